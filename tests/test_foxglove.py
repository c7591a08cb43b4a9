"""The Foxglove live view, tested with a real WebSocket client speaking the Foxglove protocol.

A live distributed run (`mtd launch --foxglove PORT`) and a replay (`mtd
replay BAG --foxglove PORT`) are each watched by a `websockets` client:
it connects with the current subprotocol, reads the advertised channels,
subscribes, and decodes every message it receives with rclpy against the
advertised schema name. Another client sends malformed requests the while;
the run must still finish with the result `mtd sim` gives for the seed.
"""

import asyncio
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
import websockets
from rclpy.serialization import deserialize_message

from mtd_bringup.processes import ProcessGroup, isolated_env, resolve_executable, ros_args
from mtd_core.engine import run_once
from mtd_core.packets import FRAME_ID
from mtd_core.scenario import load_scenario, resolve_path
from mtd_evaluator.foxglove_node import BRIDGE_NICE
from mtd_interfaces import auth, convert, topics
from mtd_interfaces.bag import message_definition, read_bag
from mtd_interfaces.live_view import SERVED

SUBPROTOCOL = 'foxglove.sdk.v1'
OLD_SUBPROTOCOL = 'foxglove.websocket.v1'
ALGORITHM, CASE, SEED = 'sj', 'unknown', 4
STEPS, WARMUP = 150, 30
MESSAGE_DATA = struct.Struct('<BIQ')        # opcode 1, subscription id, log time (ns), then the payload
REPO = Path(__file__).resolve().parents[1]


def mtd(*args, timeout=120):
    return subprocess.run([sys.executable, '-m', 'mtd_bringup.cli', *args], capture_output=True, text=True,
                          timeout=timeout)


def start_mtd(*args):
    return subprocess.Popen([sys.executable, '-m', 'mtd_bringup.cli', *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def one_error_line(proc, command):
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith(f'mtd {command}: error: '), proc.stderr
    return lines[0]


class Client:
    """One Foxglove WebSocket client: the channels the server advertised and every message it sent."""

    def __init__(self, ws):
        self.ws = ws
        self.info = None
        self.channels = {}          # channel id -> the advertised channel
        self.subscribed = {}        # subscription id -> channel
        self.status = []
        self.received = []          # (topic, log time ns, payload)

    @classmethod
    async def connect(cls, port, subprotocol=SUBPROTOCOL, within=90.0):
        """Connect as soon as the server listens (it starts with the run), within `within` seconds."""
        deadline = time.monotonic() + within
        while True:
            try:
                ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=[subprotocol], max_size=None,
                                              open_timeout=5)
                return cls(ws)
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)

    async def handshake(self, wanted=SERVED, within=10.0):
        """Read serverInfo and advertise messages until every wanted topic is advertised."""
        deadline = time.monotonic() + within
        while {c['topic'] for c in self.channels.values()} < set(wanted):
            self.on_text(await asyncio.wait_for(self.ws.recv(), max(0.1, deadline - time.monotonic())))
        return self

    def on_text(self, text):
        op = json.loads(text)
        if op['op'] == 'serverInfo':
            self.info = op
        elif op['op'] == 'advertise':
            self.channels.update({c['id']: c for c in op['channels']})
        elif op['op'] == 'status':
            self.status.append(op)

    async def subscribe(self, wanted):
        subs = [{'id': 100 + cid, 'channelId': cid} for cid, c in self.channels.items() if c['topic'] in wanted]
        self.subscribed.update({s['id']: self.channels[s['channelId']] for s in subs})
        await self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    async def receive(self, within):
        """Every message for `within` seconds; False once the server has closed the connection."""
        deadline = time.monotonic() + within
        while time.monotonic() < deadline:
            try:
                frame = await asyncio.wait_for(self.ws.recv(), max(0.1, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                break
            except websockets.ConnectionClosed:
                return False
            if isinstance(frame, str):
                self.on_text(frame)
                continue
            opcode, sub, log_time = MESSAGE_DATA.unpack_from(frame)
            assert opcode == 1 and sub in self.subscribed, frame[:16]
            self.received.append((self.subscribed[sub]['topic'], log_time, frame[MESSAGE_DATA.size:]))
        return True

    async def collect(self, within):
        """Every message until the server closes the connection (the run is over) or `within` seconds pass."""
        await self.receive(within)
        await self.ws.close()
        return self

    def decoded(self, topic):
        channel = next(c for c in self.channels.values() if c['topic'] == topic)
        cls = topics.message_class(channel['schemaName'])
        return [(t, deserialize_message(payload, cls)) for name, t, payload in self.received if name == topic]


async def abuse(port):
    """Malformed requests of every kind on a connection of their own; the server's answers, for the record."""
    client = await (await Client.connect(port)).handshake()
    bad = ['not json {', json.dumps({'op': 'no-such-op'}), json.dumps([1, 2, 3]), json.dumps({'op': 'subscribe'}),
           json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 1, 'channelId': 999_999}]}),
           json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 'x', 'channelId': -1}]}),
           json.dumps({'op': 'unsubscribe', 'subscriptionIds': [424242]}),
           json.dumps({'op': 'advertise', 'channels': [{'id': 1, 'topic': topics.HISTOGRAM, 'encoding': 'cdr',
                                                       'schemaName': 'std_msgs/msg/UInt32MultiArray'}]})]
    client.answers = []
    for text in bad:                                               # refused with an error status, or ignored
        await client.ws.send(text)
        try:
            client.answers.append(json.loads(await asyncio.wait_for(client.ws.recv(), 1.0)))
        except asyncio.TimeoutError:
            client.answers.append(None)
    try:
        await client.ws.send(b'\x01' + b'\xff' * 64)             # a client message on a channel never advertised
        await client.ws.send(b'\x7f')                             # an opcode that does not exist
        await client.ws.send('x' * (32 << 20))                    # a 32 MiB text frame
        await client.collect(2.0)
    except websockets.ConnectionClosed:
        pass                                                       # the server may drop such a client: its right
    return client


