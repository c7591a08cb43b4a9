"""The distributed system over real DDS, with real processes: equivalence, faults, stops, isolation."""

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import netns
import numpy as np
import pytest

from mtd_bringup.launch import launch_run
from mtd_bringup.processes import (
    PORT_BASE,
    PORT_DOMAIN_GAIN,
    SHM,
    ProcessGroup,
    catches,
    isolated_env,
    mapped_shm,
    remove_dead_shm,
    resolve_executable,
    ros_args,
)
from mtd_core.algorithms import REGISTRY
from mtd_core.engine import run_once
from mtd_core.scenario import load_scenario, resolve_path
from mtd_interfaces import auth
from mtd_interfaces.node_main import STACK_SIGNAL

STEPS, WARMUP = 120, 30
ALGORITHMS = [a for a in ('krishna', 'parker', 'sj', 'random') if a in REGISTRY]


def _sim_counts(scenario, case, algorithm, seed):
    return run_once(scenario, case, algorithm, seed, 0, STEPS, WARMUP).counts


def _launch(scenario_name, case, algorithm, seed, steps=STEPS, **kw):
    scenario = load_scenario(scenario_name)
    path = str(resolve_path(scenario_name).resolve())
    return scenario, launch_run(scenario, path, case, algorithm, seed, 0, steps, WARMUP, None, **kw)


@pytest.mark.parametrize('algorithm', ALGORITHMS)
def test_distributed_run_equals_in_process_run(algorithm):
    case = 'unknown' if algorithm == 'sj' else 'known'
    scenario, summary = _launch('standard', case, algorithm, 3)
    assert summary['complete'] and summary['dead'] == [], summary['events']
    # In lockstep from the first step: the world started with the evaluator, not after giving up on it.
    start = [e for e in summary['events'] if e.get('event') == 'start']
    assert [dict(e, run=None) for e in start] == [{'event': 'start', 'steps': WARMUP + STEPS, 'sensors': scenario.n_sensors,
                                                  'live': list(range(scenario.n_sensors)), 'evaluator': True, 'run': None}]
    assert start[0]['run']['algorithm'] == algorithm and start[0]['run']['seed'] == 3
    np.testing.assert_array_equal(np.array(summary['counts']), _sim_counts(scenario, case, algorithm, 3))


def test_sj_without_packets_runs_distributed_as_in_process(tmp_path):
    """`peers: ignore` still sends a position-only message, so the agents keep their lockstep and equal the sim."""
    text = resolve_path('standard').read_text() + 'algorithms: {sj: {peers: ignore}}\n'
    path = tmp_path / 'sj_alone.yaml'
    path.write_text(text)
    scenario = load_scenario(str(path))
    summary = launch_run(scenario, str(path), 'unknown', 'sj', 3, 0, STEPS, WARMUP, None)
    assert summary['complete'] and summary['dead'] == [], summary['events']
    assert not summary.get('short'), summary.get('short')          # no agent waited out a peer's message
    np.testing.assert_array_equal(np.array(summary['counts']), _sim_counts(scenario, 'unknown', 'sj', 3))


@pytest.mark.parametrize('algorithm', ['random', 'parker'])
def test_numba_is_loaded_only_by_the_nodes_that_run_kernels(algorithm):
    """numba costs a process about 0.5 s of CPU: the world and a compiled algorithm's agents load it (an agent before
    it says it is ready), the evaluator and a random agent never do."""
    seen, stop = {}, threading.Event()

    def watch(domain_id, procs):
        def loop():
            while not stop.is_set():
                for name, proc in procs.children.items():
                    with contextlib.suppress(OSError):
                        if 'llvmlite' in Path(f'/proc/{proc.pid}/maps').read_text():
                            seen[name] = True
                        seen.setdefault(name, False)
                time.sleep(0.1)
        threading.Thread(target=loop, daemon=True).start()

    try:
        _, summary = _launch('standard', 'known', algorithm, 1, steps=40, on_start=watch)
    finally:
        stop.set()
    assert summary['complete'] and summary['dead'] == [], summary['events']
    agents = sorted(name for name in seen if name.startswith('agent'))
    assert len(agents) == 5 and seen['world'] and not seen['evaluator'], seen
    assert [seen[name] for name in agents] == [algorithm == 'parker'] * 5, seen


