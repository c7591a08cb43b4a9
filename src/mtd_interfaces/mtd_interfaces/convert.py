"""Between common_interfaces messages and the core's arrays, exactly and defensively.

The lockstep messages travel as serialized CDR (`cdr.py`): encoders return
bytes to publish, decoders take the bytes a raw subscription hands over.
Every decoder checks what it is given and raises `MessageError` with one
line, so a node can drop a malformed or hostile message and say why,
instead of crashing or acting on garbage.
"""

import json

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseArray
from rosgraph_msgs.msg import Clock
from std_msgs.msg import ColorRGBA, MultiArrayDimension, String, UInt32MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from mtd_core import geometry
from mtd_core.packets import (
    FRAME_ID,
    KIND_COMMAND,
    KIND_LIVE,
    KIND_SEEN,
    KIND_SELF,
    KIND_TARGET,
    ROW_DTYPE,
    ROW_FIELDS,
    check_kinds,
    decode_items,
    encode_rows,
)
from mtd_core.world import Snapshot

from . import cdr, topics
from .topics import stamp_of, step_of


class MessageError(ValueError):
    """A message that does not say what its topic promises."""


def _stamp(header, step):
    header.stamp.sec, header.stamp.nanosec = stamp_of(step)
    header.frame_id = FRAME_ID


def _step(header):
    step = step_of(header.stamp)
    if step is None:
        raise MessageError(f'stamp {header.stamp.sec}.{header.stamp.nanosec:09d} is not on a world step')
    return step


def cloud_rows(data):
    """(step, rows) of serialized PointCloud2 bytes in the mtd row layout."""
    fast = cdr.decode_cloud(data)
    if fast is None:
        try:
            return cloud_to_rows(cdr.slow_cloud(data))
        except ValueError as exc:
            raise MessageError(str(exc)) from None
    sec, nanosec, rows = fast
    step = step_of(_Stamp(sec, nanosec))
    if step is None:
        raise MessageError(f'stamp {sec}.{nanosec:09d} is not on a world step')
    if not np.isfinite(_values(rows)).all():
        raise MessageError('point cloud holds non-finite numbers')
    return step, rows


def cloud_items(data):
    """(step, rows as (kind, id, x, y, vx, vy) tuples) of serialized PointCloud2 bytes in the mtd row layout.

    What `cloud_rows` checks, and its rows as `tolist` gives them, for the
    decoders that walk a message's rows in Python.
    """
    fast = cdr.decode_cloud_items(data)
    if fast is None:
        step, rows = cloud_rows(data)
        return step, rows.tolist()
    sec, nanosec, items, values = fast
    step = step_of(_Stamp(sec, nanosec))
    if step is None:
        raise MessageError(f'stamp {sec}.{nanosec:09d} is not on a world step')
    if not np.isfinite(values).all():
        raise MessageError('point cloud holds non-finite numbers')
    return step, items


def _values(rows):
    """The (n, 4) float64 x, y, vx, vy of contiguous `rows`, as a view (no copy)."""
    return rows.view(np.uint8).reshape(len(rows), ROW_DTYPE.itemsize)[:, _VALUES_AT:].view('<f8')


#: Where x, y, vx, vy start in a row: four float64 in a row, to its end.
_VALUES_AT = ROW_DTYPE.fields['x'][1]
if [ROW_DTYPE.fields[name][1] for name in ('x', 'y', 'vx', 'vy')] != [_VALUES_AT + 8 * k for k in range(4)] \
        or ROW_DTYPE.itemsize != _VALUES_AT + 32:
    raise ImportError('mtd_interfaces.convert: the row layout no longer ends in x, y, vx, vy')


class _Stamp:
    __slots__ = ('sec', 'nanosec')

    def __init__(self, sec, nanosec):
        self.sec, self.nanosec = sec, nanosec


def _cloud_bytes(rows, step):
    return cdr.encode_cloud(rows, *stamp_of(step))


