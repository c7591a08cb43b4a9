"""`mtd launch`: the distributed system on this machine, one process per node.

World, evaluator and one agent per sensor, each started as `ros2 run`
would start it, in a ROS domain of their own, sharing a fresh secret run
key through a file only this user can read (never on a command line). The
launcher waits for the run to end, collects the evaluator's summary, prints
the k-histogram like `mtd sim` and one line per kind of trouble (messages
dropped, strangers writing the run's topics), keeps every node's log next
to the bag, and stops every process it started, Ctrl-C included.
"""

import datetime
import json
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mtd_core import metrics
from mtd_core.scenario import load_scenario, resolve_path
from mtd_interfaces import auth

from .processes import DomainLease, LaunchError, ProcessGroup, isolated_env, resolve_executable, ros_args
from .progress import Progress
from .report_format import histogram_table, trouble_lines
from .sim import check_run, no_targets, prepare_bag


def default_bag_path(scenario, case, algorithm, run):
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    return Path('runs') / f'{stamp}-{scenario}-{case}-{algorithm}-run{run}.mcap'


def node_commands(scenario_path, case, algorithm, seed, run, steps, warmup, n_sensors,
                  summary_path, bag_path, agent_timeout, key_path):
    """(name, package, executable, node name, parameters) of every process of one run.

    An agent waits for a silent peer half as long as the world waits for an
    agent, so a dead agent never takes its waiting peers down with it.
    """
    common = {'scenario': scenario_path, 'seed': seed, 'run': run, 'use_sim_time': True,
              'run_key_file': str(key_path)}
    world = {**common, 'case': case, 'steps': steps, 'warmup': warmup, 'agent_timeout': agent_timeout}
    world['use_sim_time'] = False
    evaluator = {**common, 'case': case, 'algorithm': algorithm, 'steps': steps, 'warmup': warmup,
                 'summary_path': str(summary_path), 'bag_path': str(bag_path or '')}
    out = [('world', 'mtd_world', 'world', 'mtd_world', world),
           ('evaluator', 'mtd_evaluator', 'evaluator', 'mtd_evaluator', evaluator)]
    for i in range(n_sensors):
        agent = {**common, 'algorithm': algorithm, 'sensor_id': i, 'peer_timeout': agent_timeout / 2}
        out.append((f'agent_{i}', 'mtd_sensor_agent', 'agent', f'mtd_agent_{i}', agent))
    return out


