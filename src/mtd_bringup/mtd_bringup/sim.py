"""`mtd sim`: the in-process engine on one scenario, case and algorithm."""

import json
from pathlib import Path

from mtd_core.checks import steps_problem
from mtd_core.engine import run_once
from mtd_core.metrics import aggregate
from mtd_core.scenario import check_algorithm, load_scenario

from .errors import UsageError
from .progress import Progress
from .report_format import histogram_table, runs_text


def bag_path(path, run, runs):
    path = Path(path)
    return path if runs == 1 else path.with_name(f'{path.stem}-run{run}{path.suffix}')


def check_run(scenario, algorithm, steps):
    """UsageError before a run starts that could not finish: parameters too large for the area, too many steps."""
    check_algorithm(scenario, algorithm)
    problem = steps_problem(steps, scenario.n_sensors)
    if problem:
        raise UsageError(f'--steps: {problem}')


def prepare_bag(path):
    """Make the bag's folder and check that the bag can be written there, before the run it would record."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, 'ab'):
            pass
    except (OSError, ValueError) as exc:   # ValueError: a NUL in the path
        raise UsageError(f'--bag {short_path(path)}: cannot write: {getattr(exc, "strerror", None) or exc}') from None
    return path


def short_path(path, limit=200):
    text = str(path)
    return text if len(text) <= limit else text[:limit - 3] + '...'


def no_targets(scenario, runs, steps, warmup):
    """The one line for runs in which no measured step had a target in the area."""
    return UsageError(f'{scenario.name}: no measured step of the {runs} run(s) had a target in the area '
                      f'({steps} steps after {warmup} warm-up steps, emission_rate {scenario.emission_rate:g}): '
                      f'nothing to average; use more --steps or --warmup')


def main(args):
    scenario = load_scenario(args.scenario)
    steps = args.steps or scenario.steps
    warmup = scenario.warmup if args.warmup is None else args.warmup
    check_run(scenario, args.algorithm, steps)
    summaries = []
    with Progress(args.runs, label=f'{args.algorithm}/{args.case}') as bar:
        for run in range(args.runs):
            recording = None
            if getattr(args, 'bag', None):
                from mtd_evaluator.recording import InProcessRecording
                info = {'case': args.case, 'algorithm': args.algorithm, 'seed': args.seed, 'run': run,
                        'steps': steps, 'warmup': warmup}
                path = prepare_bag(bag_path(args.bag, run, args.runs))
                recording = InProcessRecording(path, scenario, info)
            try:
                result = run_once(scenario, args.case, args.algorithm, args.seed, run, args.steps, args.warmup,
                                  on_step=recording.on_step if recording else None,
                                  progress=lambda phase, done, total: bar.working(f'{phase} {done}/{total}'))
            finally:
                if recording is not None:
                    recording.close()
            summaries.append(result.summary())
            bar.advance()
    try:
        agg = aggregate(summaries)
    except ValueError:
        raise no_targets(scenario, args.runs, steps, warmup) from None
    if args.json:
        out = agg.as_dict()
        out.update(scenario=scenario.name, case=args.case, algorithm=args.algorithm, seed=args.seed)
        print(json.dumps(out))
    else:
        title = (f'{scenario.name} / {args.case} / {args.algorithm}: '
                 f'{runs_text(agg.runs)} x {agg.steps} steps, seed {args.seed}')
        print(histogram_table(agg, title))
    return 0
