"""What the mobile ceiling's row costs the grid: its run against the runs of the three algorithms, in alternating pairs.

For each config and case, pair i times the mobile ceiling's run i and then
the runs i of Krishna, Parker and SJ (process CPU time, each stepping its
own targets); the ratio of the two sums is what `mtd experiments --ceiling`
adds to that cell of the grid, on top of the algorithms' own time.

    nice -n 19 .venv/bin/python benchmarks/mobile_ceiling_speed.py --pairs 2 --configs standard sources4
"""

import argparse
import time

from mtd_core import engine, mobile_ceiling
from mtd_core.algorithms import PAPER_ALGORITHMS
from mtd_core.scenario import load_scenario


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--pairs', type=int, default=2)
    p.add_argument('--steps', type=int, default=1000)
    p.add_argument('--configs', nargs='+', default=['standard', 'sources4'])
    args = p.parse_args()
    total = {'mobile': 0.0, 'algorithms': 0.0}
    print('| config | case | mobile ceiling, CPU s per run | the three algorithms, CPU s per run | ratio |')
    print('|---|---|---|---|---|')
    for config in args.configs:
        scenario = load_scenario(config)
        for case in ('known', 'unknown'):
            mobile = algorithms = 0.0
            for r in range(args.pairs):
                start = time.process_time()
                mobile_ceiling.run_once(scenario, case, 1, r, args.steps)
                mid = time.process_time()
                for algorithm in PAPER_ALGORITHMS:
                    engine.run_once(scenario, case, algorithm, 1, r, args.steps)
                algorithms += time.process_time() - mid
                mobile += mid - start
            total['mobile'] += mobile
            total['algorithms'] += algorithms
            print(f'| {config} | {case} | {mobile / args.pairs:.2f} | {algorithms / args.pairs:.2f} | '
                  f'{mobile / algorithms:.2f} |', flush=True)
    print(f"| all | | | | {total['mobile'] / total['algorithms']:.2f} |")


if __name__ == '__main__':
    main()
