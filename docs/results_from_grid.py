"""Bring a finished grid (`mtd experiments --ceiling --paper ...`) into docs/: its files and results.md's tables.

    .venv/bin/python docs/results_from_grid.py out/grid --paper ../shared/data/paper-table2a.csv

It first checks that the grid is the paper's whole grid (every config, case and
algorithm with its mobile ceiling, the same number of runs in every cell, seed 1,
1000 steps after a 600-step warm-up), then copies table2.csv and ceiling.csv to
docs/, k_histograms.png and trails_*.png to docs/img/, and writes the generated
tables into docs/results.md in place of the old ones:

- under "Table 2(a) beside the paper's": paper.md's table;
- under "The paper's numbers against the mobile ceiling": each paper row against
  the grid's mobile ceiling (docs/sensitivity/joint_ceiling.py --grid);
- under "The paper's three conclusions": ranking.md;
- "Tables", up to "Plots": table2.md, every config with its two ceiling rows.

The prose around them is written by hand: the script prints the figures it
needs (the MAEs, the ceilings, the claims' verdicts). A grid that is not whole,
or a page whose sections are not where they were, is a one-line error, exit 2.
"""

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / 'sensitivity'))

from joint_ceiling import reachable_rows  # noqa: E402

from mtd_bringup.experiments import CASES, CONFIGS, MOBILE, PAPER_ALGORITHMS  # noqa: E402

PARAMS = {'seed': 1, 'steps': 1000, 'warmup': 600}
COPIED = {'table2.csv': '.', 'ceiling.csv': '.', 'k_histograms.png': 'img',
          **{f'trails_{a}.png': 'img' for a in PAPER_ALGORITHMS}}
#: results.md's headings whose first table the grid's table replaces (the heading's start is enough).
TABLE_UNDER = {
    "## Table 2(a) beside the paper's": 'paper',
    "## The paper's numbers against the mobile ceiling": 'reachable',
    "## The paper's three conclusions": 'ranking',
}
TABLES_FROM, TABLES_TO = '## Tables', '## Plots'


class Refused(Exception):
    pass


def read_csv(path):
    with open(path, newline='') as f:
        return list(csv.DictReader(f))


def check_grid(grid, runs, configs):
    """Refused unless `grid` holds every cell of the paper's grid at `runs` runs, with both ceilings, and its files."""
    for name in (*COPIED, 'table2.md', 'paper.md', 'ranking.md', 'grid.json', 'runs.jsonl'):
        if not (grid / name).is_file():
            raise Refused(f'{grid}/{name} is missing: the grid has not finished')
    params = json.loads((grid / 'grid.json').read_text())
    if params != PARAMS:
        raise Refused(f'{grid}/grid.json is {params}, not the paper grid {PARAMS}')
    cells = {(r['config'], r['case'], r['algorithm']): int(r['runs']) for r in read_csv(grid / 'table2.csv')}
    wanted = [(c, case, a) for c in configs for case in CASES for a in (*PAPER_ALGORITHMS, MOBILE)]
    short = [f'{c}/{case}/{a}: {cells.get((c, case, a), 0)}' for c, case, a in wanted if cells.get((c, case, a)) != runs]
    if short:
        raise Refused(f'{grid}/table2.csv: {len(short)} cells without {runs} runs ({", ".join(short[:3])} ...)')
    ceilings = {(r['config'], r['case'], r['ceiling']) for r in read_csv(grid / 'ceiling.csv') if r['set'] == '{}'}
    missing = [k for k in ((c, case, kind) for c in configs for case in CASES for kind in ('static', 'mobile'))
               if k not in ceilings]
    if missing:
        raise Refused(f'{grid}/ceiling.csv lacks {len(missing)} rows, the first {"/".join(missing[0])}')


def table_lines(text):
    """The lines of the first markdown table in `text`."""
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith('|')), None)
    if start is None:
        raise Refused('no table')
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith('|')), len(lines))
    return lines[start:end]


def replace_table_under(lines, heading, table):
    """`lines` with the first table after the line starting `heading` (before the next ## heading) replaced."""
    at = next((i for i, line in enumerate(lines) if line.startswith(heading)), None)
    if at is None:
        raise Refused(f'results.md has no heading {heading!r}')
    end = next((i for i in range(at + 1, len(lines)) if lines[i].startswith('## ')), len(lines))
    start = next((i for i in range(at + 1, end) if lines[i].startswith('|')), None)
    if start is None:
        raise Refused(f'results.md has no table under {heading!r}')
    stop = next((i for i in range(start, end) if not lines[i].startswith('|')), end)
    return lines[:start] + table + lines[stop:]


