"""`mtd sim`: the in-process engine on one scenario, case and algorithm."""

import json

from mtd_core.engine import run_once
from mtd_core.metrics import aggregate
from mtd_core.progress import Progress
from mtd_core.scenario import load_scenario

from .report_format import histogram_table


def main(args):
    scenario = load_scenario(args.scenario)
    summaries = []
    with Progress(args.runs, label=f'{args.algorithm}/{args.case}') as bar:
        for run in range(args.runs):
            result = run_once(scenario, args.case, args.algorithm, args.seed, run, args.steps, args.warmup)
            summaries.append(result.summary())
            bar.advance()
    agg = aggregate(summaries)
    if args.json:
        out = agg.as_dict()
        out.update(scenario=scenario.name, case=args.case, algorithm=args.algorithm, seed=args.seed)
        print(json.dumps(out))
    else:
        title = (f'{scenario.name} / {args.case} / {args.algorithm}: '
                 f'{agg.runs} runs x {agg.steps} steps, seed {args.seed}')
        print(histogram_table(agg, title))
    return 0
