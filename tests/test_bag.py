"""Tests for mtd_interfaces.bag on real files: two independent readers, truncation, kill -9."""

import array
import gc
import json
import os
import signal
import subprocess
import sys
import textwrap
import tracemalloc

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, TwistStamped
from mcap.reader import make_reader
from mcap.writer import Writer
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header, MultiArrayDimension, UInt32MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from mtd_interfaces import bag, topics

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

LATCHED_QOS_TEXT = (
    '- history: keep_last\n'
    '  depth: 1\n'
    '  reliability: reliable\n'
    '  durability: transient_local\n'
    '  deadline:\n'
    '    sec: 9223372036\n'
    '    nsec: 854775807\n'
    '  lifespan:\n'
    '    sec: 9223372036\n'
    '    nsec: 854775807\n'
    '  liveliness: automatic\n'
    '  liveliness_lease_duration:\n'
    '    sec: 9223372036\n'
    '    nsec: 854775807\n'
    '  avoid_ros_namespace_conventions: false'
)


def plain(obj, like):
    """Nested plain-Python form of a decoded message, walking the rclpy message's fields.

    rclpy, mcap_ros2 and rosbags use different containers (array.array,
    bytes, numpy); comparing plain forms checks values, not containers.
    """
    if hasattr(like, 'get_fields_and_field_types'):
        return {name: plain(getattr(obj, name), getattr(like, name))
                for name in like.get_fields_and_field_types()}
    if isinstance(like, (list, tuple)) and like and hasattr(like[0], 'get_fields_and_field_types'):
        return [plain(o, sub) for o, sub in zip(obj, like, strict=True)]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (array.array, bytes, bytearray, memoryview)):
        return list(obj)
    if isinstance(obj, (list, tuple)):
        return [x.item() if isinstance(x, np.generic) else x for x in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def header(sec, frame):
    return Header(stamp=Time(sec=sec, nanosec=250), frame_id=frame)


def sample_messages():
    """(topic, msg, log_time_ns) with float values exact in float32."""
    cloud = PointCloud2(
        header=header(1, 'map'), height=1, width=2, is_bigendian=False,
        point_step=12, row_step=24, is_dense=True,
        fields=[PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                for i, n in enumerate('xyz')],
        data=np.array([[0.5, 1.5, -2.0], [4.25, 0.0, 8.0]], dtype='<f4').tobytes())
    markers = MarkerArray(markers=[
        Marker(header=header(0, 'map'), ns='walls', id=i, type=Marker.LINE_STRIP,
               action=Marker.ADD, points=[Point(x=float(i), y=0.5, z=0.0),
                                          Point(x=2.0, y=-1.25, z=0.0)],
               color=ColorRGBA(r=1.0, g=0.5, b=0.25, a=1.0),
               lifetime=Duration(sec=3, nanosec=0), text=f'wall {i}')
        for i in range(2)])
    counts = UInt32MultiArray(data=[3, 1, 4, 1, 5, 4294967295])
    counts.layout.dim = [MultiArrayDimension(label='k', size=6, stride=6)]
    twist = TwistStamped(header=header(2, 'agent_0'))
    twist.twist.linear.x = 0.75
    twist.twist.angular.z = -0.125
    return [
        ('/world/walls', markers, 5),
        ('/clock', Clock(clock=Time(sec=0, nanosec=0)), 10),
        ('/peer/cloud', cloud, 1_000_000_000),
        ('/clock', Clock(clock=Time(sec=1, nanosec=0)), 1_000_000_010),
        ('/eval/k_histogram', counts, 1_500_000_000),
        ('/agent_0/cmd_vel', twist, 2_000_000_000),
    ]


TOPICS = {
    '/world/walls': ('visualization_msgs/msg/MarkerArray', topics.LATCHED),
    '/clock': ('rosgraph_msgs/msg/Clock', RELIABLE),
    '/peer/cloud': ('sensor_msgs/msg/PointCloud2', QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)),
    '/eval/k_histogram': ('std_msgs/msg/UInt32MultiArray', RELIABLE),
    '/agent_0/cmd_vel': ('geometry_msgs/msg/TwistStamped', QoSProfile(depth=3, reliability=ReliabilityPolicy.RELIABLE)),
}


