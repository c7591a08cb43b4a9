"""The learning env's stepping rate against engine.run_once's, with a trivial policy, in alternating pairs.

    .venv/bin/python benchmarks/env_speed.py [--pairs 6] [--steps 1000] [--algorithm random] [--flat]

Both run the same agents (`--algorithm`, the bundled random walk by
default: a policy that costs next to nothing) on the standard scenario
after its 600 warm-up steps: run_once as `mtd sim` runs it, the env as
`env.drive` drives it (the env encodes every agent's observation as a
learner gets it: a Dict, or with `--flat` one vector). Only the measured
steps are timed: run_once's from its first step's `on_step` to its end,
the env's from the end of `reset` to the end of the episode, both in CPU
time (time.process_time), which a loaded host sways less than the wall
clock. The pairs alternate which goes first.
"""

import argparse
import statistics
import time

from mtd_core.engine import make_agents, run_once
from mtd_core.env import MtdEnv
from mtd_core.scenario import load_scenario


def engine_rate(scenario, case, algorithm, seed, steps, flat=False):
    started = []
    run_once(scenario, case, algorithm, seed, 0, steps, on_step=lambda *_: started or started.append(time.process_time()))
    return (steps - 1) / (time.process_time() - started[0])


def env_rate(scenario, case, algorithm, seed, steps, flat=False):
    env = MtdEnv(scenario, case, steps=steps, flat=flat)
    agents = make_agents(scenario, algorithm, seed, 0)
    env.reset(seed=seed)
    start = time.process_time()
    while env.agents:
        actions, messages = {}, {}
        for name, agent, obs in zip(env.possible_agents, agents, env.observations):
            actions[name] = agent.decide(obs)
            messages[name] = agent.message(obs)
        env.step(actions, messages)
    return (steps - 1) / (time.process_time() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--pairs', type=int, default=6)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--algorithm', default='random')
    parser.add_argument('--flat', action='store_true', help='flat observations (one Box) instead of the Dict')
    args = parser.parse_args()
    scenario = load_scenario('standard')
    print('| case | run_once (steps/s) | env (steps/s) | env / run_once, mean of pairs (min .. max) |\n|---|---|---|---|')
    for case in ('known', 'unknown'):
        engine, env = [], []
        for pair in range(args.pairs):
            first, second = (engine_rate, env_rate) if pair % 2 == 0 else (env_rate, engine_rate)
            a = first(scenario, case, args.algorithm, 1 + pair, args.steps, args.flat)
            b = second(scenario, case, args.algorithm, 1 + pair, args.steps, args.flat)
            (engine if first is engine_rate else env).append(a)
            (env if first is engine_rate else engine).append(b)
        ratios = [b / a for a, b in zip(engine, env)]
        print(f'| {case} | {statistics.mean(engine):.0f} | {statistics.mean(env):.0f} | '
              f'{statistics.mean(ratios):.2f} ({min(ratios):.2f} .. {max(ratios):.2f}) |', flush=True)


if __name__ == '__main__':
    main()