def cloud_to_rows(msg):
    """(step, rows) of a PointCloud2 message object in the mtd row layout."""
    layout = tuple((f.name, f.datatype, f.offset, f.count) for f in msg.fields)
    if layout != tuple((n, d, o, 1) for n, d, o in ROW_FIELDS):
        raise MessageError('point cloud fields are not the mtd row layout (kind, id, x, y, vx, vy)')
    if msg.is_bigendian or msg.point_step != ROW_DTYPE.itemsize:
        raise MessageError('point cloud is big-endian or has the wrong point_step')
    n = msg.height * msg.width
    if len(msg.data) != n * ROW_DTYPE.itemsize or msg.row_step != msg.width * msg.point_step:
        raise MessageError(f'point cloud data holds {len(msg.data)} bytes, not {n} rows')
    rows = np.frombuffer(bytes(msg.data), dtype=ROW_DTYPE)
    values = np.column_stack([rows['x'], rows['y'], rows['vx'], rows['vy']])
    if not np.isfinite(values).all():
        raise MessageError('point cloud holds non-finite numbers')
    return _step(msg.header), rows


def targets_cloud(step, targets):
    rows = np.zeros(len(targets), dtype=ROW_DTYPE)
    _fill_targets(rows, targets)
    return _cloud_bytes(rows, step)


def _fill_targets(rows, targets):
    rows['kind'] = KIND_TARGET
    rows['id'] = targets[:, 0]
    rows['x'], rows['y'], rows['vx'], rows['vy'] = targets[:, 1], targets[:, 2], targets[:, 3], targets[:, 4]


def _targets_of(rows):
    """(N, 5) id, x, y, vx, vy of the TARGET rows."""
    t = rows[rows['kind'] == KIND_TARGET]
    targets = np.empty((len(t), 5))
    targets[:, 0] = t['id']
    targets[:, 1:] = _values(t)
    return targets


def decode_targets(data):
    step, rows = cloud_rows(data)
    if (rows['kind'] != KIND_TARGET).any():
        raise MessageError('target cloud holds rows that are not targets')
    return step, _targets_of(rows)


def observation_cloud(step, sensor_id, position, targets, live_peers):
    """What sensor `sensor_id` gets at `step`: its pose, what it sees, whom to wait for."""
    rows = [(KIND_SELF, sensor_id, position[0], position[1], 0.0, 0.0)]
    rows += [(KIND_TARGET, int(t[0]), t[1], t[2], t[3], t[4]) for t in np.asarray(targets).tolist()]
    rows += [(KIND_LIVE, j, 0.0, 0.0, 0.0, 0.0) for j in live_peers]
    return _cloud_bytes(np.array(rows, dtype=ROW_DTYPE), step)


def decode_observation(data):
    """(step, sensor_id, position, targets, live_peers) of an observation cloud."""
    step, items = cloud_items(data)
    kinds = [row[0] for row in items]
    if not kinds or kinds[0] != KIND_SELF or KIND_SELF in kinds[1:]:
        raise MessageError('observation must start with exactly one sensor row')
    if not set(kinds[1:]) <= _OBSERVATION_KINDS:
        raise MessageError('observation holds rows of unknown kind')
    _, sensor_id, x, y, _, _ = items[0]
    targets = np.fromiter([v for row in items if row[0] == KIND_TARGET for v in row[1:]], float).reshape(-1, 5)
    live = tuple(row[1] for row in items if row[0] == KIND_LIVE)
    return step, sensor_id, np.array((x, y)), targets, live


_OBSERVATION_KINDS = {KIND_TARGET, KIND_LIVE}


def peer_cloud(message):
    return _cloud_bytes(encode_rows(message), message.step)


def decode_peer(data):
    step, items = cloud_items(data)
    try:
        return decode_items(items, step)
    except ValueError as exc:
        raise MessageError(str(exc)) from None


def peer_sender(data):
    """(step, sensor_id) of peer message bytes, checked as `decode_peer` checks them, without building the message.

    What the evaluator needs of a peer message it meters and records as sent.
    """
    step, items = cloud_items(data)
    try:
        check_kinds([row[0] for row in items])
    except ValueError as exc:
        raise MessageError(str(exc)) from None
    return step, items[0][1]