def replace_tables_section(lines, body):
    """`lines` with everything between the `## Tables` and `## Plots` headings replaced by `body`."""
    try:
        start, stop = lines.index(TABLES_FROM), lines.index(TABLES_TO)
    except ValueError:
        raise Refused(f'results.md lacks {TABLES_FROM!r} or {TABLES_TO!r}') from None
    if stop < start:
        raise Refused(f'results.md has {TABLES_TO!r} before {TABLES_FROM!r}')
    return lines[:start + 1] + [''] + body.strip('\n').splitlines() + [''] + lines[stop:]


def summary(grid, configs, mae, n_runs):
    """The figures results.md's prose gives, printed for the hand-written parts."""
    print(f"MAE over all {mae['all'][1]} numbers: {mae['all'][0]:.3f}; over the {mae['reachable'][1]} reachable: "
          f"{mae['reachable'][0]:.3f}; known case's {mae['known'][1]}: {mae['known'][0]:.3f}; unknown case's "
          f"{mae['unknown'][1]}: {mae['unknown'][0]:.3f} ({n_runs} runs per cell)")
    rows = read_csv(grid / 'table2.csv')
    static = {(r['config'], r['case']): 1.0 - float(r['k0']) for r in read_csv(grid / 'ceiling.csv')
              if r['ceiling'] == 'static'}
    for config in configs:
        for case in CASES:
            cell = {r['algorithm']: r for r in rows if r['config'] == config and r['case'] == case}
            seen = {a: 1.0 - float(r['k0']) for a, r in cell.items()}
            best = max(PAPER_ALGORITHMS, key=seen.get)
            print(f'{config:12} {case:7} static {static[(config, case)]:.3f}  mobile {seen[MOBILE]:.3f}  '
                  f'best seen {best} {seen[best]:.3f}  margin {seen[MOBILE] - seen[best]:+.3f}  '
                  + '  '.join(f"{a} k1 {float(cell[a]['k1']):.3f} ± {float(cell[a]['k1_ci95']):.3f}"
                              f" way {float(cell[a]['static_to_mobile']):.2f}" for a in PAPER_ALGORITHMS))
    print((grid / 'ranking.md').read_text())


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('grid', help="the grid's --out directory")
    p.add_argument('--paper', required=True, help="the paper's Table 2(a) as CSV (the grid's --paper)")
    p.add_argument('--runs', type=int, default=50, help="runs every cell must have (default: the paper's 50)")
    p.add_argument('--configs', nargs='+', default=list(CONFIGS), choices=CONFIGS,
                   help='the configs the grid must have (default: all seven)')
    p.add_argument('--docs', default=str(HERE), help='the docs directory to write (default: this one)')
    args = p.parse_args()
    grid, docs = Path(args.grid), Path(args.docs)
    try:
        check_grid(grid, args.runs, args.configs)
        page = docs / 'results.md'
        lines = page.read_text().splitlines()
        reach, mae, n_runs = reachable_rows(grid, args.paper)
        if n_runs != args.runs:
            raise Refused(f'{grid}/runs.jsonl has {n_runs} runs in some standard cell, not {args.runs}')
        tables = {'paper': table_lines((grid / 'paper.md').read_text()), 'reachable': reach,
                  'ranking': table_lines((grid / 'ranking.md').read_text())}
        for heading, name in TABLE_UNDER.items():
            lines = replace_table_under(lines, heading, tables[name])
        lines = replace_tables_section(lines, (grid / 'table2.md').read_text())
    except (Refused, OSError, KeyError, ValueError) as exc:
        print(f'results_from_grid: {exc}', file=sys.stderr)
        return 2
    for name, where in COPIED.items():
        shutil.copyfile(grid / name, docs / where / name)
    page.write_text('\n'.join(lines) + '\n')
    print(f'copied {", ".join(COPIED)} from {grid}; wrote the tables of {page}')
    summary(grid, args.configs, mae, n_runs)
    return 0


if __name__ == '__main__':
    sys.exit(main())
