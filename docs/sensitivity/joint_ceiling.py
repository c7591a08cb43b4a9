"""The mobile ceiling over a joint grid of world readings (issue #21, deliverable 2).

For every combination of the readings of one case (the standard config, the
others at their defaults), the mobile ceiling (`mtd_core.mobile_ceiling`)
runs on the grid's seed and run indices, and its seen fraction (1 - k0) is
set against the highest seen fraction of the paper's Table 2(a) in that case
(`--paper`): a world in which the ceiling stays below the paper's number
cannot hold that number, whatever the algorithm.

Runs are added to a world until its 95% interval is clear of the paper's
number (after at least --min-runs) or it has --max-runs: a world far below
is called with few runs, one near the paper's number gets the most.

    nice -n 19 .venv/bin/python docs/sensitivity/joint_ceiling.py --paper ../shared/data/paper-table2a.csv \
        --case unknown --out out/joint_ceiling.jsonl
    .venv/bin/python docs/sensitivity/joint_ceiling.py --paper ../shared/data/paper-table2a.csv \
        --report out/joint_ceiling.jsonl --plot docs/sensitivity/joint_ceiling.png
    .venv/bin/python docs/sensitivity/joint_ceiling.py --paper ../shared/data/paper-table2a.csv --grid out/grid

The output holds one JSON line per world, case and run (it resumes, and more
runs can be added later with a higher --max-runs); --report prints the
markdown table of every world, highest ceiling first (several files may be
given). --grid reads a grid's runs (`mtd experiments --ceiling`) and sets each
row of the paper's table against the mobile ceiling of its case: the rows
whose seen fraction is above the ceiling's 95% interval no algorithm could
reach in that world, and the MAE is given over all the numbers and over the
rows that are not.
"""

import argparse
import itertools
import json
from pathlib import Path

import numpy as np
import yaml

from mtd_bringup.comparison import read_paper_table
from mtd_core import metrics, mobile_ceiling
from mtd_core.scenario import load_scenario, with_overrides

#: The readings searched jointly per case: the paper's text allows each (docs/model.md gives the defaults' reasons).
#: The FOV is the default's half-width 60, the largest reading of "FOV ... 60 pixels" (side 60 and radius 60 see
#: less); `--reading` replaces any of these.
READINGS = {
    'known': {
        'emission_rate': [0.025, 0.0125],             # lambda per step per source, or shared by the two sources
        'target_speed': [2.0, 1.0],
        'sensor_speed': [3.0, 6.0],
        'emission_frame': ['wall', 'screen'],
        'warmup': [600, 0],                           # a filled area, or measuring from the empty start
    },
    'unknown': {
        'emission_rate': [0.025, 0.0125, 0.005, 0.0025],   # the paper states lambda for the known case only
        'target_speed': [2.0, 1.0],
        'sensor_speed': [3.0, 6.0],
        'unknown_target_wall': ['leave', 'stay'],     # unknown-case targets leave the area, or stay in it
        'source_speed': [2.0, 0.0],                   # sources walk along their wall, or stand
        'emission_frame': ['wall', 'screen'],
        'warmup': [600, 0],
    },
}


def paper_best(path):
    """{case: (the highest seen fraction (1 - k0) of the paper's table in that case, its algorithm)}."""
    best = {}
    for (algorithm, case), ks in read_paper_table(path).items():
        seen = round(1.0 - ks[0], 6)
        if seen > best.get(case, (-1.0, ''))[0]:
            best[case] = (seen, algorithm)
    return best


def parse_reading(spec):
    key, _, values = spec.partition('=')
    if not key or not values:
        raise SystemExit(f'joint_ceiling: --reading {spec!r}: expected KEY=V1;V2 (values as YAML, ; between them)')
    values = [yaml.safe_load(v) for v in values.split(';')]
    return key, [as_value(key, v) for v in values]


def as_value(key, value):
    """Speeds and rates as floats (2 and 2.0 are one world), the warm-up as a whole number of steps."""
    if isinstance(value, int) and not isinstance(value, bool) and key != 'warmup':
        return float(value)
    return value


def worlds(readings):
    keys = list(readings)
    return [dict(zip(keys, values)) for values in itertools.product(*readings.values())]


def world_key(world, case, steps):
    return json.dumps([world, case, steps], sort_keys=True)


