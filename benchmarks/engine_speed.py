"""In-process speed: CPU seconds per run per algorithm against the stationary baseline, Krishna's planning time
against its horizon T, and the projected time of the full experiment grid on this machine.

    .venv/bin/python benchmarks/engine_speed.py [--runs 2] [--steps 1000] [--parts engine krishna grid]

Every figure is process CPU time (`time.process_time`), which a loaded host
sways far less than the wall clock: one run is one thread. A short run first
builds the per-scenario caches, as each grid worker does once, so set-up is
not in the figures. The grid projection times, per case and group of configs
that move targets alike (`world.targets_fingerprint`), what the grid does for
one seed and run index: one shared TargetTrack and a run of each paper
algorithm on each config; times 50 runs, over this machine's cores.
"""

import argparse
import os
import time

import numpy as np
from tables import markdown

from mtd_core import engine
from mtd_core.algorithms import REGISTRY
from mtd_core.algorithms.base import Observation
from mtd_core.scenario import load_scenario
from mtd_core.world import targets_fingerprint

CONFIGS = ('standard', 'fov75', 'fov30', 'sensors7', 'obstacles8', 'no_obstacles', 'sources4')
GRID_TARGET_MIN = 8.0           # issue #11


def time_runs(scenario, case, algorithm, runs, steps, warmup, run=0):
    """CPU seconds per run, after a short run that builds the per-scenario caches and loads the kernels."""
    engine.run_once(scenario, case, algorithm, seed=1, run=99, steps=50, warmup=50)
    start = time.process_time()
    for r in range(run, run + runs):
        engine.run_once(scenario, case, algorithm, seed=1, run=r, steps=steps, warmup=warmup)
    return (time.process_time() - start) / runs


def time_grid_group(scenarios, case, algorithms, steps, warmup):
    """CPU seconds of what the grid does for one seed and run index of scenarios that move targets alike."""
    for scenario in scenarios:
        for algorithm in algorithms:
            engine.run_once(scenario, case, algorithm, seed=1, run=99, steps=50, warmup=50)
    start = time.process_time()
    track = engine.target_track(scenarios[0], case, 1, 0, steps, warmup)
    for scenario in scenarios:
        for algorithm in algorithms:
            engine.run_once(scenario, case, algorithm, 1, 0, steps, warmup, track=track)
    return time.process_time() - start


def krishna_planning_time(scenario, horizons, steps=150):
    """Mean decide() CPU time of one Krishna sensor per step, against the horizon T."""
    out = []
    for horizon in horizons:
        scenario_t = scenario.__class__(**{**scenario.__dict__,
                                           'algorithms': {**scenario.algorithms, 'krishna': {'horizon': horizon}}})
        agents = engine.make_agents(scenario_t, 'krishna', 1, 0)
        world = engine.World(scenario_t, 'known', engine.world_rng(1, 0))
        spent, calls = 0.0, 0
        inbox = []
        for t in range(steps):
            snap = world.observe()
            commands, outbox = np.zeros((scenario.n_sensors, 2)), []
            for i, agent in enumerate(agents):
                obs = Observation(t, i, snap.sensors[i], snap.visible_targets(i),
                                  tuple(m for m in inbox if m.sensor_id != i))
                t0 = time.process_time()
                commands[i] = agent.decide(obs)
                if t >= 20:
                    spent += time.process_time() - t0
                    calls += 1
                msg = agent.message(obs)
                if msg is not None:
                    outbox.append(msg)
            inbox = engine.transmit(outbox)
            world.advance(commands)
        out.append((horizon, spent / calls * 1e6))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=2)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--warmup', type=int, default=600)
    parser.add_argument('--parts', nargs='+', choices=('engine', 'krishna', 'grid'), default=['engine', 'krishna', 'grid'])
    parser.add_argument('--horizons', type=int, nargs='+', default=[2, 4, 6, 8, 10], help="Krishna's T to time")
    parser.add_argument('--configs', nargs='+', choices=CONFIGS, default=list(CONFIGS), help='the grid projection')
    args = parser.parse_args()
    scenario = load_scenario('standard')
    if 'engine' in args.parts:
        algorithms = [a for a in ('stationary', 'random', 'local', 'parker', 'sj', 'krishna') if a in REGISTRY]
        print(f'In-process engine, standard scenario, {args.runs} runs x ({args.warmup} + {args.steps}) steps, '
              'CPU seconds of one thread; each run beside a stationary run of the same index, in turn first')
        rows = []
        for a in algorithms:
            for case in ('known', 'unknown'):
                seconds, base = 0.0, 0.0
                for r in range(args.runs):       # each run beside a stationary run, in turn first
                    pair = [(a, case), ('stationary', 'known')][::1 if r % 2 == 0 else -1]
                    got = {key: time_runs(scenario, key[1], key[0], 1, args.steps, args.warmup, run=r) for key in pair}
                    seconds, base = seconds + got[(a, case)], base + got[('stationary', 'known')]
                seconds, base = seconds / args.runs, base / args.runs
                rows.append((a, case, f'{seconds:.3f}', f'{(args.steps + args.warmup) / seconds:.0f}', f'{base:.3f}',
                             f'{seconds / base:.2f}'))
        print(markdown(('algorithm', 'case', 'CPU s/run', 'steps/s', 'stationary, known, beside it (CPU s/run)',
                        'x stationary'), rows), flush=True)

    if 'krishna' in args.parts and 'krishna' in REGISTRY:
        print('\nKrishna: mean decide() CPU time per sensor per step against the horizon T (the default is 6)')
        times = krishna_planning_time(scenario, args.horizons)
        base = dict(times).get(6, times[0][1])
        print(markdown(('T', 'decide() us', 'x T = 6' if 6 in args.horizons else f'x T = {times[0][0]}'),
                       [(h, f'{us:.0f}', f'{us / base:.2f}') for h, us in times]), flush=True)

    if 'grid' in args.parts:
        paper = [a for a in ('krishna', 'parker', 'sj') if a in REGISTRY]
        groups = {}
        for config in args.configs:
            sc = load_scenario(config)
            groups.setdefault(targets_fingerprint(sc), []).append(sc)
        rows, total = [], 0.0
        for scenarios in groups.values():
            for case in ('known', 'unknown'):
                seconds = time_grid_group(scenarios, case, paper, args.steps, args.warmup)
                total += seconds
                rows.append((', '.join(s.name for s in scenarios), case, f'{seconds:.2f}'))
        print(f'\nThe grid: per case and group of configs that move targets alike, one TargetTrack and one run of '
              f'each of {", ".join(paper)} on each config ({args.warmup} + {args.steps} steps), CPU s')
        print(markdown(('configs', 'case', 'CPU s'), rows))
        cores = len(os.sched_getaffinity(0))
        grid = 50 * total / cores / 60
        print(f'\nProjected: {len(args.configs)} configs x 2 cases x {len(paper)} algorithms x 50 runs on {cores} cores '
              '(time the real thing with: time .venv/bin/mtd experiments --out out/grid-timing)')
        print(markdown(('configs', 'cores', 'projected min', 'target min (issue #11)', 'projected / target'),
                       [(len(args.configs), cores, f'{grid:.1f}', f'{GRID_TARGET_MIN:.0f}',
                         f'{grid / GRID_TARGET_MIN:.2f}')]))


if __name__ == '__main__':
    main()
