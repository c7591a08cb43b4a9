"""The middleware's lockstep floors, one process per node, no algorithm in them.

`bare_rate()`: a world ticks std_msgs/UInt64, N agents echo it back
(reliable, SingleThreadedExecutor): the oldest, smallest shape of the
lockstep. Returns ticks per second.

`floor_rate()`: mtd's own deliveries, on mtd's executor, QoS and Fast DDS
profile (`node_main.run_nodes`, `topics.LOCKSTEP`, `topics.LOCKSTEP_IN`),
with messages of mtd's sizes and types, sent and read raw as mtd's nodes
do, and nothing else: no codec, no seal, no timer once the run has started.
Per step t the world sends N observations; each agent, once it holds its
observation of t and every peer's message of t - 1, sends its peer message
on the one peer topic (read by every agent and the evaluator) and its
command; once every command of t is in and the evaluator has answered
t - 1, the world sends the step record of t to the evaluator, which answers
with a histogram, and the world sends the observations of t + 1. Nobody
starts before every reader of every topic has matched its writers.
Returns the steps per second of the steps after `warmup`.

    .venv/bin/python benchmarks/pingpong.py [--floor parker|sj|krishna] [--steps 1200] [--warmup 200]
"""

import argparse
import os
import struct
import sys
import tempfile
import time

import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String, UInt32MultiArray, UInt64

from mtd_interfaces import topics
from mtd_interfaces.node_main import run_nodes

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class PingWorld(Node):
    def __init__(self, agents, ticks):
        super().__init__('ping_world')
        self.agents, self.ticks = agents, ticks
        self.pub = self.create_publisher(UInt64, '/ping/tick', QOS)
        self.subs = [self.create_subscription(UInt64, f'/ping/reply_{i}', self.on_reply, QOS) for i in range(agents)]
        self.tick = None
        self.replies = 0
        self.timer = self.create_timer(0.05, self.maybe_start)
        self.done_at = None

    def maybe_start(self):
        matched = all(s.get_publisher_count() for s in self.subs) and self.pub.get_subscription_count() >= self.agents
        if self.tick is None and matched:
            time.sleep(0.5)
            self.tick, self.start = 0, time.monotonic()
            self.pub.publish(UInt64(data=0))

    def on_reply(self, msg):
        if msg.data != self.tick:
            return
        self.replies += 1
        if self.replies == self.agents:
            self.replies = 0
            self.tick += 1
            if self.tick == self.ticks:
                self.done_at = time.monotonic()
                return
            self.pub.publish(UInt64(data=self.tick))


class PingAgent(Node):
    def __init__(self, i):
        super().__init__(f'ping_agent_{i}')
        self.pub = self.create_publisher(UInt64, f'/ping/reply_{i}', QOS)
        self.sub = self.create_subscription(UInt64, '/ping/tick', lambda m: self.pub.publish(m), QOS)


def bare_rate(agents=5, ticks=2000, on_start=None):
    """Ticks/s of the bare lockstep; `on_start(procs)` is called once its processes are started."""
    from mtd_bringup.processes import DomainLease, ProcessGroup, isolated_env
    with DomainLease() as lease, tempfile.TemporaryDirectory() as tmp:
        procs = ProcessGroup(isolated_env(lease.domain_id), tmp)
        out = os.path.join(tmp, 'rate')
        try:
            for i in range(agents):
                procs.start(f'agent_{i}', [sys.executable, __file__, 'agent', str(i)])
            procs.start('world', [sys.executable, __file__, 'world', str(agents), str(ticks), out])
            if on_start is not None:
                on_start(procs)
            if not procs.wait(['world'], 300):
                raise RuntimeError('the ping-pong did not finish')
        finally:
            procs.stop()
        with open(out) as f:
            return float(f.read())


#: Mean sealed CDR bytes of each lockstep message of a standard-scenario launch at 1f406bc (600 warm-up and 400
#: measured steps, seed 1; the observations, peer messages, commands and histograms from its bag, each with its seal,
#: the step record from the rows it holds): observation, peer message, command, step record, histogram.
SIZES = {'parker': (424, 264, 124, 1253, 100), 'sj': (480, 332, 124, 1997, 100), 'krishna': (455, 504, 124, 1193, 100)}
FLOOR_PEERS = '/floor/peers'
FLOOR_STEP = '/floor/step'
FLOOR_HISTOGRAM = '/floor/histogram'
FLOOR_JOIN = '/floor/join'
_HEAD = struct.Struct('<4sII')          # CDR encapsulation, then step and sender where a header's stamp would be
_CDR = b'\0\1\0\0'


def floor_observation(i):
    return f'/floor/sensor_{i}/observation'


def floor_command(i):
    return f'/floor/sensor_{i}/cmd'


