"""The evaluator: the k-histogram of every step, the bandwidth of every agent topic, the bag.

It hears what the world publishes (ground truth and each sensor's
observation), counts for each target how many sensors see it, publishes
that histogram (which also tells the world the step is evaluated), meters
the serialized bytes agents send, and records every topic to one MCAP bag.
At the end of the run it writes a JSON summary for the launcher.
"""

import json
import sys
import time
from functools import partial

import numpy as np
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_msgs.msg import String, UInt32MultiArray

from mtd_core import bandwidth, metrics
from mtd_core.algorithms import REGISTRY
from mtd_core.scenario import ScenarioError, load_scenario
from mtd_interfaces import convert, topics


class Evaluator(Node):

    def __init__(self):
        super().__init__('mtd_evaluator')
        scenario_name = self.declare_parameter('scenario', 'standard').value
        steps = self.declare_parameter('steps', 0).value
        warmup = self.declare_parameter('warmup', -1).value
        self.summary_path = self.declare_parameter('summary_path', '').value
        bag_path = self.declare_parameter('bag_path', '').value
        self.startup_timeout = self.declare_parameter('startup_timeout', 100.0).value
        self.drain_timeout = self.declare_parameter('drain_timeout', 2.0).value
        run_info = {'case': self.declare_parameter('case', 'known').value,
                    'algorithm': self.declare_parameter('algorithm', '').value,
                    'seed': self.declare_parameter('seed', 1).value,
                    'run': self.declare_parameter('run', 0).value}
        self.scenario = load_scenario(scenario_name)
        self.warmup = warmup if warmup >= 0 else self.scenario.warmup
        self.steps = steps or self.scenario.steps
        self.n = self.scenario.n_sensors
        self.recorder = None
        if bag_path:
            from .recording import RunRecorder
            self.recorder = RunRecorder(bag_path, self.scenario, {**run_info, 'steps': self.steps, 'warmup': self.warmup})
        self.meter = bandwidth.BandwidthMeter()
        self.counts = {}
        self.truth = {}
        self.seen = {}
        self.events = []
        self.dropped = 0
        self.shares = bool(REGISTRY[run_info['algorithm']].shares) if run_info['algorithm'] in REGISTRY else True
        self.last_heard = {}
        self.end = None
        self.over_since = None       # when the run was over: its last step evaluated or the end event heard
        self.started = time.monotonic()
        self.finished = Future()
        # A watchdog in wall time: on sim time it would wait for /clock, which waits for this node.
        self.timer = self.create_timer(0.1, self.on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.histogram_pub = None
        self.graph = [g for g in topics.graph(self.n, readers=True) if g[0] != topics.HISTOGRAM]
        self.subs = [self.create_subscription(topics.message_class(msg_type), topic, partial(self.on_raw, topic),
                                              profile, raw=True, event_callbacks=topics.QUIET_SUB)
                     for topic, msg_type, profile in self.graph]

    def on_timer(self):
        if self.histogram_pub is None:
            self.join_when_ready()
        self.finish_when_drained()

    def join_when_ready(self):
        """Offer the histogram (which the world waits for) only once every agent's publishers are matched.

        Until then an agent's first messages could miss the recorder and the
        meter; after `startup_timeout` it joins anyway, with what it has.
        """
        subs = {topic: sub for sub, (topic, _, _) in zip(self.subs, self.graph)}
        ready = all(subs[topics.command_topic(i)].get_publisher_count() >= 1 for i in range(self.n))
        if self.shares:
            ready = ready and subs[topics.PEERS].get_publisher_count() >= self.n
        waited = time.monotonic() - self.started
        if ready or waited > self.startup_timeout:
            self.get_logger().info(f'joined after {waited:.1f} s' + ('' if ready else ' without every agent'))
            self.histogram_pub = self.create_publisher(UInt32MultiArray, topics.HISTOGRAM, topics.LOCKSTEP,
                                                       event_callbacks=topics.QUIET_PUB)

    def on_raw(self, topic, data):
        if self.recorder is not None:
            self.recorder.write_raw(topic, data)
        try:
            if topic == topics.TARGETS:
                step, targets = convert.decode_targets(data)
                self.truth[step] = targets[:, 0].astype(np.int64)
                self.try_evaluate(step)
            elif topic.endswith('/observation'):
                step, sensor, _, targets, _ = convert.decode_observation(data)
                self.meter.add(bandwidth.WORLD_TO_AGENT, topic, sensor, len(data))
                self.seen.setdefault(step, {})[sensor] = targets[:, 0].astype(np.int64)
                self.try_evaluate(step)
            elif topic.endswith('/cmd'):
                step, _ = convert.decode_command(data)
                sensor = int(topic.split('_')[-1].split('/')[0])
                self.meter.add(bandwidth.AGENT_TO_WORLD, topic, sensor, len(data))
                self.last_heard[('cmd', sensor)] = step
                self.finish_when_drained()
            elif topic == topics.PEERS:
                message = convert.decode_peer(data)
                self.meter.add(bandwidth.AGENT_TO_AGENT, topic, message.sensor_id, len(data))
                self.last_heard[('peer', message.sensor_id)] = message.step
                self.finish_when_drained()
            elif topic == topics.EVENTS:
                self.on_event(deserialize_message(data, String))
        except (convert.MessageError, ValueError, TypeError) as exc:
            self.dropped += 1
            self.get_logger().warning(f'dropped a message on {topic}: {exc}', throttle_duration_sec=5.0)

    def try_evaluate(self, step):
        seen = self.seen.get(step, {})
        if step not in self.truth or len(seen) < self.n:
            return
        ids = self.truth.pop(step)
        del self.seen[step]
        counts = metrics.detection_counts(ids, seen.values(), self.n)
        msg = convert.histogram_msg(step, counts)
        if self.histogram_pub is not None:
            self.histogram_pub.publish(msg)
        if self.recorder is not None:
            self.recorder.write(topics.HISTOGRAM, msg, step * topics.STEP_NS)
        if step >= self.warmup:
            self.counts[step] = counts
        if step == self.warmup + self.steps - 1 and self.over_since is None:
            self.over_since = time.monotonic()
            self.finish_when_drained()

    def on_event(self, msg):
        event = convert.decode_event(msg)
        self.events.append(event)
        if event['event'] == 'end' and not self.finished.done():
            self.end = event
            self.over_since = self.over_since or time.monotonic()
            self.finish_when_drained()

    def finish_when_drained(self):
        """Finish once every live agent's last command (and peer message) is in, or after a grace period.

        The run is over when the world's end event and the agents' last
        messages are in; if the end event does not come (a world that exits at
        once can take it with it), `drain_timeout` after the last step was
        evaluated. The end event can also overtake the agents' last messages
        on their own topics; metering and recording them all is the point.
        """
        if self.over_since is None or self.finished.done():
            return
        last = self.warmup + self.steps - 1
        live = set(range(self.n)) - self.dead()
        kinds = ('cmd', 'peer') if self.shares else ('cmd',)
        drained = all(self.last_heard.get((kind, i), -1) >= last for kind in kinds for i in live)
        if (drained and self.end is not None) or time.monotonic() - self.over_since > self.drain_timeout:
            self.finish()

    def dead(self):
        """The sensors the world declared dead, from its timeout events and its end event."""
        dead = {e['sensor'] for e in self.events if e['event'] == 'timeout' and 'sensor' in e}
        if self.end is not None:
            dead.update(self.end.get('dead', []))
        return dead

    def finish(self):
        measured = [self.counts[s] for s in sorted(self.counts)]
        summary = {
            'counts': [c.tolist() for c in measured],
            'complete': len(measured) == self.steps,
            'events': self.events,
            'dead': sorted(self.dead()),
            'dropped_messages': self.dropped,
            'bandwidth': self.meter.rows(self.steps, self.steps * topics.STEP_NS / 1e9,
                                         time.monotonic() - self.started),
        }
        if self.recorder is not None:
            self.recorder.add_metadata('mtd_summary', {'complete': summary['complete'], 'dead': summary['dead'],
                                                       'steps': len(measured)})
        if self.summary_path:
            with open(self.summary_path, 'w', encoding='utf-8') as f:
                json.dump(summary, f)
        self.finished.set_result(True)

    def destroy_node(self):
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None
        super().destroy_node()


def main(args=None):
    rclpy.init(args=args)
    node = None
    try:
        node = Evaluator()
        rclpy.spin_until_future_complete(node, node.finished)
    except ScenarioError as exc:
        print(f'mtd_evaluator: error: {exc}', file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
