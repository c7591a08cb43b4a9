"""Sealed lockstep messages: the seal itself, and a stranger in a live run's domain on the real DDS."""

import importlib.util
import json
import os
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import UInt32MultiArray
from visualization_msgs.msg import Marker

from mtd_bringup.launch import launch_run, trouble_lines
from mtd_bringup.processes import DomainLease, isolated_env, resolve_executable
from mtd_core.engine import run_once
from mtd_core.scenario import load_scenario, resolve_path
from mtd_interfaces import auth, convert, topics
from mtd_interfaces.bag import read_bag

REPO = Path(__file__).resolve().parents[1]
ATTACK = importlib.util.spec_from_file_location('attack', REPO / 'benchmarks' / 'attack.py')
attack = importlib.util.module_from_spec(ATTACK)
ATTACK.loader.exec_module(attack)
KEY = auth.RunKey(b'k' * 32)


def _observation():
    return convert.observation_cloud(7, 2, (1.0, 2.0), np.array([[3, 4.0, 5.0, 0.1, 0.2]]), (0, 1))


SEALED = [  # (topic, sender, CDR bytes, where the seal goes, message class a tool decodes it as)
    (topics.observation_topic(2), auth.WORLD, _observation(), auth.HEADER_FRAME_AT, PointCloud2),
    (topics.command_topic(3), 'sensor_3', convert.command_msg(5, 3, (0.5, -0.25)), auth.HEADER_FRAME_AT, TwistStamped),
    (topics.command_topic(12), 'sensor_12', convert.command_msg(5, 12, (0.5, -0.25)), auth.HEADER_FRAME_AT, TwistStamped),
    (topics.HISTOGRAM, auth.EVALUATOR, serialize_message(convert.histogram_msg(9, [1, 2, 3])), auth.FIRST_LABEL_AT,
     UInt32MultiArray),
    (topics.OBSTACLES, auth.WORLD, serialize_message(convert.obstacles_marker(np.array([[0, 0, 10, 10.0]]), 3)),
     auth.HEADER_FRAME_AT, Marker),
]


@pytest.mark.parametrize('topic, sender, data, at, msg_type', SEALED)
def test_a_sealed_message_still_decodes_as_its_type_and_opens_to_the_same_bytes(topic, sender, data, at, msg_type):
    sealed = KEY.seal(data, topic, sender, at=at)
    plain, tool_view = deserialize_message(data, msg_type), deserialize_message(sealed, msg_type)
    for field in plain.get_fields_and_field_types():
        if field not in ('header', 'layout'):
            assert getattr(tool_view, field) == getattr(plain, field), field
    assert KEY.open(sealed, topic, at=at, sender=sender) == (sender, data)
    # Fast DDS may deliver the payload padded to 4 bytes.
    padded = sealed + b'\0' * (-len(sealed) % 4)
    assert KEY.open(padded, topic, at=at, sender=sender)[1][:len(data)] == data


