"""`mtd`: the command line of the project, one sub-command a job.

Bad arguments are one line on stderr, `mtd <command>: error: ...`, and exit
code 2, like every other bad input.
"""

import argparse
import sys

from mtd_core.algorithms import AlgorithmError
from mtd_core.checks import MAX_RUNS, MAX_SEED, MAX_SENSORS, MAX_STEPS, MAX_WARMUP, short
from mtd_core.scenario import CASES, ScenarioError

from .errors import UsageError, one_line


def _add_run_args(p, runs_default=1):
    from mtd_core.algorithms import REGISTRY
    p.add_argument('--scenario', default='standard', help='bundled scenario name or a YAML path')
    p.add_argument('--case', choices=CASES, default='known')
    p.add_argument('--algorithm', type=_algorithm, default='random', metavar='ALG',
                   help=f'one of {", ".join(sorted(REGISTRY))} (default: %(default)s)')
    p.add_argument('--runs', type=_runs, default=runs_default)
    p.add_argument('--steps', type=_steps, default=None, help="measured steps per run (default: the scenario's)")
    p.add_argument('--warmup', type=_warmup, default=None, help="warm-up steps (default: the scenario's)")
    p.add_argument('--seed', type=_seed, default=1, help=f'0 .. {MAX_SEED}')
    p.add_argument('--json', action='store_true', help='print the result as JSON')


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: `PROG: error: MESSAGE`, exit 2 (no usage block)."""

    def error(self, message):
        print(f'{self.prog}: error: {one_line(message)}', file=sys.stderr)
        sys.exit(2)


#: Worker processes: far above any machine's cores, low enough that a typo is not a fork bomb.
MAX_JOBS = 256
#: Seconds a command may be told to wait (--agent-timeout, --delay): time.sleep refuses much more.
MAX_WAIT = 3600.0
#: Seconds `mtd launch --foxglove-wait` holds the first step by default, and at most: the agents give up on a
#: world that has not started within 180 s (agent_node.FIRST_CONTACT_S), and the graph may take some of that.
DEFAULT_VIEWER_WAIT = 60.0
MAX_VIEWER_WAIT = 120.0


def _whole_number(text, low, kind, high=None):
    try:
        value = int(text) if len(text) <= 30 else None
    except ValueError:
        value = None
    if value is None:
        raise argparse.ArgumentTypeError(f'must be a {kind} whole number, got {short(text)}')
    if value < low:
        raise argparse.ArgumentTypeError(f'must be a {kind} whole number, got {short(text)}')
    if high is not None and value > high:
        raise argparse.ArgumentTypeError(f'must be at most {high}, got {short(text)}')
    return value


def _ipv4(text):
    import ipaddress
    try:
        return str(ipaddress.IPv4Address(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f'not an IPv4 address: {text[:40]!r}') from None


def _bounded_int(low, high, what):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            value = low - 1
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f'{what} is a whole number in {low} .. {high}, got {text[:30]!r}')
        return value
    return parse


_port = _bounded_int(1, 65535, 'a UDP port')
_tcp_port = _bounded_int(1, 65535, 'a TCP port')


def _host(text):
    """An IP address or a host name (RFC 1123); whether this host has it is checked when binding."""
    import ipaddress
    import re
    try:
        return str(ipaddress.ip_address(text))
    except ValueError:
        pass
    if len(text) <= 253 and re.fullmatch(r'(?!-)[A-Za-z0-9-]{1,63}(?<!-)(\.(?!-)[A-Za-z0-9-]{1,63}(?<!-))*', text):
        return text
    raise argparse.ArgumentTypeError(f'not an IP address or host name: {short(text)}')


def _add_foxglove_args(p):
    from mtd_interfaces.live_view import DEFAULT_HOST, DEFAULT_PORT
    p.add_argument('--foxglove', type=_tcp_port, nargs='?', const=DEFAULT_PORT, default=None, metavar='PORT',
                   help=f'serve the run live on the Foxglove WebSocket protocol (default port {DEFAULT_PORT}); '
                        'docs/live-view.md')
    p.add_argument('--foxglove-host', type=_host, default=None, metavar='HOST',
                   help=f'the address the Foxglove server listens on (default {DEFAULT_HOST}, this host only)')
_server_id = _bounded_int(0, 255, 'a discovery server id')
_domain_id = _bounded_int(0, 232, 'a ROS domain id')


def _algorithm(text):
    """A bundled or installed plugin algorithm; a plugin that fails to load says why, in one line."""
    from mtd_core.algorithms import REGISTRY, AlgorithmError
    try:
        REGISTRY.get_class(text)
    except AlgorithmError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _list_algorithms(args):
    """One line per algorithm (name, cooperation, what it shares, where it comes from), then the broken plugins."""
    from mtd_core.algorithms import BUNDLED, REGISTRY
    print(f'{"algorithm":<12} {"cooperation":<11} {"shares":<24} from')
    for name in sorted(REGISTRY, key=lambda n: (n not in BUNDLED, n)):
        cls = REGISTRY[name]
        origin = 'bundled' if name in BUNDLED else cls.origin
        print(f'{name:<12} {cls.cooperation:<11} {", ".join(cls.shares) or "nothing":<24} {origin}')
    broken = REGISTRY.broken()
    if broken:
        print(f'\n{len(broken)} installed plugin(s) not loaded:')
        for name in sorted(broken):
            print(f'  {broken[name]}')
    return 0


def _key_file(text):
    from mtd_interfaces.auth import RunKeyError, read_key_file
    try:
        read_key_file(text)
    except RunKeyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _scheduler(text):
    """tcp://HOST:PORT, the address `dask scheduler` prints; checked here so a typo is not a 10 s wait."""
    import re
    m = re.fullmatch(r'tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]{1,253}):([0-9]{1,5})', text)
    if not m or not 1 <= int(m[2]) <= 65535:
        raise argparse.ArgumentTypeError(f'must be tcp://HOST:PORT (as dask scheduler prints it), got {short(text)}')
    return text


