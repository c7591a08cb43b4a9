"""The evaluator: the k-histogram of every step, the bandwidth of every agent topic, the bag.

It hears the world's record of each step taken (the ground truth, what
each sensor saw, the commands applied), counts for each target how many
sensors see it, publishes that histogram (which also tells the world the
step is evaluated), meters the bytes of every agent topic, and records
the run to one MCAP bag. The observations and commands of a step are
rebuilt from its record by the converters that built them (so the bag and
the meter get the bytes that travelled) instead of being heard: 2 S
deliveries a step fewer. Peer messages are heard. At the end of the run it
writes a JSON summary for the launcher.

It takes only messages sealed under the run key by the sender their topic
allows (`auth`), each step of each sender once: a stranger's message, a
replay, or a second copy is dropped and counted per topic and claimed
writer, never recorded or metered. It also watches the graph for writers
on the lockstep topics beyond the run's own, and names their nodes.
"""

import hashlib
import json
import time
from functools import partial

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_msgs.msg import String, UInt32MultiArray

from mtd_core.algorithms import REGISTRY
from mtd_core.scenario import load_scenario
from mtd_interfaces import auth, cdr, convert, topics
from mtd_interfaces.node_main import run_node

from .bandwidth import BandwidthMeter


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
        self.world_timeout = self.declare_parameter('world_timeout', 15.0).value
        self.marker_period = self.declare_parameter('marker_period', 10).value
        self.key = auth.RunKey.from_file(self.declare_parameter('run_key_file', '').value)
        run_info = {'case': self.declare_parameter('case', 'known').value,
                    'algorithm': self.declare_parameter('algorithm', '').value,
                    'seed': self.declare_parameter('seed', 1).value,
                    'run': self.declare_parameter('run', 0).value}
        self.scenario = load_scenario(scenario_name)
        self.run_info = run_info
        self.warmup = warmup if warmup >= 0 else self.scenario.warmup
        self.steps = steps or self.scenario.steps
        self.n = self.scenario.n_sensors
        self.recorder = None
        if bag_path:
            from .recording import RunRecorder
            self.recorder = RunRecorder(bag_path, self.scenario, {**run_info, 'steps': self.steps, 'warmup': self.warmup})
        self.meter = BandwidthMeter()
        # Every measured step's k-counts, which the launcher's summary is computed from: one int32 row a step (24
        # bytes with 5 sensors) and its flag. Written whole now (np.full: np.zeros's pages are mapped only as the
        # steps fill them, 25 bytes a step), so the evaluator's memory is flat over a run and a soak's growth is a leak.
        self.counts = np.full((self.steps, self.n + 1), 0, dtype=np.int32)
        self.counted = np.full(self.steps, False)
        self.events = []
        self.dropped = auth.DropCounter(self.get_logger())
        self.heard = {}              # (topic, sender) -> the last step taken from it
        self.intruders = {}          # topic -> node names of its writers, when there are more than the run's
        self.shares = bool(REGISTRY[run_info['algorithm']].shares) if run_info['algorithm'] in REGISTRY else True
        self.last_heard = {}
        self.expected_writers = self.run_writers()
        self.sensor_of = {**{topics.observation_topic(i): (topics.WORLD_TO_AGENT, i) for i in range(self.n)},
                          **{topics.command_topic(i): (topics.AGENT_TO_WORLD, i) for i in range(self.n)}}
        self.graph_watched = -1.0
        self.end = None
        self.aborted = None
        self.heard_world = None
        self.over_since = None       # when the run was over: its last step evaluated or the end event heard
        self.started = time.monotonic()
        self.finished = Future()
        # A watchdog in wall time: on sim time it would wait for /clock, which waits for this node.
        self.timer = self.create_timer(0.1, self.on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.histogram_pub = None
        heard = (topics.STEP, topics.PEERS, topics.EVENTS, topics.OBSTACLES)
        self.graph = [g for g in topics.graph(self.n, readers=True) if g[0] in heard]
        self.subs = [self.create_subscription(topics.message_class(msg_type), topic, partial(self.on_raw, topic),
                                              profile, raw=True, event_callbacks=topics.QUIET_SUB)
                     for topic, msg_type, profile in self.graph]

    def on_timer(self):
        if self.histogram_pub is None:
            self.join_when_ready()
        self.watch_graph()
        self.finish_when_drained()
        if (not self.finished.done() and self.heard_world is not None
                and time.monotonic() - self.heard_world > self.world_timeout and self.over_since is None):
            self.stop_early(f'no word from the world for {self.world_timeout:g} s')

    def run_writers(self):
        """How many writers each sealed topic has in a whole run: the world, the agents, this node."""
        writers = {topic: 1 for topic in (topics.TARGETS, topics.STEP, topics.EVENTS, topics.OBSTACLES, topics.HISTOGRAM)}
        for i in range(self.n):
            writers[topics.observation_topic(i)] = writers[topics.command_topic(i)] = 1
        writers[topics.PEERS] = self.n if self.shares else 0
        writers[topics.JOIN] = self.n
        return writers

    def watch_graph(self):
        """Once a second, name every node writing a lockstep topic that has more writers than the run has."""
        now = time.monotonic()
        if now - self.graph_watched < 1.0:
            return
        self.graph_watched = now
        for topic, expected in self.expected_writers.items():
            writers = self.get_publishers_info_by_topic(topic)
            if len(writers) > expected:
                names = sorted(f'{w.node_namespace.rstrip("/")}/{w.node_name}' for w in writers)
                if self.intruders.get(topic) != names:
                    self.get_logger().error(f'{topic} has {len(writers)} writers, the run has {expected}: '
                                            f'{", ".join(names)}')
                self.intruders[topic] = names

    def join_when_ready(self):
        """Offer the histogram (which the world waits for) only once the world and every sharing agent are matched.

        Until then an agent's first peer messages could miss the recorder and
        the meter; after `startup_timeout` it joins anyway, with what it has.
        """
        subs = {topic: sub for sub, (topic, _, _) in zip(self.subs, self.graph)}
        ready = subs[topics.STEP].get_publisher_count() >= 1
        if self.shares:
            ready = ready and subs[topics.PEERS].get_publisher_count() >= self.n
        waited = time.monotonic() - self.started
        if ready or waited > self.startup_timeout:
            self.get_logger().info(f'joined after {waited:.1f} s' + ('' if ready else ' without every agent'))
            self.histogram_pub = self.create_publisher(UInt32MultiArray, topics.HISTOGRAM, topics.LOCKSTEP,
                                                       event_callbacks=topics.QUIET_PUB)

    def on_raw(self, topic, data):
        """Every message of the topics this node reads, raw, its seal still on."""
        claimed = '?'
        try:
            if topic == topics.EVENTS:
                text = self.key.open_event(deserialize_message(data, String).data)
                self.heard_world = time.monotonic()
                self.on_event(String(data=text))
                self.record(topic, cdr.serialize(String(data=text)))
                return
            claimed, inner = self.key.open(data, topic, sender=None if topic == topics.PEERS else auth.WORLD)
            if claimed == auth.WORLD and topic != topics.OBSTACLES:   # the map is latched: no sign of life
                self.heard_world = time.monotonic()
            self.take(topic, claimed, inner)
        except auth.SealError as exc:
            self.dropped.add(topic, exc.sender, exc.kind, str(exc))
        except (convert.MessageError, ValueError, TypeError) as exc:
            self.dropped.add(topic, claimed, auth.MALFORMED, str(exc))

    def once(self, topic, sender, step):
        """True the first time a sender's message of a step (or a later one) comes; a replay or copy is counted."""
        if step <= self.heard.get((topic, sender), -1):
            self.dropped.add(topic, sender, auth.STALE, f'step {step} again')
            return False
        self.heard[(topic, sender)] = step
        return True

    def take(self, topic, sender, data):
        """A verified message, as sealed: meter it, record it, count it.

        The meter charges the message without its seal, as the in-process
        engine charges its rows: the seal adds the same few dozen bytes to
        every message of every algorithm (docs/security.md).
        """
        if topic == topics.STEP:
            snapshot, commands, answered_last = convert.decode_step_record(data, self.n)
            if self.once(topic, sender, snapshot.step):
                self.take_step(snapshot, commands, answered_last)
        elif topic == topics.PEERS:
            step, sensor_id = convert.peer_sender(data)
            if sender != auth.sensor_name(sensor_id) or not 0 <= sensor_id < self.n:
                raise auth.SealError(auth.WRONG_SENDER, f'sealed by {sender}, speaks for {sensor_id}', sender)
            if self.once(topic, sender, step):
                self.meter.add(topics.AGENT_TO_AGENT, topic, sensor_id, len(data))
                self.record(topic, data, step)
                self.last_heard[('peer', sensor_id)] = step
                self.finish_when_drained()
        elif topic == topics.OBSTACLES:
            if self.once(topic, sender, 0):
                self.record(topic, data, self.warmup)

    def take_step(self, snapshot, commands, answered_last):
        """A step record: the observations and commands it stands for metered (and recorded), its histogram out."""
        step = snapshot.step
        if self.recorder is not None:
            messages = convert.record_messages(snapshot, commands, answered_last, self.scenario, self.marker_period)
            sizes = [(topic, len(msg)) for topic, msg in messages if topic in self.sensor_of]
        else:       # nothing to record: the sizes alone (the commands are a few bytes to build)
            messages = []
            sizes = convert.observation_sizes(snapshot, answered_last) + [
                (topic, len(msg)) for topic, msg in convert.command_messages(step, commands)]
        for topic, size in sizes:
            kind, sensor = self.sensor_of[topic]
            self.meter.add(kind, topic, sensor, size)
        for topic, msg in messages:
            self.record(topic, msg, step)
        for i in commands:
            self.last_heard[('cmd', i)] = step
        self.evaluate(step, snapshot.detection_counts())
        self.finish_when_drained()

    def record(self, topic, data, step=None):
        if self.recorder is not None:
            self.recorder.write_step(topic, data, step)

    def evaluate(self, step, counts):
        """Publish, record and keep the histogram of a step."""
        data = cdr.serialize(convert.histogram_msg(step, counts))
        if self.histogram_pub is not None:
            self.histogram_pub.publish(self.key.seal(data, topics.HISTOGRAM, auth.EVALUATOR, at=auth.FIRST_LABEL_AT))
        self.record(topics.HISTOGRAM, data, step)
        if self.warmup <= step < self.warmup + self.steps:
            self.counts[step - self.warmup] = counts
            self.counted[step - self.warmup] = True
        if step == self.warmup + self.steps - 1 and self.over_since is None:
            self.over_since = time.monotonic()
            self.finish_when_drained()

    def on_event(self, msg):
        event = convert.decode_event(msg)
        self.events.append(event)
        if self.finished.done():
            return
        if event['event'] == 'start':
            self.check_run(event.get('run'))
        if event['event'] == 'abort':
            self.stop_early(f'the world aborted the run: {event.get("reason", "no reason given")}')
        if event['event'] == 'end':
            self.end = event
            self.over_since = self.over_since or time.monotonic()
            self.finish_when_drained()

    def check_run(self, run):
        """Stop, with a summary saying so, if the world announces a run this evaluator's parameters do not describe."""
        if not isinstance(run, dict):
            return
        mine = {'scenario': hashlib.sha256(self.scenario.text.encode()).hexdigest()[:16], 'case': self.run_info['case'],
                'seed': self.run_info['seed'], 'run': self.run_info['run'], 'steps': self.steps, 'warmup': self.warmup}
        if run.get('algorithm'):
            mine['algorithm'] = self.run_info['algorithm']
        differ = [f'{key} {mine[key]!r} here, {run.get(key)!r} in the world' for key in mine if run.get(key) != mine[key]]
        if differ:
            self.stop_early(f'the evaluator\'s parameters disagree with the run: {"; ".join(differ)}')

    def stop_early(self, reason):
        """End with a summary that says why the run has no whole result; the launcher reports it."""
        self.get_logger().error(reason)
        self.aborted = reason
        self.finish()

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
        drained = self.counted[-1] and all(self.last_heard.get((kind, i), -1) >= last for kind in kinds for i in live)
        if (drained and self.end is not None) or time.monotonic() - self.over_since > self.drain_timeout:
            self.finish()

    def degraded(self):
        """Each sensor the run lost: from which step and why (the world's timeout events)."""
        out = {}
        for e in self.events:
            if e['event'] == 'timeout' and 'sensor' in e and e['sensor'] not in out:
                out[e['sensor']] = {'sensor': e['sensor'], 'step': e.get('step'), 'reason': str(e.get('reason', ''))}
        for sensor in (self.end or {}).get('dead', []):
            out.setdefault(sensor, {'sensor': sensor, 'step': None, 'reason': 'dead at the end of the run'})
        return [out[s] for s in sorted(out)]

    def short(self):
        """Each step an agent decided without some live peer's message (the world's 'short' events)."""
        out = []
        for e in self.events:
            if e['event'] == 'short' and isinstance(e.get('step'), int) and isinstance(e.get('missing'), list):
                out.append({'sensor': e['sensor'], 'step': e['step'], 'missing': e['missing']})
        return out

    def dropped_rows(self):
        """What this node dropped, what the world did (histogram, join, commands) and what the agents said they did.

        This node reads none of the topics the world and the agents read but
        the events, so nothing is counted twice. An agent's counts are those
        of its last beacon before the end.
        """
        end = self.end or {}
        world = [dict(row, node='world') for row in end.get('dropped', []) if isinstance(row, dict)]
        agents = end.get('agents_dropped', {})
        agents = [dict(row, node=f'agent_{sensor}') for sensor, rows in sorted(agents.items())
                  for row in rows if isinstance(row, dict)] if isinstance(agents, dict) else []
        return [dict(row, node='evaluator') for row in self.dropped.rows()] + world + agents

    def dead(self):
        """The sensors the world declared dead, from its timeout events and its end event."""
        dead = {e['sensor'] for e in self.events if e['event'] == 'timeout' and 'sensor' in e}
        if self.end is not None:
            dead.update(self.end.get('dead', []))
        return dead

    def missing(self, complete):
        """Messages live agents sent that never reached this evaluator: its meter and its bag lack them.

        A live agent sends one command a measured step, and one peer message
        when its algorithm shares. Reliable DDS repairs a lost sample while
        its writer still holds it, so a shortfall here is one the writer gave
        up on, or one still on its way when `drain_timeout` ran out (a
        loaded machine), and the run's bandwidth figures and bag are short
        by it. Only a whole run is checked: a cut one says so already.
        """
        if not complete or self.aborted:
            return []
        rows = []
        for i in sorted(set(range(self.n)) - self.dead()):
            wanted = [(topics.AGENT_TO_WORLD, topics.command_topic(i))]
            if self.shares:
                wanted.append((topics.AGENT_TO_AGENT, topics.PEERS))
            for kind, topic in wanted:
                tally = self.meter.tallies.get((kind, topic, i))
                heard = tally.messages if tally is not None else 0
                if heard < self.steps:
                    rows.append({'topic': topic, 'sender': auth.sensor_name(i), 'expected': self.steps, 'heard': heard})
        return rows

    def finish(self):
        measured = self.counts[self.counted]
        complete = bool(self.counted.all())
        summary = {
            'counts': measured.tolist(),
            'complete': complete,
            'missing': self.missing(complete),
            'events': self.events,
            'dead': sorted(self.dead()),
            'degraded': self.degraded(),
            'short': self.short(),
            'aborted': self.aborted,
            'dropped': self.dropped_rows(),
            'intruders': [{'topic': t, 'writers': w, 'expected': self.expected_writers[t]}
                          for t, w in sorted(self.intruders.items())],
            'bandwidth': self.meter.rows(self.steps, self.steps * topics.STEP_NS / 1e9,
                                         time.monotonic() - self.started),
        }
        if self.recorder is not None:
            self.recorder.add_metadata('mtd_summary', {'complete': summary['complete'], 'dead': summary['dead'],
                                                       'steps': len(measured),
                                                       'degraded': json.dumps(summary['degraded']),
                                                       'aborted': summary['aborted'] or ''})
            self.recorder.add_metadata('mtd_trouble', {'dropped': json.dumps(summary['dropped']),
                                                       'intruders': json.dumps(summary['intruders']),
                                                       'missing': json.dumps(summary['missing']),
                                                       'short': json.dumps(summary['short'])})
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
    run_node(Evaluator, 'mtd_evaluator', args)


if __name__ == '__main__':
    main()