def load(*paths):
    """{world key: {run: row}} of the runs already in `paths`."""
    runs = {}
    for path in paths:
        if Path(path).exists():
            for line in Path(path).read_text().splitlines():
                row = json.loads(line)
                runs.setdefault(world_key(row['world'], row['case'], row['steps']), {})[row['run']] = row
    return runs


def interval(seen):
    """(mean, half-width of the 95% Student-t interval) of the runs' seen fractions."""
    seen = np.asarray(seen, dtype=float)
    if len(seen) < 2:
        return float(seen.mean()), float('inf')
    return float(seen.mean()), float(metrics.t975(len(seen) - 1) * seen.std(ddof=1) / np.sqrt(len(seen)))


def call(mean, half, best):
    if mean + half < best:
        return 'below'
    if mean - half >= best:
        return 'reaches'
    return 'cannot tell'


def search(args, best):
    readings = dict(READINGS[args.case])
    readings.update(parse_reading(s) for s in args.reading or ())
    todo = worlds(readings)
    if args.shard:
        index, count = (int(x) for x in args.shard.split('/'))
        todo = todo[index::count]
    done = load(args.out)
    base = load_scenario('standard')
    target = best[args.case][0]
    with open(args.out, 'a') as log:
        for world in todo:
            runs = done.get(world_key(world, args.case, args.steps), {})
            scenario = with_overrides(base, {k: v for k, v in world.items() if k != 'warmup'})
            warmup = world.get('warmup', scenario.warmup)
            while len(runs) < args.max_runs:
                if len(runs) >= args.min_runs and call(*interval([r['seen'] for r in runs.values()]), target) != \
                        'cannot tell':
                    break
                run = len(runs)
                k = mobile_ceiling.run_once(scenario, args.case, args.seed, run, args.steps, warmup).summary().fractions
                row = {'world': world, 'case': args.case, 'steps': args.steps, 'seed': args.seed, 'run': run,
                       'seen': 1.0 - float(k[0]), 'k': [float(x) for x in k[:4]]}
                runs[run] = row
                log.write(json.dumps(row) + '\n')
                log.flush()
            mean, half = interval([r['seen'] for r in runs.values()])
            print(f'{args.case} {json.dumps(world)}: {mean:.3f} +- {half:.3f} ({len(runs)} runs), '
                  f'{call(mean, half, target)} {target:.2f}', flush=True)


def cells(paths, best):
    out = []
    for key, runs in load(*paths).items():
        world, case, steps = json.loads(key)
        mean, half = interval([r['seen'] for r in runs.values()])
        out.append({'world': world, 'case': case, 'steps': steps, 'runs': len(runs), 'seen': mean, 'ci95': half,
                    'best': best[case][0], 'call': call(mean, half, best[case][0])})
    return sorted(out, key=lambda c: (c['case'], -c['seen']))


def report(args, best):
    rows = cells(args.report, best)
    present = set(k for c in rows for k in c['world'])
    keys = [k for k in READINGS['unknown'] if k in present] + sorted(present - set(READINGS['unknown']))
    print('| case | ' + ' | '.join(keys) + " | runs | mobile ceiling seen | paper's best | call |")
    print('|---|' + '---|' * len(keys) + '---|---|---|---|')
    for c in rows:
        values = ' | '.join(f'{c["world"][k]:g}' if isinstance(c['world'].get(k), float) else str(c['world'].get(k, ''))
                            for k in keys)
        shown = {'below': 'below', 'reaches': '**reaches**', 'cannot tell': 'cannot tell'}[c['call']]
        print(f"| {c['case']} | {values} | {c['runs']} | {c['seen']:.3f} ± {c['ci95']:.3f} | "
              f"{c['best']:.2f} ({best[c['case']][1]}) | {shown} |")
    for case in dict.fromkeys(c['case'] for c in rows):
        sub = [c for c in rows if c['case'] == case]
        print(f'\n{case}: {len(sub)} worlds, ' + ', '.join(f'{n} {v}' for v in ('below', 'cannot tell', 'reaches')
                                                          if (n := sum(c['call'] == v for c in sub))),
              f'; highest {sub[0]["seen"]:.3f} ± {sub[0]["ci95"]:.3f} at {json.dumps(sub[0]["world"])}')
    if args.plot:
        plot(rows, best, args.plot)