def _positive_int(text):
    return _whole_number(text, 1, 'positive')


def _non_negative_int(text):
    return _whole_number(text, 0, 'non-negative')


def _agents_per_process(text):
    return _whole_number(text, 1, 'positive', MAX_SENSORS)


def _seed(text):
    return _whole_number(text, 0, 'non-negative', MAX_SEED)


def _steps(text):
    return _whole_number(text, 1, 'positive', MAX_STEPS)


def _warmup(text):
    return _whole_number(text, 0, 'non-negative', MAX_WARMUP)


def _runs(text):
    return _whole_number(text, 1, 'positive', MAX_RUNS)


def _jobs(text):
    return _whole_number(text, 1, 'positive', MAX_JOBS)


def _rate(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'must be a number in (0, 1], got {short(text)}') from None
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f'must be in (0, 1] (targets per step per source), got {short(text)}')
    return value


def _choice_of(allowed, what):
    """A positive whole number that must be one of `allowed`."""
    def parse(text):
        value = _positive_int(text)
        if value not in allowed:
            raise argparse.ArgumentTypeError(f'must be {what}, got {text}')
        return value
    return parse


def _float_type(low, strict, high=None):
    """A float argument of at least `low` (above it when `strict`), finite, and at most `high` if given."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            value = float('nan')
        if not (value > low if strict else value >= low) or value == float('inf'):
            kind = 'positive' if strict else 'non-negative'
            raise argparse.ArgumentTypeError(f'must be a {kind} finite number, got {short(text)}')
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f'must be at most {high:g}, got {short(text)}')
        return value
    return parse


def _lazy_main(module):
    """A sub-command's main, imported when it runs: rclpy and matplotlib cost a second at every start."""
    def run(args):
        import importlib
        return importlib.import_module(f'.{module}', __package__).main(args)
    return run