def write_sample(path, **kwargs):
    messages = sample_messages()
    with bag.BagWriter(path, **kwargs) as writer:
        for topic, (msg_type, qos) in TOPICS.items():
            writer.add_topic(topic, msg_type, qos)
        for topic, msg, stamp in messages:
            writer.write(topic, msg, stamp)
    return messages


def test_two_independent_readers_agree_with_what_was_written(tmp_path):
    path = tmp_path / 'sample.mcap'
    written = write_sample(path)
    expected = [(t, TOPICS[t][0], stamp, plain(m, m)) for t, m, stamp in written]

    reader = bag.read_bag(path)
    by_mcap_ros2 = [(m.topic, m.msg_type, m.log_time_ns, plain(m.msg, w[1]))
                    for m, w in zip(reader, written, strict=True)]
    assert by_mcap_ros2 == expected
    assert reader.truncated is False

    with AnyReader([path]) as any_reader:
        assert any_reader.default_typestore is None
        by_rosbags = [
            (conn.topic, conn.msgtype, stamp,
             plain(any_reader.deserialize(raw, conn.msgtype), w[1]))
            for (conn, stamp, raw), w in zip(any_reader.messages(), written, strict=True)]
        qos = {c.topic: c.ext.offered_qos_profiles for c in any_reader.connections}
    assert by_rosbags == expected

    assert len(qos['/world/walls']) == 1
    assert qos['/world/walls'][0].durability == QosDurability.TRANSIENT_LOCAL
    assert qos['/world/walls'][0].reliability == QosReliability.RELIABLE
    assert qos['/world/walls'][0].depth == 1
    assert qos['/peer/cloud'][0].reliability == QosReliability.BEST_EFFORT
    assert qos['/agent_0/cmd_vel'][0].depth == 3


