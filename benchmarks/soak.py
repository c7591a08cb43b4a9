"""Soak: launches back to back over every algorithm, both cases and a few seeds, one long launch beside
them, optional CPU hogs and faults; how each run ended, what it left behind, the long run's memory and rate.

    .venv/bin/python benchmarks/soak.py [--launches 200] [--steps 300] [--seeds 1 2 3] [--long-steps 100000]
                                        [--hogs 2] [--faults] [--minutes M] [--out out/soak] [--quick]

Each launch is the real command line (`mtd launch --json`, a bag, its own
leased ROS domain; the standard scenario with the learned policy's bundled
weights, written to the output folder), run to its end; its outcome is its exit code: 0 whole,
3 degraded, anything else failed, and hung when it outlives its time limit.
A whole run must give `mtd sim`'s numbers (computed here, once per seed,
case and algorithm): a normal exit with other numbers is WRONG, the worst
outcome. After each run: the processes still alive that carry its token in
their environment, the UDP and TCP ports of its domain still bound, and the
Fast DDS files in /dev/shm that no live process holds of the ports and
segments its processes owned (polled while it ran, told from a later
owner's by their inode) or in its domain's port range; those the soak's own /mtd/histogram reader (a fault run's, the long
run's) still mapped when the run ended are counted apart (reader_shm).

The long launch runs beside the short ones (started first, in a domain of
its own); every 5 s and every 1 % of its steps each of its nodes' RSS is
sampled (psutil), and its step from a best-effort reader of /mtd/histogram
(the step the evaluator just counted), which gives steps/s over time. Its
bag is read back with `mtd report` at the end.

--hogs N starts N busy-loop processes at normal priority for the whole soak.
--faults adds four launches during it: kill -9 of agent 2, of the world and of
the evaluator, and SIGSTOP of agent 2 (SIGCONT after the world has given up
on it), each once the run is 60 steps into its measured steps. What must
hold: an agent fault is degraded (exit 3), a world or evaluator fault is
failed (exit 1 with one line), none exits 0, and its bag reads with
`mtd report` (exit 0, or 2 with one line when no measured step was kept).

Output (in --out): runs.csv (one row a run), long.csv (one row a sample),
soak.png (RSS and steps/s over time), the same tables on stdout, and kept/run<N>/
with the bag and every node's log of each run that did not hold.
--quick: 2 short launches (parker, random), a 400-step long launch, 1 hog, in well under a minute.
"""

import argparse
import contextlib
import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import psutil

from mtd_bringup.processes import PORT_BASE, PORT_DOMAIN_GAIN, DomainLease, mapped_shm, remove_dead_shm
from mtd_core import metrics
from mtd_core.algorithms import REGISTRY
from mtd_core.engine import run_once
from mtd_core.scenario import load_scenario, with_overrides

#: The scenario every launch runs: the bundled standard one, with the learned policy's weights (written by main).
SCENARIO = 'standard'
#: Where a run that did not hold leaves its bag and its nodes' logs (OUT/kept), set by main.
KEPT = None
POLICY_WEIGHTS = Path(__file__).resolve().parents[1] / 'examples' / 'learned-policy' / 'weights.npz'
TOKEN_VAR = 'MTD_SOAK_TOKEN'
FAULTS = ('kill-agent', 'stop-agent', 'kill-world', 'kill-evaluator')
#: The node a fault hits, by its --ros-args node name.
FAULT_NODE = {'kill-agent': 'mtd_agent_2', 'stop-agent': 'mtd_agent_2', 'kill-world': 'mtd_world',
              'kill-evaluator': 'mtd_evaluator'}
FAULT_AFTER = 60          # measured steps before a fault
SAMPLE_S = 5.0
RUN_FIELDS = ['run', 'kind', 'algorithm', 'case', 'seed', 'steps', 'exit', 'outcome', 'equals_sim', 'wall_s',
              'lockstep_steps_s', 'fault_step', 'bag_report', 'leftover_procs', 'leftover_ports', 'leftover_shm',
              'reader_shm', 'shm_files', 'shm_left', 'held', 'why']


def mtd_command():
    return [sys.executable, '-m', 'mtd_bringup.cli']


