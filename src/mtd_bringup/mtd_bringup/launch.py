"""`mtd launch`: the distributed system on this machine, one process per node (or K agents per process).

World, evaluator and one agent per sensor, each started as `ros2 run`
would start it, in a ROS domain of their own, sharing a fresh secret run
key through a file only this user can read (never on a command line). The
launcher waits for the run to end, collects the evaluator's summary, prints
the k-histogram like `mtd sim` and one line per kind of trouble (messages
dropped, strangers writing the run's topics), keeps every node's log next
to the bag, and stops every process it started, Ctrl-C included.
"""

import contextlib
import dataclasses
import datetime
import json
import shutil
import signal
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mtd_core import metrics
from mtd_core.scenario import load_scenario, resolve_path
from mtd_interfaces import auth, live_view
from mtd_interfaces.node_main import STACK_SIGNAL

from .errors import UsageError
from .processes import Discovery, DomainLease, LaunchError, ProcessGroup, isolated_env, resolve_executable, ros_args
from .progress import Progress
from .report_format import histogram_table, missing_lines, runs_text, short_lines, trouble_lines
from .sim import check_run, no_targets, prepare_bag

LOCALHOST = Discovery()


def default_bag_path(scenario, case, algorithm, run):
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    return Path('runs') / f'{stamp}-{scenario}-{case}-{algorithm}-run{run}.mcap'


def node_commands(scenario_path, case, algorithm, seed, run, steps, warmup, n_sensors,
                  summary_path, bag_path, agent_timeout, key_path, startup_timeout=120.0, viewer_wait=0.0):
    """(name, package, executable, node name, parameters) of every process of one run.

    Every node gets the run's whole description it can check (scenario,
    seed, run, and what it uses of case, algorithm, steps and warm-up), so a
    part started on another host from the same flags cannot disagree
    unnoticed. An agent waits for a silent peer half as long as the world
    waits for an agent, so a dead agent never takes its waiting peers down
    with it; agents and evaluator give up on a world silent for three
    agent timeouts. The evaluator joins the lockstep without a missing agent
    when the world gives up on it, not later. With `viewer_wait` the world
    holds the first step until a viewer reads /clock, at most that long.
    """
    # No node reads sim time: the nodes' timers run on the steady clock, the bag's log times come from the
    # world's step records, and a /clock subscription would be one more delivery per node and step.
    common = {'scenario': scenario_path, 'seed': seed, 'run': run, 'use_sim_time': False,
              'run_key_file': str(key_path)}
    world_timeout = 3 * agent_timeout
    world = {**common, 'case': case, 'algorithm': algorithm, 'steps': steps, 'warmup': warmup,
             'agent_timeout': agent_timeout, 'startup_timeout': startup_timeout}
    if viewer_wait > 0:
        world['viewer_wait'] = float(viewer_wait)
    evaluator = {**common, 'case': case, 'algorithm': algorithm, 'steps': steps, 'warmup': warmup,
                 'summary_path': str(summary_path), 'bag_path': str(bag_path or ''), 'world_timeout': world_timeout,
                 'startup_timeout': startup_timeout}
    out = [('world', 'mtd_world', 'world', 'mtd_world', world),
           ('evaluator', 'mtd_evaluator', 'evaluator', 'mtd_evaluator', evaluator)]
    for i in range(n_sensors):
        agent = {**common, 'algorithm': algorithm, 'sensor_id': i, 'peer_timeout': agent_timeout / 2,
                 'world_timeout': world_timeout}
        out.append((f'agent_{i}', 'mtd_sensor_agent', 'agent', f'mtd_agent_{i}', agent))
    return out


def process_plan(commands, wanted, agents_per_process=1):
    """(process name, package, executable, node name, parameters) of each process to start here.

    With `agents_per_process` K > 1 the agents started here run K to a
    process (`agents`, one executor): consecutive sensor ids, a group
    ending early where this host's ids skip a sensor another host runs, so
    a group never spans hosts. A group's process is named agents_I-J and
    gives its nodes their names itself.
    """
    out, group = [], []

    def close():
        if group:
            ids = [params['sensor_id'] for _, params in group]
            params = {k: v for k, v in group[0][1].items() if k != 'sensor_id'}
            params['sensor_ids'] = ids
            out.append((f'agents_{ids[0]}-{ids[-1]}', 'mtd_sensor_agent', 'agents', None, params))
            group.clear()

    for name, package, exe, node_name, params in commands:
        if name not in wanted:
            continue
        if agents_per_process == 1 or exe != 'agent':
            out.append((name, package, exe, node_name, params))
            continue
        if group and (params['sensor_id'] != group[-1][1]['sensor_id'] + 1 or len(group) == agents_per_process):
            close()
        group.append((name, params))
    close()
    return out