def test_file_layout_matches_rosbag2(tmp_path):
    path = tmp_path / 'sample.mcap'
    write_sample(path)
    with open(path, 'rb') as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == set(TOPICS)
    assert {c.message_encoding for c in channels.values()} == {'cdr'}
    assert channels['/world/walls'].metadata['offered_qos_profiles'] == LATCHED_QOS_TEXT
    for channel in channels.values():
        (profile,) = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert list(profile) == [
            'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions']
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {t for t, _ in TOPICS.values()}
    assert {s.encoding for s in schemas.values()} == {'ros2msg'}

    twist_text = schemas['geometry_msgs/msg/TwistStamped'].data.decode()
    sections = twist_text.split('\n' + '=' * 80 + '\n')
    assert sections[0].startswith('# A twist with reference coordinate frame and timestamp')
    assert [s.split('\n', 1)[0] for s in sections[1:]] == [
        'MSG: geometry_msgs/Twist', 'MSG: geometry_msgs/Vector3',
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    marker_text = schemas['visualization_msgs/msg/MarkerArray'].data.decode()
    assert marker_text.startswith('Marker[] markers\n')
    assert marker_text.count('\nMSG: std_msgs/Header\n') == 1
    assert '\nMSG: visualization_msgs/UVCoordinate\n' in marker_text


def test_metadata_roundtrip(tmp_path):
    path = tmp_path / 'meta.mcap'
    scenario = yaml.safe_dump({'name': 'standard', 'sensors': 5, 'fov_deg': 75.0})
    with bag.BagWriter(path, metadata={'mtd': {'scenario': scenario, 'seed': '42'}}) as writer:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', RELIABLE)
        writer.write('/clock', Clock(), 0)
        writer.add_metadata('mtd_result', {'partial': 'false', 'A': '0.5'})

    metadata = bag.read_metadata(path)
    assert metadata['mtd'] == {'scenario': scenario, 'seed': '42'}
    assert metadata['mtd_result'] == {'partial': 'false', 'A': '0.5'}
    rosbag2 = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
    assert rosbag2['version'] == 9
    assert rosbag2['storage_identifier'] == 'mcap'
    assert rosbag2['relative_file_paths'] == ['meta.mcap']
    assert set(metadata) == {'rosbag2', 'mtd', 'mtd_result'}

    with pytest.raises(ValueError):
        bag.BagWriter(tmp_path / 'bad.mcap', metadata={'mtd': {'seed': 42}})
    with pytest.raises(ValueError):
        bag.BagWriter(tmp_path / 'bad.mcap', metadata={'rosbag2': {}})


def write_many(path, count):
    """count UInt32MultiArray messages at log times 0..count-1 in chunks of a few messages."""
    with bag.BagWriter(path, chunk_size=300, metadata={'mtd': {'seed': '7'}}) as writer:
        writer.add_topic('/eval/k_histogram', 'std_msgs/msg/UInt32MultiArray', RELIABLE)
        for i in range(count):
            writer.write('/eval/k_histogram', UInt32MultiArray(data=[i] * 16), i)


def chunk_layout(path):
    """Chunk byte ranges and log times from the mcap library's own index."""
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    return sorted(
        (c.chunk_start_offset, c.chunk_start_offset + c.chunk_length,
         range(c.message_start_time, c.message_end_time + 1))
        for c in summary.chunk_indexes)


def header_end(data):
    length = int.from_bytes(data[9:17], 'little')
    return 8 + 9 + length


def expected_times(chunks, cut):
    return [t for _, end, times in chunks if end <= cut for t in times]


def cut_copy(data, cut, path):
    path.write_bytes(data[:cut])
    return path


def test_truncated_file_yields_messages_of_complete_chunks(tmp_path):
    full = tmp_path / 'full.mcap'
    write_many(full, 120)
    data = full.read_bytes()
    chunks = chunk_layout(full)
    assert len(chunks) > 10
    assert expected_times(chunks, len(data)) == list(range(120))
    footer_start = len(data) - 8 - 29
    summary_start = int.from_bytes(data[footer_start + 9:footer_start + 17], 'little')
    last_chunk_end = chunks[-1][1]

    named_cuts = {
        'inside closing magic': len(data) - 3,
        'footer removed': footer_start,
        'summary removed': summary_start,
        'after last chunk': last_chunk_end,
        'mid last chunk': (chunks[-1][0] + last_chunk_end) // 2,
        'chunk boundary': chunks[5][0],
        'mid chunk 5': chunks[5][0] + 20,
        'inside message index after chunk 3': chunks[3][1] + 5,
        'mid first chunk': chunks[0][0] + 30,
        'after header': header_end(data),
    }
    for name, cut in named_cuts.items():
        reader = bag.read_bag(cut_copy(data, cut, tmp_path / 'cut.mcap'))
        got = [m.log_time_ns for m in reader]
        assert got == expected_times(chunks, cut), name
        assert reader.truncated, name
        metadata = bag.read_metadata(tmp_path / 'cut.mcap')
        if name == 'after header':
            assert metadata == {}
        else:
            assert metadata['mtd'] == {'seed': '7'}, name
    assert named_cuts['mid chunk 5'] < chunks[5][1]
    assert expected_times(chunks, named_cuts['mid last chunk']) == list(range(chunks[-1][2][0]))

    decoded = list(bag.read_bag(cut_copy(data, named_cuts['mid chunk 5'], tmp_path / 'c.mcap')))
    assert [list(m.msg.data) for m in decoded] == [[i] * 16 for i in range(len(decoded))]

    for cut in range(0, len(data), max(1, len(data) // 150)):
        path = cut_copy(data, cut, tmp_path / 'sweep.mcap')
        if cut < header_end(data):
            with pytest.raises(bag.BagError) as err:
                bag.read_bag(path)
            assert '\n' not in str(err.value)
            continue
        reader = bag.read_bag(path, raw=True)
        assert [m.log_time_ns for m in reader] == expected_times(chunks, cut), cut
        assert reader.truncated


def test_corrupted_chunk_raises_bag_error_after_earlier_messages(tmp_path):
    full = tmp_path / 'full.mcap'
    write_many(full, 60)
    chunks = chunk_layout(full)
    start, end, _ = chunks[2]
    data = bytearray(full.read_bytes())
    for offset in range(end - 24, end - 8):
        data[offset] ^= 0xFF
    broken = tmp_path / 'broken.mcap'
    broken.write_bytes(bytes(data))

    got = []
    with pytest.raises(bag.BagError) as err:
        for message in bag.read_bag(broken):
            got.append(message.log_time_ns)
    assert got == expected_times(chunks, start)
    assert '\n' not in str(err.value)
    assert 'corrupt' in str(err.value)


def test_broken_framing_in_finished_file_is_corruption_not_truncation(tmp_path):
    full = tmp_path / 'full.mcap'
    write_many(full, 60)
    start, _, _ = chunk_layout(full)[2]
    data = bytearray(full.read_bytes())
    data[start + 1:start + 9] = (len(data) * 2).to_bytes(8, 'little')
    broken = tmp_path / 'broken.mcap'
    broken.write_bytes(bytes(data))
    for read in (bag.read_bag, bag.read_metadata):
        with pytest.raises(bag.BagError, match=f'framing breaks at byte {start}$'):
            read(broken)


def foreign_files(tmp_path):
    rng = np.random.default_rng(3)
    files = {
        'random': rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(),
        'json': json.dumps({'rosbag2_bagfile_information': {'version': 9}}).encode(),
        'empty': b'',
        'magic prefix': b'\x89MCA',
    }
    paths = {}
    for name, content in files.items():
        paths[name] = tmp_path / f'{name.replace(" ", "_")}.mcap'
        paths[name].write_bytes(content)
    plain_mcap = tmp_path / 'not_ros2.mcap'
    with open(plain_mcap, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='', library='test')
        channel = writer.register_channel('/x', 'json', 0)
        writer.add_message(channel, 0, b'{}', 0)
        writer.finish()
    paths['mcap without ros2 profile'] = plain_mcap
    paths['missing'] = tmp_path / 'missing.mcap'
    return paths


def test_foreign_files_raise_one_line_bag_error(tmp_path):
    for name, path in foreign_files(tmp_path).items():
        for read in (bag.read_bag, bag.read_metadata):
            with pytest.raises(bag.BagError) as err:
                list(read(path))
            message = str(err.value)
            assert message and '\n' not in message, name
            assert str(path) in message, name
    with pytest.raises(bag.BagError, match="profile is ''"):
        bag.read_bag(tmp_path / 'not_ros2.mcap')


KILLED_WRITER = textwrap.dedent('''
    import sys, time
    from mtd_interfaces import topics
    from mtd_interfaces.bag import BagWriter
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import UInt32MultiArray

    writer = BagWriter(sys.argv[1], chunk_size=1 << 24, metadata={'mtd': {'seed': '9'}})
    writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', topics.LATCHED)
    writer.add_topic('/eval/k_histogram', 'std_msgs/msg/UInt32MultiArray', topics.LOCKSTEP)
    for second in range(4):
        for step in range(10):
            stamp = second * 1_000_000_000 + step * 100_000_000
            writer.write('/clock', Clock(clock=Time(sec=second, nanosec=step)), stamp)
            writer.write('/eval/k_histogram', UInt32MultiArray(data=[second, step]), stamp)
        if second < 3:
            writer.flush()
            print('flushed', second, flush=True)
    print('ready', flush=True)
    time.sleep(600)
''')


def test_sigkill_keeps_everything_up_to_last_flush(tmp_path):
    path = tmp_path / 'killed.mcap'
    script = tmp_path / 'writer.py'
    script.write_text(KILLED_WRITER)
    child = subprocess.Popen([sys.executable, str(script), str(path)],
                             stdout=subprocess.PIPE, text=True)
    try:
        lines = [child.stdout.readline().strip() for _ in range(4)]
        assert lines == ['flushed 0', 'flushed 1', 'flushed 2', 'ready']
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(timeout=30) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stdout.close()

    reader = bag.read_bag(path)
    messages = list(reader)
    assert reader.truncated
    assert len(messages) == 60
    assert max(m.log_time_ns for m in messages) == 2_900_000_000
    clocks = [(m.msg.clock.sec, m.msg.clock.nanosec) for m in messages if m.topic == '/clock']
    assert clocks == [(s, n) for s in range(3) for n in range(10)]
    assert bag.read_metadata(path)['mtd'] == {'seed': '9'}
    assert sorted(p.name for p in tmp_path.iterdir()) == ['killed.mcap', 'writer.py']


def test_a_writer_holds_no_memory_per_chunk_and_indexes_every_chunk(tmp_path):
    """A recorder flushes every few steps for the whole run: its chunk index must not live in memory."""
    path = tmp_path / 'long.mcap'
    channels = [f'/sensor_{i}/observation' for i in range(12)]
    grown = {}
    with bag.BagWriter(path) as writer:
        for topic in channels:
            writer.add_topic(topic, 'std_msgs/msg/UInt32MultiArray', RELIABLE)
        for chunk in range(1500):
            if chunk in (500, 1500 - 1):
                gc.collect()
                grown[chunk] = tracemalloc.get_traced_memory()[0]
            if chunk == 100:
                tracemalloc.start()
            for topic in channels:
                writer.write(topic, UInt32MultiArray(data=[chunk]), chunk)
            writer.flush()
        tracemalloc.stop()
    per_chunk = (grown[1499] - grown[500]) / 999
    assert per_chunk < 100, f'{per_chunk:.0f} bytes a chunk'
    with open(path, 'rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) == summary.statistics.chunk_count >= 1500
        times = [message.log_time for _, _, message in reader.iter_messages(topics=[channels[7]])]
    assert times == list(range(1500))


def test_serialized_and_raw_roundtrip(tmp_path):
    path = tmp_path / 'raw.mcap'
    msg = UInt32MultiArray(data=[7, 8, 9])
    with bag.BagWriter(path) as writer:
        writer.add_topic('/eval/k_histogram', 'std_msgs/msg/UInt32MultiArray', RELIABLE)
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', RELIABLE)
        writer.write_serialized('/eval/k_histogram', serialize_message(msg), 3)
        writer.write('/clock', Clock(), 4)
    (raw,) = bag.read_bag(path, topics=['/eval/k_histogram'], raw=True)
    assert raw.msg == serialize_message(msg)
    assert deserialize_message(raw.msg, UInt32MultiArray) == msg
    assert (raw.topic, raw.msg_type, raw.log_time_ns) == (
        '/eval/k_histogram', 'std_msgs/msg/UInt32MultiArray', 3)


def test_writer_rejects_misuse(tmp_path):
    with bag.BagWriter(tmp_path / 'misuse.mcap') as writer:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', RELIABLE)
        with pytest.raises(ValueError):
            writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', RELIABLE)
        with pytest.raises(ValueError):
            writer.add_topic('/x', 'std_msgs/msg/NoSuchType', RELIABLE)
        with pytest.raises(ValueError):
            writer.write('/unknown', Clock(), 0)
        with pytest.raises(TypeError):
            writer.write('/clock', UInt32MultiArray(), 0)
        with pytest.raises(ValueError):
            writer.write('/clock', Clock(), -1)
    with pytest.raises(ValueError):
        writer.write('/clock', Clock(), 0)
    writer.close()