def step_record(snapshot, commands, answered_last):
    """The world's record of a step once it is taken: everything the evaluator needs of it, in one message.

    Rows, in this order: the ground truth (TARGET rows); per sensor, in id
    order, a SELF row (its pose) followed by one SEEN row per target it saw
    (id = the target's id, in ground-truth order); a COMMAND row (x, y = the
    displacement applied) per sensor whose command the step took; a LIVE
    row per peer named in this step's observations (those that answered the
    step before). From it the evaluator rebuilds, byte for byte, the
    observations and commands of the step (`record_messages`) instead of
    hearing 2 S messages.
    """
    targets = [(KIND_TARGET, int(t[0]), t[1], t[2], t[3], t[4]) for t in snapshot.targets.tolist()]
    rows = list(targets)
    for i, (position, seen) in enumerate(zip(snapshot.sensors.tolist(), snapshot.seen.tolist())):
        rows.append((KIND_SELF, i, position[0], position[1], 0.0, 0.0))
        rows += [(KIND_SEEN, target[1], 0.0, 0.0, 0.0, 0.0) for target, saw in zip(targets, seen) if saw]
    rows += [(KIND_COMMAND, i, float(commands[i][0]), float(commands[i][1]), 0.0, 0.0) for i in sorted(commands)]
    rows += [(KIND_LIVE, j, 0.0, 0.0, 0.0, 0.0) for j in answered_last]
    return _cloud_bytes(np.array(rows, dtype=ROW_DTYPE), snapshot.step)


#: The place of each row kind in a step record, in the order its rows must come.
_RECORD_PLACE = {KIND_TARGET: 0, KIND_SELF: 1, KIND_SEEN: 1, KIND_COMMAND: 2, KIND_LIVE: 3}


def decode_step_record(data, n_sensors):
    """(Snapshot, commands {sensor: (dx, dy)}, answered_last) of step record bytes, checked row by row.

    Read as Python tuples (`tolist`): a record holds a few dozen rows, fewer
    than the numpy calls that checking them as arrays took.
    """
    step, items = cloud_items(data)
    places = [_RECORD_PLACE.get(row[0], -1) for row in items]
    if -1 in places or any(b < a for a, b in zip(places, places[1:])):
        raise MessageError('step record rows are not targets, sensors with what they saw, commands, live peers')
    n_targets = places.count(0)
    truth = items[:n_targets]
    index_of = {row[1]: k for k, row in enumerate(truth)}
    if len(index_of) != n_targets:
        raise MessageError('step record names a target twice')
    selves = [k for k, row in enumerate(items) if row[0] == KIND_SELF]
    if len(selves) != n_sensors or [items[k][1] for k in selves] != list(range(n_sensors)):
        raise MessageError(f'step record must hold sensors 0..{n_sensors - 1} in order')
    if n_sensors and selves[0] != n_targets:
        raise MessageError('step record has what a sensor saw before the sensor')
    seen_sensor, seen_target = [], []
    sensor, last = -1, -1
    for kind, target_id, *_ in items[n_targets:]:
        if kind == KIND_SELF:
            sensor, last = sensor + 1, -1
        elif kind == KIND_SEEN:
            where = index_of.get(target_id)
            if sensor < 0 or where is None or where <= last:
                raise MessageError('step record: a sensor sees targets not in the ground truth, or out of order')
            last = where
            seen_sensor.append(sensor)
            seen_target.append(where)
    seen = np.zeros((n_sensors, n_targets), dtype=bool)
    seen[seen_sensor, seen_target] = True
    targets = np.fromiter([v for row in truth for v in row[1:]], float).reshape(-1, 5)
    sensors = np.fromiter([v for k in selves for v in items[k][2:4]], float).reshape(-1, 2)
    command_rows = [row for row in items if row[0] == KIND_COMMAND]
    command_ids = [row[1] for row in command_rows]
    live = tuple(row[1] for row in items if row[0] == KIND_LIVE)
    if any(not 0 <= i < n_sensors for i in command_ids + list(live)) or len(set(command_ids)) != len(command_ids) \
            or len(set(live)) != len(live):
        raise MessageError('step record names a sensor twice or one the run does not have')
    displacements = np.fromiter([v for row in command_rows for v in row[2:4]], float).reshape(-1, 2)
    commands = dict(zip(command_ids, displacements))
    return Snapshot(step, sensors, targets, seen), commands, live


def record_messages(snapshot, commands, answered_last, scenario, marker_period):
    """(topic, bytes) of everything the world published or heard at a step, rebuilt from its step record.

    The same converters build them as the world and the agents do, so the
    evaluator's bag and meter get the bytes that travelled, and `mtd sim
    --bag` writes the same.
    """
    return step_messages(snapshot, answered_last, scenario, marker_period) + command_messages(snapshot.step, commands)


def command_messages(step, commands):
    """(topic, bytes) of the commands {sensor: displacement} of a step, as the agents sent them."""
    return [(topics.command_topic(i), command_msg(step, i, commands[i])) for i in sorted(commands)]


