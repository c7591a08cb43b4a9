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


def build_parser():
    parser = argparse.ArgumentParser(prog='mtd', description='Multi-sensor multi-target detection: run, compare, replay.')
    sub = parser.add_subparsers(dest='command', required=True)

    from . import sim
    p = sub.add_parser('sim', help='run a scenario in-process and print the k-histogram')
    _add_run_args(p)
    p.set_defaults(func=sim.main)

    from . import experiments
    p = sub.add_parser('experiments', help="rerun the paper's grid of configs, cases and algorithms")
    p.add_argument('--out', default='out/experiments', help='folder for runs.jsonl, tables and plots')
    p.add_argument('--runs', type=_positive_int, default=50)
    p.add_argument('--steps', type=_positive_int, default=1000, help='measured steps per run')
    p.add_argument('--warmup', type=_non_negative_int, default=300)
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
