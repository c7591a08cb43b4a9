"""SJ where targets gather (issue #21, deliverable 4): SJ's variants against Parker, in both worlds and both cases.

The worlds: the default one (unknown-case targets leave the area) and the
confined one (`unknown_target_wall: stay`: they gather at the walls away from
their source). The known case is the same in both worlds. Every cell runs on
the same seeds and run indices, so the variants are compared on the same
targets. Prints one Markdown table row per variant and cell: seen (1 - k0)
and k1, each with its 95% interval over the runs, and k2.

    nice -n 19 .venv/bin/python docs/sensitivity/sj_gather.py --runs 8 --variant '{}' --variant '{"idle": "seek"}'
"""

import argparse
import json

import numpy as np

from mtd_core import metrics
from mtd_core.engine import run_once
from mtd_core.scenario import load_scenario, with_overrides

CELLS = (('known', 'leave'), ('unknown', 'leave'), ('unknown', 'stay'))


def cell(scenario, case, algorithm, runs, steps, seed):
    summaries = [run_once(scenario, case, algorithm, seed, r, steps).summary() for r in range(runs)]
    agg = metrics.aggregate(summaries)
    return {'seen': 1.0 - float(agg.k[0]), 'seen_ci': float(agg.ci95[0]), 'k1': float(agg.k[1]),
            'k1_ci': float(agg.ci95[1]), 'k2': float(agg.k[2])}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--config', default='standard')
    p.add_argument('--runs', type=int, default=8)
    p.add_argument('--steps', type=int, default=1000)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--variant', action='append', default=None, help="JSON of algorithms.sj overrides ('{}': default)")
    p.add_argument('--parker', action='store_true', help='also run Parker, the reference')
    args = p.parse_args()
    base = load_scenario(args.config)
    runs = [('parker', {})] if args.parker else []
    runs += [('sj', json.loads(v)) for v in (args.variant or ['{}'])]
    print('| algorithm | variant | case | world | seen | k1 | k2 |')
    print('|---|---|---|---|---|---|---|')
    for algorithm, variant in runs:
        for case, wall in CELLS:
            overrides = {'unknown_target_wall': wall, **{f'algorithms.sj.{k}': v for k, v in variant.items()}}
            r = cell(with_overrides(base, overrides), case, algorithm, args.runs, args.steps, args.seed)
            world = 'targets leave' if wall == 'leave' else 'targets confined'
            print(f"| {algorithm} | `{json.dumps(variant)}` | {case} | {world} | {r['seen']:.3f} ± {r['seen_ci']:.3f} | "
                  f"{r['k1']:.3f} ± {r['k1_ci']:.3f} | {r['k2']:.3f} |", flush=True)


if __name__ == '__main__':
    np.seterr(all='ignore')
    main()
