"""What sensors say to each other, and what it costs on the wire.

A `PeerMessage` is the one thing an agent may send to the other agents. On
DDS it travels as a `sensor_msgs/PointCloud2` whose rows are typed records
(`ROW_FIELDS`): one SELF row (sender id, position, goal), then TARGET rows
(target id, position, velocity) and PLAN rows (step offset, waypoint).
The world's observations to the agents use the same rows, plus LIVE rows
naming the peers whose messages the agent must wait for. The
in-process engine does not encode: it charges every message the exact CDR
size of its rows (`wire_size`) and hands it on with the wire's number types
(`engine.transmit`; the round trip through the rows is exact, which the
tests check), so both engines count bandwidth alike and the agents decide
on bit-identical numbers.
"""

import dataclasses
import math

import numpy as np

KIND_SELF, KIND_TARGET, KIND_PLAN, KIND_LIVE = 0, 1, 2, 3
#: Rows only the world's step record holds (`mtd_interfaces.convert.step_record`).
KIND_SEEN, KIND_COMMAND = 4, 5

#: (name, PointField datatype, byte offset): INT32 = 5, FLOAT64 = 8.
ROW_FIELDS = (('kind', 5, 0), ('id', 5, 4), ('x', 8, 8), ('y', 8, 16), ('vx', 8, 24), ('vy', 8, 32))
ROW_DTYPE = np.dtype({'names': [f[0] for f in ROW_FIELDS],
                      'formats': ['<i4', '<i4', '<f8', '<f8', '<f8', '<f8'],
                      'offsets': [f[2] for f in ROW_FIELDS], 'itemsize': 40})
FRAME_ID = 'map'


@dataclasses.dataclass(frozen=True)
class PeerMessage:
    """One sensor's broadcast after step `step`; its peers read it at `step + 1`."""

    sensor_id: int
    step: int
    position: tuple
    goal: tuple = (0.0, 0.0)
    targets: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 5)))
    plan: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))


def _columns(rows):
    """(int32 view (N, 10), float64 view (N, 5)) of rows: ints 0-1 are kind, id; floats 1-4 are x, y, vx, vy."""
    return rows.view('<i4').reshape(-1, 10), rows.view('<f8').reshape(-1, 5)


def encode_rows(msg):
    """The message as a structured array of ROW_DTYPE, SELF row first."""
    targets = np.asarray(msg.targets, dtype=float).reshape(-1, 5)
    plan = np.asarray(msg.plan, dtype=float).reshape(-1, 2)
    nt, n_plan = len(targets), len(plan)
    rows = np.zeros(1 + nt + n_plan, dtype=ROW_DTYPE)
    ints, floats = _columns(rows)
    ints[0, 0:2] = KIND_SELF, msg.sensor_id
    floats[0, 1:5] = msg.position[0], msg.position[1], msg.goal[0], msg.goal[1]
    ints[1:1 + nt, 0] = KIND_TARGET
    ints[1:1 + nt, 1] = targets[:, 0]
    floats[1:1 + nt, 1:5] = targets[:, 1:5]
    ints[1 + nt:, 0] = KIND_PLAN
    ints[1 + nt:, 1] = np.arange(1, n_plan + 1)
    floats[1 + nt:, 1:3] = plan
    return rows


def check_kinds(kinds):
    """Check a peer message's row kinds (a list): its sender row first, then targets and plan points."""
    if not kinds or kinds[0] != KIND_SELF:
        raise ValueError('peer message does not start with its sender row')
    if not set(kinds[1:]) <= _PEER_KINDS:
        raise ValueError('peer message has rows of unknown kind')


_PEER_KINDS = {KIND_TARGET, KIND_PLAN}


def decode_rows(rows, step):
    """Inverse of `encode_rows`; raises ValueError on a malformed message."""
    rows = np.asarray(rows)
    if rows.dtype != ROW_DTYPE:
        raise ValueError('peer message rows have the wrong layout')
    return decode_items(rows.tolist(), step)


def decode_items(items, step):
    """`decode_rows` of the rows as Python tuples (`rows.tolist()`): a peer message holds a few rows, and per-row
    numpy masks cost more than the rows themselves."""
    check_kinds([row[0] for row in items])
    if not all(map(math.isfinite, [v for row in items for v in row[2:]])):
        raise ValueError('peer message has non-finite numbers')
    _, sensor_id, x, y, goal_x, goal_y = items[0]
    targets = np.fromiter([v for row in items if row[0] == KIND_TARGET for v in row[1:]], float).reshape(-1, 5)
    plan = np.fromiter([v for row in items if row[0] == KIND_PLAN for v in row[2:4]], float).reshape(-1, 2)
    return PeerMessage(sensor_id=sensor_id, step=int(step), position=(x, y), goal=(goal_x, goal_y),
                       targets=targets, plan=plan)


def _align(offset, size):
    return offset + (-offset) % size


def pointcloud2_cdr_size(n_rows, frame_id=FRAME_ID, fields=ROW_FIELDS, point_step=40):
    """Serialized size in bytes of a one-row-high PointCloud2, as `ros2 topic bw` counts it.

    XCDR1 little endian: a 4-byte encapsulation header, then every primitive
    aligned to its own size relative to the end of that header. Fast DDS
    pads each serialized sample to a multiple of 4 bytes, and that padded
    length is what a raw subscription (and so `ros2 topic bw`) receives;
    `rclpy.serialization.serialize_message` returns the unpadded length.
    """
    o = 8                                   # header.stamp: int32 sec, uint32 nanosec
    o += 4 + len(frame_id) + 1              # header.frame_id
    o = _align(o, 4) + 8                    # height, width
    o = _align(o, 4) + 4                    # fields: sequence length
    for name, _, _ in fields:
        o = _align(o, 4) + 4 + len(name) + 1
        o = _align(o, 4) + 4                # offset
        o += 1                              # datatype
        o = _align(o, 4) + 4                # count
    o += 1                                  # is_bigendian
    o = _align(o, 4) + 8                    # point_step, row_step
    o = _align(o, 4) + 4 + n_rows * point_step
    o += 1                                  # is_dense
    return _align(4 + o, 4)


_ONE_ROW = pointcloud2_cdr_size(1)


def wire_size(msg):
    """CDR bytes of a PeerMessage as the distributed system sends it (40 bytes a row)."""
    return _ONE_ROW + 40 * (len(msg.targets) + len(msg.plan))
