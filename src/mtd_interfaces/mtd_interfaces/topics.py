"""Every topic of the mtd graph: its name, type and QoS, in one place.

The topic table of docs/distributed.md is written from this module; the nodes, the
recorder and the replayer all take names and profiles from here.
"""

import importlib
import re

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Latched: late joiners (RViz, a recorder started later) still get the one message.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Lockstep traffic: nothing may be lost, and a message sent just before its
#: reader was matched is still delivered (transient local). 100 deep, not 10:
#: a reliable keep-last writer drops what a slow reader has not acknowledged
#: once its history is full, and the evaluator (the busiest reader, which
#: meters every message) lagging 10 samples behind one writer lost a few.
LOCKSTEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: What the lockstep readers keep: everything. A reader that keeps only the
#: last N lets a stranger's flood push a real message out before it is taken
#: (10,000 junk commands did, at N = 1000); keeping all, a full reader makes
#: the writers resend later instead, and every real message still arrives.
LOCKSTEP_IN = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The latched map as read: one real map must survive junk on the same topic.
LATCHED_IN = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Views for people (markers, poses): reliable, volatile.
VIEW = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                  reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: What /clock subscribers with use_sim_time expect to be compatible with.
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                   reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

#: The lockstep entities carry no QoS-event handlers: each handler is one more
#: waitable the executor walks on every spin, and within mtd's own graph the
#: profiles always match. The user-facing topics keep the default warnings.
QUIET_PUB = PublisherEventCallbacks(use_default_callbacks=False)
QUIET_SUB = SubscriptionEventCallbacks(use_default_callbacks=False)

#: 'pkg/msg/Type' or 'pkg/Type', as schemas and .msg dependencies name types.
_TYPE_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/(?:msg/)?([a-zA-Z][a-zA-Z0-9_]*)$')

STEP_NS = 100_000_000          # one world step is 0.1 s of sim time

CLOCK_TOPIC = '/clock'
OBSTACLES = '/mtd/obstacles'
TARGETS = '/mtd/targets'
STEP = '/mtd/step'
SENSOR_POSES = '/mtd/sensor_poses'
MARKERS = '/mtd/markers'
PEERS = '/mtd/peers'
HISTOGRAM = '/mtd/histogram'
EVENTS = '/mtd/events'
JOIN = '/mtd/join'


#: The evaluator's traffic classes (the 'class' of its bandwidth rows): between
#: agents (peer messages), agents to world (commands), world to agents (observations).
AGENT_TO_AGENT = 'agent-to-agent'
AGENT_TO_WORLD = 'agent-to-world'
WORLD_TO_AGENT = 'world-to-agent'
TRAFFIC_CLASSES = (AGENT_TO_AGENT, AGENT_TO_WORLD, WORLD_TO_AGENT)


def observation_topic(sensor_id):
    return f'/mtd/sensor_{sensor_id}/observation'


def command_topic(sensor_id):
    return f'/mtd/sensor_{sensor_id}/cmd'


def stamp_of(step):
    """Sim time of a step as (sec, nanosec)."""
    ns = step * STEP_NS
    return ns // 1_000_000_000, ns % 1_000_000_000


def step_of(stamp):
    """The step a message stamp names, or None when the stamp is not on a step."""
    ns = stamp.sec * 1_000_000_000 + stamp.nanosec
    if ns < 0 or ns % STEP_NS:
        return None
    return ns // STEP_NS