def plot(rows, best, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    cases = list(dict.fromkeys(c['case'] for c in rows))
    fig, axes = plt.subplots(1, len(cases), figsize=(6 * len(cases), 4.5), squeeze=False)
    for ax, case in zip(axes[0], cases):
        sub = [c for c in rows if c['case'] == case]
        x = np.arange(len(sub))
        colors = ['tab:green' if c['call'] == 'reaches' else 'tab:orange' if c['call'] == 'cannot tell'
                  else 'tab:blue' for c in sub]
        ax.errorbar(x, [c['seen'] for c in sub], yerr=[c['ci95'] for c in sub], fmt='none', ecolor='0.6', lw=0.8)
        ax.scatter(x, [c['seen'] for c in sub], c=colors, s=10, zorder=3)
        ax.axhline(best[case][0], color='tab:red', ls='--', label=f"paper's best seen, {best[case][1]} "
                                                                  f'{best[case][0]:.2f}')
        ax.set_title(f'{case} case: {len(sub)} worlds, highest mobile ceiling first')
        ax.set_xlabel('world (rank)')
        ax.set_ylabel('mobile ceiling, seen fraction (95% interval)')
        ax.set_ylim(0, 1)
        ax.legend(loc='lower left')
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def reachable_rows(grid, paper_path):
    """Each row of the paper's table against the grid's mobile ceiling of its case (standard config), and the MAEs.

    Returns (the markdown table's lines, {'all' | 'reachable' | 'known' | 'unknown': (MAE, numbers)}, runs per
    cell): 'reachable' is over the rows whose seen fraction is not above the ceiling's 95% interval.
    """
    paper = read_paper_table(paper_path)
    runs = {}
    for line in (Path(grid) / 'runs.jsonl').read_text().splitlines():
        row = json.loads(line)
        if row['config'] == 'standard' and not row.get('set'):
            runs.setdefault((row['algorithm'], row['case']), {})[row['run']] = np.array(row['fractions'][:4])
    ceiling = {case: interval([1.0 - f[0] for f in runs[('mobile_ceiling', case)].values()])
               for case in ('known', 'unknown')}
    lines = ["| row | paper's seen (1 - k0) | ours, seen | mobile ceiling, seen | paper above the ceiling by | reachable |",
             '|---|---|---|---|---|---|']
    errors = {'all': [], 'reachable': [], 'known': [], 'unknown': []}
    for (algorithm, case), theirs in paper.items():
        ours = np.mean(list(runs[(algorithm, case)].values()), axis=0)
        mean, half = ceiling[case]
        seen = 1.0 - theirs[0]
        ok = seen <= mean + half
        diffs = list(np.abs(ours - np.array(theirs)))
        for kind in ('all', case) + (('reachable',) if ok else ()):
            errors[kind] += diffs
        lines.append(f'| {algorithm} ({case[0].upper()}) | {seen:.2f} | {1.0 - ours[0]:.3f} | {mean:.3f} ± {half:.3f} | '
                     f'{seen - mean:+.3f} | {"yes" if ok else "**no**"} |')
    mae = {kind: (float(np.mean(e)) if e else float('nan'), len(e)) for kind, e in errors.items()}
    return lines, mae, min(len(r) for r in runs.values())


def reachable(args, paper_path):
    lines, mae, n_runs = reachable_rows(args.grid, paper_path)
    print('\n'.join(lines))
    print(f"\nMAE over all {mae['all'][1]} numbers: {mae['all'][0]:.3f}; over the {mae['reachable'][1]} numbers of the "
          f"rows at or below the mobile ceiling: {mae['reachable'][0]:.3f} ({n_runs} runs per cell)")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--paper', required=True)
    p.add_argument('--case', choices=('known', 'unknown'), default='unknown')
    p.add_argument('--reading', action='append', metavar='KEY=V1;V2', help='replace or add a reading')
    p.add_argument('--min-runs', type=int, default=3)
    p.add_argument('--max-runs', type=int, default=10)
    p.add_argument('--steps', type=int, default=1000, help='measured steps per run')
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--shard', default=None, metavar='I/N', help='run every N-th world from the I-th only')
    p.add_argument('--out', default='out/joint_ceiling.jsonl')
    p.add_argument('--report', nargs='+', default=None, metavar='JSONL', help='print the table of these runs instead')
    p.add_argument('--grid', default=None, metavar='OUT', help="the paper's rows against this grid's mobile ceiling")
    p.add_argument('--plot', default=None, metavar='PNG', help='with --report: the plot of every world')
    args = p.parse_args()
    best = paper_best(args.paper)
    if args.grid:
        reachable(args, args.paper)
    elif args.report:
        report(args, best)
    else:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        search(args, best)


if __name__ == '__main__':
    main()