def clock_msg(step):
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = stamp_of(step)
    return clock


def observation_messages(snapshot, answered_last):
    """(topic, bytes) of each sensor's observation: its pose, what it sees, the peers that answered the step before."""
    step = snapshot.step
    return [(topics.observation_topic(i),
             observation_cloud(step, i, position, snapshot.visible_targets(i), [j for j in answered_last if j != i]))
            for i, position in enumerate(snapshot.sensors)]


def observation_sizes(snapshot, answered_last):
    """(topic, len(bytes)) of each observation `observation_messages` builds, from the row counts alone."""
    answered = set(answered_last)
    return [(topics.observation_topic(i), cdr.cloud_size(1 + seen + len(answered) - (i in answered)))
            for i, seen in enumerate(snapshot.seen.sum(axis=1).tolist())]


#: What the world publishes at a step besides the observations, for viewers and the bag.
VIEW_TOPICS = (topics.CLOCK_TOPIC, topics.TARGETS, topics.SENSOR_POSES, topics.MARKERS)


def view_messages(snapshot, scenario, marker_period, wanted=VIEW_TOPICS):
    """(topic, bytes) of /clock, the ground truth, the poses and, every `marker_period` steps, the markers.

    Only the topics in `wanted` are built: the world builds what somebody
    reads. The bytes are zero-padded (`cdr.serialize`): the world, the
    evaluator and `mtd sim --bag` write the same bytes for the same step.
    """
    step = snapshot.step
    builders = {topics.CLOCK_TOPIC: lambda: cdr.serialize(clock_msg(step)),
                topics.TARGETS: lambda: targets_cloud(step, snapshot.targets),
                topics.SENSOR_POSES: lambda: cdr.serialize(pose_array(step, snapshot.sensors))}
    if marker_period > 0 and step % marker_period == 0:
        builders[topics.MARKERS] = lambda: cdr.serialize(
            view_markers(step, snapshot, scenario.fov, scenario.obstacles, scenario.area))
    return [(topic, build()) for topic, build in builders.items() if topic in wanted]


def step_messages(snapshot, answered_last, scenario, marker_period):
    """(topic, bytes) of all the world publishes at a step: the views, then the observations.

    The evaluator rebuilds them from the world's step record and `mtd sim
    --bag` builds them from the engine's snapshot, so both bags hold the
    messages the world published, in the same order.
    """
    return view_messages(snapshot, scenario, marker_period) + observation_messages(snapshot, answered_last)


def command_msg(step, sensor_id, displacement):
    """TwistStamped bytes: the displacement in linear.x, linear.y, stamped with the step."""
    return cdr.encode_twist(*stamp_of(step), f'sensor_{sensor_id}', float(displacement[0]), float(displacement[1]))


def decode_command(data):
    """(step, displacement) of command bytes; non-finite commands are refused."""
    try:
        sec, nanosec, values = cdr.decode_twist(data)
    except ValueError as exc:
        raise MessageError(str(exc)) from None
    step = step_of(_Stamp(sec, nanosec))
    if step is None:
        raise MessageError(f'stamp {sec}.{nanosec:09d} is not on a world step')
    if not all(np.isfinite(values)):
        raise MessageError('command holds non-finite numbers')
    return step, np.array(values[:2])


def histogram_msg(step, counts):
    """data[0] is the step (the layout's data_offset), then counts for k = 0 .. S."""
    msg = UInt32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='k', size=len(counts), stride=len(counts))]
    msg.layout.data_offset = 1
    msg.data = [int(step)] + [int(c) for c in counts]
    return msg


def decode_histogram(msg):
    if msg.layout.data_offset != 1 or len(msg.layout.dim) != 1 or len(msg.data) != 1 + msg.layout.dim[0].size:
        raise MessageError('histogram layout is not [step, counts k = 0..S]')
    data = np.asarray(msg.data, dtype=np.int64)
    return int(data[0]), data[1:]


def event_msg(event, **fields):
    """A run event ('start', 'timeout', 'end') as the JSON object /mtd/events carries."""
    return String(data=json.dumps({'event': event, **fields}))


def _is_int(value):
    return isinstance(value, int) and not isinstance(value, bool)