async def old_name(port):
    """The older subprotocol name: refused at the handshake, or accepted and served like the new one."""
    try:
        client = await Client.connect(port, OLD_SUBPROTOCOL, within=5.0)
    except websockets.InvalidStatus as exc:
        return exc.response.status_code
    await client.handshake()
    await client.ws.close()
    return client


async def watch(port, wanted, within):
    """Connect, subscribe to `wanted`, be abused alongside, and collect until the server closes."""
    client = await (await Client.connect(port)).handshake()
    await client.subscribe(wanted)
    collecting = asyncio.create_task(client.collect(within))    # reading all along, as a viewer does
    abuser, old = await asyncio.gather(abuse(port), old_name(port))
    late = await (await Client.connect(port, within=5.0)).handshake()   # the server still takes new clients
    await late.ws.close()
    await collecting
    return client, abuser, old


def sim_json(steps=STEPS):
    proc = mtd('sim', '--algorithm', ALGORITHM, '--case', CASE, '--seed', str(SEED), '--steps', str(steps),
               '--warmup', str(WARMUP), '--json')
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def bag_payloads(path):
    out = {}
    for m in read_bag(path, raw=True):
        out.setdefault(m.topic, []).append((m.log_time_ns, bytes(m.msg)))
    return out


def padded(payload):
    return payload + b'\0' * (-len(payload) % 4)


def check_channels(client):
    """Every served topic is advertised as a CDR channel with the bag's ros2msg schema for its type."""
    types = {topic: msg_type for topic, msg_type, *_ in topics.TABLE}
    advertised = {c['topic']: c for c in client.channels.values()}
    assert set(advertised) == set(SERVED)
    for topic, c in advertised.items():
        assert (c['encoding'], c['schemaEncoding'], c['schemaName']) == ('cdr', 'ros2msg', types[topic])
        assert c['schema'] == message_definition(types[topic])
    assert client.info['op'] == 'serverInfo'


def check_abuse_was_harmless(abuser, old):
    answers = abuser.answers
    assert all(a is None or (a['op'], a['level']) == ('status', 2) for a in answers), answers
    assert None not in answers[:6], answers        # bad JSON, an unknown op, an unknown channel...: each refused
    if isinstance(old, int):
        assert 400 <= old < 500
    else:
        check_channels(old)


