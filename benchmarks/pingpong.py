"""The middleware's lockstep floor: a world ticks std_msgs/UInt64, N agents echo it back.

Reliable QoS, SingleThreadedExecutor, one process per agent: the shape of
mtd's lockstep with nothing else in it. `bare_rate()` starts it in a leased
domain and returns ticks per second.
"""

import os
import sys
import tempfile
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt64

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


def main():
    role = sys.argv[1]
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