def test_a_node_told_an_unknown_executor_is_one_line_and_exit_2(domain):
    env = dict(isolated_env(domain), MTD_EXECUTOR='multithreaded')
    proc = subprocess.run([str(resolve_executable('mtd_sensor_agent', 'agent'))], env=env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "mtd_sensor_agent: error: MTD_EXECUTOR must be one of events, single, got 'multithreaded'"]


def test_ros2_run_resolves_every_executable_through_the_ament_index():
    for package, exe in [('mtd_world', 'world'), ('mtd_sensor_agent', 'agent'), ('mtd_sensor_agent', 'agents'),
                         ('mtd_evaluator', 'evaluator'), ('mtd_bringup', 'mtd')]:
        path = resolve_executable(package, exe)
        assert path.parts[-3:] == ('lib', package, exe)
        assert (path.parents[2] / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).exists()


def test_a_killed_agent_is_reported_and_the_run_finishes():
    def kill_agent_later(domain_id, procs):
        def kill():
            time.sleep(4.0)
            os.killpg(procs.children['agent_2'].pid, signal.SIGKILL)
        threading.Thread(target=kill, daemon=True).start()

    # 3 s, not less: with 8 processes on 2 cores a healthy agent can miss 1 s (seen once in CI-like
    # runs: sensor 0 declared dead next to the killed sensor 2; issue #10 has the general problem).
    scenario, summary = _launch('standard', 'known', 'random', 5, steps=2000, agent_timeout=3.0,
                                on_start=kill_agent_later)
    assert summary['dead'] == [2]
    assert summary['complete'] and len(summary['counts']) == 2000
    assert any(e.get('event') == 'timeout' and e.get('sensor') == 2 for e in summary['events'])


def _processes_with_token(token):
    found = []
    for pid in os.listdir('/proc'):
        if not pid.isdigit():
            continue
        try:
            environ = Path(f'/proc/{pid}/environ').read_bytes()
        except OSError:
            continue
        if f'MTD_TEST_TOKEN={token}'.encode() in environ.split(b'\0'):
            found.append(int(pid))
    return found