def build_parser():
    parser = _Parser(prog='mtd', description='Multi-sensor multi-target detection: run, compare, replay.')
    sub = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)

    from . import sim
    p = sub.add_parser('sim', help='run a scenario in-process and print the k-histogram')
    _add_run_args(p)
    p.add_argument('--bag', default=None,
                   help='also record the run to this MCAP bag, as mtd launch does (one per run: -runN)')
    p.set_defaults(func=sim.main)

    from . import experiments
    p = sub.add_parser('experiments', help="rerun the paper's grid of configs, cases and algorithms")
    p.add_argument('--out', default='out/experiments', help='folder for runs.jsonl, tables and plots')
    p.add_argument('--runs', type=_runs, default=50)
    p.add_argument('--steps', type=_steps, default=1000, help='measured steps per run')
    p.add_argument('--warmup', type=_warmup, default=600)
    p.add_argument('--seed', type=_seed, default=1)
    p.add_argument('--jobs', type=_jobs, default=None,
                   help='worker processes of the local Dask cluster (default: every core this process may use)')
    p.add_argument('--scheduler', type=_scheduler, default=None, metavar='tcp://HOST:PORT',
                   help='run the runs on the Dask cluster of this scheduler instead (docs/cluster.md)')
    p.add_argument('--configs', nargs='+', choices=experiments.CONFIGS, default=None)
    p.add_argument('--cases', nargs='+', choices=CASES, default=None)
    p.add_argument('--algorithms', nargs='+', default=None, help='default: krishna parker sj')
    p.add_argument('--baselines', action='store_true', help='add random, stationary and local')
    p.add_argument('--paper', default=None, metavar='CSV',
                   help="the paper's table (algorithm,case,k0..k3, e.g. shared/data/paper-table2a.csv): "
                        'writes paper.md, the standard config beside it, with the mean absolute error')
    p.add_argument('--ceiling', action='store_true',
                   help='add a reference row per config and case: the best static placement (mtd ceiling)')
    p.add_argument('--set', action='append', metavar='KEY=V1,V2',
                   help='sweep a scenario field over values (repeatable; dotted keys such as obstacles.count '
                        'or algorithms.sj.margin): the grid runs for every combination; a set steps or warmup '
                        'takes the place of --steps or --warmup')
    p.set_defaults(func=experiments.main)

    from . import launch
    p = sub.add_parser('launch', help='run the distributed system: world, evaluator, one process per agent')
    _add_run_args(p)
    p.add_argument('--agents-per-process', type=_agents_per_process, default=1, metavar='K',
                   help='run K agent nodes in one process, on one executor (consecutive sensor ids; default 1). '
                        'With --nodes, a host groups only the agents it starts')
    p.add_argument('--bag', default=None, help='MCAP bag to record (default: a timestamped file under runs/)')
    p.add_argument('--no-bag', action='store_true', help='record no bag')
    p.add_argument('--agent-timeout', type=_float_type(0, strict=True, high=MAX_WAIT), default=5.0,
                   help='seconds the world waits for an agent')
    p.add_argument('--nodes', default=None, metavar='LIST',
                   help='start only these nodes of the run here: world, evaluator, agent:I, agent:I-J (comma list)')
    p.add_argument('--domain-id', type=_domain_id, default=None, metavar='N',
                   help="the run's ROS_DOMAIN_ID, the same on every host (default: a free one of this machine)")
    p.add_argument('--discovery', default='localhost', metavar='HOW',
                   help='how the nodes find each other: localhost (default), subnet, or server=HOST:PORT[,HOST:PORT]')
    p.add_argument('--startup-timeout', type=_float_type(0, strict=True, high=MAX_WAIT), default=120.0,
                   help='seconds the world waits for the agents before the first step')
    p.add_argument('--accept-degraded', action='store_true',
                   help='exit 0 even when an agent never joined or was lost (the run is still reported as degraded)')
    p.add_argument('--run-key-file', type=_key_file, default=None, metavar='FILE',
                   help='the run key (any file of 16 or more random bytes, e.g. head -c 32 /dev/urandom > run.key); '
                        'default: a fresh key for each run')
    _add_foxglove_args(p)
    p.add_argument('--foxglove-wait', type=_float_type(0, strict=True, high=MAX_VIEWER_WAIT), nargs='?',
                   const=DEFAULT_VIEWER_WAIT, default=None, metavar='SECONDS',
                   help='hold the first step until a Foxglove client is subscribed, at most SECONDS '
                        f'(default {DEFAULT_VIEWER_WAIT:g}); with --foxglove')
    p.set_defaults(func=launch.main)

    from . import discovery
    p = sub.add_parser('discovery-server', help='run the Fast DDS discovery server a run across routers finds itself by')
    p.add_argument('--listen', type=_ipv4, required=True, metavar='ADDR', help='the IPv4 address to listen on')
    p.add_argument('--port', type=_port, default=11811, help='UDP port (default: %(default)s)')
    p.add_argument('--server-id', type=_server_id, default=0,
                   help='its position in ROS_DISCOVERY_SERVER when there are several (default: 0)')
    p.set_defaults(func=discovery.main)

    p = sub.add_parser('algorithms', help='the algorithms mtd can run: the bundled ones and the installed plugins')
    p.set_defaults(func=_list_algorithms)

    p = sub.add_parser('ceiling', help='the fraction of targets the best static placement of the sensors sees')
    p.add_argument('--scenario', default='standard', help='bundled scenario name or a YAML path')
    p.add_argument('--cases', nargs='+', choices=CASES, default=list(CASES))
    p.add_argument('--runs', type=_runs, default=4, help='held-still runs the targets are sampled from')
    p.add_argument('--steps', type=_steps, default=1000, help='steps per run after the warm-up')
    p.add_argument('--spacing', type=_float_type(0, strict=True), default=10.0, help='candidate grid spacing')
    p.add_argument('--mobile', action='store_true',
                   help='the mobile ceiling instead: a central planner that knows every target, on the targets of '
                        "the grid's runs (--seed, runs 0 .. --runs - 1); --spacing does not apply")
    p.add_argument('--seed', type=_seed, default=1, help="--mobile: the seed of the runs (default 1, the grid's)")
    p.add_argument('--json', action='store_true', help='print the result as JSON')
    p.set_defaults(func=_lazy_main('coverage'))

    p = sub.add_parser('report', help="recompute a recorded run's k-histograms offline, check them against the bag")
    p.add_argument('bag', help='MCAP bag of a run (mtd launch --bag)')
    p.add_argument('--out', default=None,
                   help='folder for histogram.csv and the plots (default: <bag stem>-report/ beside the bag)')
    p.add_argument('--html', nargs='?', const='', default=None, metavar='FILE',
                   help='also write the run as one self-contained HTML page (an animation, the tables and the plots; '
                        'works offline) to FILE (default: report.html in the --out folder); put it after the bag')
    p.add_argument('--json', action='store_true',
                   help="print the result as JSON: mtd sim's keys plus partial, steps_recorded, matches_recorded")
    p.set_defaults(func=_lazy_main('report'))

    p = sub.add_parser('replay', help='publish a recorded run into the live ROS graph (current ROS_DOMAIN_ID)')
    p.add_argument('bag', help='MCAP bag of a run (mtd launch --bag)')
    pace = p.add_mutually_exclusive_group()
    pace.add_argument('--rate', type=_float_type(0, strict=True), default=1.0,
                      help='multiple of the recorded sim-time speed (default 1)')
    pace.add_argument('--fast', action='store_true', help='publish as fast as possible')
    p.add_argument('--delay', type=_float_type(0, strict=False, high=MAX_WAIT), default=1.0,
                   help='seconds between creating the publishers and the first message, so subscribers match')
    _add_foxglove_args(p)
    p.set_defaults(func=_lazy_main('replay'))

    _add_bandwidth_parser(sub)
    return parser