def check_views(client, counts_at, steps=STEPS):
    """Histograms decode to the counts of their step; markers colour each target by the k of that step."""
    histograms = {}
    for _, msg in client.decoded(topics.HISTOGRAM):
        step, counts = convert.decode_histogram(msg)
        assert step not in histograms and msg.layout.dim[0].label == 'k'     # one per step, seal opened
        histograms[step] = counts
        np.testing.assert_array_equal(counts, counts_at(step))
    # The evaluator offers its histograms only as the run starts, and the bridge, below the run in priority, may match
    # them a few steps late on a busy machine: from the first one served, at most a tenth is lost.
    served = sorted(histograms)
    assert served and served[0] <= WARMUP + steps // 2, served
    assert len(served) >= 0.9 * (WARMUP + steps - served[0]), served
    colours = np.array(convert.K_COLOURS, dtype=np.float32)
    markers = client.decoded(topics.MARKERS)
    # Markers go out every 10 steps, and the bridge reads them only from the client's subscription on:
    # at 130 steps/s the reader's matching can take the first few. From the first one served, none is lost.
    marker_steps = [topics.step_of(array.markers[0].header.stamp) for _, array in markers]
    assert marker_steps and marker_steps[0] <= WARMUP + steps // 2, marker_steps
    assert marker_steps == list(range(marker_steps[0], WARMUP + steps, 10)), marker_steps
    for _, array in markers:
        by_ns = {m.ns: m for m in array.markers}
        assert {'sensors', 'targets', 'fov', 'obstacles', 'area'} <= set(by_ns)
        step = topics.step_of(array.markers[0].header.stamp)
        targets = by_ns['targets']
        assert len(targets.colors) == len(targets.points)
        k = [int(np.argmin(np.abs(colours - (c.r, c.g, c.b)).sum(axis=1))) for c in targets.colors]
        counts = counts_at(step)
        assert np.bincount(k, minlength=4).tolist() == [*counts[:3], counts[3:].sum()]
    peers = client.decoded(topics.PEERS)
    assert peers and all('#' not in msg.header.frame_id for _, msg in peers)      # served without the seal
    (_, obstacles), = client.decoded(topics.OBSTACLES)
    assert obstacles.type == obstacles.LINE_LIST and obstacles.points


def check_whole_and_equal_to_sim(proc, out, err, steps=STEPS):
    """The launch exited 0 with a whole run whose k-histogram and A are `mtd sim`'s."""
    assert proc.returncode == 0, err
    result = json.loads(out)
    assert result['complete'] == [True] and result['dead'] == [[]]
    assert {k: result[k] for k in ('k', 'A')} == {k: v for k, v in sim_json(steps).items() if k in ('k', 'A')}


#: Long enough for the bridge to be serving before half of it is over: it starts with the run, below it in
#: priority, and the client subscribes only once it listens; on a quiet host 150 steps were over in 1.5 s, and
#: the first histogram came at step 143 to 146 in 3 of 5 trials (none at all in one).
LIVE_STEPS = 600


def test_a_live_distributed_run_on_foxglove(tmp_path):
    scenario = load_scenario('standard')
    engine = run_once(scenario, CASE, ALGORITHM, SEED, 0, LIVE_STEPS, WARMUP).counts
    port, bag = free_port(), tmp_path / 'run.mcap'
    proc = start_mtd('launch', '--algorithm', ALGORITHM, '--case', CASE, '--seed', str(SEED), '--steps', str(LIVE_STEPS),
                     '--warmup', str(WARMUP), '--bag', str(bag), '--json', '--foxglove', str(port))
    try:
        client, abuser, old = asyncio.run(watch(port, SERVED, within=150.0))
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    check_whole_and_equal_to_sim(proc, out, err, LIVE_STEPS)
    check_channels(client)
    check_abuse_was_harmless(abuser, old)
    check_views(client, lambda step: engine[step - WARMUP], LIVE_STEPS)
    # What the bridge served is what the evaluator recorded: the same bytes, seals opened. Fast DDS pads some
    # deliveries to 4 bytes and not others (auth._tag), so each reader may hold a copy with its own padding.
    # The bag's poses and markers are rebuilt by the evaluator from the world's step records, with the world's own
    # converters, and both zero the alignment gaps rclpy leaves unset (cdr.serialize): the same bytes too.
    recorded = bag_payloads(bag)
    for topic in (topics.HISTOGRAM, topics.PEERS, topics.OBSTACLES, topics.SENSOR_POSES, topics.MARKERS):
        served = [padded(payload) for name, _, payload in client.received if name == topic]
        assert served and set(served) <= {padded(payload) for _, payload in recorded[topic]}, topic
    bridge_log = (bag.parent / 'run.logs' / 'foxglove.log').read_text()
    assert 'serving Foxglove on ws://127.0.0.1:' in bridge_log and 'dropped' not in bridge_log


