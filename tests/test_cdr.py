"""The CDR fast path writes what rclpy would and reads what rclpy writes; junk never gets through."""

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField

from mtd_core.packets import FRAME_ID, ROW_DTYPE, ROW_FIELDS, PeerMessage
from mtd_interfaces import cdr, convert, topics


def rows_to_cloud(rows, step):
    """The PointCloud2 object rclpy would build for `rows`: the reference the fast encoder is held to."""
    msg = PointCloud2()
    msg.header.stamp.sec, msg.header.stamp.nanosec = topics.stamp_of(step)
    msg.header.frame_id = FRAME_ID
    msg.height = 1
    msg.width = len(rows)
    msg.fields = [PointField(name=name, offset=offset, datatype=datatype, count=1)
                  for name, datatype, offset in ROW_FIELDS]
    msg.is_bigendian = False
    msg.point_step = ROW_DTYPE.itemsize
    msg.row_step = ROW_DTYPE.itemsize * len(rows)
    msg.data = rows.tobytes()
    msg.is_dense = True
    return msg


def _rows(n, rng):
    rows = np.zeros(n, dtype=ROW_DTYPE)
    rows['kind'] = rng.integers(0, 3, n)
    rows['id'] = rng.integers(0, 10000, n)
    for f in ('x', 'y', 'vx', 'vy'):
        rows[f] = rng.normal(size=n) * 100
    return rows


@pytest.mark.parametrize('n', [0, 1, 7, 40])
def test_cloud_bytes_deserialize_to_the_same_message_rclpy_builds(n):
    rows = _rows(n, np.random.default_rng(n))
    ours = deserialize_message(cdr.encode_cloud(rows, 12, 300_000_000), PointCloud2)
    ref = rows_to_cloud(rows, 123)
    for field in ('height', 'width', 'point_step', 'row_step', 'is_bigendian', 'is_dense'):
        assert getattr(ours, field) == getattr(ref, field)
    assert [(f.name, f.offset, f.datatype, f.count) for f in ours.fields] == \
        [(f.name, f.offset, f.datatype, f.count) for f in ref.fields]
    assert bytes(ours.data) == bytes(ref.data) and ours.header.frame_id == 'map'
    assert (ours.header.stamp.sec, ours.header.stamp.nanosec) == (12, 300_000_000)


def test_fast_and_slow_paths_read_the_same_rows():
    rows = _rows(9, np.random.default_rng(1))
    fast = convert.cloud_rows(cdr.encode_cloud(rows, 1, 200_000_000))
    slow = convert.cloud_rows(serialize_message(rows_to_cloud(rows, 12)))
    assert fast[0] == slow[0] == 12
    assert fast[1].tobytes() == slow[1].tobytes() == rows.tobytes()


def test_a_foreign_but_valid_cloud_takes_the_slow_path_and_is_checked():
    msg = rows_to_cloud(_rows(2, np.random.default_rng(2)), 5)
    msg.header.frame_id = 'odom'
    step, rows = convert.cloud_rows(serialize_message(msg))
    assert step == 5 and len(rows) == 2
    msg.fields = msg.fields[:3]
    with pytest.raises(convert.MessageError, match='row layout'):
        convert.cloud_rows(serialize_message(msg))


@pytest.mark.parametrize('frame', ['sensor_0', 'sensor_12', 'x', ''])
def test_twist_bytes_match_rclpy(frame):
    msg = TwistStamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 100_000_000
    msg.twist.linear.x, msg.twist.linear.y = 1.5, -2.25
    ours = deserialize_message(cdr.encode_twist(3, 100_000_000, frame, 1.5, -2.25), TwistStamped)
    assert ours == msg
    assert cdr.decode_twist(serialize_message(msg)) == (3, 100_000_000, (1.5, -2.25, 0.0, 0.0, 0.0, 0.0))