# --- what a run leaves behind -----------------------------------------------------------

def processes_with_token(token):
    found = []
    for proc in psutil.process_iter():
        try:
            if proc.environ().get(TOKEN_VAR) == token:
                found.append(proc)
        except (psutil.Error, OSError):
            continue
    return found


def shm_files():
    try:
        return set(os.listdir('/dev/shm'))
    except OSError:
        return set()


def shm_group(name):
    """The Fast DDS object a /dev/shm file belongs to ('port7411' for a port's ring buffer, lock and mutex, the
    16 hex digits for a segment and its lock), or None for a file that is not Fast DDS's."""
    port = re.fullmatch(r'(?:sem\.)?fastrtps_port(\d+)(?:_el|_sl|_mutex)?', name)
    if port:
        return f'port{port.group(1)}'
    segment = re.fullmatch(r'fastrtps_([0-9a-f]{16})(?:_el|_sl)?', name)
    return segment.group(1) if segment else None


def inode(name):
    with contextlib.suppress(OSError):
        return os.stat(f'/dev/shm/{name}').st_ino
    return None


def owned_files(pids):
    """The files (name, inode) of the Fast DDS ports and segments whose lock file one of `pids` holds: what
    those processes own. The inode tells them from a later owner's: the ports numbered from 7000 are the
    machine's, and another participant takes a free number as soon as it is free."""
    groups = {shm_group(name) for name in mapped_shm(pids) if name.endswith(('_el', '_sl'))} - {None}
    return {(name, inode(name)) for name in shm_files() if shm_group(name) in groups}


def fastdds_left(owned, domain_id):
    """Fast DDS's /dev/shm files of a run that no live process holds: those of the ports and segments its
    processes owned (the very files: same inode), and every port in its domain's range."""
    low = PORT_BASE + PORT_DOMAIN_GAIN * domain_id
    mine = {}
    for name in shm_files():
        group = shm_group(name)
        in_range = group and group.startswith('port') and low <= int(group[4:]) < low + PORT_DOMAIN_GAIN
        if in_range or (name, inode(name)) in owned:
            mine[name] = group
    held = {shm_group(name) for name in mapped_shm()}     # an object is held when any of its files is
    return sorted(name for name, group in mine.items() if group not in held)


class OwnedWatcher:
    """Polls which Fast DDS files the processes under a launcher own while it runs, and what this process (the
    soak's reader) maps: the last look before the launcher's end is what its clean-up had to leave to the reader."""

    def __init__(self, proc, reader):
        self.owned, self.reader_maps = set(), set()
        self._proc, self._reader = proc, reader
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()

    def _watch(self):
        while True:
            self.owned |= owned_files([p.pid for p in descendants(self._proc.pid)])
            if self._reader:
                maps = {shm_group(name) for name in mapped_shm([os.getpid()])}
            if self._proc.poll() is not None:
                return
            if self._reader:
                self.reader_maps = maps
            time.sleep(0.5)

    def join(self):
        self._thread.join(10)
        return self.owned


def domain_ports(domain_id):
    """Local UDP and TCP ports in the domain's range that a socket of another process still holds."""
    low = PORT_BASE + PORT_DOMAIN_GAIN * domain_id
    try:
        connections = psutil.net_connections(kind='inet')
    except (psutil.Error, OSError):
        return []
    return sorted({c.laddr.port for c in connections
                   if c.laddr and low <= c.laddr.port < low + PORT_DOMAIN_GAIN and c.pid != os.getpid()})


def node_name(proc):
    """The node name a launcher child was started with (`-r __node:=NAME`), or its process name."""
    try:
        for arg in proc.cmdline():
            if arg.startswith('__node:='):
                return arg.split('=', 1)[1]
        return proc.name()
    except psutil.Error:
        return '?'


def descendants(pid):
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.Error:
        return []


# --- the step a live run is at ------------------------------------------------------------