#: (topic or pattern, type, QoS name, publisher, subscribers, what it carries)
TABLE = (
    (CLOCK_TOPIC, 'rosgraph_msgs/msg/Clock', 'CLOCK', 'world', 'RViz, Foxglove (sent only while read)', 'sim time, one tick a step'),
    (OBSTACLES, 'visualization_msgs/msg/Marker', 'LATCHED', 'world', 'agents, evaluator', 'obstacle segments (LINE_LIST, float64)'),
    (TARGETS, 'sensor_msgs/msg/PointCloud2', 'LOCKSTEP', 'world', 'RViz, Foxglove (sent only while read); the bag', 'ground truth: every target in the area (id, x, y, vx, vy)'),
    (observation_topic('<i>'), 'sensor_msgs/msg/PointCloud2', 'LOCKSTEP', 'world', 'agent i; the bag', "sensor i's pose, the targets it sees, the live peers"),
    (command_topic('<i>'), 'geometry_msgs/msg/TwistStamped', 'LOCKSTEP', 'agent i', 'world; the bag', 'displacement for this step (linear.x, linear.y)'),
    (STEP, 'sensor_msgs/msg/PointCloud2', 'LOCKSTEP', 'world', 'evaluator', "the step taken: ground truth, each sensor's pose and what it saw, the commands applied, the live peers (the evaluator rebuilds the bag's observations and commands from it)"),
    (PEERS, 'sensor_msgs/msg/PointCloud2', 'LOCKSTEP', 'agents', 'agents, evaluator', 'peer messages: pose, plan (krishna), target packets (sj)'),
    (HISTOGRAM, 'std_msgs/msg/UInt32MultiArray', 'LOCKSTEP', 'evaluator', 'world (the step is evaluated)', 'data[0] = step, then counts of targets seen by k = 0..S'),
    (SENSOR_POSES, 'geometry_msgs/msg/PoseArray', 'VIEW', 'world', 'RViz, Foxglove (sent only while read)', 'every sensor pose'),
    (MARKERS, 'visualization_msgs/msg/MarkerArray', 'VIEW', 'world', 'RViz, Foxglove (sent only while read)', 'sensors, FOV polygons, targets coloured by k, obstacles, the area'),
    (EVENTS, 'std_msgs/msg/String', 'LOCKSTEP', 'world', 'agents, evaluator', 'run events as JSON: start, agent timeouts, end'),
    (JOIN, 'std_msgs/msg/String', 'LOCKSTEP', 'agents', 'world', "an agent's sealed 'ready' (JSON), once it can answer, then a counted 'alive' beacon twice a second and, after its last command, its 'last' word"),
)

PROFILES = {'CLOCK': CLOCK, 'LATCHED': LATCHED, 'LOCKSTEP': LOCKSTEP, 'VIEW': VIEW}
#: The recorder must keep up with every topic: a volatile reader of depth 10 that
#: falls 10 messages behind (the evaluator is the busiest node) silently drops.
RECORDING_IN = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
READER_PROFILES = {'CLOCK': RECORDING_IN, 'LATCHED': LATCHED_IN, 'LOCKSTEP': LOCKSTEP_IN, 'VIEW': RECORDING_IN}


def graph(n_sensors, readers=False):
    """Every concrete (topic, type, QoS profile) of a run with `n_sensors` sensors.

    The profiles are the publishers' (what a bag records as offered), or with
    `readers` the deeper ones subscribers use.
    """
    profiles = READER_PROFILES if readers else PROFILES
    out = []
    for topic, msg_type, qos, *_ in TABLE:
        if '<i>' in topic:
            out += [(topic.replace('<i>', str(i)), msg_type, profiles[qos]) for i in range(n_sensors)]
        else:
            out.append((topic, msg_type, profiles[qos]))
    return out


def recorded_graph(n_sensors):
    """What a run's bag holds: the whole graph but the start-up handshake (/mtd/join), which is no part of a run,
    and the step records, whose content the bag holds as the messages they stand for."""
    return [g for g in graph(n_sensors) if g[0] not in (JOIN, STEP)]


def split_type(msg_type):
    """('pkg', 'Type') of 'pkg/msg/Type' or 'pkg/Type'; ValueError for anything else."""
    match = _TYPE_NAME.match(msg_type)
    if not match:
        raise ValueError(f'not a ROS 2 message type name: {msg_type!r}')
    return match.group(1), match.group(2)


def message_class(msg_type):
    """The Python class of 'pkg/msg/Type' (or 'pkg/Type'); ValueError names what is missing.

    The name is checked first: it may come from a bag, and a bag may be hostile.
    """
    package, name = split_type(msg_type)
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'no Python message class for {msg_type}: {exc}') from None
