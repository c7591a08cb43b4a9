"""What sharing a run's targets between algorithms saves the grid (engine.target_track).

For each config and case, the runs of the paper's three algorithms for one seed and run index,
computed twice in turns on this one core: each run stepping its own targets (as before), and one
TargetTrack plus the three runs on it (as `mtd experiments` does). Prints the seconds of both,
timed around exactly that work, and their ratio; the per-scenario caches are built first, as a
grid worker does once.

    .venv/bin/python benchmarks/track_speed.py [--runs 1] [--steps 1000] [--warmup 600]
"""

import argparse
import time

import numpy as np

from mtd_core import engine
from mtd_core.scenario import load_scenario

CONFIGS = ('standard', 'fov75', 'fov30', 'sensors7', 'obstacles8', 'no_obstacles', 'sources4')
ALGORITHMS = ('krishna', 'parker', 'sj')


def alone(scenario, case, run, steps, warmup):
    return [engine.run_once(scenario, case, a, 1, run, steps, warmup).counts for a in ALGORITHMS]


def shared(scenario, case, run, steps, warmup):
    track = engine.target_track(scenario, case, 1, run, steps, warmup)
    return [engine.run_once(scenario, case, a, 1, run, steps, warmup, track=track).counts for a in ALGORITHMS]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=1)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--warmup', type=int, default=600)
    args = parser.parse_args()
    print(f'{"config":<14}{"case":<9}{"alone s":>9}{"shared s":>10}{"ratio":>7}')
    totals = np.zeros(2)
    for config in CONFIGS:
        scenario = load_scenario(config)
        for case in ('known', 'unknown'):
            alone(scenario, case, 99, 5, 0)                  # the caches, as a worker builds them once
            spent = np.zeros(2)
            for run in range(args.runs):
                counts = {}
                for way in (alone, shared) if run % 2 == 0 else (shared, alone):
                    start = time.perf_counter()
                    counts[way] = way(scenario, case, run, args.steps, args.warmup)
                    spent[int(way is shared)] += time.perf_counter() - start
                if not all(np.array_equal(a, b) for a, b in zip(counts[alone], counts[shared])):
                    raise SystemExit(f'{config} {case} run {run}: the shared track changed a count')
            totals += spent
            print(f'{config:<14}{case:<9}{spent[0]:>9.2f}{spent[1]:>10.2f}{spent[1] / spent[0]:>7.3f}', flush=True)
    print(f'{"all":<23}{totals[0]:>9.2f}{totals[1]:>10.2f}{totals[1] / totals[0]:>7.3f}')
    print(f"the grid on shared tracks takes {totals[1] / totals[0]:.3f} of its time stepping every run's own targets")


if __name__ == '__main__':
    main()
