"""`mtd report` and `mtd replay` on bags from real runs: recount, two readers, truncation, kill -9, bad files, DDS."""

import contextlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter

import numpy as np
import pytest
import rclpy
from mcap.reader import make_reader
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from std_msgs.msg import UInt32MultiArray
from visualization_msgs.msg import Marker

from mtd_bringup import cli, report
from mtd_bringup.launch import launch_run
from mtd_bringup.processes import LaunchError, clean_shared_memory, isolated_env
from mtd_core import metrics
from mtd_core.algorithms import REGISTRY
from mtd_core.engine import run_once
from mtd_core.scenario import load_scenario, resolve_path
from mtd_interfaces import bag, topics

STEPS, WARMUP, SEED = 120, 30, 3
ALGORITHM = 'sj' if 'sj' in REGISTRY else 'random'
CASE = 'unknown'
DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE)


def mtd(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


def one_error_line(proc, command):
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert len(lines) == 1 and lines[0].startswith(f'mtd {command}: error: '), proc.stderr
    return lines[0]


@pytest.fixture(scope='module')
def scenario():
    return load_scenario('standard')


@pytest.fixture(scope='module')
def engine_counts(scenario):
    return run_once(scenario, CASE, ALGORITHM, SEED, 0, STEPS, WARMUP).counts


@pytest.fixture(scope='module')
def launch_bag(tmp_path_factory, scenario):
    """A real distributed run recorded by its evaluator: (bag path, the launcher's summary)."""
    path = tmp_path_factory.mktemp('launch') / 'run.mcap'
    summary = launch_run(scenario, str(resolve_path('standard').resolve()), CASE, ALGORITHM, SEED, 0,
                         STEPS, WARMUP, path)
    assert summary['complete'] and summary['dead'] == []
    return path, summary


def _sim_takes_a_bag():
    with contextlib.redirect_stderr(io.StringIO()):
        try:
            cli.build_parser().parse_args(['sim', '--bag', 'x.mcap'])
        except SystemExit:
            return False
    return True


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    if not _sim_takes_a_bag():
        pytest.skip('mtd sim has no --bag option yet')
    path = tmp_path_factory.mktemp('sim') / 'sim.mcap'
    proc = mtd('sim', '--scenario', 'standard', '--case', CASE, '--algorithm', ALGORITHM, '--seed', str(SEED),
               '--steps', str(STEPS), '--warmup', str(WARMUP), '--bag', str(path), '--json')
    assert proc.returncode == 0, proc.stderr
    return path, json.loads(proc.stdout)


@pytest.fixture(params=['launch', 'sim'])
def any_bag(request):
    """Each kind of run bag: (kind, path)."""
    return request.param, request.getfixturevalue(f'{request.param}_bag')[0]


@contextlib.contextmanager
def listener(domain_id):
    """A node of the test process in `domain_id`, spun in a thread; its own context, not the default one."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node('replay_listener', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield node
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        thread.join(5)


def recorded(path, topic):
    return [m for m in bag.read_bag(path, topics=[topic], raw=True)]


# --- report -------------------------------------------------------------------

def test_report_recounts_the_recorded_histograms_and_the_run(any_bag, launch_bag, engine_counts, tmp_path,
                                                              monkeypatch, capsys):
    kind, path = any_bag

    def no_context(*args, **kwargs):
        raise AssertionError('mtd report must not create an rclpy context')
    monkeypatch.setattr(rclpy, 'init', no_context)
    monkeypatch.setattr(Context, 'init', no_context)

    result = report.analyse(path)
    assert result.mismatches == [] and not result.truncated and not result.partial
    assert sorted(result.counts) == sorted(result.recorded) == list(range(WARMUP, WARMUP + STEPS))
    np.testing.assert_array_equal(result.measured_counts, engine_counts)
    if kind == 'launch':
        np.testing.assert_array_equal(result.measured_counts, np.array(launch_bag[1]['counts']))

    assert cli.main(['report', str(path), '--json', '--out', str(tmp_path / 'json')]) == 0
    out = json.loads(capsys.readouterr().out)
    launch_figures = metrics.aggregate([metrics.summarize_run(engine_counts)]).as_dict()
    assert {k: out[k] for k in launch_figures} == launch_figures
    assert out['partial'] is False and out['matches_recorded'] is True
    assert out['steps_recorded'] == STEPS
    assert (out['scenario'], out['case'], out['algorithm'], out['seed']) == ('standard', CASE, ALGORITHM, SEED)

    assert cli.main(['report', str(path)]) == 0
    text = capsys.readouterr().out
    assert 'k   fraction' in text and 'PARTIAL' not in text
    assert f'all {STEPS} steps match' in text
    out_dir = path.with_name(f'{path.stem}-report')
    assert {p.name for p in out_dir.iterdir()} >= {'histogram.csv', 'k_histogram.png', 'trails.png'}
    rows = (out_dir / 'histogram.csv').read_text().splitlines()
    assert rows[0] == 'step,n_targets,k0,k1,k2,k3,k4,k5'
    table = np.array([[int(v) for v in row.split(',')] for row in rows[1:]])
    np.testing.assert_array_equal(table[:, 0], np.arange(WARMUP, WARMUP + STEPS))
    np.testing.assert_array_equal(table[:, 2:], engine_counts)
    np.testing.assert_array_equal(table[:, 1], table[:, 2:].sum(axis=1))


def test_launch_json_figures_equal_the_report_of_its_bag(launch_bag, tmp_path):
    path, summary = launch_bag
    proc = mtd('report', str(path), '--json', '--out', str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    printed_by_launch = metrics.aggregate(
        [metrics.summarize_run(np.array(summary['counts']).reshape(-1, 6))]).as_dict()
    out = json.loads(proc.stdout)
    assert {k: out[k] for k in printed_by_launch} == printed_by_launch


def test_a_tampered_histogram_is_reported_as_a_mismatch_with_exit_1(launch_bag, tmp_path):
    path, _ = launch_bag
    forged = tmp_path / 'forged.mcap'
    n = load_scenario('standard').n_sensors
    with bag.BagWriter(forged, metadata={'mtd': bag.read_metadata(path)['mtd']}) as writer:
        for topic, msg_type, profile in topics.graph(n):
            writer.add_topic(topic, msg_type, profile)
        for m in bag.read_bag(path, raw=True):
            data = m.msg
            if m.topic == topics.HISTOGRAM:
                msg = deserialize_message(data, UInt32MultiArray)
                if msg.data[0] == WARMUP + 7:
                    msg.data[1] += 1
                    writer.write(m.topic, msg, m.log_time_ns)
                    continue
            writer.write_serialized(m.topic, data, m.log_time_ns)
    proc = mtd('report', str(forged), '--out', str(tmp_path / 'out'))
    assert proc.returncode == 1, proc.stderr
    assert f'MISMATCH at step {WARMUP + 7}' in proc.stderr
    assert 'DO NOT MATCH' in proc.stdout and 'Traceback' not in proc.stderr


def test_the_bag_reads_with_mcap_ros2_and_with_rosbags_from_embedded_definitions(any_bag, scenario):
    _, path = any_bag
    expected_topics = {t for t, _, _ in topics.recorded_graph(scenario.n_sensors)}
    by_mcap_ros2 = Counter(m.topic for m in bag.read_bag(path))
    with AnyReader([path]) as reader:
        assert reader.default_typestore is None
        by_rosbags = Counter()
        histograms = []
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            by_rosbags[connection.topic] += 1
            if connection.topic == topics.HISTOGRAM:
                histograms.append(msg.data.tolist())
    assert set(by_mcap_ros2) == set(by_rosbags) == expected_topics
    assert by_mcap_ros2 == by_rosbags
    assert by_mcap_ros2[topics.HISTOGRAM] == by_mcap_ros2[topics.TARGETS] == STEPS
    assert histograms == [list(m.msg.data) for m in bag.read_bag(path, topics=[topics.HISTOGRAM])]


# --- truncation ---------------------------------------------------------------------

def chunk_ends(path):
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    return sorted(c.chunk_start_offset + c.chunk_length for c in summary.chunk_indexes)


def test_truncated_copies_give_partial_reports_from_their_complete_chunks(launch_bag, tmp_path, capsys):
    path, _ = launch_bag
    data = path.read_bytes()
    full = report.analyse(path)
    ends = chunk_ends(path)
    assert len(ends) >= 10
    cuts = sorted({*ends[::3], ends[-1], ends[4] + 7, (ends[-2] + ends[-1]) // 2, len(data) - 5, 40, 300})
    cut = tmp_path / 'cut.mcap'
    last_steps = []
    for offset in cuts:
        cut.write_bytes(data[:offset])
        try:
            partial = report.analyse(cut)
        except bag.BagError as exc:
            assert offset < ends[0] and '\n' not in str(exc), offset
            continue
        assert partial.truncated and partial.partial and partial.mismatches == [], offset
        assert set(partial.counts) == set(partial.recorded), offset
        for step, counts in partial.counts.items():
            np.testing.assert_array_equal(counts, full.counts[step])
        last_steps.append(-1 if partial.last_step is None else partial.last_step)
        code = cli.main(['report', str(cut), '--out', str(tmp_path / 'out')])
        out, err = capsys.readouterr()
        if partial.measured_counts.any():
            assert code == 0 and out.startswith(f'PARTIAL: bag truncated after step {partial.last_step}\n'), offset
        else:
            assert code == 2 and 'nothing to report' in err and len(err.strip().splitlines()) == 1, offset
    assert last_steps == sorted(last_steps) and last_steps[-1] == WARMUP + STEPS - 1
    assert any(WARMUP <= s < WARMUP + STEPS - 1 for s in last_steps)

    cut.write_bytes(data[:ends[len(ends) // 2] + 11])
    proc = mtd('report', str(cut), '--json', '--out', str(tmp_path / 'json'))
    assert proc.returncode == 0 and 'Traceback' not in proc.stderr, proc.stderr
    out = json.loads(proc.stdout)
    assert out['partial'] is True and out['matches_recorded'] is True and 0 < out['steps'] < STEPS
    assert 'PARTIAL: bag truncated after step' in proc.stderr


def test_kill_9_of_the_recording_evaluator_loses_at_most_the_open_chunk(tmp_path, scenario):
    """The evaluator is killed once the world has published step `kill_at`; the bag keeps all but its open chunk."""
    kill_at = WARMUP + 70
    path = tmp_path / 'killed.mcap'
    seen = {'stamps': []}
    with contextlib.ExitStack() as stack:
        def on_clock(msg, info, procs):
            step = (msg.clock.sec * 1_000_000_000 + msg.clock.nanosec) // topics.STEP_NS
            seen['stamps'].append((step, info['source_timestamp']))
            if step >= kill_at and 'killed' not in seen:
                seen['killed'] = time.time_ns()
                os.killpg(procs.children['evaluator'].pid, signal.SIGKILL)

        def watch_the_clock(domain_id, procs):
            seen['domain'] = domain_id
            node = stack.enter_context(listener(domain_id))
            node.create_subscription(Clock, topics.CLOCK_TOPIC, lambda msg, info: on_clock(msg, info, procs), DEEP)

        with pytest.raises(LaunchError, match='evaluator'):
            launch_run(scenario, str(resolve_path('standard').resolve()), CASE, ALGORITHM, SEED, 0,
                       2000, WARMUP, path, on_start=watch_the_clock, timeout=180)
    clean_shared_memory(isolated_env(seen['domain']))
    assert 'killed' in seen, 'the world never reached the step at which to kill'
    # By the world's own send times, not by when this process heard them: a listener that lags
    # the world would otherwise count steps published before the kill as steps after it.
    world_last = max(step for step, _ in seen['stamps'])
    before_kill = max(step for step, sent in seen['stamps'] if sent <= seen['killed'])
    assert kill_at <= before_kill <= world_last <= before_kill + 5, 'the world went on after the evaluator died'

    reader = bag.read_bag(path)
    assert Counter(m.topic for m in reader)[topics.TARGETS] > 0 and reader.truncated
    result = report.analyse(path)
    assert result.truncated and result.partial and result.mismatches == []
    # Lost: the open chunk (the recorder closes one every 5 steps, on the first message of the step), the
    # histogram of the step before it (written after that message), and the 2 steps the world may run
    # ahead of the evaluator (it waits for the histogram of t - 1 before publishing t + 1), and what was
    # still queued for the recorder: at most about 1 s of sim time (10 steps) plus those 3.
    assert world_last - 13 <= result.last_step <= world_last
    proc = mtd('report', str(path), '--out', str(tmp_path / 'out'))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f'PARTIAL: bag truncated after step {result.last_step}\n')


# --- bad input ------------------------------------------------------------------------

def bad_files(tmp_path, real_bag):
    """name -> path of files that are not readable run bags."""
    rng = np.random.default_rng(5)
    files = {'random bytes': rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(), 'empty': b'',
             'json': b'{"rosbag2_bagfile_information": {}}', 'magic prefix': b'\x89MCA'}
    paths = {}
    for name, content in files.items():
        paths[name] = tmp_path / f'{name.replace(" ", "_")}.mcap'
        paths[name].write_bytes(content)
    from mcap.writer import Writer
    paths['mcap without ros2 profile'] = tmp_path / 'plain.mcap'
    with open(paths['mcap without ros2 profile'], 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='', library='test')
        writer.add_message(writer.register_channel('/x', 'json', 0), 0, b'{}', 0)
        writer.finish()
    paths['ros2 bag without mtd metadata'] = tmp_path / 'foreign_ros2.mcap'
    with bag.BagWriter(paths['ros2 bag without mtd metadata']) as writer:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', topics.CLOCK)
        writer.write('/clock', Clock(), 0)
    data = bytearray(real_bag.read_bytes())
    middle = chunk_ends(real_bag)[len(chunk_ends(real_bag)) // 2]
    data[middle - 200:middle - 100] = bytes(100)
    paths['corrupted chunk'] = tmp_path / 'corrupted.mcap'
    paths['corrupted chunk'].write_bytes(bytes(data))
    paths['missing'] = tmp_path / 'missing.mcap'
    paths['directory'] = tmp_path
    return paths


def test_foreign_corrupt_and_missing_files_exit_2_with_one_line(launch_bag, tmp_path, domain):
    files = bad_files(tmp_path, launch_bag[0])
    for name, path in files.items():
        proc = mtd('report', str(path), '--out', str(tmp_path / 'out'))
        assert proc.returncode == 2, (name, proc.stdout, proc.stderr)
        assert str(path) in one_error_line(proc, 'report'), name
        assert proc.stdout == '', name
    assert not (tmp_path / 'out').exists()
    env = isolated_env(domain)
    for name in ('random bytes', 'ros2 bag without mtd metadata', 'corrupted chunk', 'missing'):
        proc = mtd('replay', str(files[name]), '--fast', env=env)
        assert proc.returncode == 2, (name, proc.stdout, proc.stderr)
        one_error_line(proc, 'replay')


# --- replay ----------------------------------------------------------------------------

MATCH_DELAY = 4.0


@contextlib.contextmanager
def replaying(path, domain, node, *args):
    """`mtd replay` in `domain`, started once `node`'s subscriptions exist; the process is never left behind.

    The replay waits MATCH_DELAY s before its first message; the test checks
    that its node has discovered the replay's publishers within that time,
    so a slow discovery fails clearly instead of looking like lost messages.
    """
    launched = time.monotonic()
    proc = subprocess.Popen([sys.executable, '-m', 'mtd_bringup.cli', 'replay', str(path), *args,
                             '--delay', str(MATCH_DELAY)], env=isolated_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        subscribed = {sub.topic_name for sub in node.subscriptions}
        started = None
        while any(node.count_publishers(t) < 1 for t in subscribed):
            # Its MATCH_DELAY s run from its node's start, not from the process's, whose start-up (imports, the
            # bag) took more than 4 s on shared cores.
            if started is None and 'mtd_replay' in node.get_node_names():
                started = time.monotonic()
            assert started is not None or time.monotonic() - launched < 120, 'the replay node never came up'
            assert started is None or time.monotonic() - started < MATCH_DELAY, \
                'the replay was not discovered before it started'
            time.sleep(0.05)
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_replay_fast_delivers_every_histogram_and_the_bags_clock(any_bag, domain):
    _, path = any_bag
    expected_histograms = [m.msg for m in recorded(path, topics.HISTOGRAM)]
    expected_clocks = [m.msg for m in recorded(path, topics.CLOCK_TOPIC)]
    histograms, clocks = [], []
    with listener(domain) as node:
        node.create_subscription(UInt32MultiArray, topics.HISTOGRAM, histograms.append,
                                 topics.READER_PROFILES['LOCKSTEP'], raw=True)
        node.create_subscription(Clock, topics.CLOCK_TOPIC, clocks.append, DEEP, raw=True)
        with replaying(path, domain, node, '--fast') as proc:
            out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        deadline = time.monotonic() + 10
        while (len(histograms), len(clocks)) < (len(expected_histograms), len(expected_clocks)) \
                and time.monotonic() < deadline:
            time.sleep(0.05)
    assert histograms == expected_histograms
    assert clocks == expected_clocks
    times = [(c.clock.sec, c.clock.nanosec) for c in (deserialize_message(b, Clock) for b in clocks)]
    assert times == [topics.stamp_of(step) for step in range(WARMUP, WARMUP + STEPS)]
    messages = [m.log_time_ns for m in bag.read_bag(path, raw=True)]
    sim_span = (max(messages) - min(messages)) / 1e9
    assert f'mtd replay: {len(messages)} messages, {sim_span:.1f} s sim time' in out, out


def test_replay_latches_the_obstacles_for_a_late_joiner_and_keeps_the_rate(launch_bag, domain):
    path, _ = launch_bag
    (obstacles_recorded,) = [m.msg for m in recorded(path, topics.OBSTACLES)]
    sim_span = (STEPS - 1) * topics.STEP_NS / 1e9
    arrivals, obstacles = [], []
    with listener(domain) as node:
        node.create_subscription(Clock, topics.CLOCK_TOPIC, lambda msg: arrivals.append(time.monotonic()), DEEP)
        with replaying(path, domain, node, '--rate', '2') as proc:
            started = proc.stdout.readline()
            assert 'at 2x sim-time speed' in started, started
            time.sleep(1.5)
            node.create_subscription(Marker, topics.OBSTACLES, obstacles.append, topics.READER_PROFILES['LATCHED'],
                                     raw=True)
            out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert obstacles == [obstacles_recorded]
    assert len(arrivals) == STEPS
    assert arrivals[-1] - arrivals[0] >= 0.9 * sim_span / 2
    wall = float(re.search(r'in ([0-9.]+) s wall', out).group(1))
    assert wall >= 0.9 * sim_span / 2


def test_replay_of_a_truncated_bag_says_so_and_ctrl_c_stops_it_cleanly(launch_bag, tmp_path, domain):
    path, _ = launch_bag
    cut = tmp_path / 'cut.mcap'
    data = path.read_bytes()
    cut.write_bytes(data[:chunk_ends(path)[5] + 3])
    env = isolated_env(domain)
    proc = mtd('replay', str(cut), '--fast', '--delay', '0', env=env)
    assert proc.returncode == 0, proc.stderr
    assert 'bag truncated' in proc.stdout.splitlines()[0] and 'truncated' in proc.stdout.splitlines()[-1]

    proc = subprocess.Popen([sys.executable, '-m', 'mtd_bringup.cli', 'replay', str(path), '--delay', '0'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert 'messages on' in proc.stdout.readline()
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130 and 'Traceback' not in err, err
    assert out.strip().endswith('(interrupted)')