@pytest.mark.parametrize('topic, sender, data, at, msg_type', SEALED)
def test_a_seal_under_another_key_for_another_topic_or_sender_or_of_other_bytes_is_refused(topic, sender, data, at,
                                                                                           msg_type):
    sealed = KEY.seal(data, topic, sender, at=at)
    with pytest.raises(auth.SealError) as other_key:
        auth.RunKey(b'x' * 32).open(sealed, topic, at=at, sender=sender)
    assert other_key.value.kind == auth.BAD_SEAL
    with pytest.raises(auth.SealError) as other_topic:
        KEY.open(sealed, '/mtd/elsewhere', at=at, sender=sender)
    assert other_topic.value.kind == auth.BAD_SEAL
    with pytest.raises(auth.SealError) as wrong_sender:
        KEY.open(sealed, topic, at=at, sender='sensor_99')
    assert wrong_sender.value.kind == auth.WRONG_SENDER
    flipped = bytearray(sealed)
    flipped[-9] ^= 1
    with pytest.raises(auth.SealError):
        KEY.open(bytes(flipped), topic, at=at, sender=sender)
    with pytest.raises(auth.SealError) as unsealed:
        KEY.open(data, topic, at=at, sender=sender)
    assert unsealed.value.kind == auth.BAD_SEAL
    for cut in (3, 10, len(sealed) // 2):
        with pytest.raises(auth.SealError):
            KEY.open(sealed[:cut], topic, at=at, sender=sender)


def test_an_event_seal_is_one_more_json_member_and_verifies_only_unchanged():
    text = convert.event_msg('end', steps=3, dead=[]).data
    sealed = KEY.seal_event(text)
    assert json.loads(sealed)['event'] == 'end' and json.loads(sealed)['seal'].startswith('world#')
    assert KEY.open_event(sealed) == text
    for forged in (text, sealed.replace('"steps": 3', '"steps": 4'), sealed.replace('world#', 'sensor_1#'),
                   auth.RunKey(b'x' * 32).seal_event(text)):
        with pytest.raises(auth.SealError):
            KEY.open_event(forged)


def test_key_files_are_owner_only_and_any_bad_one_is_one_line(tmp_path):
    path = auth.write_key_file(tmp_path / 'run.key')
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and len(auth.read_key_file(path)) == 32
    (tmp_path / 'short.key').write_bytes(b'x' * 15)
    (tmp_path / 'big.key').write_bytes(b'x' * (auth.MAX_KEY_BYTES + 1))
    for bad in ('', tmp_path / 'missing.key', tmp_path / 'short.key', tmp_path / 'big.key', tmp_path):
        with pytest.raises(auth.RunKeyError) as exc:
            auth.read_key_file(bad)
        assert '\n' not in str(exc.value)


def test_a_node_without_the_run_key_exits_2_with_one_line(domain):
    for package, exe in [('mtd_world', 'world'), ('mtd_sensor_agent', 'agent'), ('mtd_evaluator', 'evaluator')]:
        proc = subprocess.run([str(resolve_executable(package, exe))], env=isolated_env(domain),
                              capture_output=True, text=True, timeout=60)
        lines = [line for line in proc.stderr.splitlines() if line.strip()]
        assert proc.returncode == 2 and len(lines) == 1 and 'run key' in lines[0], proc.stderr


def test_the_launcher_never_puts_the_key_on_a_command_line(tmp_path):
    seen = []

    def look(domain_id, procs):
        time.sleep(1.0)
        for proc in procs.children.values():
            seen.append(Path(f'/proc/{proc.pid}/cmdline').read_bytes())
    scenario = load_scenario('standard')
    key = auth.write_key_file(tmp_path / 'run.key')
    launch_run(scenario, str(resolve_path('standard').resolve()), 'known', 'random', 1, 0, 20, 5, None,
               on_start=look, key_file=key)
    secret = key.read_bytes()
    assert seen and all(secret not in cmdline and secret.hex().encode() not in cmdline for cmdline in seen)
    assert all(str(key).encode() in cmdline for cmdline in seen)


STEPS, WARMUP = 150, 30


def test_a_stranger_in_the_domain_changes_nothing_and_what_it_sent_is_counted(tmp_path):
    """The issue's test: forged commands, histograms, peers and events, a 10,000-message flood, an agent's name, replays."""
    scenario = load_scenario('standard')
    bag = tmp_path / 'attacked.mcap'
    with DomainLease() as lease:
        stranger = attack.start_stranger(lease.domain_id)      # listening before the run starts
        try:
            summary = launch_run(scenario, str(resolve_path('standard').resolve()), 'unknown', 'sj', 4, 0, STEPS,
                                 WARMUP, bag, domain_id=lease.domain_id)
        finally:
            stranger.send_signal(2)
    sent = json.loads(stranger.communicate(timeout=60)[0].strip().splitlines()[-1])
    assert summary['complete'] and summary['dead'] == [], summary['events']
    sim = run_once(scenario, 'unknown', 'sj', 4, 0, STEPS, WARMUP).counts
    np.testing.assert_array_equal(np.array(summary['counts']), sim)
    # Every attack went out; how many steps it forged for depends on how much CPU it got beside the run.
    assert sent[topics.command_topic(1)] >= 10_000 and sent[topics.HISTOGRAM] > 0 and sent[topics.EVENTS] == 3
    dropped = {}
    for row in summary['dropped']:
        dropped[(row['node'], row['topic'], row['kind'])] = dropped.get((row['node'], row['topic'], row['kind']), 0) \
            + row['count']
    for i in range(scenario.n_sensors):
        assert dropped[('world', topics.command_topic(i), auth.BAD_SEAL)] > 0
        assert dropped[(f'agent_{i}', topics.observation_topic(i), auth.STALE)] > 0      # replays, the agent says
    assert dropped[('world', topics.command_topic(1), auth.BAD_SEAL)] > 1000            # the flood reached the world
    assert dropped[('evaluator', topics.EVENTS, auth.BAD_SEAL)] == 3
    assert dropped[('world', topics.HISTOGRAM, auth.BAD_SEAL)] > 0
    intruded = {row['topic']: row['writers'] for row in summary['intruders']}
    assert intruded[topics.command_topic(2)] == ['/mtd_agent_2', '/mtd_agent_2']     # its name, taken
    assert set(intruded) >= {topics.HISTOGRAM, topics.EVENTS, topics.PEERS, topics.TARGETS}
    assert any('bad seal' in line for line in trouble_lines(summary))
    # The bag holds only the run's own messages, each sealed step once, logged on the recorder's clock.
    messages = list(read_bag(bag, raw=True))
    commands = [m for m in messages if m.topic == topics.command_topic(1)]
    assert len(commands) == STEPS
    assert max(m.log_time_ns for m in messages) <= (WARMUP + STEPS) * topics.STEP_NS
    assert all(b'#' not in m.msg[12:60] for m in messages if m.topic in (topics.TARGETS, topics.command_topic(0)))


def test_a_replay_into_a_live_run_leaves_its_result_unchanged(tmp_path, domain):
    steps = 600
    scenario = load_scenario('standard')
    recorded = tmp_path / 'recorded.mcap'
    subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', 'sim', '--algorithm', 'sj', '--case', 'unknown',
                    '--steps', str(steps), '--warmup', str(WARMUP), '--seed', '9', '--bag', str(recorded)],
                   check=True, capture_output=True, timeout=120)
    env = dict(isolated_env(domain), PYTHONPATH=os.pathsep.join(sys.path))
    # The replay plays before the run starts (it says so once it does) and, at sim-time speed, for 63 s: the whole
    # run, its start-up on shared cores included, goes on inside it. Started with the run, the replay's own
    # start-up raced the run, which was sometimes over first (nothing dropped).
    replay = subprocess.Popen([sys.executable, '-m', 'mtd_bringup.cli', 'replay', str(recorded), '--rate', '1'],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        playing = replay.stdout.readline()
        assert 'messages on' in playing, (playing, replay.poll())
        summary = launch_run(scenario, str(resolve_path('standard').resolve()), 'unknown', 'sj', 4, 0, steps, WARMUP,
                             None, domain_id=domain)
        assert replay.poll() is None, 'the replay was over before the run'
    finally:
        replay.kill()
        replay.communicate()
    assert summary['complete'] and summary['dead'] == []
    sim = run_once(scenario, 'unknown', 'sj', 4, 0, steps, WARMUP).counts
    np.testing.assert_array_equal(np.array(summary['counts']), sim)
    unsealed = sum(row['count'] for row in summary['dropped'] if row['kind'] == auth.BAD_SEAL)
    assert unsealed > 0, summary['dropped']
    assert {row['topic'] for row in summary['intruders']} >= {topics.TARGETS, topics.EVENTS}