def is_agent_process(name):
    return name.startswith(('agent_', 'agents_'))


def parse_nodes(text, n_sensors):
    """The node names of `--nodes world,evaluator,agent:I,agent:I-J`; ValueError says what is wrong."""
    names = []
    for item in text.split(','):
        item = item.strip()
        if item in ('world', 'evaluator'):
            names.append(item)
            continue
        kind, _, ids = item.partition(':')
        first, _, last = ids.partition('-')
        if kind != 'agent' or not first.isdigit() or not (last or first).isdigit():
            raise ValueError(f'{item!r} is not world, evaluator, agent:I or agent:I-J')
        lo, hi = int(first), int(last or first)
        if not lo <= hi < n_sensors:
            raise ValueError(f'{item!r}: the scenario has sensors 0 .. {n_sensors - 1}')
        names += [f'agent_{i}' for i in range(lo, hi + 1)]
    if len(set(names)) != len(names):
        raise ValueError(f'{text!r} names a node twice')
    return names


def foxglove_command(scenario_path, key_path, host, port):
    """(name, package, executable, node name, parameters) of the Foxglove bridge, which no part of the run waits for."""
    params = {'scenario': scenario_path, 'run_key_file': str(key_path), 'host': host, 'port': port}
    return ('foxglove', 'mtd_evaluator', 'foxglove', 'mtd_foxglove', params)


