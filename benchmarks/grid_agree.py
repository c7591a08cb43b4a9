"""Do two grids agree? Each cell's k1 must lie within the other grid's 95 % interval, both ways.

    .venv/bin/python benchmarks/grid_agree.py docs/table2.csv out/grid/table2.csv

The check a speed change owes when its numbers may move by floating-point
reassociation (issue #20): the old code's grid (docs/table2.csv) against
the new code's, cell by cell; exit 1 naming the cells that do not agree.
Cells identical to the last digit are counted apart.
"""

import argparse
import csv
import sys


def read(path):
    with open(path, newline='') as f:
        return {(r['config'], r['case'], r['algorithm']): r for r in csv.DictReader(f)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('old', help="the old code's table2.csv")
    parser.add_argument('new', help="the new code's table2.csv")
    args = parser.parse_args()
    old, new = read(args.old), read(args.new)
    missing = sorted(set(old) ^ set(new))
    same = apart = 0
    print(f'{"config":<13} {"case":<8} {"algorithm":<10} {"k1 old":>8} {"+-":>7} {"k1 new":>8} {"+-":>7}  verdict')
    for key in sorted(set(old) & set(new)):
        a, b = old[key], new[key]
        k_old, ci_old, k_new, ci_new = (float(a['k1']), float(a['k1_ci95']), float(b['k1']), float(b['k1_ci95']))
        if all(a[c] == b[c] for c in a if c in b):
            verdict, same = 'identical', same + 1
        elif abs(k_new - k_old) <= min(ci_old, ci_new):
            verdict = 'within both intervals'
        else:
            verdict, apart = 'APART', apart + 1
        print(f'{key[0]:<13} {key[1]:<8} {key[2]:<10} {k_old:8.4f} {ci_old:7.4f} {k_new:8.4f} {ci_new:7.4f}  {verdict}')
    for key in missing:
        print(f'only in one grid: {"/".join(key)}')
    total = len(set(old) & set(new))
    print(f'{total} cells: {same} identical, {total - same - apart} within both intervals, {apart} apart, '
          f'{len(missing)} in one grid only')
    sys.exit(1 if apart or missing else 0)


if __name__ == '__main__':
    main()
