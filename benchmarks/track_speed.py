"""What sharing a run's targets saves the grid (engine.target_track).

The grid's configs fall into groups that move targets alike (world.targets_fingerprint: standard,
fov75, fov30 and sensors7 are one). For each group and case, the runs of the paper's three
algorithms on every config of the group, for one seed and run index, are computed twice in turns
on this one core: each run stepping its own targets (as before), and one TargetTrack plus every
run on it (as `mtd experiments` does). Prints the seconds of both, timed around exactly that work,
and their ratio; the per-scenario caches are built first, as a grid worker does once.

    .venv/bin/python benchmarks/track_speed.py [--runs 1] [--steps 1000] [--warmup 600]
"""

import argparse
import time

import numpy as np

from mtd_core import engine
from mtd_core.scenario import load_scenario
from mtd_core.world import targets_fingerprint

CONFIGS = ('standard', 'fov75', 'fov30', 'sensors7', 'obstacles8', 'no_obstacles', 'sources4')
ALGORITHMS = ('krishna', 'parker', 'sj')


def alone(scenarios, case, run, steps, warmup):
    return [engine.run_once(sc, case, a, 1, run, steps, warmup).counts for sc in scenarios for a in ALGORITHMS]


def shared(scenarios, case, run, steps, warmup):
    track = engine.target_track(scenarios[0], case, 1, run, steps, warmup)
    return [engine.run_once(sc, case, a, 1, run, steps, warmup, track=track).counts
            for sc in scenarios for a in ALGORITHMS]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=1)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--warmup', type=int, default=600)
    args = parser.parse_args()
    groups = {}
    for config in CONFIGS:
        scenario = load_scenario(config)
        groups.setdefault(targets_fingerprint(scenario), []).append(scenario)
    print(f'{"configs":<38}{"case":<9}{"alone s":>9}{"shared s":>10}{"ratio":>7}')
    totals = np.zeros(2)
    for scenarios in groups.values():
        names = ', '.join(sc.name for sc in scenarios)
        for case in ('known', 'unknown'):
            for sc in scenarios:
                alone([sc], case, 99, 5, 0)                  # the caches, as a worker builds them once
            spent = np.zeros(2)
            for run in range(args.runs):
                counts = {}
                for way in (alone, shared) if run % 2 == 0 else (shared, alone):
                    start = time.perf_counter()
                    counts[way] = way(scenarios, case, run, args.steps, args.warmup)
                    spent[int(way is shared)] += time.perf_counter() - start
                if not all(np.array_equal(a, b) for a, b in zip(counts[alone], counts[shared])):
                    raise SystemExit(f'{names} {case} run {run}: the shared track changed a count')
            totals += spent
            print(f'{names:<38}{case:<9}{spent[0]:>9.2f}{spent[1]:>10.2f}{spent[1] / spent[0]:>7.3f}', flush=True)
    print(f'{"all":<47}{totals[0]:>9.2f}{totals[1]:>10.2f}{totals[1] / totals[0]:>7.3f}')
    print(f"the grid on shared tracks takes {totals[1] / totals[0]:.3f} of its time stepping every run's own targets")


if __name__ == '__main__':
    main()
