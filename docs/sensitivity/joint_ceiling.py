"""The mobile ceiling over a joint grid of world readings (issue #21, deliverable 2, a start).

For every combination of the readings below (the standard config, the
others at their defaults), the mobile ceiling (`mtd_core.mobile_ceiling`)
is run in both cases on the same seeds, and its seen fraction (1 - k0) is
set against the highest seen fraction of the paper's Table 2(a) in that case
(`--paper`): a world in which the ceiling stays below the paper's number
cannot hold that number, whatever the algorithm. Few runs: a screen, not a
measurement; every row gives its 95% interval.

    nice -n 19 .venv/bin/python docs/sensitivity/joint_ceiling.py --paper ../shared/data/paper-table2a.csv \
        --runs 2 --steps 500 --out out/joint_ceiling.jsonl
"""

import argparse
import itertools
import json
from pathlib import Path

from mtd_bringup.comparison import read_paper_table
from mtd_core import metrics, mobile_ceiling
from mtd_core.scenario import load_scenario, with_overrides

#: The readings searched jointly: the paper's text allows each (docs/model.md gives the defaults' reasons).
READINGS = {
    'emission_rate': [0.025, 0.0125],            # lambda per step per source, or per two steps
    'target_speed': [2.0, 1.0],
    'sensor_speed': [3.0, 6.0],
    'unknown_target_wall': ['leave', 'stay'],    # unknown-case targets leave the area, or stay in it
    'source_speed': [2.0, 0.0],                  # unknown case: sources walk along their wall, or stand
}


def paper_best(path):
    """{case: the highest seen fraction (1 - k0) of the paper's table in that case}."""
    best = {}
    for (_, case), ks in read_paper_table(path).items():
        best[case] = max(best.get(case, 0.0), 1.0 - ks[0])
    return best


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--paper', required=True)
    p.add_argument('--runs', type=int, default=2)
    p.add_argument('--steps', type=int, default=500)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--out', default='out/joint_ceiling.jsonl', help='one JSON line per world and case (resumes)')
    args = p.parse_args()
    best = paper_best(args.paper)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = {json.dumps([r['world'], r['case']]) for r in map(json.loads, out.read_text().splitlines())} \
        if out.exists() else set()
    base = load_scenario('standard')
    keys = list(READINGS)
    with open(out, 'a') as log:
        for values in itertools.product(*READINGS.values()):
            world = dict(zip(keys, values))
            for case in ('known', 'unknown'):
                if case == 'known' and (world['unknown_target_wall'] != 'leave' or world['source_speed'] != 2.0):
                    continue                     # these two readings do not touch the known case
                if json.dumps([world, case]) in done:
                    continue
                scenario = with_overrides(base, world)
                agg = metrics.aggregate([mobile_ceiling.run_once(scenario, case, args.seed, r, args.steps).summary()
                                         for r in range(args.runs)])
                row = {'world': world, 'case': case, 'runs': args.runs, 'steps': args.steps,
                       'seen': 1.0 - float(agg.k[0]), 'seen_ci95': float(agg.ci95[0]), 'paper_best': best[case]}
                log.write(json.dumps(row) + '\n')
                log.flush()
                print(json.dumps(row), flush=True)


if __name__ == '__main__':
    main()