def test_a_replay_on_foxglove_serves_the_bag_bytes_paced(tmp_path):
    bag = tmp_path / 'sim.mcap'
    proc = mtd('sim', '--algorithm', ALGORITHM, '--case', CASE, '--seed', str(SEED), '--steps', str(STEPS),
               '--warmup', str(WARMUP), '--bag', str(bag))
    assert proc.returncode == 0, proc.stderr
    recorded = bag_payloads(bag)
    port = free_port()
    started = time.monotonic()
    proc = start_mtd('replay', str(bag), '--rate', '4', '--delay', '5', '--foxglove', str(port))
    try:
        client, abuser, old = asyncio.run(watch(port, SERVED, within=60.0))
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    wall = time.monotonic() - started
    assert proc.returncode == 0 and f'serving Foxglove on ws://127.0.0.1:{port}' in out, err
    check_channels(client)
    check_abuse_was_harmless(abuser, old)
    engine = run_once(load_scenario('standard'), CASE, ALGORITHM, SEED, 0, STEPS, WARMUP).counts
    check_views(client, lambda step: engine[step - WARMUP])
    # Every served topic, every message, in order, at its log time: the bag's own bytes.
    for topic in SERVED:
        served = [(t, payload) for name, t, payload in client.received if name == topic]
        assert served == recorded.get(topic, []), topic
    assert wall >= STEPS * 0.1 / 4                 # paced at 4x the recorded sim time, not as fast as possible


@pytest.mark.parametrize('command', ['launch', 'replay'])
@pytest.mark.parametrize('flags, says', [
    (['--foxglove', '0'], 'a TCP port is a whole number in 1 .. 65535'),
    (['--foxglove', '65536'], 'a TCP port is a whole number in 1 .. 65535'),
    (['--foxglove', 'http'], 'a TCP port is a whole number in 1 .. 65535'),
    (['--foxglove', '--foxglove-host', 'no such host!'], 'not an IP address or host name'),
    (['--foxglove', '--foxglove-host', '-x'], 'expected one argument'),
    (['--foxglove-host', '127.0.0.1'], '--foxglove-host: give --foxglove [PORT] too'),
])
def test_bad_foxglove_flags_are_one_line_and_exit_2(command, flags, says, tiny_bag):
    target = [str(tiny_bag)] if command == 'replay' else ['--steps', '5', '--no-bag']
    proc = mtd(command, *target, *flags)
    assert says in one_error_line(proc, command)


@pytest.mark.parametrize('command', ['launch', 'replay'])
def test_a_port_in_use_or_an_address_not_here_is_one_line_and_exit_2(command, tiny_bag):
    target = [str(tiny_bag)] if command == 'replay' else ['--steps', '5', '--no-bag']
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        proc = mtd(command, *target, '--foxglove', str(busy.getsockname()[1]))
    assert 'cannot listen on' in one_error_line(proc, command) or 'cannot serve Foxglove' in proc.stderr
    # 192.0.2.1 is TEST-NET-1 (RFC 5737): no host has it, so binding fails at once and nothing is sent.
    proc = mtd(command, *target, '--foxglove', str(free_port()), '--foxglove-host', '192.0.2.1')
    line = one_error_line(proc, command)
    assert '192.0.2.1' in line and ('cannot listen on' in line or 'cannot serve Foxglove' in line)


@pytest.fixture(scope='module')
def tiny_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp('tiny') / 'tiny.mcap'
    proc = mtd('sim', '--steps', '20', '--warmup', str(WARMUP), '--bag', str(bag))
    assert proc.returncode == 0, proc.stderr
    return bag


def _panels(node):
    return [node] if isinstance(node, str) else _panels(node['first']) + _panels(node['second'])


