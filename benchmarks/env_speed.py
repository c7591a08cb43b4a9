"""The learning env's stepping rate against engine.run_once's, with a trivial policy, in alternating pairs.

    .venv/bin/python benchmarks/env_speed.py [--pairs 6] [--steps 1000] [--algorithm random] [--flat] [--policy stay]

Both run the same agents on the standard scenario after its 600 warm-up
steps. By default they are a bundled algorithm (`--algorithm`, the random
walk: next to no cost of its own): run_once as `mtd sim` runs it, the env as
`env.drive` drives it, deciding on the env's raw Observations (the env
encodes every agent's observation as a learner gets it as well: a Dict, or
with `--flat` one vector). With `--policy stay` the env is stepped as a
learner steps it: a trivial policy reads each agent's encoding and keeps
the sensor where it is, the env sends its default messages, and no raw
Observation is made; run_once runs `stationary`, the bundled algorithm
that does the same, and the counts must be equal. Only the measured
steps are timed: run_once's from its first step's `on_step` to its end,
the env's from the end of `reset` to the end of the episode, both in CPU
time (time.process_time), which a loaded host sways less than the wall
clock. The pairs alternate which goes first.
"""

import argparse
import statistics
import time

import numpy as np

from mtd_core.engine import make_agents, run_once
from mtd_core.env import STAY, MtdEnv
from mtd_core.scenario import load_scenario


def engine_rate(scenario, case, algorithm, seed, steps, flat=False):
    started = []
    run_once(scenario, case, algorithm, seed, 0, steps, on_step=lambda *_: started or started.append(time.process_time()))
    return (steps - 1) / (time.process_time() - started[0])


def stay_rate(scenario, case, _algorithm, seed, steps, flat=False, counts=None):
    """The env stepped by a policy of the encodings that keeps every sensor where it is."""
    env = MtdEnv(scenario, case, steps=steps, flat=flat)
    obs, infos = env.reset(seed=seed)
    seen = [infos[env.possible_agents[0]]['counts']]
    start = time.process_time()
    while env.agents:
        obs, _, _, _, infos = env.step({name: stay_policy(o) for name, o in obs.items()})
        seen.append(infos[env.possible_agents[0]]['counts'])
    took = time.process_time() - start
    if counts is not None:
        counts.append(np.array(seen))
    return (steps - 1) / took


def stay_policy(_encoded):
    return STAY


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


def check_stay(scenario, case, steps, flat):
    """The trivial policy's counts are `stationary`'s in run_once, or the pair timed different runs."""
    counts = []
    stay_rate(scenario, case, 'stationary', 1, steps, flat, counts)
    if not np.array_equal(counts[0], run_once(scenario, case, 'stationary', 1, 0, steps).counts):
        raise SystemExit(f'env_speed.py: {case}: the env with every sensor staying differs from run_once of stationary')


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--pairs', type=int, default=6)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--algorithm', default='random')
    parser.add_argument('--flat', action='store_true', help='flat observations (one Box) instead of the Dict')
    parser.add_argument('--policy', choices=('algorithm', 'stay'), default='algorithm',
                        help="algorithm: --algorithm on the raw Observations; stay: a learner's trivial policy")
    args = parser.parse_args()
    algorithm, stepped = (args.algorithm, env_rate) if args.policy == 'algorithm' else ('stationary', stay_rate)
    scenario = load_scenario('standard')
    print('| case | run_once (steps/s) | env (steps/s) | env / run_once, mean of pairs (min .. max) |\n|---|---|---|---|')
    for case in ('known', 'unknown'):
        engine, env = [], []
        for pair in range(args.pairs):
            first, second = (engine_rate, stepped) if pair % 2 == 0 else (stepped, engine_rate)
            a = first(scenario, case, algorithm, 1 + pair, args.steps, args.flat)
            b = second(scenario, case, algorithm, 1 + pair, args.steps, args.flat)
            (engine if first is engine_rate else env).append(a)
            (env if first is engine_rate else engine).append(b)
        if args.policy == 'stay':
            check_stay(scenario, case, args.steps, args.flat)
        ratios = [b / a for a, b in zip(engine, env)]
        print(f'| {case} | {statistics.mean(engine):.0f} | {statistics.mean(env):.0f} | '
              f'{statistics.mean(ratios):.2f} ({min(ratios):.2f} .. {max(ratios):.2f}) |', flush=True)


if __name__ == '__main__':
    main()
