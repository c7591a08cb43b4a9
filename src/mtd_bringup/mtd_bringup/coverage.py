"""`mtd ceiling`: the fraction of targets the best static placement of a scenario's sensors sees.

A reference for the tables: how close an algorithm comes to sensors parked
in the best places (greedy, with line of sight, on the real target
distribution of the case; `mtd_core.ceiling`). Mobile sensors that follow
targets can beat it; an algorithm far below it wastes its FOV. It also
prints the targets' pile-up at obstacles (`ceiling.obstacle_pile_up`).

`mtd ceiling --mobile`: the mobile ceiling instead (`mtd_core.mobile_ceiling`),
a central planner that knows every target and moves the sensors by the
world's rules, run on the targets of the grid's runs (seed, run 0 .. runs - 1).
"""

import json

from mtd_core import ceiling, metrics, mobile_ceiling
from mtd_core.scenario import load_scenario

from .progress import Progress
from .report_format import k_columns, plus_minus, runs_text


def ceiling_row(scenario, case, runs=4, steps=1000, spacing=10.0):
    """The ceiling as a row of the experiment tables ('algorithm' = 'ceiling')."""
    c = ceiling.coverage_ceiling(scenario, case, spacing=spacing, runs=runs, steps=steps)
    return {'case': case, 'algorithm': 'ceiling', **k_columns(c.fractions), 'seen': c.seen,
            'placement': c.placement.tolist(),
            'sampled_steps': c.steps, 'pile_up': c.pile_up}


def mobile_row(scenario, case, runs=4, steps=None, seed=1, warmup=None, advance=None):
    """The mobile ceiling over `runs` runs as a row of the experiment tables ('algorithm' = 'mobile_ceiling')."""
    summaries = []
    for r in range(runs):
        summaries.append(mobile_ceiling.run_once(scenario, case, seed, r, steps, warmup).summary())
        if advance is not None:
            advance()
    agg = metrics.aggregate(summaries)
    return {'case': case, 'algorithm': 'mobile_ceiling', **k_columns(agg.k), 'seen': 1.0 - float(agg.k[0]),
            'seen_ci95': float(agg.ci95[0]), 'runs': agg.runs, 'steps': agg.steps}


def main(args):
    scenario = load_scenario(args.scenario)
    if args.mobile:
        return mobile_main(args, scenario)
    rows = []
    with Progress(len(args.cases), label='ceiling') as bar:
        for case in args.cases:
            rows.append(ceiling_row(scenario, case, args.runs, args.steps, args.spacing))
            bar.advance()
    if args.json:
        print(json.dumps({'scenario': scenario.name, 'fov': scenario.fov.describe(), 'rows': rows}))
        return 0
    print(f'{scenario.name}: best static placement of {scenario.n_sensors} sensors '
          f'(greedy on a {args.spacing:g} grid, line of sight; FOV {scenario.fov.describe()}; '
          f'targets of {args.runs} runs x {args.steps} steps after the warm-up)')
    print('  case       seen    k=0    k=1    k=2   k>=3  pile-up   placement')
    for r in rows:
        spots = ' '.join(f'({x:.0f},{y:.0f})' for x, y in r['placement'])
        print(f"  {r['case']:<8} {r['seen']:6.3f} {r['k0']:6.3f} {r['k1']:6.3f} {r['k2']:6.3f} "
              f"{r['k3'] + r['k4plus']:6.3f}  {r['pile_up']:7.2f}   {spots}")
    print('  pile-up: the share of targets within 10 of an obstacle over the share of the area that band covers '
          '(1: no more targets near obstacles than elsewhere)')
    return 0


def mobile_main(args, scenario):
    with Progress(len(args.cases) * args.runs, label='mobile ceiling') as bar:
        rows = [mobile_row(scenario, case, args.runs, args.steps, args.seed, advance=bar.advance) for case in args.cases]
    if args.json:
        print(json.dumps({'scenario': scenario.name, 'fov': scenario.fov.describe(), 'seed': args.seed, 'rows': rows}))
        return 0
    print(f'{scenario.name}: mobile ceiling of {scenario.n_sensors} sensors (central planner, every target known, '
          f"line of sight, the world's motion rules; FOV {scenario.fov.describe()}; seed {args.seed}, "
          f'{runs_text(args.runs)} x {args.steps} steps after the warm-up)')
    print('  case       seen  ± 95%    k=0    k=1    k=2   k>=3')
    for r in rows:
        print(f"  {r['case']:<8} {r['seen']:6.3f}{plus_minus(r['seen_ci95']):>8} {r['k0']:6.3f} {r['k1']:6.3f} "
              f"{r['k2']:6.3f} {r['k3'] + r['k4plus']:6.3f}")
    return 0