class StepReader:
    """A best-effort reader of /mtd/histogram in `domain_id`: the last step the evaluator counted, and callbacks."""

    def __init__(self, domain_id):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import UInt32MultiArray

        from mtd_interfaces import topics
        self._rclpy = rclpy
        self.step = -1
        self.on_step = []
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('soak_step_reader', context=self.context)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
        self.node.create_subscription(UInt32MultiArray, topics.HISTOGRAM, self._heard, qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _heard(self, msg):
        if msg.data and msg.data[0] > self.step:
            self.step = int(msg.data[0])
            for callback in list(self.on_step):
                callback(self.step)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
        self.thread.join(5)


def soak_scenario(out):
    """The standard scenario as a file, with the weights of the policy (its one field without a default) bundled."""
    path = Path(out) / 'scenario.yaml'
    path.write_text(with_overrides(load_scenario('standard'), {'algorithms.policy.weights': str(POLICY_WEIGHTS)}).text)
    return str(path)


# --- one launch ----------------------------------------------------------------------------

_SIM = {}


def sim_k(algorithm, case, seed, steps, warmup):
    """`mtd sim --runs 1`'s k-histogram of the same run, computed once."""
    key = (algorithm, case, seed, steps, warmup)
    if key not in _SIM:
        counts = run_once(load_scenario(SCENARIO), case, algorithm, seed, 0, steps, warmup).counts
        _SIM[key] = metrics.aggregate([metrics.summarize_run(counts)]).as_dict()['k']
    return _SIM[key]


def report_bag(path, out):
    """`mtd report` on a bag: 'whole', 'partial', 'empty' (exit 2, one line) or what went wrong."""
    limit = 600 + 10 * path.stat().st_size // 2 ** 20      # 10 s a MB more: the long launch's bag is 180 MB
    try:
        proc = subprocess.run([*mtd_command(), 'report', str(path), '--json', '--out', str(out)], capture_output=True,
                              text=True, timeout=limit)
    except subprocess.TimeoutExpired:
        return f'no answer in {limit} s'
    if 'Traceback' in proc.stderr:
        return 'TRACEBACK'
    if proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1:
        return 'empty'
    if proc.returncode == 0:
        return 'partial' if json.loads(proc.stdout).get('partial') else 'whole'
    return f'exit {proc.returncode}'


def inject(fault, launcher_pid, step, log):
    """The fault on the node it hits; SIGSTOP is followed by SIGCONT once the world has given up on the agent."""
    target = next((p for p in descendants(launcher_pid) if node_name(p) == FAULT_NODE[fault]), None)
    if target is None:
        log['fault_step'] = f'no {FAULT_NODE[fault]}'
        return
    sig = signal.SIGSTOP if fault == 'stop-agent' else signal.SIGKILL
    with contextlib.suppress(ProcessLookupError):
        os.killpg(target.pid, sig)
    log['fault_step'] = step
    if fault == 'stop-agent':
        def resume():
            time.sleep(8.0)        # past the world's agent timeout (5 s): the agent comes back to a run without it
            with contextlib.suppress(ProcessLookupError):
                os.killpg(target.pid, signal.SIGCONT)
        threading.Thread(target=resume, daemon=True).start()


def launch(spec, work, limit_s, fault=None, sampler=None):
    """One `mtd launch`; its row of runs.csv. `sampler(proc, reader)` runs in a thread while it does."""
    token = uuid.uuid4().hex
    bag = Path(work) / f'run{spec["run"]}.mcap'
    row = {k: spec[k] for k in ('run', 'kind', 'algorithm', 'case', 'seed', 'steps')}
    row.update(fault_step='', bag_report='', why='')
    with DomainLease() as lease:
        reader = StepReader(lease.domain_id) if fault or sampler else None
        command = [*mtd_command(), 'launch', '--scenario', SCENARIO, '--case', spec['case'], '--algorithm',
                   spec['algorithm'], '--seed', str(spec['seed']), '--steps', str(spec['steps']), '--warmup',
                   str(spec['warmup']), '--json', '--bag', str(bag), '--domain-id', str(lease.domain_id)]
        started = time.monotonic()
        proc = subprocess.Popen(command, env=dict(os.environ, **{TOKEN_VAR: token}), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        if fault:
            log = {}
            first = spec['warmup'] + FAULT_AFTER

            def maybe_inject(step):
                if step >= first and not log:
                    log['fault_step'] = 'injecting'
                    inject(fault, proc.pid, step, log)
            reader.on_step.append(maybe_inject)
        owned = OwnedWatcher(proc, reader is not None)
        watcher = None
        if sampler is not None:
            watcher = threading.Thread(target=sampler, args=(proc, reader), daemon=True)
            watcher.start()
        try:
            out, err = proc.communicate(timeout=limit_s)
            hung = False
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGINT)
            try:
                out, err = proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                out, err = proc.communicate()
            hung = True
        row['wall_s'] = round(time.monotonic() - started, 1)
        if watcher is not None:
            watcher.join(10)
        if fault:
            row['fault_step'] = log.get('fault_step', 'never')
        time.sleep(0.5)
        leftovers = processes_with_token(token)
        row['leftover_procs'] = len(leftovers)
        for p in leftovers:         # the soak goes on without them, but they are counted above
            with contextlib.suppress(psutil.Error):
                p.kill()
        row['leftover_ports'] = len(domain_ports(lease.domain_id))      # this process's reader's own not counted
        reader_maps = set()
        if reader is not None:
            # A participant that talked to the nodes (a viewer, for a user) maps their ports past the launcher's
            # clean-up, and its own port outlives it when a killed node had it open: counted apart, then removed.
            owned.join()
            reader_maps = owned.reader_maps | {shm_group(name) for name in mapped_shm([os.getpid()])}
            reader.close()
            time.sleep(0.5)
        left = fastdds_left(owned.join(), lease.domain_id)
        if reader is not None:
            remove_dead_shm(lease.domain_id)
    row['leftover_shm'] = sum(shm_group(name) not in reader_maps for name in left)
    row['reader_shm'] = len(left) - row['leftover_shm']
    row['shm_files'] = len(shm_files())
    row['shm_left'] = ' '.join(left[:6])
    row['exit'] = proc.returncode
    lines = [line for line in err.strip().splitlines() if line.strip()]
    if hung:
        row['outcome'] = 'hung'
    else:
        row['outcome'] = {0: 'whole', 3: 'degraded'}.get(proc.returncode, 'failed')
    row['why'] = ' | '.join(lines)[:300]
    row['one_line'] = len(lines) == 1 and lines[0].startswith('mtd launch: error: ')
    row['equals_sim'] = ''
    row['lockstep_steps_s'] = ''
    if proc.returncode in (0, 3) and out.strip():
        result = json.loads(out)
        wall = (result.get('wall_s') or [None])[0]
        row['lockstep_steps_s'] = round(spec['steps'] / wall, 1) if wall else ''
        if proc.returncode == 0:
            same = result['k'] == sim_k(spec['algorithm'], spec['case'], spec['seed'], spec['steps'], spec['warmup'])
            row['equals_sim'] = 'yes' if same else 'NO'
            if not same:
                row['outcome'] = 'WRONG'
    if fault or spec['kind'] == 'long':
        row['bag_report'] = report_bag(bag, Path(work) / f'report{spec["run"]}') if bag.exists() else 'no bag'
    row['held'] = held(row, fault)
    clear_run(work, spec['run'], KEPT if row['held'] == 'NO' else None)
    return row


def clear_run(work, run, keep=None):
    """Remove a run's bag and node logs from `work`; with `keep`, move them to keep/run<N>/ first, to be read."""
    files = sorted(Path(work).glob(f'run{run}.*'))
    if keep is not None and files:
        target = Path(keep) / f'run{run}'
        target.mkdir(parents=True, exist_ok=True)
        for path in files:
            shutil.move(str(path), str(target / path.name))
        return
    for path in files:
        shutil.rmtree(path) if path.is_dir() else path.unlink()


def held(row, fault):
    """Whether the run kept mtd's promises: what its outcome must be, nothing left behind, a readable bag."""
    clean = row['leftover_procs'] == 0 and row['leftover_ports'] == 0 and row['leftover_shm'] == 0
    if not clean or row['outcome'] in ('hung', 'WRONG'):
        return 'NO'
    if fault is None:
        return 'yes' if row['outcome'] in ('whole', 'degraded') and row['bag_report'] in ('', 'whole') else 'NO'
    if not isinstance(row['fault_step'], int) or row['bag_report'] not in ('whole', 'partial', 'empty'):
        return 'NO'
    expected = 'degraded' if 'agent' in fault else 'failed'
    one_line = row['outcome'] != 'failed' or (row['exit'] == 1 and row['one_line'])
    return 'yes' if row['outcome'] == expected and one_line else 'NO'


# --- the long launch's samples -------------------------------------------------------------

def long_sampler(samples, stop, steps):
    """Every node's RSS and the step, every SAMPLE_S seconds and every 1 % of the measured steps (so that a short
    long launch, the quick one's, is sampled through its measured steps however fast the machine runs it)."""
    every = max(steps // 100, 1)

    def sample(proc, reader):
        started = last = time.monotonic()
        next_step = 0
        while proc.poll() is None and not stop.is_set():
            step = reader.step if reader else -1
            if step >= next_step or time.monotonic() - last >= SAMPLE_S or last == started:
                row = {'t_s': round(time.monotonic() - started, 1), 'step': step}
                for child in descendants(proc.pid):
                    name = node_name(child)
                    if name.startswith('mtd_'):
                        with contextlib.suppress(psutil.Error):
                            row[name] = round(child.memory_info().rss / 2 ** 20, 1)
                if len(row) > 2:
                    samples.append(row)
                    last = time.monotonic()
                    next_step = max(step, 0) + every
            stop.wait(0.1)
    return sample


def rates(samples, warmup, window_s=30.0):
    """steps/s over the `window_s` seconds before each sample, from the first measured step on."""
    out = []
    j = 0
    for row in samples:
        while j + 1 < len(samples) and samples[j + 1]['t_s'] <= row['t_s'] - window_s:
            j += 1
        dt = row['t_s'] - samples[j]['t_s']
        ok = row['step'] >= warmup and samples[j]['step'] >= warmup and dt >= window_s
        out.append(round((row['step'] - samples[j]['step']) / dt, 1) if ok else '')
    return out


def plot(samples, path, title):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    nodes = sorted({k for row in samples for k in row if k.startswith('mtd_')})
    t = np.array([row['t_s'] for row in samples]) / 60
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for name in nodes:
        top.plot(t, [row.get(name, np.nan) for row in samples], label=name.removeprefix('mtd_'))
    top.set_ylabel('RSS (MiB)')
    top.legend(ncol=4, fontsize=8)
    top.set_title(title, fontsize=9)
    bottom.plot(t, [np.nan if row['steps_s'] == '' else row['steps_s'] for row in samples])
    bottom.set_ylabel('steps/s (30 s window)')
    bottom.set_xlabel('minutes since the long launch started')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# --- the soak ------------------------------------------------------------------------------

def plan(launches, steps, warmup, seeds, algorithms):
    combos = [(a, c, s) for s in seeds for c in ('known', 'unknown') for a in algorithms]
    return [{'run': i, 'kind': 'short', 'algorithm': a, 'case': c, 'seed': s, 'steps': steps, 'warmup': warmup}
            for i, (a, c, s) in ((i, combos[i % len(combos)]) for i in range(launches))]


def start_hogs(n):
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def print_rows(rows, fields, file=sys.stdout):
    widths = {f: max(len(f), *(len(str(r.get(f, ''))) for r in rows)) for f in fields}
    print('  '.join(f'{f:<{widths[f]}}' for f in fields), file=file)
    for r in rows:
        print('  '.join(f'{str(r.get(f, "")):<{widths[f]}}' for f in fields), file=file)


def write_csv(path, rows, fields):
    with open(path, 'w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction='ignore')
        writer.writeheader()
        writer.writerows(rows)


def soak(args):
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    global SCENARIO, KEPT
    SCENARIO = soak_scenario(out)
    KEPT = out / 'kept'
    algorithms = args.algorithms
    specs = plan(args.launches, args.steps, args.warmup, args.seeds, algorithms)
    faults = list(FAULTS) if args.faults else []
    # the faults go a third of the way in, the long launch is running
    at = len(specs) // 3
    fault_specs = [{'run': len(specs) + i, 'kind': f, 'algorithm': 'random', 'case': 'known', 'seed': 7,
                    'steps': args.fault_steps, 'warmup': args.warmup} for i, f in enumerate(faults)]
    hogs = start_hogs(args.hogs)
    samples, stop = [], threading.Event()
    rows = []
    started = time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())
    print(f'soak: {len(specs)} short launches of {args.steps} steps ({", ".join(algorithms)}; known, unknown; '
          f'seeds {args.seeds}), {len(faults)} faults, a long launch of {args.long_steps} steps '
          f'({args.long_algorithm}/{args.long_case}), {args.hogs} CPU hogs; from {started}', flush=True)
    try:
        with tempfile.TemporaryDirectory(prefix='mtd-soak-') as work:
            long_row = {}
            long_thread = None
            if args.long_steps:
                long_spec = {'run': 'long', 'kind': 'long', 'algorithm': args.long_algorithm, 'case': args.long_case,
                             'seed': 1, 'steps': args.long_steps, 'warmup': args.warmup}
                sampler = long_sampler(samples, stop, args.long_steps)
                long_thread = threading.Thread(target=lambda: long_row.update(launch(
                    long_spec, work, 300 + args.long_steps, sampler=sampler)), daemon=True)
                long_thread.start()
            t0 = time.monotonic()

            def run_faults():
                for fault_spec in fault_specs:
                    keep(launch(fault_spec, work, 600, fault=fault_spec['kind']))
                fault_specs.clear()

            def keep(row):
                rows.append(row)
                print_progress(row, flush=True)
                write_csv(out / 'runs.csv', rows, RUN_FIELDS)      # as it goes: a soak cut short keeps its rows

            for i, spec in enumerate(specs):
                if args.minutes and time.monotonic() - t0 > args.minutes * 60:
                    print(f'soak: --minutes {args.minutes} spent: {i} of {len(specs)} short launches ran', flush=True)
                    break
                if i == at:
                    run_faults()
                keep(launch(spec, work, 300))
            run_faults()
            if long_thread is not None:
                long_thread.join()
                keep(long_row)
    finally:
        stop.set()
        for hog in hogs:
            hog.kill()
            hog.wait()
    for row, rate in zip(samples, rates(samples, args.warmup)):
        row['steps_s'] = rate
    write_csv(out / 'runs.csv', rows, RUN_FIELDS)
    nodes = sorted({k for row in samples for k in row if k.startswith('mtd_')})
    write_csv(out / 'long.csv', samples, ['t_s', 'step', 'steps_s', *nodes])
    if samples:
        shorts = sum(r['kind'] == 'short' for r in rows)
        plot(samples, out / 'soak.png', f'long launch: {args.long_algorithm}/{args.long_case}, {args.long_steps} steps, '
                                        f'{args.hogs} CPU hogs, beside {shorts} short launches; {started}')
    print()
    print_rows(rows, ['run', 'kind', 'algorithm', 'case', 'seed', 'exit', 'outcome', 'equals_sim', 'wall_s',
                      'fault_step', 'bag_report', 'leftover_procs', 'leftover_ports', 'leftover_shm', 'reader_shm',
                      'held'])
    summary = summarize(rows, samples, args.warmup)
    print()
    for line in summary:
        print(line)
    (out / 'summary.txt').write_text('\n'.join(summary) + '\n')
    return 0 if all(r['held'] == 'yes' for r in rows) else 1


def print_progress(row, flush=False):
    left = (f'; left {row["leftover_procs"]} processes, {row["leftover_ports"]} ports, {row["leftover_shm"]} shm files'
            f' ({row["shm_left"]})' if row['held'] != 'yes' else '')
    reader = f'; {row["reader_shm"]} shm files of the reader' if row['reader_shm'] else ''
    print(f'  {row["run"]}: {row["kind"]} {row["algorithm"]}/{row["case"]} seed {row["seed"]}: {row["outcome"]} '
          f'(exit {row["exit"]}, {row["wall_s"]} s{", " + row["why"] if row["why"] else ""}) held {row["held"]}'
          f'{left}{reader}', flush=flush)


def summarize(rows, samples, warmup):
    """The lines docs/reliability.md quotes: outcomes, leftovers, and the long run's RSS and rate."""
    lines = []
    for kind in ['short', *FAULTS, 'long']:
        mine = [r for r in rows if r['kind'] == kind]
        if not mine:
            continue
        outcomes = {o: sum(r['outcome'] == o for r in mine) for o in ('whole', 'degraded', 'failed', 'hung', 'WRONG')}
        lines.append(f'{kind}: {len(mine)} run(s): ' + ', '.join(f'{v} {k}' for k, v in outcomes.items() if v)
                     + f'; equal to mtd sim {sum(r["equals_sim"] == "yes" for r in mine)} of '
                     f'{sum(r["equals_sim"] != "" for r in mine)} whole; held {sum(r["held"] == "yes" for r in mine)}'
                     f'; leftovers: {sum(r["leftover_procs"] for r in mine)} processes, '
                     f'{sum(r["leftover_ports"] for r in mine)} ports, {sum(r["leftover_shm"] for r in mine)} shm files'
                     f' (and {sum(r["reader_shm"] for r in mine)} of the soak\'s reader)')
        for r in mine:
            if r['outcome'] != 'whole' and kind == 'short':
                lines.append(f'  run {r["run"]} ({r["algorithm"]}/{r["case"]} seed {r["seed"]}) {r["outcome"]}: '
                             f'{r["why"]}')
    measured = [s for s in samples if s['step'] >= warmup]
    if len(measured) >= 2:
        nodes = sorted({k for row in samples for k in row if k.startswith('mtd_')})
        first, last = measured[len(measured) // 10], measured[-1]

        def last_alive(node):       # the agents end before the last sample, which has no RSS of theirs
            return next((s[node] for s in reversed(measured) if s.get(node) not in (None, '')), 0)
        growth = ', '.join(f'{n.removeprefix("mtd_")} {first.get(n, 0):.0f} -> {last_alive(n):.0f}' for n in nodes)
        lines.append(f'long: RSS MiB from step {first["step"]} ({first["t_s"] / 60:.1f} min) to step {last["step"]} '
                     f'({last["t_s"] / 60:.1f} min; each node\'s last sample while it ran): {growth}')
        steps_s = [s['steps_s'] for s in measured if s.get('steps_s') != '']
        if steps_s:
            tenth = max(len(steps_s) // 10, 1)
            lines.append(f'long: steps/s over 30 s windows: median {np.median(steps_s):.0f}, '
                         f'min {min(steps_s):.0f}, max {max(steps_s):.0f}; first tenth {np.mean(steps_s[:tenth]):.0f}, '
                         f'last tenth {np.mean(steps_s[-tenth:]):.0f}')
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--launches', type=int, default=200)
    parser.add_argument('--steps', type=int, default=300, help='measured steps of each short launch')
    parser.add_argument('--warmup', type=int, default=100)
    parser.add_argument('--seeds', type=int, nargs='+', default=[1, 2, 3])
    parser.add_argument('--algorithms', nargs='+', default=sorted(REGISTRY), choices=sorted(REGISTRY))
    parser.add_argument('--long-steps', type=int, default=100_000, help='0: no long launch')
    parser.add_argument('--long-algorithm', default='sj')
    parser.add_argument('--long-case', default='unknown')
    parser.add_argument('--hogs', type=int, default=0, help='busy-loop processes beside the soak')
    parser.add_argument('--faults', action='store_true', help='four fault launches a third of the way in')
    parser.add_argument('--fault-steps', type=int, default=250)
    parser.add_argument('--minutes', type=float, default=0, help='start no short launch after this many minutes')
    parser.add_argument('--out', default='out/soak')
    parser.add_argument('--quick', action='store_true', help='2 short launches (parker, random), a 400-step long one, 1 hog')
    args = parser.parse_args()
    if args.quick:
        args.launches, args.steps, args.warmup, args.seeds, args.algorithms = 2, 60, 30, [1], ['parker', 'random']
        args.long_steps, args.hogs = 400, 1
    return soak(args)


if __name__ == '__main__':
    sys.exit(main())