def payload(step, sender, size):
    return _HEAD.pack(_CDR, step, sender) + bytes(size - _HEAD.size)


def read_head(data):
    """(step, sender) of a floor message."""
    return _HEAD.unpack_from(data)[1:]


class FloorNode(Node):
    """Lockstep publishers and raw readers as mtd's nodes make them; joins once every reader it needs has matched."""

    def __init__(self, name):
        super().__init__(name)
        self.finished = Future()
        self.join_pub = self.create_publisher(String, FLOOR_JOIN, topics.LOCKSTEP, event_callbacks=topics.QUIET_PUB)
        self.join_timer = self.create_timer(0.05, self.join_when_matched)

    def pub(self, msg_type, topic):
        return self.create_publisher(msg_type, topic, topics.LOCKSTEP, event_callbacks=topics.QUIET_PUB)

    def sub(self, msg_type, topic, callback):
        return self.create_subscription(msg_type, topic, callback, topics.LOCKSTEP_IN, raw=True,
                                        event_callbacks=topics.QUIET_SUB)

    def join_when_matched(self):
        if self.matched():
            self.destroy_timer(self.join_timer)
            self.join_pub.publish(String(data=self.get_name()))


class FloorWorld(FloorNode):
    def __init__(self, n, steps, warmup, sizes):
        super().__init__('floor_world')
        self.n, self.steps, self.warmup = n, steps, warmup
        self.observation_size, _, _, self.step_size, _ = sizes
        self.observation_pubs = [self.pub(PointCloud2, floor_observation(i)) for i in range(n)]
        self.command_subs = [self.sub(TwistStamped, floor_command(i), self.on_command) for i in range(n)]
        self.step_pub = self.pub(PointCloud2, FLOOR_STEP)
        self.histogram_sub = self.sub(UInt32MultiArray, FLOOR_HISTOGRAM, self.on_histogram)
        self.join_sub = self.create_subscription(String, FLOOR_JOIN, self.on_join, topics.LOCKSTEP_IN,
                                                 event_callbacks=topics.QUIET_SUB)
        self.joined = set()
        self.step, self.commands, self.evaluated = None, 0, -1
        self.clock = {}

    def matched(self):
        return (all(p.get_subscription_count() >= 1 for p in self.observation_pubs)
                and all(s.get_publisher_count() >= 1 for s in self.command_subs)
                and self.step_pub.get_subscription_count() >= 1 and self.histogram_sub.get_publisher_count() >= 1
                and self.join_sub.get_publisher_count() >= self.n + 2)

    def join_when_matched(self):
        """The world starts the run once it and every other node have matched all their readers and writers."""
        if self.matched() and len(self.joined) == self.n + 1:
            self.destroy_timer(self.join_timer)
            self.step = 0
            self.publish_step()

    def on_join(self, msg):
        self.joined.add(msg.data)

    def publish_step(self):
        if self.step in (self.warmup, self.steps):
            self.clock[self.step] = time.monotonic()
        if self.step == self.steps:
            self.finished.set_result(True)
            return
        self.commands = 0
        for i, pub in enumerate(self.observation_pubs):
            pub.publish(payload(self.step, i, self.observation_size))

    def on_command(self, data):
        if read_head(data)[0] == self.step:
            self.commands += 1
            self.try_advance()

    def on_histogram(self, data):
        self.evaluated = read_head(data)[0]
        self.try_advance()

    def try_advance(self):
        if self.commands == self.n and self.evaluated >= self.step - 1:
            self.step_pub.publish(payload(self.step, self.n, self.step_size))
            self.step += 1
            self.publish_step()

    def rate(self):
        return (self.steps - self.warmup) / (self.clock[self.steps] - self.clock[self.warmup])


class FloorAgent(FloorNode):
    def __init__(self, i, n, steps, sizes):
        super().__init__(f'floor_agent_{i}')
        self.i, self.n, self.last = i, n, steps - 1
        _, self.peer_size, self.command_size, _, _ = sizes
        self.peer_pub = self.pub(PointCloud2, FLOOR_PEERS)
        self.command_pub = self.pub(TwistStamped, floor_command(i))
        self.peer_sub = self.sub(PointCloud2, FLOOR_PEERS, self.on_peer)
        self.observation_sub = self.sub(PointCloud2, floor_observation(i), self.on_observation)
        self.pending = None
        self.inbox = {}

    def matched(self):
        return (self.peer_sub.get_publisher_count() >= self.n and self.peer_pub.get_subscription_count() >= self.n + 1
                and self.command_pub.get_subscription_count() >= 1 and self.observation_sub.get_publisher_count() >= 1
                and self.join_pub.get_subscription_count() >= 1)

    def on_observation(self, data):
        self.pending = read_head(data)[0]
        self.try_answer()

    def on_peer(self, data):
        step, sender = read_head(data)
        if sender != self.i:
            self.inbox[step] = self.inbox.get(step, 0) + 1
            self.try_answer()

    def try_answer(self):
        step = self.pending
        if step is None or (step > 0 and self.inbox.get(step - 1, 0) < self.n - 1):
            return
        self.pending = None
        self.inbox.pop(step - 1, None)
        self.peer_pub.publish(payload(step, self.i, self.peer_size))
        self.command_pub.publish(payload(step, self.i, self.command_size))
        if step == self.last:
            self.finished.set_result(True)


