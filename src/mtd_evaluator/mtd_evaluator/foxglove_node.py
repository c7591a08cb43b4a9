"""The Foxglove bridge: a live run on the Foxglove WebSocket protocol (`mtd launch --foxglove`).

It listens to the served topics (`live_view.SERVED`) and hands their bytes
to a `LiveView`. The views (/clock, poses, markers) carry no seal and go out
as they come; every sealed message (histogram, peers, obstacles, events) is
opened with the run key first, and only the bytes as sealed, the bytes the
bag records, are served: a message whose seal fails, or a sealed step heard
again, is dropped and counted, as the evaluator does.

It takes no part in the lockstep: nothing waits for it and it waits for
nothing. It reads a topic only while some Foxglove client is subscribed to
it (and /clock while any is), so a bridge nobody watches costs the run
nothing but the latched obstacle map, which it always keeps. Its readers
are best effort (a writer never waits for them to acknowledge), but for
that map, and it runs at nice 10 (`yield_the_cpu`): below the run's
processes, so on a busy machine the view loses messages before the lockstep
loses much time, but never starved of the CPU it needs to follow the run.
Messages go out at the sim time of the last /clock tick heard.
"""

import os
import sys
from functools import partial

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_msgs.msg import String, UInt32MultiArray

from mtd_core.scenario import load_scenario
from mtd_interfaces import auth, cdr, convert, topics
from mtd_interfaces.live_view import DEFAULT_HOST, DEFAULT_PORT, LiveView, served_types
from mtd_interfaces.node_main import run_node

#: Keeps the last 100 and never makes a writer wait.
WATCHING = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)
#: The obstacle map is published once, latched: reliable and transient local, or a late reader never has it.
LATCHED_WATCHING = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Seconds between two looks at what the Foxglove clients are subscribed to.
FOLLOW_PERIOD = 0.2
#: Who may seal what; the seal of a histogram is in its first dimension label.
SEALED = {topics.HISTOGRAM: (auth.EVALUATOR, auth.FIRST_LABEL_AT), topics.OBSTACLES: (auth.WORLD, auth.HEADER_FRAME_AT),
          topics.PEERS: (None, auth.HEADER_FRAME_AT)}


class FoxgloveBridge(Node):

    def __init__(self):
        super().__init__('mtd_foxglove')
        scenario = load_scenario(self.declare_parameter('scenario', 'standard').value)
        host = self.declare_parameter('host', DEFAULT_HOST).value
        port = self.declare_parameter('port', DEFAULT_PORT).value
        self.key = auth.RunKey.from_file(self.declare_parameter('run_key_file', '').value)
        self.sensors = {auth.sensor_name(i) for i in range(scenario.n_sensors)}
        self.dropped = auth.DropCounter(self.get_logger())
        self.heard = {}              # (topic, sender) -> the last step served from it
        self.sim_ns = 0
        self.finished = Future()     # never done: the bridge serves until it is stopped
        self.types = served_types()
        self.view = LiveView(host, port, self.types, name='mtd live run')
        self.subs = {}
        self.follow_clients()
        self.timer = self.create_timer(FOLLOW_PERIOD, self.follow_clients, clock=Clock(clock_type=ClockType.STEADY_TIME))
        yield_the_cpu()
        self.get_logger().info(f'serving Foxglove on ws://{host}:{self.view.port}')

    def follow_clients(self):
        """Read what some client is subscribed to (with /clock, for the time) and the obstacle map; nothing else."""
        wanted = self.view.subscribed()
        if wanted:
            wanted.add(topics.CLOCK_TOPIC)
        wanted.add(topics.OBSTACLES)
        for topic in wanted - self.subs.keys():
            self.subs[topic] = self.create_subscription(
                topics.message_class(self.types[topic]), topic, partial(self.on_raw, topic),
                LATCHED_WATCHING if topic == topics.OBSTACLES else WATCHING, raw=True, event_callbacks=topics.QUIET_SUB)
        for topic in self.subs.keys() - wanted:
            self.destroy_subscription(self.subs.pop(topic))
        self.view.resend_latched()

    def on_raw(self, topic, data):
        if topic == topics.CLOCK_TOPIC:
            self.sim_ns = max(self.sim_ns, cdr.read_stamp_ns(data) or 0)
        elif topic in SEALED or topic == topics.EVENTS:
            data = self.opened(topic, data)
            if data is None:
                return
        self.view.log(topic, data, self.sim_ns)

    def opened(self, topic, data):
        """The bytes as sealed, or None (dropped and counted): a bad or foreign seal, a step heard again."""
        claimed = '?'
        try:
            if topic == topics.EVENTS:
                text = self.key.open_event(deserialize_message(data, String).data)
                return cdr.serialize(String(data=text))
            sender, at = SEALED[topic]
            claimed, inner = self.key.open(data, topic, at=at, sender=sender)
            if topic == topics.PEERS and claimed not in self.sensors:
                raise auth.SealError(auth.WRONG_SENDER, f'sealed by {claimed}, not a sensor of the run', claimed)
            step = self.step_of(topic, inner)
        except auth.SealError as exc:
            self.dropped.add(topic, exc.sender, exc.kind, str(exc))
            return None
        except (ValueError, RuntimeError) as exc:   # bytes rclpy cannot deserialize (RMWError), a bad stamp or layout
            self.dropped.add(topic, claimed, auth.MALFORMED, str(exc))
            return None
        if step <= self.heard.get((topic, claimed), -1):
            self.dropped.add(topic, claimed, auth.STALE, f'step {step} again')
            return None
        self.heard[(topic, claimed)] = step
        return inner

    @staticmethod
    def step_of(topic, data):
        """The step a sealed message speaks for: a histogram's data[0], a peer message's stamp, the map's 0."""
        if topic == topics.OBSTACLES:
            return 0
        if topic == topics.HISTOGRAM:
            return convert.decode_histogram(deserialize_message(data, UInt32MultiArray))[0]
        ns = cdr.read_stamp_ns(data)
        if ns is None or ns % topics.STEP_NS:
            raise ValueError('its stamp is not on a world step')
        return ns // topics.STEP_NS

    def destroy_node(self):
        self.view.close()
        for row in self.dropped.rows():     # printed: on Ctrl-C the context (and so /rosout) is gone by now
            print(f'mtd_foxglove: dropped {row["count"]} message(s) on {row["topic"]} claimed by {row["writer"]}: '
                  f'{row["kind"]}', file=sys.stderr)
        super().destroy_node()


#: The bridge's nice value: below the run's processes, never starved by them.
BRIDGE_NICE = 10


def yield_the_cpu():
    """Give way to the run's processes: every thread at nice BRIDGE_NICE.

    Nice is a thread's, inherited by the threads it makes: this is called
    before the node is made and again once it is (numpy's and the server's
    threads exist from their imports and its start). SCHED_IDLE, tried
    first, starves the bridge outright on a machine the run keeps busy: in
    fresh-clone test runs on 2 cores it matched the evaluator's histograms
    after a 150-step run had ended, and the world's markers at its last
    steps. At nice 10 a watched launch on one shared core ran 0.90 of the
    unwatched rate, against 0.94 under SCHED_IDLE, within the runs' spread
    (docs/benchmarks.md).
    """
    for task in os.listdir('/proc/self/task'):
        try:
            os.setpriority(os.PRIO_PROCESS, int(task), BRIDGE_NICE)
        except OSError:
            pass


def main(args=None):
    yield_the_cpu()
    run_node(FoxgloveBridge, 'mtd_foxglove', args)


if __name__ == '__main__':
    main()