def test_round_trips_through_the_converters():
    targets = np.array([[4.0, 10.0, 20.0, 1.0, -1.0], [9.0, 11.0, 21.0, 0.5, 0.5]])
    step, sid, pos, seen, live = convert.decode_observation(
        convert.observation_cloud(7, 2, np.array([3.0, 4.0]), targets, [0, 1, 4]))
    assert (step, sid, live) == (7, 2, (0, 1, 4))
    np.testing.assert_array_equal(pos, [3.0, 4.0])
    np.testing.assert_array_equal(seen, targets)
    peer = PeerMessage(sensor_id=3, step=8, position=(1.0, 2.0), goal=(5.0, 6.0), targets=targets,
                       plan=np.array([[1.0, 1.0], [2.0, 2.0]]))
    back = convert.decode_peer(convert.peer_cloud(peer))
    assert back.sensor_id == 3 and back.step == 8 and back.goal == (5.0, 6.0)
    np.testing.assert_array_equal(back.targets, targets)
    np.testing.assert_array_equal(back.plan, peer.plan)
    assert convert.decode_command(convert.command_msg(9, 1, (0.5, -0.25)))[0] == 9


def test_junk_bytes_are_refused_with_a_message_error():
    rng = np.random.default_rng(3)
    good = convert.observation_cloud(1, 0, np.zeros(2), np.zeros((0, 5)), [])
    samples = [b'', b'\x00', bytes(rng.integers(0, 256, 300, dtype=np.uint8)), good[:-5]]
    nan_rows = _rows(1, rng)
    nan_rows['x'] = np.nan
    samples.append(cdr.encode_cloud(nan_rows, 0, 100_000_000))
    samples.append(cdr.encode_cloud(_rows(1, rng), 0, 123))          # not on a step
    for data in samples:
        with pytest.raises(convert.MessageError):
            convert.decode_observation(data)
    for data in (b'', bytes(40), cdr.encode_twist(0, 5, 'sensor_0', float('nan'), 0.0)):
        with pytest.raises(convert.MessageError):
            convert.decode_command(data)


PUBLISHER = '''
import sys, time
import numpy as np
import rclpy
from sensor_msgs.msg import PointCloud2
from mtd_core.packets import PeerMessage
from mtd_interfaces import convert, topics
rclpy.init()
node = rclpy.create_node('wire_size_publisher')
pub = node.create_publisher(PointCloud2, '/probe', topics.LOCKSTEP)
end = time.monotonic() + 30
while pub.get_subscription_count() < 1 and time.monotonic() < end:
    time.sleep(0.05)
for s in range(6):
    pub.publish(convert.peer_cloud(PeerMessage(sensor_id=1, step=s, position=(1.0, 2.0),
                                               targets=np.ones((s, 5)), plan=np.ones((s % 3, 2)))))
time.sleep(3)
rclpy.shutdown()
'''


def test_wire_size_is_what_a_raw_subscription_in_another_process_receives(domain, tmp_path):
    """The bytes `ros2 topic bw` counts, over real DDS between two processes."""
    import subprocess
    import sys

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from mtd_bringup.processes import isolated_env
    from mtd_core.packets import wire_size
    from mtd_interfaces import topics

    script = tmp_path / 'publisher.py'
    script.write_text(PUBLISHER)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    publisher = subprocess.Popen([sys.executable, str(script)], env=isolated_env(domain))
    try:
        node = rclpy.create_node('wire_size_probe', context=context)
        received = []
        node.create_subscription(PointCloud2, '/probe', received.append, topics.LOCKSTEP_IN, raw=True)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        for _ in range(600):
            executor.spin_once(timeout_sec=0.05)
            if len(received) == 6:
                break
        expected = [wire_size(PeerMessage(sensor_id=1, step=s, position=(1.0, 2.0), targets=np.ones((s, 5)),
                                          plan=np.ones((s % 3, 2)))) for s in range(6)]
        assert [len(r) for r in received] == expected
        assert all(size % 4 == 0 for size in expected)
    finally:
        publisher.kill()
        publisher.wait()
        rclpy.shutdown(context=context)


def test_the_in_process_engine_passes_on_exactly_what_the_wire_carries():
    from mtd_core.engine import transmit
    from mtd_core.packets import decode_rows, encode_rows
    rng = np.random.default_rng(5)
    messages = [PeerMessage(sensor_id=i, step=3, position=tuple(rng.normal(size=2) * 100),
                            goal=tuple(rng.normal(size=2)),
                            targets=np.column_stack([rng.integers(0, 999, i), rng.normal(size=(i, 4))]),
                            plan=rng.normal(size=(i % 3, 2)).astype(np.float32)) for i in range(5)]
    for ours, wire in zip(transmit(messages), [decode_rows(encode_rows(m), m.step) for m in messages]):
        assert (ours.sensor_id, ours.step, ours.position, ours.goal) == (wire.sensor_id, wire.step, wire.position, wire.goal)
        assert ours.targets.tobytes() == wire.targets.tobytes() and ours.plan.tobytes() == wire.plan.tobytes()