def _mtd_launch(token, *args):
    env = dict(os.environ, MTD_TEST_TOKEN=token)
    return subprocess.Popen([sys.executable, '-m', 'mtd_bringup.cli', 'launch', *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_a_node_asked_for_its_stacks_writes_them_to_its_log_and_goes_on(tmp_path, domain):
    """How the launcher learns where a node that outlived its run is stuck (ProcessGroup.dump_stacks).

    A process that does not catch the signal (one not in Python yet, or past its exit) is not sent it.
    """
    key = auth.write_key_file(tmp_path / 'run.key')
    procs = ProcessGroup(isolated_env(domain), tmp_path)
    params = {'scenario': 'standard', 'algorithm': 'random', 'run_key_file': key, 'startup_timeout': 60.0}
    evaluator = procs.start('evaluator', [str(resolve_executable('mtd_evaluator', 'evaluator')),
                                          *ros_args('mtd_evaluator', params)])
    sleeper = procs.start('sleeper', ['sleep', '60'])
    try:
        deadline = time.monotonic() + 60
        while not catches(evaluator.pid, STACK_SIGNAL) and time.monotonic() < deadline:
            assert evaluator.poll() is None, procs.log_tail('evaluator')
            time.sleep(0.05)
        assert procs.dump_stacks(['evaluator', 'sleeper'], STACK_SIGNAL) == {'evaluator': True, 'sleeper': False}
        stacks = (tmp_path / 'evaluator.log').read_text()
        assert 'most recent call first' in stacks and 'in run_nodes' in stacks and 'node_main.py' in stacks, stacks
        time.sleep(0.5)
        assert evaluator.poll() is None, 'the node died of the signal'
        assert sleeper.poll() is None, 'a process without a handler was sent the signal'
    finally:
        procs.stop()


def test_sigint_stops_the_launch_and_leaves_no_process(tmp_path):
    token = uuid.uuid4().hex
    proc = _mtd_launch(token, '--algorithm', 'random', '--steps', '100000', '--bag', str(tmp_path / 'run.mcap'))
    deadline = time.monotonic() + 60
    while len(_processes_with_token(token)) < 8 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert len(_processes_with_token(token)) >= 8, 'the launch never started its nodes'
    time.sleep(3.0)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert 'Traceback' not in err
    time.sleep(0.5)
    assert _processes_with_token(token) == []
    assert (tmp_path / 'run.mcap').exists()


def test_two_launches_at_once_stay_apart():
    runs = [('parker' if 'parker' in REGISTRY else 'random', 11), ('random', 12)]
    procs = [_mtd_launch(uuid.uuid4().hex, '--algorithm', alg, '--seed', str(seed), '--steps', str(STEPS),
                         '--warmup', str(WARMUP), '--no-bag', '--json') for alg, seed in runs]
    outputs = [p.communicate(timeout=300) for p in procs]
    scenario = load_scenario('standard')
    for (alg, seed), proc, (out, err) in zip(runs, procs, outputs):
        assert proc.returncode == 0, err
        result = json.loads(out)
        assert result['dead'] == [[]] and result['complete'] == [True], result
        sim = run_once(scenario, 'known', alg, seed, 0, STEPS, WARMUP).summary()
        np.testing.assert_allclose(result['k'], np.round(sim.fractions, 6), atol=1e-9, err_msg=str(result))


HOSTILE = r'''
import math, sys, time
import rclpy
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import String, UInt32MultiArray
from visualization_msgs.msg import Marker
from mtd_interfaces import topics

rclpy.init()
node = rclpy.create_node('hostile')
pubs = {
    'cmd': node.create_publisher(TwistStamped, topics.command_topic(0), topics.LOCKSTEP),
    'obs': node.create_publisher(PointCloud2, topics.observation_topic(1), topics.LOCKSTEP),
    'peers': node.create_publisher(PointCloud2, topics.PEERS, topics.LOCKSTEP),
    'targets': node.create_publisher(PointCloud2, topics.TARGETS, topics.LOCKSTEP),
    'events': node.create_publisher(String, topics.EVENTS, topics.LOCKSTEP),
    'hist': node.create_publisher(UInt32MultiArray, topics.HISTOGRAM, topics.LOCKSTEP),
    'obstacles': node.create_publisher(Marker, topics.OBSTACLES, topics.LATCHED),
}
end = time.monotonic() + float(sys.argv[1])
flooding = False
while time.monotonic() < end:
    nan = TwistStamped(); nan.twist.linear.x = math.nan; nan.header.stamp.sec = 1
    off = TwistStamped(); off.header.stamp.nanosec = 12345; off.twist.linear.x = 100.0
    pubs['cmd'].publish(nan); pubs['cmd'].publish(off)
    cloud = PointCloud2(); cloud.width = 3; cloud.data = bytes(7)
    cloud.fields = [PointField(name='x', offset=0, datatype=7, count=1)]
    for key in ('obs', 'peers', 'targets'):
        pubs[key].publish(cloud)
    pubs['events'].publish(String(data='{not json'))
    pubs['events'].publish(String(data='[1, 2]'))
    pubs['events'].publish(String(data='{"event": "end", "dead": 5}'))
    h = UInt32MultiArray(); h.data = [1, 2, 3]
    pubs['hist'].publish(h)
    m = Marker(); m.type = Marker.SPHERE; pubs['obstacles'].publish(m)
    if not flooding:
        print('flooding', flush=True)
        flooding = True
    time.sleep(0.01)
node.destroy_node()
rclpy.try_shutdown()
'''


@pytest.mark.parametrize('algorithm', [a for a in ('sj', 'random') if a in REGISTRY][:1])
def test_malformed_and_hostile_messages_on_every_topic_are_dropped(algorithm, tmp_path, domain):
    script = tmp_path / 'hostile.py'
    script.write_text(HOSTILE)
    # It floods from before the nodes start until the run is over (killed below): a run that a fast machine
    # finishes while the flooder is still importing rclpy would hear none of it.
    with open(tmp_path / 'hostile.log', 'w') as log:
        hostile = subprocess.Popen([sys.executable, str(script), '600'], env=isolated_env(domain),
                                   stdout=subprocess.PIPE, stderr=log, text=True)
    try:
        if hostile.stdout.readline().strip() != 'flooding':
            pytest.fail(f'the flooder did not start: {(tmp_path / "hostile.log").read_text()[-2000:]}')
        scenario, summary = _launch('standard', 'unknown', algorithm, 4, domain_id=domain)
    finally:
        hostile.kill()
        hostile.wait()
    assert summary['complete'] and summary['dead'] == []
    kinds = {row['kind'] for row in summary['dropped']}
    assert 'bad seal' in kinds, summary['dropped']
    np.testing.assert_array_equal(np.array(summary['counts']), _sim_counts(scenario, 'unknown', algorithm, 4))


def test_a_node_with_a_bad_scenario_exits_2_with_one_line(tmp_path, domain):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('area: -1\n')
    key = auth.write_key_file(tmp_path / 'run.key')
    for package, exe in [('mtd_world', 'world'), ('mtd_sensor_agent', 'agent'), ('mtd_evaluator', 'evaluator')]:
        proc = subprocess.run([str(resolve_executable(package, exe)), '--ros-args', '-p', f'scenario:={bad}',
                               '-p', f'run_key_file:={key}'],
                              env=isolated_env(domain), capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (exe, proc.stderr)
        lines = [line for line in proc.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and 'Traceback' not in proc.stderr, proc.stderr
        assert str(bad) in lines[0]


PARTICIPANT = '''
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('port_check')
pub = node.create_publisher(String, 'port_check', 10)
node.create_subscription(String, 'port_check', lambda msg: None, 10)
node.create_timer(0.2, lambda: pub.publish(String(data='x')))
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
node.destroy_node()
rclpy.try_shutdown()
'''


def _files_of_ports(ports):
    ports = list(ports)
    return sorted(name for name in os.listdir(SHM) if any(name in (f'fastrtps_port{p}', f'fastrtps_port{p}_el',
                                                                      f'sem.fastrtps_port{p}_mutex') for p in ports))


HOLD_OPEN = 'import sys, time; f = open(sys.argv[1], "rb"); print("held", flush=True); time.sleep(600)'


@pytest.mark.private_shm
def test_a_file_of_the_same_name_in_another_dev_shm_is_not_held_here():
    """mapped_shm matches files, not names: a process of the machine's /dev/shm holding a file named as one of this
    /dev/shm's does not make ours held, while a process here holding ours does."""
    name = f'fastrtps_port{PORT_BASE + PORT_DOMAIN_GAIN * 300}'
    machine = ['nsenter', f'--target={os.environ[netns.PRIVATE_SHM_ENV]}', '--mount', '--']
    outside = inside = None
    try:
        subprocess.run([*machine, 'touch', f'/dev/shm/{name}'], check=True)
        outside = subprocess.Popen([*machine, sys.executable, '-c', HOLD_OPEN, f'/dev/shm/{name}'],
                                   stdout=subprocess.PIPE, text=True)
        assert outside.stdout.readline().strip() == 'held'
        assert not (SHM / name).exists(), 'not a /dev/shm of its own'
        (SHM / name).write_bytes(b'')
        assert name not in mapped_shm()
        inside = subprocess.Popen([sys.executable, '-c', HOLD_OPEN, str(SHM / name)], stdout=subprocess.PIPE, text=True)
        assert inside.stdout.readline().strip() == 'held'
        assert name in mapped_shm() and name in mapped_shm([inside.pid]) and name not in mapped_shm([outside.pid])
    finally:
        for proc in (outside, inside):
            if proc is not None:
                proc.kill()
                proc.wait()
                proc.stdout.close()
        subprocess.run([*machine, 'rm', '-f', f'/dev/shm/{name}'], check=True)
        (SHM / name).unlink(missing_ok=True)


@pytest.mark.private_shm
def test_a_whole_run_removes_only_the_unused_lock_less_ports_of_its_domain(domain):
    """Fast DDS left a lock-less port of a whole run's domain once in the 200 launches of a loaded soak. A whole run's
    end removes such a port, but none that a live process holds and none outside its domain's range."""
    low = PORT_BASE + PORT_DOMAIN_GAIN * domain
    dead, held, foreign = (SHM / f'fastrtps_port{port}' for port in (low + 200, low + 201, low + PORT_DOMAIN_GAIN + 200))
    for path in (dead, held, foreign):
        path.write_bytes(b'')
    holder = subprocess.Popen([sys.executable, '-c', HOLD_OPEN, str(held)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == 'held'
        proc = subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', 'launch', '--algorithm', 'random', '--steps',
                               '20', '--warmup', '5', '--no-bag', '--domain-id', str(domain)], capture_output=True,
                              text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        assert (dead.exists(), held.exists(), foreign.exists()) == (False, True, True)
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
        for path in (dead, held, foreign):
            path.unlink(missing_ok=True)


@pytest.mark.private_shm
def test_what_a_killed_participant_had_open_in_shared_memory_is_removed_and_a_live_ones_kept(domain):
    """kill -9 of one of three participants: its segment, its ports and the ports of one that then closed are dead
    and removed, though the third still maps them; its own (lock file held) are kept, and go once it closes too."""
    env = isolated_env(domain)
    low = PORT_BASE + PORT_DOMAIN_GAIN * domain
    procs = [subprocess.Popen([sys.executable, '-c', PARTICIPANT], env=env, start_new_session=True,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(3)]
    try:
        owned = [set() for _ in procs]
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            owned = [{int(n[len('fastrtps_port'):-3]) for n in mapped_shm([p.pid])
                      if n.startswith('fastrtps_port') and n.endswith('_el')} for p in procs]
            maps = mapped_shm([procs[2].pid])
            if all(len(o) >= 2 for o in owned) and all(f'fastrtps_port{q}' in maps for o in owned[:2] for q in o):
                break
            time.sleep(0.5)
        assert all(len(o) >= 2 for o in owned), owned      # one in the domain's range, one from 7000
        killed, closed, live = owned
        segments = [f'{n[:-3]}{suffix}' for n in mapped_shm([procs[0].pid])      # its own: it holds their lock files
                    if re.fullmatch(r'fastrtps_[0-9a-f]{16}_el', n) for suffix in ('', '_el')]
        assert segments
        os.killpg(procs[0].pid, signal.SIGKILL)
        procs[0].wait()
        os.killpg(procs[1].pid, signal.SIGINT)
        procs[1].wait(60)
        assert _files_of_ports(killed | closed), 'Fast DDS removed them itself: nothing to check'
        # The live one lets go of the closed one's ports once it hears it leave (seconds under load); until then a
        # lock-less port from 7000 that it maps may be a sender's, opened before its listener, and must be kept.
        machine_ports = {f'fastrtps_port{p}' for p in closed if not low <= p < low + PORT_DOMAIN_GAIN}
        deadline = time.monotonic() + 60
        while machine_ports & mapped_shm([procs[2].pid]) and time.monotonic() < deadline:
            time.sleep(0.5)
        remove_dead_shm(domain)
        assert _files_of_ports(killed | closed) == []
        assert not any((SHM / name).exists() for name in segments)
        port_files = [('fastrtps_port', ''), ('fastrtps_port', '_el'), ('sem.fastrtps_port', '_mutex')]
        assert _files_of_ports(live) == sorted(f'{pre}{p}{post}' for p in live for pre, post in port_files)
        os.killpg(procs[2].pid, signal.SIGINT)
        procs[2].wait(60)
        remove_dead_shm(domain)
        assert _files_of_ports(live) == []
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
