"""A short launch's start-up, this tree against another checkout, in alternating pairs: wall, CPU and peak memory.

    git worktree add --detach ../before REV        # and its colcon build: see trees.py
    .venv/bin/python -m benchmarks startup --before ../before --pairs 4 --algorithms random krishna

Each run is `mtd launch --algorithm A --steps 5 --no-bag` (standard scenario, seed 1, one agent a
process: a world, an evaluator and 5 agents) in a process of its own with one tree's sources on its
path. Five lockstep steps (after the world's warm-up, which it steps alone before the agents join)
make the run almost all start-up and wind-down: interpreters, imports, a Fast DDS participant and the
kernels' cache in every node. Its figures are the whole command's,
from `os.wait4`: wall seconds, the CPU seconds of the launcher and every node it reaped, and the
largest peak resident memory of any of them. One run of each tree and algorithm comes first,
uncounted, so that each tree's kernels are in its cache; then the trees take turns, before then after.
"""

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from tables import markdown
from trees import PACKAGES


def one_launch(tree, algorithm, steps):
    """(wall s, CPU s, peak MiB) of one launch with `tree`'s sources."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(Path(tree) / 'src' / p) for p in PACKAGES))
    command = [sys.executable, '-m', 'mtd_bringup.cli', 'launch', '--algorithm', algorithm, '--steps', str(steps),
               '--no-bag']
    start = time.monotonic()
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with proc.stderr:
        err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f'{tree}: mtd launch --algorithm {algorithm} exited {proc.returncode}: '
                         + ' | '.join(err.strip().splitlines()[-2:]))
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024


def mean(values):
    return sum(values) / len(values)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--before', required=True, help='the other tree (its src/ and its ros2_ws build are used)')
    parser.add_argument('--pairs', type=int, default=4)
    parser.add_argument('--steps', type=int, default=5)
    parser.add_argument('--algorithms', nargs='+', default=['random', 'krishna'])
    args = parser.parse_args()
    after = Path(__file__).resolve().parents[1]
    before = Path(args.before).resolve()
    if not (before / 'ros2_ws' / 'install').is_dir():
        parser.error(f'{args.before} has no ros2_ws/install: build it with colcon first (see trees.py)')
    rows = []
    for algorithm in args.algorithms:
        one_launch(before, algorithm, args.steps)
        one_launch(after, algorithm, args.steps)
        runs = {'before': [], 'after': []}
        for _ in range(args.pairs):
            runs['before'].append(one_launch(before, algorithm, args.steps))
            runs['after'].append(one_launch(after, algorithm, args.steps))
        (wall_b, cpu_b, mem_b), (wall_a, cpu_a, mem_a) = ([mean(column) for column in zip(*runs[tree])]
                                                          for tree in ('before', 'after'))
        ratios = [a[1] / b[1] for b, a in zip(runs['before'], runs['after'])]
        rows.append((algorithm, len(ratios), f'{wall_b:.2f}', f'{wall_a:.2f}', f'{wall_a / wall_b:.2f}',
                     f'{cpu_b:.2f}', f'{cpu_a:.2f}', ', '.join(f'{r:.2f}' for r in ratios), f'{cpu_a / cpu_b:.2f}',
                     f'{mem_b:.0f}', f'{mem_a:.0f}'))
        print(f'{algorithm}: CPU after / before {cpu_a / cpu_b:.2f}', file=sys.stderr, flush=True)
    print(markdown(('algorithm', 'pairs', 'before wall s', 'after wall s', 'wall after / before', 'before CPU s',
                    'after CPU s', 'each pair', 'CPU after / before', 'before peak MiB',
                    'after peak MiB'), rows))
    return 0


if __name__ == '__main__':
    sys.exit(main())