def test_run_events_round_trip_and_malformed_ones_are_refused_with_one_line():
    from std_msgs.msg import String
    end = convert.decode_event(convert.event_msg('end', steps=150, dead=[2], wall_s=1.5))
    assert end == {'event': 'end', 'steps': 150, 'dead': [2], 'wall_s': 1.5}
    for bad in ['{not json', '[1, 2]', '{"steps": 3}', '{"event": 7}', '{"event": "end", "dead": 5}',
                '{"event": "end", "dead": [1, "x"]}', '{"event": "end", "dead": [true]}',
                '{"event": "timeout", "sensor": "3"}']:
        with pytest.raises(convert.MessageError) as exc:
            convert.decode_event(String(data=bad))
        assert '\n' not in str(exc.value)


def test_cloud_bytes_are_the_same_in_every_process_and_foreign_padding_still_takes_the_fast_path():
    import subprocess
    import sys
    script = ('import numpy as np; from mtd_interfaces import cdr; from mtd_core.packets import ROW_DTYPE; '
              'print(cdr.encode_cloud(np.zeros(3, dtype=ROW_DTYPE), 4, 5).hex())')
    outputs = {subprocess.run([sys.executable, '-c', script], capture_output=True, text=True, check=True).stdout
               for _ in range(3)}
    assert len(outputs) == 1                     # padding is zeroed, not left to the allocator
    for n in (0, 1, 5):
        rows = _rows(n, np.random.default_rng(n))
        foreign = serialize_message(rows_to_cloud(rows, 7))      # rclpy's bytes, its padding as it left it
        fast = cdr.decode_cloud(foreign)
        assert fast is not None and fast[2].tobytes() == rows.tobytes()


def test_a_cloud_with_the_zeros_fast_dds_pads_a_delivery_with_still_takes_the_fast_path():
    """Peer messages sealed by `sensor_i` arrive padded to 4 bytes: they took the slow path (py-spy: 13% of an agent)."""
    rows = _rows(2, np.random.default_rng(3))
    data = cdr.encode_cloud(rows, 4, 5)
    assert len(data) % 4                                   # a delivery pads this one
    for padding in range(-len(data) % 4 + 1):
        fast = cdr.decode_cloud(data + bytes(padding))
        assert fast is not None and fast[2].tobytes() == rows.tobytes()
    assert cdr.decode_cloud(data + bytes(4)) is None and cdr.decode_cloud(data + b'\0\1') is None


def _random_messages(rng):
    """Messages of every shape the padding walk meets: strings of every length mod 4, empty and full sequences."""
    from geometry_msgs.msg import Point, Pose, PoseArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import ColorRGBA, Float64MultiArray, MultiArrayDimension, UInt32MultiArray
    from visualization_msgs.msg import Marker, MarkerArray

    def text():
        return 'abcdefg'[:rng.integers(0, 7)]

    def numbers():
        return rng.random(rng.integers(0, 3)).tolist()

    joints = JointState(name=[text() for _ in range(rng.integers(0, 3))], position=numbers(), velocity=numbers(),
                        effort=numbers())
    joints.header.frame_id = text()
    marker = Marker(ns=text(), text=text(), mesh_resource=text(), texture_resource=text(),
                    points=[Point(x=float(x)) for x in numbers()], colors=[ColorRGBA(r=1.0)] * int(rng.integers(0, 3)))
    marker.header.frame_id = text()
    marker.texture.format, marker.texture.data = text(), bytes(int(rng.integers(0, 5)))
    marker.mesh_file.filename, marker.mesh_file.data = text(), bytes(int(rng.integers(0, 5)))
    floats = Float64MultiArray(data=numbers())
    floats.layout.dim = [MultiArrayDimension(label=text(), size=1, stride=2) for _ in range(rng.integers(0, 3))]
    counts = UInt32MultiArray(data=rng.integers(0, 9, rng.integers(0, 4)).tolist())
    counts.layout.dim = [MultiArrayDimension(label=text())]
    return [joints, marker, floats, counts, MarkerArray(markers=[marker, marker]),
            PoseArray(poses=[Pose()] * int(rng.integers(0, 3)))]