class FloorEvaluator(FloorNode):
    def __init__(self, n, steps, sizes):
        super().__init__('floor_evaluator')
        self.n, self.last = n, steps - 1
        self.histogram_size = sizes[4]
        self.histogram_pub = self.pub(UInt32MultiArray, FLOOR_HISTOGRAM)
        self.step_sub = self.sub(PointCloud2, FLOOR_STEP, self.on_step)
        self.peer_sub = self.sub(PointCloud2, FLOOR_PEERS, self.on_peer)
        self.peers = 0

    def matched(self):
        return (self.step_sub.get_publisher_count() >= 1 and self.peer_sub.get_publisher_count() >= self.n
                and self.histogram_pub.get_subscription_count() >= 1 and self.join_pub.get_subscription_count() >= 1)

    def on_step(self, data):
        step = read_head(data)[0]
        self.histogram_pub.publish(payload(step, self.n, self.histogram_size))
        if step == self.last:
            self.finished.set_result(True)

    def on_peer(self, data):
        self.peers += 1


def deliver_last(node):
    """Stay until every reader has what this node sent last, as mtd's nodes do before they exit."""
    for name in ('step_pub', 'peer_pub', 'command_pub', 'histogram_pub'):
        if hasattr(node, name):
            getattr(node, name).wait_for_all_acked(Duration(seconds=5.0))


def floor_rate(algorithm='parker', agents=5, steps=1200, warmup=200, on_start=None):
    """Steps/s of mtd's deliveries alone with `algorithm`'s message sizes, over the steps after `warmup`."""
    from mtd_bringup.processes import DomainLease, ProcessGroup, isolated_env
    with DomainLease() as lease, tempfile.TemporaryDirectory() as tmp:
        procs = ProcessGroup(isolated_env(lease.domain_id), tmp)
        out = os.path.join(tmp, 'rate')
        common = [algorithm, str(agents), str(steps), str(warmup)]
        try:
            for i in range(agents):
                procs.start(f'agent_{i}', [sys.executable, __file__, 'floor-agent', *common, str(i)])
            procs.start('evaluator', [sys.executable, __file__, 'floor-evaluator', *common])
            procs.start('world', [sys.executable, __file__, 'floor-world', *common, out])
            if on_start is not None:
                on_start(procs)
            if not procs.wait(['world'], 120 + steps * 0.1) or not os.path.exists(out):
                raise RuntimeError(f'the floor did not finish: {procs.log_tail("world")}')
        finally:
            procs.stop()
        with open(out) as f:
            return float(f.read())


def floor_main(role, algorithm, agents, steps, warmup, *rest):
    sizes, agents, steps, warmup = SIZES[algorithm], int(agents), int(steps), int(warmup)
    if role == 'floor-world':
        def wrap_up(node):
            deliver_last(node)
            with open(rest[0], 'w') as f:
                f.write(str(node.rate()))
        run_nodes([lambda: FloorWorld(agents, steps, warmup, sizes)], 'floor_world', wrap_up=wrap_up)
    elif role == 'floor-agent':
        run_nodes([lambda: FloorAgent(int(rest[0]), agents, steps, sizes)], 'floor_agent', wrap_up=deliver_last)
    else:
        run_nodes([lambda: FloorEvaluator(agents, steps, sizes)], 'floor_evaluator', wrap_up=deliver_last)


def main():
    role = sys.argv[1] if len(sys.argv) > 1 else '--floor'
    if role.startswith('floor-'):
        floor_main(*sys.argv[1:])
        return
    if role.startswith('-'):
        parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
        parser.add_argument('--floor', choices=sorted(SIZES), default='parker')
        parser.add_argument('--steps', type=int, default=1200)
        parser.add_argument('--warmup', type=int, default=200)
        args = parser.parse_args()
        print(f'{floor_rate(args.floor, 5, args.steps, args.warmup):.1f} steps/s')
        return
    rclpy.init()
    try:
        if role == 'world':
            node = PingWorld(int(sys.argv[2]), int(sys.argv[3]))
            while rclpy.ok() and node.done_at is None:
                rclpy.spin_once(node, timeout_sec=0.1)
            with open(sys.argv[4], 'w') as f:
                f.write(str(node.ticks / (node.done_at - node.start)))
        else:
            node = PingAgent(int(sys.argv[2]))
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