def decode_event(msg):
    """The run event of a String, as a dict, checked as far as its readers rely on it."""
    try:
        event = json.loads(msg.data)
    except (ValueError, RecursionError):   # RecursionError: nesting deeper than the interpreter's stack
        raise MessageError('event is not JSON') from None
    if not isinstance(event, dict) or not isinstance(event.get('event'), str):
        raise MessageError('event is not a JSON object with an "event" name')
    dead = event.get('dead', [])
    if not isinstance(dead, list) or not all(_is_int(s) for s in dead):
        raise MessageError("event's 'dead' is not a list of sensor ids")
    if 'sensor' in event and not _is_int(event['sensor']):
        raise MessageError("event's 'sensor' is not a sensor id")
    return event


def obstacles_marker(segments, step=0):
    """The obstacle map as a LINE_LIST, stamped with the first step it serves."""
    msg = Marker()
    _stamp(msg.header, step)
    msg.ns, msg.id, msg.type, msg.action = 'obstacles', 0, Marker.LINE_LIST, Marker.ADD
    msg.pose.orientation.w = 1.0
    msg.scale.x = 2.0
    msg.color = ColorRGBA(r=0.1, g=0.1, b=0.1, a=1.0)
    msg.points = [Point(x=float(x), y=float(y)) for seg in segments for x, y in (seg[0:2], seg[2:4])]
    return msg


def decode_obstacles(msg):
    if msg.type != Marker.LINE_LIST or len(msg.points) % 2:
        raise MessageError('obstacles must be a LINE_LIST marker with an even number of points')
    coords = np.array([(p.x, p.y) for p in msg.points], dtype=float).reshape(-1, 4)
    if not np.isfinite(coords).all():
        raise MessageError('obstacles hold non-finite numbers')
    return geometry.as_segments(coords)


def pose_array(step, sensors):
    msg = PoseArray()
    _stamp(msg.header, step)
    for x, y in sensors:
        pose = Pose()
        pose.position.x, pose.position.y = float(x), float(y)
        pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


#: A target's colour by how many sensors see it: 0 grey, 1 orange, 2 yellow, 3 or more green.
K_COLOURS = ((0.55, 0.55, 0.55), (0.95, 0.45, 0.1), (0.9, 0.85, 0.1), (0.1, 0.75, 0.25))


def view_markers(step, snapshot, fov, obstacles, area):
    """Sensors, their visible FOV polygons, targets coloured by k (`K_COLOURS`), obstacles and the area's outline."""
    stamp = stamp_of(step)
    out = MarkerArray()

    def marker(ns, mid, kind, scale, color):
        m = Marker()
        m.header.frame_id = FRAME_ID
        m.header.stamp.sec, m.header.stamp.nanosec = stamp
        m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = scale
        m.color = ColorRGBA(r=color[0], g=color[1], b=color[2], a=1.0)
        out.markers.append(m)
        return m

    sensors = marker('sensors', 0, Marker.SPHERE_LIST, 8.0, (0.1, 0.3, 0.9))
    sensors.points = [Point(x=float(x), y=float(y)) for x, y in snapshot.sensors]
    targets = marker('targets', 0, Marker.SPHERE_LIST, 4.0, (0.9, 0.2, 0.1))
    targets.points = [Point(x=float(t[1]), y=float(t[2])) for t in snapshot.targets]
    k_colours = [ColorRGBA(r=r, g=g, b=b, a=1.0) for r, g, b in K_COLOURS]
    targets.colors = [k_colours[min(int(k), len(k_colours) - 1)] for k in snapshot.seen.sum(axis=0)]
    for i, pos in enumerate(snapshot.sensors):
        fov_line = marker('fov', i, Marker.LINE_LIST, 1.0, (0.2, 0.6, 0.2))
        region = geometry.visible_region(pos, fov, obstacles)
        polygons = getattr(region, 'geoms', [region])
        for poly in polygons:
            ring = list(poly.exterior.coords)
            for a, b in zip(ring[:-1], ring[1:]):
                fov_line.points += [Point(x=a[0], y=a[1]), Point(x=b[0], y=b[1])]
    obstacle_marker = obstacles_marker(obstacles)
    obstacle_marker.header.stamp.sec, obstacle_marker.header.stamp.nanosec = stamp
    out.markers.append(obstacle_marker)
    outline = marker('area', 0, Marker.LINE_STRIP, 1.0, (0.3, 0.3, 0.3))
    outline.points = [Point(x=float(x), y=float(y)) for x, y in ((0, 0), (area, 0), (area, area), (0, area), (0, 0))]
    return out