def test_the_layout_shows_the_area_and_plots_k1_from_served_topics():
    """docs/foxglove-layout.json: a 3D panel of the markers, a plot of k1 from its user script, the raw histogram."""
    layout = json.loads((REPO / 'docs' / 'foxglove-layout.json').read_text())
    panels = _panels(layout['layout'])
    assert sorted(panels) == sorted(layout['configById'])
    kinds = {panel.split('!')[0]: layout['configById'][panel] for panel in panels}
    assert set(kinds) == {'3D', 'Plot', 'RawMessages'}
    three_d = kinds['3D']
    assert three_d['followTf'] == FRAME_ID
    assert {t for t, s in three_d['topics'].items() if s['visible']} == {topics.MARKERS, topics.OBSTACLES}
    assert kinds['RawMessages']['topicPath'] == topics.HISTOGRAM
    (script,) = layout['userNodes'].values()
    source = script['sourceCode']
    inputs = json.loads(source.split('export const inputs = ')[1].split(';')[0])
    output = json.loads(source.split('export const output = ')[1].split(';')[0])
    assert set(inputs) <= set(SERVED) and output.startswith('/foxglove_script/')
    plotted = [p['value'] for p in kinds['Plot']['paths'] if p['enabled']]
    assert plotted == [f'{output}.k1'] and 'k1: f(1)' in source


FORGER = '''
import sys, time
import numpy as np
import rclpy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String, UInt32MultiArray
from visualization_msgs.msg import MarkerArray
from mtd_interfaces import auth, convert, topics

key, other = auth.RunKey.from_file(sys.argv[1]), auth.RunKey(b'not the run key, another one')
rclpy.init()
node = rclpy.create_node('forger')
pubs = {topic: node.create_publisher(cls, topic, topics.LOCKSTEP) for topic, cls in
        ((topics.HISTOGRAM, UInt32MultiArray), (topics.PEERS, PointCloud2), (topics.EVENTS, String),
         (topics.MARKERS, MarkerArray))}
deadline = time.monotonic() + 60
while any(p.get_subscription_count() < 1 for p in pubs.values()) and time.monotonic() < deadline:
    time.sleep(0.1)
time.sleep(1.0)
hist = serialize_message(convert.histogram_msg(7, [3, 2, 1, 0, 0, 0]))
peer = convert.targets_cloud(7, np.zeros((0, 5)))
event = convert.event_msg('start', steps=9).data
sent = [
    (topics.HISTOGRAM, other.seal(hist, topics.HISTOGRAM, auth.EVALUATOR, at=auth.FIRST_LABEL_AT)),
    (topics.HISTOGRAM, key.seal(hist, topics.HISTOGRAM, auth.WORLD, at=auth.FIRST_LABEL_AT)),
    (topics.HISTOGRAM, hist),
    (topics.HISTOGRAM, key.seal(hist, topics.HISTOGRAM, auth.EVALUATOR, at=auth.FIRST_LABEL_AT)),
    (topics.HISTOGRAM, key.seal(hist, topics.HISTOGRAM, auth.EVALUATOR, at=auth.FIRST_LABEL_AT)),
    (topics.PEERS, key.seal(peer, topics.PEERS, 'sensor_9')),
    (topics.PEERS, b'\\x00\\x01\\x00\\x00' + b'\\xff' * 40),
    (topics.PEERS, key.seal(peer, topics.PEERS, 'sensor_1')),
    (topics.EVENTS, serialize_message(String(data=event))),
    (topics.EVENTS, serialize_message(String(data=key.seal_event(event)))),
    (topics.MARKERS, serialize_message(MarkerArray())),
]
for topic, data in sent:
    pubs[topic].publish(data)
    time.sleep(0.05)
time.sleep(2.0)
node.destroy_node()
rclpy.shutdown()
'''


async def watch_forger(port, forgers, key_file):
    """Subscribe to every channel of a bridge, then start the forger and receive until it is done."""
    client = await (await Client.connect(port, within=60.0)).handshake()
    await client.subscribe(SERVED)
    forger = forgers.start('forger', [sys.executable, '-c', FORGER, str(key_file)])
    deadline = time.monotonic() + 90.0
    while forger.poll() is None and time.monotonic() < deadline:
        assert await client.receive(0.5)
    await client.collect(1.0)
    return client, forger.poll()


