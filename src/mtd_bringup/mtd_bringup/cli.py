"""`mtd`: the command line of the project, one sub-command a job."""

import argparse
import sys

from mtd_core.scenario import CASES, ScenarioError

from .errors import UsageError


def _add_run_args(p, runs_default=1):
    from mtd_core.algorithms import REGISTRY
    p.add_argument('--scenario', default='standard', help='bundled scenario name or a YAML path')
    p.add_argument('--case', choices=CASES, default='known')
    p.add_argument('--algorithm', choices=sorted(REGISTRY), default='random')
    p.add_argument('--runs', type=_positive_int, default=runs_default)
    p.add_argument('--steps', type=_positive_int, default=None, help='measured steps per run (default: the scenario\'s)')
    p.add_argument('--warmup', type=_non_negative_int, default=None, help='warm-up steps (default: the scenario\'s)')
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--json', action='store_true', help='print the result as JSON')


def _positive_int(text):
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f'must be a positive whole number, got {text}')
    return value


def _non_negative_int(text):
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f'must be a non-negative whole number, got {text}')
    return value


def _float_type(low, strict):
    """A float argument of at least `low` (above it when `strict`), finite."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            value = float('nan')
        if not (value > low if strict else value >= low) or value == float('inf'):
            kind = 'positive' if strict else 'non-negative'
            raise argparse.ArgumentTypeError(f'must be a {kind} number, got {text}')
        return value
    return parse


def _lazy_main(module):
    """A sub-command's main, imported when it runs: rclpy and matplotlib cost a second at every start."""
    def run(args):
        import importlib
        return importlib.import_module(f'.{module}', __package__).main(args)
    return run


def build_parser():
    parser = argparse.ArgumentParser(prog='mtd', description='Multi-sensor multi-target detection: run, compare, replay.')
    sub = parser.add_subparsers(dest='command', required=True)

    from . import sim
    p = sub.add_parser('sim', help='run a scenario in-process and print the k-histogram')
    _add_run_args(p)
    p.add_argument('--bag', default=None,
                   help='also record the run to this MCAP bag, as mtd launch does (one per run: -runN)')
    p.set_defaults(func=sim.main)

    from . import experiments
    p = sub.add_parser('experiments', help="rerun the paper's grid of configs, cases and algorithms")
    p.add_argument('--out', default='out/experiments', help='folder for runs.jsonl, tables and plots')
    p.add_argument('--runs', type=_positive_int, default=50)
    p.add_argument('--steps', type=_positive_int, default=1000, help='measured steps per run')
    p.add_argument('--warmup', type=_non_negative_int, default=600)
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--jobs', type=_positive_int, default=None, help='worker processes (default: every core)')
    p.add_argument('--configs', nargs='+', choices=experiments.CONFIGS, default=None)
    p.add_argument('--cases', nargs='+', choices=CASES, default=None)
    p.add_argument('--algorithms', nargs='+', default=None, help='default: krishna parker sj')
    p.add_argument('--baselines', action='store_true', help='add random, stationary and local')
    p.set_defaults(func=experiments.main)

    from . import launch
    p = sub.add_parser('launch', help='run the distributed system: world, evaluator, one process per agent')
    _add_run_args(p)
    p.add_argument('--bag', default=None, help='MCAP bag to record (default: a timestamped file under runs/)')
    p.add_argument('--no-bag', action='store_true', help='record no bag')
    p.add_argument('--agent-timeout', type=float, default=5.0, help='seconds the world waits for an agent')
    p.set_defaults(func=launch.main)

    p = sub.add_parser('report', help="recompute a recorded run's k-histograms offline, check them against the bag")
    p.add_argument('bag', help='MCAP bag of a run (mtd launch --bag)')
    p.add_argument('--out', default=None,
                   help='folder for histogram.csv and the plots (default: <bag stem>-report/ beside the bag)')
    p.add_argument('--json', action='store_true',
                   help="print the result as JSON: mtd sim's keys plus partial, steps_recorded, matches_recorded")
    p.set_defaults(func=_lazy_main('report'))

    p = sub.add_parser('replay', help='publish a recorded run into the live ROS graph (current ROS_DOMAIN_ID)')
    p.add_argument('bag', help='MCAP bag of a run (mtd launch --bag)')
    pace = p.add_mutually_exclusive_group()
    pace.add_argument('--rate', type=_float_type(0, strict=True), default=1.0,
                      help='multiple of the recorded sim-time speed (default 1)')
    pace.add_argument('--fast', action='store_true', help='publish as fast as possible')
    p.add_argument('--delay', type=_float_type(0, strict=False), default=1.0,
                   help='seconds between creating the publishers and the first message, so subscribers match')
    p.set_defaults(func=_lazy_main('replay'))

    from . import bandwidth
    bandwidth.add_parser(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args) or 0
    except (ScenarioError, UsageError) as exc:
        print(f'mtd {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'mtd {args.command}: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == '__main__':
    sys.exit(main())