def launch_run(scenario, scenario_path, case, algorithm, seed, run, steps, warmup, bag_path,
               agent_timeout=5.0, on_start=None, keep_logs=None, timeout=None, key_file=None):
    """One distributed run; returns the evaluator's summary dict.

    `keep_logs`: a directory that gets every node's log when the run is over.
    `key_file`: the run key to use (a fresh one otherwise).
    """
    with DomainLease() as lease, tempfile.TemporaryDirectory(prefix='mtd-launch-') as tmp:
        env = isolated_env(lease.domain_id)
        summary_path = Path(tmp) / 'summary.json'
        key_path = key_file or auth.write_key_file(Path(tmp) / 'run.key')
        procs = ProcessGroup(env, tmp)
        total = warmup + steps
        timeout = timeout or 120.0 + total * 0.5
        try:
            for name, package, exe, node_name, params in node_commands(
                    scenario_path, case, algorithm, seed, run, steps, warmup, scenario.n_sensors,
                    summary_path, bag_path, agent_timeout, key_path):
                procs.start(name, [str(resolve_executable(package, exe)), *ros_args(node_name, params)])
            if on_start is not None:
                on_start(lease.domain_id, procs)
            deadline = time.monotonic() + timeout
            while procs.children['world'].poll() is None:
                if time.monotonic() > deadline:
                    raise LaunchError(f'run did not finish within {timeout:.0f} s')
                if procs.children['evaluator'].poll() not in (None, 0):
                    raise LaunchError(f'the evaluator failed: {procs.log_tail("evaluator")}')
                time.sleep(0.05)
            if procs.children['world'].returncode != 0:
                raise LaunchError(f'the world failed (exit {procs.children["world"].returncode}): '
                                  f'{procs.log_tail("world")}')
            if not procs.wait(['evaluator'], 30.0):
                raise LaunchError(f'the evaluator did not finish within 30 s of the world: '
                                  f'{procs.log_tail("evaluator")}')
            if not summary_path.exists():
                raise LaunchError(f'the evaluator exited (code {procs.children["evaluator"].returncode}) '
                                  f'without a summary: {procs.log_tail("evaluator")}')
            procs.wait([n for n in procs.children if n.startswith('agent_')], 5.0)
            return json.loads(summary_path.read_text())
        finally:
            procs.stop()
            if keep_logs is not None:
                keep = Path(keep_logs)
                keep.mkdir(parents=True, exist_ok=True)
                for log in Path(tmp).glob('*.log'):
                    shutil.copy(log, keep / log.name)


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def main(args):
    scenario = load_scenario(args.scenario)
    scenario_path = str(resolve_path(args.scenario).resolve())
    steps = args.steps or scenario.steps
    warmup = scenario.warmup if args.warmup is None else args.warmup
    check_run(scenario, args.algorithm, steps)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    summaries, dead, complete, bags, trouble, dropped, intruders = [], [], [], [], [], [], []
    with Progress(args.runs, label=f'launch {args.algorithm}/{args.case}') as bar:
        for run in range(args.runs):
            bag = None
            if not args.no_bag:
                bag = Path(args.bag) if args.bag else default_bag_path(scenario.name, args.case, args.algorithm, run)
                if args.bag and args.runs > 1:
                    bag = bag.with_name(f'{bag.stem}-run{run}{bag.suffix}')
                prepare_bag(bag)
                bags.append(str(bag))
            try:
                logs = bag.with_name(f'{bag.stem}.logs') if bag is not None else None
                summary = launch_run(scenario, scenario_path, args.case, args.algorithm, args.seed, run,
                                     steps, warmup, bag, agent_timeout=args.agent_timeout, keep_logs=logs,
                                     key_file=args.run_key_file)
            except LaunchError as exc:
                print(f'mtd launch: error: {exc}', file=sys.stderr)
                return 1
            summaries.append(metrics.summarize_run(np.array(summary['counts']).reshape(-1, scenario.n_sensors + 1)))
            dead.append(summary['dead'])
            complete.append(summary['complete'])
            trouble.append(trouble_lines(summary))
            dropped.append(summary.get('dropped', []))
            intruders.append(summary.get('intruders', []))
            bar.advance()
    try:
        agg = metrics.aggregate(summaries)
    except ValueError:
        raise no_targets(scenario, args.runs, steps, warmup) from None
    if args.json:
        out = agg.as_dict()
        out.update(scenario=scenario.name, case=args.case, algorithm=args.algorithm, seed=args.seed,
                   dead=dead, complete=complete, bags=bags, dropped=dropped, intruders=intruders)
        print(json.dumps(out))
        for run, lines in enumerate(trouble):
            for line in lines:
                print(f'mtd launch: run {run}: {line}', file=sys.stderr)
    else:
        title = (f'{scenario.name} / {args.case} / {args.algorithm} (distributed): '
                 f'{agg.runs} runs x {agg.steps} steps, seed {args.seed}')
        print(histogram_table(agg, title))
        for run, d in enumerate(dead):
            if d:
                print(f'  run {run}: sensors {d} stopped answering and were held stationary')
        for run, ok in enumerate(complete):
            if not ok:
                print(f'  run {run}: the evaluator missed steps; its histogram covers the steps it saw')
        for run, lines in enumerate(trouble):
            for line in lines:
                print(f'  run {run}: {line}')
        for bag in bags:
            print(f'  bag: {bag} (node logs in {Path(bag).stem}.logs/)')
    return 0