def test_the_bridge_serves_only_what_the_run_key_opens(domain, tmp_path):
    """Forged, foreign, unsealed and repeated sealed messages are dropped and counted; the rest served opened."""
    key_file = auth.write_key_file(tmp_path / 'run.key')
    port = free_port()
    procs = ProcessGroup(isolated_env(domain), tmp_path)
    forgers = ProcessGroup(dict(isolated_env(domain), PYTHONPATH=os.pathsep.join(sys.path)), tmp_path)
    params = {'scenario': str(resolve_path('standard').resolve()), 'run_key_file': str(key_file), 'port': port}
    try:
        bridge = procs.start('foxglove', [str(resolve_executable('mtd_evaluator', 'foxglove')),
                                          *ros_args('mtd_foxglove', params)])
        client, forger_code = asyncio.run(watch_forger(port, forgers, key_file))
        threads = [int(t) for t in os.listdir(f'/proc/{bridge.pid}/task')]
        assert len(threads) > 1 and {os.getpriority(os.PRIO_PROCESS, t) for t in threads} == {BRIDGE_NICE}
    finally:
        forgers.stop()
        procs.stop()
    assert forger_code == 0, forgers.log_tail('forger')
    (_, histogram), = client.decoded(topics.HISTOGRAM)
    assert convert.decode_histogram(histogram)[0] == 7 and histogram.layout.dim[0].label == 'k'
    (_, peer), = client.decoded(topics.PEERS)
    assert peer.header.frame_id == FRAME_ID
    (_, event), = client.decoded(topics.EVENTS)
    assert json.loads(event.data) == {'event': 'start', 'steps': 9}
    assert len(client.decoded(topics.MARKERS)) == 1
    log = (tmp_path / 'foxglove.log').read_text()
    dropped = [(topics.HISTOGRAM, auth.EVALUATOR, auth.BAD_SEAL), (topics.HISTOGRAM, auth.WORLD, auth.WRONG_SENDER),
               (topics.HISTOGRAM, '?', auth.BAD_SEAL), (topics.HISTOGRAM, auth.EVALUATOR, auth.STALE),
               (topics.PEERS, 'sensor_9', auth.WRONG_SENDER), (topics.EVENTS, '?', auth.BAD_SEAL)]
    for topic, writer, kind in dropped:
        assert f'dropped 1 message(s) on {topic} claimed by {writer}: {kind}' in log, (topic, writer, kind, log)
    assert 'dropped 1 message(s) on /mtd/peers claimed by ?' in log, log


async def freeze_the_bridge(port, launcher):
    """Subscribe to everything (so the bridge reads every served topic), then SIGSTOP the bridge for good."""
    client = await (await Client.connect(port)).handshake()
    await client.subscribe(SERVED)
    await client.receive(2.0)                   # the bridge makes its readers within 0.2 s of the subscription
    (bridge,) = [p for p in psutil.Process(launcher.pid).children() if _runs(p, 'mtd_evaluator/foxglove')]
    world = [p for p in psutil.Process(launcher.pid).children() if _runs(p, 'mtd_world/world')]
    assert world and world[0].status() != psutil.STATUS_ZOMBIE, 'the run was over before the bridge was frozen'
    bridge.send_signal(signal.SIGSTOP)
    deadline = time.monotonic() + 5.0
    while bridge.status() != psutil.STATUS_STOPPED and time.monotonic() < deadline:
        await asyncio.sleep(0.05)
    return client, bridge


def _runs(process, executable):
    """Whether `process` runs `executable` (a path's end); False for one that has exited meanwhile."""
    try:
        return any(part.endswith(executable) for part in process.cmdline())
    except psutil.Error:
        return False


def test_a_frozen_bridge_with_every_reader_made_holds_up_nothing():
    """Nothing waits for the bridge: a run whose bridge is stopped (SIGSTOP) still finishes, with mtd sim's result.

    1500 steps (10 s and more): the lockstep must still be running when the bridge is frozen, 2 s after the
    client subscribed."""
    port, steps = free_port(), 1500
    proc = start_mtd('launch', '--algorithm', ALGORITHM, '--case', CASE, '--seed', str(SEED), '--steps', str(steps),
                     '--warmup', str(WARMUP), '--no-bag', '--json', '--foxglove', str(port))
    try:
        client, bridge = asyncio.run(freeze_the_bridge(port, proc))
        assert bridge.status() == psutil.STATUS_STOPPED
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    check_whole_and_equal_to_sim(proc, out, err, steps)
    assert not bridge.is_running()              # and the launcher still stopped it (SIGKILL after the grace)