def test_zeroed_padding_keeps_every_value_and_the_length_of_rclpys_bytes():
    rng = np.random.default_rng(5)
    for _ in range(300):
        for msg in _random_messages(rng):
            data = serialize_message(msg)
            zeroed = cdr.zero_padding(data, type(msg))
            assert len(zeroed) == len(data) and deserialize_message(zeroed, type(msg)) == msg
            assert cdr.serialize(msg) == zeroed
            # Only gaps changed: each changed byte was padding, so setting it to anything else keeps the message.
            changed = [i for i in range(len(data)) if data[i] != zeroed[i]]
            junk = bytearray(zeroed)
            for i in changed:
                junk[i] = 0xA5
            assert deserialize_message(bytes(junk), type(msg)) == msg
            assert cdr.zero_padding(bytes(junk), type(msg)) == zeroed


def test_every_recorded_type_serializes_to_the_same_bytes_in_every_process():
    """rclpy leaves its gaps as the heap had them; `cdr.serialize` zeroes them, so its bytes are the same everywhere.

    Each process fills the freed heap with its own byte before every
    serialization, so that rclpy's buffer, taken from it, shows what its
    gaps hold: a byte of the last owner's, not of the message.
    """
    import subprocess
    import sys
    script = '''
import ctypes, sys
import numpy as np
from mtd_core.scenario import load_scenario
from mtd_core.world import Snapshot
from mtd_interfaces import cdr, convert
from rclpy.serialization import serialize_message
libc = ctypes.CDLL(None)
libc.malloc.restype, libc.malloc.argtypes, libc.free.argtypes = ctypes.c_void_p, [ctypes.c_size_t], [ctypes.c_void_p]
SIZES = [size for size in range(16, 8192, 16) for _ in range(8)]   # 8 a size class: more than glibc's tcache keeps
def dirty_heap(byte):
    blocks = [libc.malloc(size) for size in SIZES]
    for block, size in zip(blocks, SIZES):
        ctypes.memset(block, byte, size)
    for block in blocks:
        libc.free(block)
def serialized(serialize, m, byte):
    dirty_heap(byte)
    return serialize(m).hex()
byte = int(sys.argv[1])
s = load_scenario('standard')
sensors = np.array(s.sensors, dtype=float)
targets = np.array([[3, 10.0, 20.0, 1.0, 0.5], [4, 200.0, 100.0, -1.0, 0.0]])
snap = Snapshot(40, sensors, targets, np.ones((len(sensors), 2), dtype=bool))
msgs = [convert.pose_array(40, sensors), convert.view_markers(40, snap, s.fov, s.obstacles, s.area),
        convert.obstacles_marker(s.obstacles, 40), convert.histogram_msg(40, [1, 2, 0, 0, 0, 0]), convert.clock_msg(40),
        convert.event_msg('end', steps=40, dead=[])]
print(' '.join(serialized(cdr.serialize, m, byte) for m in msgs), '|',
      ' '.join(serialized(serialize_message, m, byte) for m in msgs[:3]))
'''
    outputs = [subprocess.run([sys.executable, '-c', script, str(byte)], capture_output=True, text=True,
                              check=True).stdout.split('|') for byte in (0xA5, 0x5A, 0xC3)]
    assert len({zeroed for zeroed, _ in outputs}) == 1
    assert len({raw for _, raw in outputs}) == 3, 'rclpy zeroes its gaps now: cdr.serialize may be dropped'


def test_bytes_of_another_type_or_length_are_refused_by_the_padding_walk():
    from geometry_msgs.msg import PoseArray
    from visualization_msgs.msg import Marker
    data = serialize_message(convert.pose_array(3, np.array([[1.0, 2.0], [3.0, 4.0]])))
    for bad, cls in [(data[:-8], PoseArray), (data + bytes(9), PoseArray), (data, Marker), (b'\x01' + data[1:], PoseArray),
                     (data[:20] + b'\xff\xff\xff\x7f' + data[24:], PoseArray)]:
        with pytest.raises(ValueError):
            cdr.zero_padding(bad, cls)