def check_foxglove_address(host, port):
    """UsageError unless a server can listen on host:port now (the bridge would fail later, the run begun)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
        with socket.socket(infos[0][0], socket.SOCK_STREAM) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(infos[0][4])
    except OSError as exc:
        raise UsageError(f'--foxglove: cannot listen on {host}:{port}: {exc.strerror or exc}') from None


def foxglove_address(args):
    """(host, port) of `--foxglove [PORT]` and `--foxglove-host`, checked free; None without --foxglove."""
    if args.foxglove is None:
        if args.foxglove_host is not None:
            raise UsageError('--foxglove-host: give --foxglove [PORT] too')
        return None
    address = (args.foxglove_host or live_view.DEFAULT_HOST, args.foxglove)
    check_foxglove_address(*address)
    return address


def run_processes(scenario_path, case, algorithm, seed, run, steps, warmup, n_sensors, summary_path, bag_path, key_path,
                  agent_timeout=5.0, startup_timeout=120.0, agents_per_process=1, nodes=None, foxglove=None,
                  foxglove_wait=0.0):
    """(process name, package, executable, node name, parameters) of every process one run starts here.

    `mtd launch` starts these, and so does the ROS 2 launch file
    (launch/mtd.launch.py): one list, so the two cannot drift apart.
    `nodes`, `agents_per_process`, `foxglove` and `foxglove_wait` as `launch_run` takes them.
    """
    commands = node_commands(scenario_path, case, algorithm, seed, run, steps, warmup, n_sensors,
                             summary_path, bag_path, agent_timeout, key_path, startup_timeout, foxglove_wait)
    wanted = set(nodes) if nodes is not None else {c[0] for c in commands}
    if foxglove is not None:
        commands.append(foxglove_command(scenario_path, key_path, *foxglove))
        wanted.add('foxglove')
    return process_plan(commands, wanted, agents_per_process)


def launch_run(scenario, scenario_path, case, algorithm, seed, run, steps, warmup, bag_path,
               agent_timeout=5.0, on_start=None, keep_logs=None, timeout=None, key_file=None,
               nodes=None, domain_id=None, discovery=LOCALHOST, startup_timeout=120.0, agents_per_process=1,
               foxglove=None, foxglove_wait=0.0, keep_failed_logs=False):
    """One distributed run, or this host's part of it; returns the evaluator's summary (None without one).

    `nodes`: the names to start here (default: all). `domain_id`: the run's
    domain (default: a leased one). `keep_logs`: a directory that gets every
    node's log when the run is over; without one, `keep_failed_logs` keeps them
    in a new temporary directory when the run fails (as `mtd launch` does), and
    the error names where they are. `key_file`: the run key (default: a fresh
    one, which only works when every node runs here). `agents_per_process`: see
    `process_plan`. `foxglove`: (host, port) to serve the run on with the
    Foxglove bridge, one more process that nothing waits for; a bridge that
    fails is a warning. `foxglove_wait`: seconds the world holds the first step
    for a Foxglove client (0: none).
    """
    lease = DomainLease() if domain_id is None else contextlib.nullcontext()
    with lease, tempfile.TemporaryDirectory(prefix='mtd-launch-') as tmp:
        domain = lease.domain_id if domain_id is None else domain_id
        env = isolated_env(domain, discovery=discovery)
        summary_path = Path(tmp) / 'summary.json'
        key_path = key_file or auth.write_key_file(Path(tmp) / 'run.key')
        procs = ProcessGroup(env, tmp)
        total = warmup + steps
        timeout = timeout or startup_timeout + 60.0 + total * 0.5
        plan = run_processes(scenario_path, case, algorithm, seed, run, steps, warmup, scenario.n_sensors, summary_path,
                             bag_path, key_path, agent_timeout, startup_timeout, agents_per_process, nodes, foxglove,
                             foxglove_wait)
        kept = None
        try:
            for name, package, exe, node_name, params in plan:
                procs.start(name, [str(resolve_executable(package, exe)), *ros_args(node_name, params)])
            if on_start is not None:
                on_start(domain, procs)
            _wait_for_the_run(procs, time.monotonic() + timeout, timeout)
            if foxglove is not None and procs.children['foxglove'].poll() is not None:
                print(f'mtd launch: warning: the Foxglove bridge exited (code {procs.children["foxglove"].returncode}) '
                      f'before the run was over: {procs.log_tail("foxglove", 1)}', file=sys.stderr)
            if 'evaluator' not in procs.children:
                return None
            if not summary_path.exists():
                raise LaunchError(f'the evaluator exited (code {procs.children["evaluator"].returncode}) '
                                  f'without a summary: {procs.log_tail("evaluator")}')
            summary = json.loads(summary_path.read_text())
            summary['node_exits'] = [f'{name.replace("_", " ")} exited with code {proc.returncode}: '
                                     f'{procs.log_tail(name, 1)}' for name, proc in procs.children.items()
                                     if name.startswith('agent_') and proc.returncode not in (None, 0)]
            return summary
        except LaunchError as exc:
            if not (keep_failed_logs or keep_logs) or not procs.children:
                raise
            procs.stop()
            kept = _keep_logs(tmp, keep_logs)
            where = f'node logs in {kept}/' if kept else 'its node logs could not be kept'
            raise LaunchError(f'{exc} ({where})') from None
        finally:
            procs.stop()
            if keep_logs is not None and kept is None:
                _keep_logs(tmp, keep_logs)


def _keep_logs(log_dir, keep=None):
    """Copy every node's log (whole: the nodes are stopped) into `keep`, or a new temporary directory; where, or None.

    None if it cannot be done: the run's own error is what the user must see.
    """
    try:
        keep = Path(keep or tempfile.mkdtemp(prefix='mtd-launch-logs-'))
        keep.mkdir(parents=True, exist_ok=True)
        for log in Path(log_dir).glob('*.log'):
            shutil.copy(log, keep / log.name)
    except OSError:
        return None
    return keep


def _wait_for_the_run(procs, deadline, timeout):
    """Until the run is over for the nodes started here; LaunchError with the culprit's last words otherwise.

    The world ends the run; without it here, the evaluator does, and with
    neither, the agents (each on the world's end event).
    """
    children = {name: proc for name, proc in procs.children.items() if name != 'foxglove'}
    leader = 'world' if 'world' in children else 'evaluator' if 'evaluator' in children else None
    waiting = [leader] if leader else list(children)
    while any(children[name].poll() is None for name in waiting):
        if time.monotonic() > deadline:
            raise LaunchError(f'run did not finish within {timeout:.0f} s' + _stacks(procs, waiting))
        if leader == 'world' and 'evaluator' in children and children['evaluator'].poll() not in (None, 0):
            raise LaunchError(f'the evaluator failed: {procs.log_tail("evaluator")}')
        time.sleep(0.05)
    for name in waiting:
        if children[name].returncode != 0:
            raise LaunchError(f'{name.replace("_", " ")} failed (exit {children[name].returncode}): '
                              f'{procs.log_tail(name, 1)}')
    if leader == 'world' and 'evaluator' in children and not procs.wait(['evaluator'], 30.0):
        tail = procs.log_tail('evaluator')
        raise LaunchError(f'the evaluator did not finish within 30 s of the world: {tail}; '
                          f'the world: {procs.log_tail("world", 2)}' + _stacks(procs, ['evaluator']))
    procs.wait([n for n in children if is_agent_process(n)], 5.0)


def _stacks(procs, names):
    """Ask the live nodes of `names` for their stacks (into their logs); what the error line says of it."""
    answers = procs.dump_stacks(names, STACK_SIGNAL)
    said = [f'{name.replace("_", " ")}: ' + ('its stacks are in its log' if took else
                                             'no stack (not in Python: starting, or past its exit)')
            for name, took in answers.items()]
    return f'; {"; ".join(said)}' if said else ''


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def unwatched(summary):
    """Whether the world gave up waiting for a viewer (--foxglove-wait) and ran the run unwatched."""
    return any(e.get('event') == 'start' and e.get('watched') is False for e in summary.get('events', []))


def degraded_lines(summary):
    """Why a run is not a whole one: each sensor lost (from which step, why), and steps the evaluator missed."""
    lines = [f'sensor {d["sensor"]} lost from step {d["step"]}: {d["reason"]}' for d in summary.get('degraded', [])]
    lines += short_lines(summary)
    lines += summary.get('node_exits', [])
    lines += missing_lines(summary)
    if not summary['complete']:
        lines.append(f'the evaluator has {len(summary["counts"])} of the run\'s steps; '
                     f'{summary.get("aborted") or "it missed the others"}')
    return lines


@dataclasses.dataclass(frozen=True)
class Choices:
    """What `mtd launch ARGS` runs, checked: the scenario, the steps, the nodes started here, the bag, the bridge."""

    scenario: object
    scenario_path: str
    steps: int
    warmup: int
    nodes: object           # the node names to start here, None for all
    discovery: Discovery
    records_bag: bool
    foxglove: object        # (host, port) of the bridge, or None
    foxglove_wait: float    # seconds the first step waits for a Foxglove client, 0 for none


def checked_choices(args):
    """The `Choices` of parsed `mtd launch` arguments, before anything starts; UsageError says what is wrong."""
    scenario = load_scenario(args.scenario)
    steps = args.steps or scenario.steps
    check_run(scenario, args.algorithm, steps)
    try:
        nodes = parse_nodes(args.nodes, scenario.n_sensors) if args.nodes else None
        discovery = Discovery.parse(args.discovery)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.agents_per_process > scenario.n_sensors:
        raise UsageError(f'--agents-per-process {args.agents_per_process}: {scenario.name} has '
                         f'{scenario.n_sensors} sensors')
    if nodes is not None and args.run_key_file is None and len(nodes) < 2 + scenario.n_sensors:
        raise UsageError('--nodes starts part of a run: give every part the same --run-key-file')
    if nodes is not None and 'evaluator' not in nodes and not args.no_bag and args.bag:
        raise UsageError('--bag: the bag is written where the evaluator runs, and --nodes starts none here')
    foxglove_wait = args.foxglove_wait
    if foxglove_wait is not None and args.foxglove is None:
        raise UsageError('--foxglove-wait: give --foxglove [PORT] too')
    if foxglove_wait is not None and nodes is not None and 'world' not in nodes:
        raise UsageError('--foxglove-wait: the world holds the first step, and --nodes starts none here')
    return Choices(scenario, str(resolve_path(args.scenario).resolve()), steps,
                   scenario.warmup if args.warmup is None else args.warmup, nodes, discovery,
                   not args.no_bag and (nodes is None or 'evaluator' in nodes), foxglove_address(args),
                   foxglove_wait or 0.0)


def run_bag_path(args, choices, run):
    """Where run `run` records its bag (None: no bag here): --bag, with -runN when there are several, or runs/."""
    if not choices.records_bag:
        return None
    if not args.bag:
        return default_bag_path(choices.scenario.name, args.case, args.algorithm, run)
    bag = Path(args.bag)
    return bag.with_name(f'{bag.stem}-run{run}{bag.suffix}') if args.runs > 1 else bag


def main(args):
    choices = checked_choices(args)
    scenario, scenario_path, steps, warmup = choices.scenario, choices.scenario_path, choices.steps, choices.warmup
    nodes, foxglove = choices.nodes, choices.foxglove
    if choices.foxglove_wait:
        print(f'mtd launch: each run holds its first step until a Foxglove client is subscribed on '
              f'ws://{foxglove[0]}:{foxglove[1]}, at most {choices.foxglove_wait:g} s', file=sys.stderr)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    summaries, runs, bags = [], [], []
    with Progress(args.runs, label=f'launch {args.algorithm}/{args.case}') as bar:
        for run in range(args.runs):
            bag = run_bag_path(args, choices, run)
            if bag is not None:
                prepare_bag(bag)
                bags.append(str(bag))
            try:
                logs = bag.with_name(f'{bag.stem}.logs') if bag is not None else None
                summary = launch_run(scenario, scenario_path, args.case, args.algorithm, args.seed, run,
                                     steps, warmup, bag, agent_timeout=args.agent_timeout, keep_logs=logs,
                                     key_file=args.run_key_file, nodes=nodes, domain_id=args.domain_id,
                                     discovery=choices.discovery, startup_timeout=args.startup_timeout,
                                     agents_per_process=args.agents_per_process, foxglove=foxglove,
                                     foxglove_wait=choices.foxglove_wait, keep_failed_logs=True)
            except LaunchError as exc:
                print(f'mtd launch: error: {exc}', file=sys.stderr)
                return 1
            bar.advance()
            if summary is None:
                continue
            summaries.append(metrics.summarize_run(np.array(summary['counts']).reshape(-1, scenario.n_sensors + 1)))
            runs.append(summary)
    if not runs:
        print(f'mtd launch: this host ran {", ".join(nodes)} of {args.runs} run(s); '
              f'the host with the evaluator prints the result')
        return 0
    try:
        agg = metrics.aggregate(summaries)
    except ValueError:
        raise no_targets(scenario, args.runs, steps, warmup) from None
    degraded = [degraded_lines(summary) for summary in runs]
    if args.json:
        out = agg.as_dict()
        out.update(scenario=scenario.name, case=args.case, algorithm=args.algorithm, seed=args.seed,
                   dead=[r['dead'] for r in runs], complete=[r['complete'] for r in runs],
                   degraded=[r.get('degraded', []) for r in runs], bags=bags,
                   dropped=[r.get('dropped', []) for r in runs], intruders=[r.get('intruders', []) for r in runs],
                   wall_s=[next((e.get('wall_s') for e in r['events'] if e.get('event') == 'end'), None) for r in runs],
                   node_exits=[r.get('node_exits', []) for r in runs], missing=[r.get('missing', []) for r in runs],
                   bandwidth=[r['bandwidth'] for r in runs])
        print(json.dumps(out))
        for run, summary in enumerate(runs):
            for line in degraded[run] + trouble_lines(summary):
                print(f'mtd launch: run {run}: {line}', file=sys.stderr)
    else:
        title = (f'{scenario.name} / {args.case} / {args.algorithm} (distributed): '
                 f'{runs_text(agg.runs)} x {agg.steps} steps, seed {args.seed}')
        print(histogram_table(agg, title))
        for run, summary in enumerate(runs):
            for line in degraded[run]:
                print(f'  run {run} DEGRADED: {line}')
            for line in trouble_lines(summary):
                print(f'  run {run}: {line}')
        for bag in bags:
            print(f'  bag: {bag} (node logs in {Path(bag).stem}.logs/)')
    for run, summary in enumerate(runs):
        if unwatched(summary):
            print(f'mtd launch: run {run}: no Foxglove client subscribed within --foxglove-wait '
                  f'{choices.foxglove_wait:g} s: the run went on unwatched', file=sys.stderr)
    if any(degraded) and not args.accept_degraded:
        bad = [str(run) for run, lines in enumerate(degraded) if lines]
        print(f'mtd launch: run {", ".join(bad)} degraded: not a whole run (--accept-degraded accepts it)',
              file=sys.stderr)
        return 3
    return 0