def world_log(launcher, within=90.0):
    """The world's log, in the launcher's own folder (where its run key is), once the world runs."""
    deadline = time.monotonic() + within
    while time.monotonic() < deadline:
        for child in psutil.Process(launcher.pid).children():
            if _runs(child, 'mtd_world/world'):
                key = next(part for part in child.cmdline() if part.startswith('run_key_file:='))
                return Path(key.split(':=', 1)[1]).parent / 'world.log'
        time.sleep(0.1)
    raise AssertionError('the world did not start')


async def watch_once_held(port, log, within):
    """A client that connects only once the world says it holds the first step, then collects until the end."""
    deadline = time.monotonic() + 90.0
    while 'holding the first step until a viewer subscribes' not in (log.read_text() if log.exists() else ''):
        assert time.monotonic() < deadline, 'the world never held its first step'
        await asyncio.sleep(0.1)
    await asyncio.sleep(2.0)                  # and held it a while: the run would be over without the hold
    client = await (await Client.connect(port)).handshake()
    await client.subscribe(SERVED)
    return await client.collect(within)


def test_foxglove_wait_holds_the_first_step_until_a_client_subscribes(tmp_path):
    """A client that comes once the graph is ready, and 2 s later, still sees the run from its first step.

    Without the hold the first steps would be over by then (150 steps take 1.5 s on a quiet host): the client
    gets /clock from step WARMUP on and the markers of step WARMUP, and the start event says the run was watched.
    """
    port, bag = free_port(), tmp_path / 'run.mcap'
    proc = start_mtd('launch', '--algorithm', ALGORITHM, '--case', CASE, '--seed', str(SEED), '--steps', str(STEPS),
                     '--warmup', str(WARMUP), '--bag', str(bag), '--json', '--foxglove', str(port), '--foxglove-wait', '60')
    try:
        client = asyncio.run(watch_once_held(port, world_log(proc), within=120.0))
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    check_whole_and_equal_to_sim(proc, out, err)
    assert f'holds its first step until a Foxglove client is subscribed on ws://127.0.0.1:{port}, at most 60 s' in err
    assert 'unwatched' not in err
    clock_steps = [topics.step_of(msg.clock) for _, msg in client.decoded(topics.CLOCK_TOPIC)]
    assert clock_steps[0] == WARMUP and clock_steps[-1] == WARMUP + STEPS - 1, clock_steps[:5]
    marker_steps = [topics.step_of(array.markers[0].header.stamp) for _, array in client.decoded(topics.MARKERS)]
    assert marker_steps == list(range(WARMUP, WARMUP + STEPS, 10)), marker_steps
    (start,) = [json.loads(m.msg.data) for m in read_bag(bag, topics=[topics.EVENTS]) if '"start"' in m.msg.data]
    assert start['watched'] is True


def test_foxglove_wait_without_a_client_goes_on_unwatched_and_says_so():
    proc = mtd('launch', '--steps', '20', '--warmup', str(WARMUP), '--no-bag', '--json', '--foxglove', str(free_port()),
               '--foxglove-wait', '2', timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert 'mtd launch: run 0: no Foxglove client subscribed within --foxglove-wait 2 s: the run went on unwatched' \
        in proc.stderr
    assert json.loads(proc.stdout)['complete'] == [True]


@pytest.mark.parametrize('flags, says', [
    (['--foxglove-wait'], '--foxglove-wait: give --foxglove [PORT] too'),
    (['--foxglove', '--foxglove-wait', '0'], 'must be a positive finite number'),
    (['--foxglove', '--foxglove-wait', '121'], 'must be at most 120'),
    (['--foxglove', '--foxglove-wait', 'soon'], 'must be a positive finite number'),
    (['--foxglove', '--foxglove-wait', '--nodes', 'agent:0-4', '--run-key-file', 'KEY'],
     '--foxglove-wait: the world holds the first step, and --nodes starts none here'),
])
def test_bad_foxglove_wait_flags_are_one_line_and_exit_2(flags, says, tmp_path):
    key = str(auth.write_key_file(tmp_path / 'run.key'))
    proc = mtd('launch', '--steps', '5', '--no-bag', *[key if flag == 'KEY' else flag for flag in flags])
    assert says in one_error_line(proc, 'launch')
