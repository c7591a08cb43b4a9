"""In-process CPU seconds per run of this tree against another checkout's sources, in alternating (paired) runs.

    git archive REV src | tar -x -C ../before        # or a worktree of REV
    .venv/bin/python benchmarks/paired_engine_speed.py --before ../before [--pairs 5] [--cases parker:standard:known]

Each run is a fresh process with one tree's `mtd_core` on its path: a 5-step run to load (or compile) the
kernels and build the per-scenario caches, as `engine_speed.time_runs` does, then `engine.run_once` at
the scenario's own length (600 warm-up + 1000 steps, seed 1, run 0), timed alone by its CPU time (one
thread: on an idle host, its wall time; on a shared one, without the waits for a core). The two trees
take turns, before then after, so a busy host slows both alike; the ratio is after / before of the means.
"""

import argparse
import os
import subprocess
import sys
from pathlib import Path

ONE_RUN = '''
import sys, time
from mtd_core import engine
from mtd_core.scenario import load_scenario
scenario = load_scenario(sys.argv[1])
engine.run_once(scenario, sys.argv[2], sys.argv[3], seed=1, run=99, steps=5, warmup=0)
start = time.process_time()
engine.run_once(scenario, sys.argv[2], sys.argv[3], seed=1, run=0)
print(time.process_time() - start)
'''


def seconds(tree, config, case, algorithm):
    """Seconds of one run with `tree`'s mtd_core (None: this tree's)."""
    env = dict(os.environ)
    if tree is not None:
        env['PYTHONPATH'] = str(Path(tree) / 'src' / 'mtd_core')
    out = subprocess.run([sys.executable, '-c', ONE_RUN, config, case, algorithm], env=env, check=True,
                         capture_output=True, text=True, timeout=1800).stdout
    return float(out.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--before', required=True, help='the other tree (its src/mtd_core is used)')
    parser.add_argument('--pairs', type=int, default=5)
    parser.add_argument('--cases', nargs='+', default=['stationary:standard:known', 'parker:standard:known'],
                        metavar='ALG:CONFIG:CASE')
    args = parser.parse_args()
    if not (Path(args.before) / 'src' / 'mtd_core' / 'mtd_core').is_dir():
        parser.error(f'{args.before} has no src/mtd_core/mtd_core')
    print('| algorithm, config, case | before (CPU s/run) | after (CPU s/run) | after / before |\n|---|---|---|---|')
    for item in args.cases:
        algorithm, config, case = item.split(':')
        before, after = [], []
        for _ in range(args.pairs):
            before.append(seconds(args.before, config, case, algorithm))
            after.append(seconds(None, config, case, algorithm))
        mean_b, mean_a = sum(before) / len(before), sum(after) / len(after)
        print(f'| {algorithm}, {config}, {case} | {", ".join(f"{s:.2f}" for s in before)} (mean {mean_b:.2f}) | '
              f'{", ".join(f"{s:.2f}" for s in after)} (mean {mean_a:.2f}) | {mean_a / mean_b:.3f} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