def _add_bandwidth_parser(sub):
    from mtd_core.algorithms import REGISTRY

    from . import bandwidth as bw
    p = sub.add_parser('bandwidth', help='agent-to-agent bytes per step against targets and sensors',
                       description=bw.__doc__.split('\n\n')[0])
    p.add_argument('--out', default='out/bandwidth', help='folder for bandwidth.csv and bandwidth.png')
    p.add_argument('--runs', type=_runs, default=None,
                   help=f'runs per point (default: {bw.DEFAULT_RUNS}, with --distributed {bw.DEFAULT_DISTRIBUTED_RUNS})')
    p.add_argument('--steps', type=_steps, default=bw.DEFAULT_STEPS,
                   help="measured steps per run, after the scenario's warm-up (default: %(default)s)")
    p.add_argument('--seed', type=_seed, default=1)
    p.add_argument('--case', choices=CASES, default='known')
    p.add_argument('--algorithms', nargs='+', type=_algorithm, default=list(bw.ALGORITHMS), metavar='ALG',
                   help=f'default: {" ".join(bw.ALGORITHMS)} (any of {", ".join(sorted(REGISTRY))})')
    p.add_argument('--rates', nargs='+', type=_rate, default=list(bw.RATES), metavar='LAMBDA',
                   help='emission rates, targets per step per source (default: %(default)s)')
    sources = sorted(bw.SOURCE_SCENARIOS)
    p.add_argument('--sources', nargs='+', type=_choice_of(sources, f'one of {", ".join(map(str, sources))}'),
                   default=sources, metavar='N', help='2 (standard) and/or 4 (sources4) (default: %(default)s)')
    p.add_argument('--sensors', nargs='+', type=_choice_of(range(1, 8), f'1 .. 7 (the start positions of {bw.SENSOR_POOL})'),
                   default=list(bw.SENSORS), metavar='N',
                   help=f'sensor counts, the first N starts of {bw.SENSOR_POOL} (default: %(default)s)')
    p.add_argument('--jobs', type=_jobs, default=None, help='in-process worker processes (default: every core)')
    p.add_argument('--scheduler', type=_scheduler, default=None, metavar='tcp://HOST:PORT',
                   help='run the in-process runs on the Dask cluster of this scheduler (docs/cluster.md)')
    p.add_argument('--distributed', action='store_true',
                   help="also run every point over DDS (mtd launch) and compare the evaluator's metered bytes")
    p.add_argument('--agent-timeout', type=_float_type(0, strict=True, high=MAX_WAIT), default=5.0,
                   help='with --distributed: seconds the world waits for an agent')
    p.set_defaults(func=bw.main)


def main(argv=None):
    parser = build_parser()
    args, extras = parser.parse_known_args(argv)
    if extras:
        print(f'mtd {args.command}: error: {one_line("unrecognized arguments: " + " ".join(map(short, extras)))}',
              file=sys.stderr)
        return 2
    try:
        return args.func(args) or 0
    except (ScenarioError, UsageError, AlgorithmError) as exc:
        print(f'mtd {args.command}: error: {one_line(exc, 1000)}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'mtd {args.command}: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == '__main__':
    sys.exit(main())
