"""The world node: owns the simulated physics and steps it in lockstep with the agents.

Step t: publish every sensor's observation (and, to whoever reads them,
/clock, the ground truth and the views); wait until every live agent has
sent its command for t and the evaluator has evaluated step t - 1 (it
works in parallel with the agents); publish the step record of t (what
the evaluator counts and records, in one message); advance. An agent
silent for `agent_timeout`
seconds is reported on /mtd/events and is stationary from then on; one
that answers later is told again that it is out, and is not re-admitted
(its state is a step behind for good). A run that no agent joins does not
start: the world says what is missing and exits 1.

Every lockstep message is sealed under the run key (`auth`); a command or
histogram whose seal does not verify, from a sender the topic does not
allow, or for a step other than the one being decided, is dropped and
counted, and the counts travel in the end event.
"""

import hashlib
import os
import time
from functools import partial

import numpy as np
from geometry_msgs.msg import PoseArray, TwistStamped
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String, UInt32MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from mtd_core.engine import warm_up, world_rng
from mtd_core.scenario import CASES, ScenarioError, load_scenario
from mtd_core.world import World
from mtd_interfaces import auth, cdr, convert, topics
from mtd_interfaces.node_main import run_node


class WorldNode(Node):

    def __init__(self):
        super().__init__('mtd_world')
        scenario_name = self.declare_parameter('scenario', 'standard').value
        case = self.declare_parameter('case', 'known').value
        algorithm = self.declare_parameter('algorithm', '').value
        seed = self.declare_parameter('seed', 1).value
        run = self.declare_parameter('run', 0).value
        steps = self.declare_parameter('steps', 0).value
        warmup = self.declare_parameter('warmup', -1).value
        self.agent_timeout = self.declare_parameter('agent_timeout', 5.0).value
        self.startup_timeout = self.declare_parameter('startup_timeout', 120.0).value
        self.marker_period = self.declare_parameter('marker_period', 10).value
        self.wait_for_evaluator = self.declare_parameter('wait_for_evaluator', True).value
        self.end_ack_timeout = self.declare_parameter('end_ack_timeout', 3.0).value
        self.viewer_wait = self.declare_parameter('viewer_wait', 0.0).value
        self.held_for_viewer = self.viewer_wait > 0
        self.viewer_since = None
        self.unwatched = False
        self.key = auth.RunKey.from_file(self.declare_parameter('run_key_file', '').value)
        if case not in CASES:
            raise ScenarioError(f'parameter case: must be one of {", ".join(CASES)}, got {case!r}')
        self.scenario = load_scenario(scenario_name)
        warmup = warmup if warmup >= 0 else self.scenario.warmup
        self.total_steps = warmup + (steps or self.scenario.steps)
        self.world = World(self.scenario, case, world_rng(seed, run))
        warm_up(self.world, warmup)
        n = self.scenario.n_sensors

        lockstep_pub = partial(self.create_publisher, qos_profile=topics.LOCKSTEP, event_callbacks=topics.QUIET_PUB)
        lockstep_sub = partial(self.create_subscription, qos_profile=topics.LOCKSTEP_IN,
                               event_callbacks=topics.QUIET_SUB)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK_TOPIC, topics.CLOCK)
        self.obstacles_pub = self.create_publisher(Marker, topics.OBSTACLES, topics.LATCHED)
        self.poses_pub = self.create_publisher(PoseArray, topics.SENSOR_POSES, topics.VIEW)
        self.markers_pub = self.create_publisher(MarkerArray, topics.MARKERS, topics.VIEW)
        self.targets_pub = lockstep_pub(PointCloud2, topics.TARGETS)
        self.step_pub = lockstep_pub(PointCloud2, topics.STEP)
        self.events_pub = lockstep_pub(String, topics.EVENTS)
        self.observation_pubs = [lockstep_pub(PointCloud2, topics.observation_topic(i)) for i in range(n)]
        self.command_subs = [lockstep_sub(TwistStamped, topics.command_topic(i), partial(self.on_command, i), raw=True)
                             for i in range(n)]
        self.histogram_sub = lockstep_sub(UInt32MultiArray, topics.HISTOGRAM, self.on_histogram, raw=True)
        self.join_sub = lockstep_sub(String, topics.JOIN, self.on_join)
        self.joined = set()
        self.alive_at = {}
        self.said = {}
        self.agent_dropped = {}      # sensor -> its drop rows, as its last beacon said
        self.last_words = set()      # the agents that have said their 'last' (with their final drop rows)
        obstacles = cdr.serialize(convert.obstacles_marker(self.scenario.obstacles, warmup))
        self.obstacles_pub.publish(self.key.seal(obstacles, topics.OBSTACLES, auth.WORLD))
        self.view_pubs = {topics.CLOCK_TOPIC: self.clock_pub, topics.TARGETS: self.targets_pub,
                          topics.SENSOR_POSES: self.poses_pub, topics.MARKERS: self.markers_pub}
        self.step_pubs = {**self.view_pubs,
                          **{topics.observation_topic(i): pub for i, pub in enumerate(self.observation_pubs)}}
        self.sealed = {topics.TARGETS, *(topics.observation_topic(i) for i in range(n))}
        self.first_step = warmup
        self.dropped = auth.DropCounter(self.get_logger())

        self.description = run_description(self.scenario, case, algorithm, seed, run, self.total_steps - warmup, warmup)
        self.told_out = {}
        self.live = set(range(n))
        self.answered_last = ()
        self.commands = {}
        self.snapshot = None
        self.evaluated = -1
        self.evaluator_live = False
        self.step_started = None
        self.started_at = time.monotonic()
        self.finished = Future()
        self.timer = self.create_timer(0.02, self.on_timer)
        self.get_logger().info(f'{self.scenario.name}/{case}: {n} sensors, {self.total_steps} steps, waiting for the graph')

    def on_timer(self):
        if self.finished.done():
            return
        if self.step_started is None:
            self.wait_for_graph()
        elif time.monotonic() - self.step_started > self.agent_timeout:
            self.time_out()

    def wait_for_graph(self):
        """Start once every agent has joined (its sealed ready on /mtd/join) and it and the evaluator are matched.

        An agent missing after `startup_timeout` is reported as never joined
        and the run goes on without it. The evaluator is waited for as long as
        it takes (unless `wait_for_evaluator` is false): a run it does not see
        from the first step has no result.
        """
        missing = [i for i in self.live
                   if i not in self.joined or self.command_subs[i].get_publisher_count() < 1
                   or self.observation_pubs[i].get_subscription_count() < 1]
        evaluator = self.histogram_sub.get_publisher_count() > 0 and self.step_pub.get_subscription_count() > 0
        waited = time.monotonic() - self.started_at
        if missing and waited < self.startup_timeout:
            return
        if len(missing) == len(self.live):
            readers = self.obstacles_pub.get_subscription_count() - self.step_pub.get_subscription_count()
            reason = f'no agent joined within {self.startup_timeout:g} s: {nobody_joined_hint(readers)}'
            self.report('abort', reason=reason)
            self.finished.set_result(reason)
            return
        if self.wait_for_evaluator and not evaluator:
            self.get_logger().warning('waiting for the evaluator (wait_for_evaluator:=false runs without one)',
                                      throttle_duration_sec=10.0, skip_first=True)
            return
        if not self.watched_or_waited():
            return
        for i in missing:
            self.report('timeout', sensor=i, step=self.world.step_index, reason='never joined')
            self.live.discard(i)
        self.evaluator_live = evaluator and self.wait_for_evaluator
        watched = {'watched': not self.unwatched} if self.held_for_viewer else {}
        self.report('start', steps=self.total_steps, sensors=self.scenario.n_sensors, live=sorted(self.live),
                    evaluator=self.evaluator_live, run=self.description, **watched)
        self.stepping_since = time.monotonic()
        self.publish_step()

    def watched_or_waited(self):
        """True once somebody reads /clock (a Foxglove bridge does while a client is subscribed), or after `viewer_wait` s.

        With `viewer_wait` 0 (the default) the run never waits for a viewer.
        Otherwise the first step is held, once the rest of the graph is
        ready, until a reader of /clock is matched, at most `viewer_wait`
        seconds; then the run goes on unwatched, and the start event says so.
        """
        if self.viewer_wait <= 0 or self.clock_pub.get_subscription_count() > 0:
            return True
        now = time.monotonic()
        if self.viewer_since is None:
            self.viewer_since = now
            self.get_logger().info(f'holding the first step until a viewer subscribes, at most {self.viewer_wait:g} s')
        if now - self.viewer_since < self.viewer_wait:
            return False
        self.get_logger().warning(f'no viewer subscribed within {self.viewer_wait:g} s: the run goes on unwatched')
        self.viewer_wait = 0.0
        self.unwatched = True
        return True

    def on_join(self, msg):
        """An agent's sealed 'ready' (it has built its algorithm and made its publishers), then its beacons."""
        try:
            claimed, text = self.key.open_event_from(msg.data, None, topics.JOIN)
            said = convert.decode_event(String(data=text))
            sensor, count = said.get('sensor'), said.get('count')
        except auth.SealError as exc:
            self.dropped.add(topics.JOIN, exc.sender, exc.kind, str(exc))
            return
        except convert.MessageError as exc:
            self.dropped.add(topics.JOIN, '?', auth.MALFORMED, str(exc))
            return
        if not isinstance(sensor, int) or claimed != auth.sensor_name(sensor):
            self.dropped.add(topics.JOIN, claimed, auth.WRONG_SENDER, f'sealed by {claimed}, speaks for {sensor}')
            return
        if not isinstance(count, int) or count <= self.said.get(sensor, 0):
            self.dropped.add(topics.JOIN, claimed, auth.STALE, f'beacon {count} after {self.said.get(sensor)}')
            return
        self.said[sensor] = count
        self.joined.add(sensor)
        self.alive_at[sensor] = time.monotonic()
        if said.get('event') == 'short':
            self.report_short(sensor, said.get('step'), said.get('missing'))
        if said.get('event') in ('alive', 'last') and said.get('dropped'):
            self.take_agent_drops(sensor, said['dropped'])
        if said.get('event') == 'last':
            self.last_words.add(sensor)
            self.try_advance()

    def take_agent_drops(self, sensor, rows):
        """The latest drop counts an agent reports (its beacons carry them), kept for the end event."""
        if not isinstance(rows, list) or len(rows) > MAX_DROP_ROWS or not all(
                isinstance(r, dict) and r.keys() == {'topic', 'writer', 'kind', 'count'}
                and all(isinstance(r[k], str) and len(r[k]) <= 200 for k in ('topic', 'writer', 'kind'))
                and isinstance(r['count'], int) and r['count'] >= 0 for r in rows):
            self.dropped.add(topics.JOIN, auth.sensor_name(sensor), auth.MALFORMED, 'drop counts that are not rows')
            return
        self.agent_dropped[sensor] = rows

    def report_short(self, sensor, step, missing):
        """An agent decided `step` without the messages of the live peers `missing`: the evaluator must know."""
        if not isinstance(step, int) or not isinstance(missing, list) or not all(isinstance(j, int) for j in missing):
            self.dropped.add(topics.JOIN, auth.sensor_name(sensor), auth.MALFORMED, 'a short step without step or peers')
            return
        self.get_logger().error(f'sensor {sensor} decided step {step} without the messages of peers {missing}')
        self.report('short', sensor=sensor, step=step, missing=missing)

    def publish_step(self):
        """The observations, then the views somebody reads (nobody reads them in a plain run: the bag has them anyway)."""
        self.commands = {}
        self.snapshot = snap = self.world.observe()
        read = {topic for topic, pub in self.view_pubs.items() if pub.get_subscription_count() > 0}
        for topic, msg in (convert.observation_messages(snap, self.answered_last)
                           + convert.view_messages(snap, self.scenario, self.marker_period, read)):
            self.step_pubs[topic].publish(self.key.seal(msg, topic, auth.WORLD) if topic in self.sealed else msg)
        self.step_started = time.monotonic()

    def on_command(self, sensor_id, data):
        topic, sender = topics.command_topic(sensor_id), auth.sensor_name(sensor_id)
        try:
            step, displacement = convert.decode_command(self.key.open(data, topic, sender=sender)[1])
        except auth.SealError as exc:
            self.dropped.add(topic, exc.sender, exc.kind, str(exc))
            return
        except convert.MessageError as exc:
            self.dropped.add(topic, sender, auth.MALFORMED, str(exc))
            return
        if sensor_id not in self.live and self.step_started is not None:
            self.tell_out(sensor_id)
        if step != self.world.step_index or sensor_id not in self.live or sensor_id in self.commands:
            self.dropped.add(topic, sender, auth.STALE, f'a command for step {step} while deciding {self.world.step_index}')
            return
        self.commands[sensor_id] = displacement
        self.try_advance()

    def on_histogram(self, data):
        try:
            inner = self.key.open(data, topics.HISTOGRAM, at=auth.FIRST_LABEL_AT, sender=auth.EVALUATOR)[1]
            step, _ = convert.decode_histogram(deserialize_message(inner, UInt32MultiArray))
        except auth.SealError as exc:
            self.dropped.add(topics.HISTOGRAM, exc.sender, exc.kind, str(exc))
            return
        except (convert.MessageError, ValueError, TypeError) as exc:
            self.dropped.add(topics.HISTOGRAM, auth.EVALUATOR, auth.MALFORMED, str(exc))
            return
        if step <= self.evaluated or step > self.world.step_index:
            self.dropped.add(topics.HISTOGRAM, auth.EVALUATOR, auth.STALE, f'a histogram of step {step}')
            return
        self.evaluated = step
        self.try_advance()

    def tell_out(self, sensor_id):
        """An agent declared dead that still answers (back after a cut) hears so again, once a second."""
        now = time.monotonic()
        if now - self.told_out.get(sensor_id, -1.0) >= 1.0:
            self.told_out[sensor_id] = now
            self.report('timeout', sensor=sensor_id, step=self.world.step_index,
                        reason='declared dead earlier, not re-admitted: its state is steps behind the run')

    def evaluator_behind(self):
        """The evaluator may lag one step (it counts the record of t - 1 while the agents decide t), never more."""
        needed = self.world.step_index - 1
        return self.evaluator_live and needed >= self.first_step and self.evaluated < needed

    def answered(self):
        """The agents done with this step: their command in, and at the last step their 'last' word too.

        An agent's drop counts ride in its beacons, twice a second; its 'last'
        word, said once it has sent its last command, carries its final ones,
        so what it dropped in the run's last half second is not lost.
        """
        done = set(self.commands)
        if self.world.step_index == self.total_steps - 1:
            done &= self.last_words
        return done

    def try_advance(self):
        if self.finished.done() or self.step_started is None or not self.live <= self.answered():
            return
        if self.evaluator_behind():
            return
        self.advance()

    def time_out(self):
        """Declare dead every agent silent this step, and with them those gone silent since they answered.

        A link cut in the middle of a step leaves some agents' commands in and
        others' not; the ones that answered then fall silent too. Their alive
        beacons (/mtd/join, every ALIVE_PERIOD_S) tell, so all the agents of
        a cut host are declared dead by one timeout, not one timeout each:
        those that answered this step from the next step on.
        """
        now = time.monotonic()
        for i in sorted(set(self.commands) & self.live):
            if now - self.alive_at.get(i, now) > 3 * ALIVE_PERIOD_S:
                self.report('timeout', sensor=i, step=self.world.step_index + 1,
                            reason=f'silent for {now - self.alive_at[i]:.1f} s after answering step {self.world.step_index}')
                self.get_logger().error(f'sensor {i} went silent after step {self.world.step_index}: stationary from now on')
                self.live.discard(i)
        for i in sorted(self.live - self.answered()):
            heard = topics.JOIN if i in self.commands else topics.command_topic(i)
            reason = (f'no last word (its final drop counts) within {self.agent_timeout} s' if i in self.commands
                      else f'no command within {self.agent_timeout} s')
            forged = sum(n for (topic, writer, kind), n in self.dropped.counts.items()
                         if topic == heard and kind in (auth.BAD_SEAL, auth.WRONG_SENDER)
                         and (heard != topics.JOIN or writer == auth.sensor_name(i)))
            if forged:
                reason += f' that verifies under the run key ({forged} dropped for their seal: a node with another key?)'
            self.report('timeout', sensor=i, step=self.world.step_index, reason=reason)
            self.get_logger().error(f'sensor {i} did not answer step {self.world.step_index}: stationary from now on')
            self.live.discard(i)
        if self.evaluator_behind():
            self.report('timeout', evaluator=True, step=self.world.step_index)
            self.evaluator_live = False
        self.advance()

    def advance(self):
        n = self.scenario.n_sensors
        displacement = np.zeros((n, 2))
        for i, d in self.commands.items():
            displacement[i] = d
        record = convert.step_record(self.snapshot, self.commands, self.answered_last)
        self.step_pub.publish(self.key.seal(record, topics.STEP, auth.WORLD))
        self.answered_last = tuple(sorted(self.commands))
        self.world.advance(displacement)
        if self.world.step_index >= self.total_steps:
            self.report('end', steps=self.total_steps, dead=sorted(set(range(n)) - self.live),
                        wall_s=round(time.monotonic() - self.stepping_since, 6), dropped=self.dropped.rows(),
                        agents_dropped={str(i): rows for i, rows in sorted(self.agent_dropped.items())})
            self.get_logger().info(f'run finished after {self.total_steps} steps')
            self.finished.set_result(True)
            return
        self.publish_step()

    def deliver_end(self):
        """Stay until every reader has acknowledged the end event and the last step record: exiting at once can take
        them with us.

        A reader of a killed agent never acknowledges, hence the bound. Only the evaluator reads the step record,
        so its log says when the evaluator had not taken the last one.
        """
        if not self.step_pub.wait_for_all_acked(Duration(seconds=self.end_ack_timeout)):
            self.get_logger().warning(f'the evaluator had not acknowledged the last step record {self.end_ack_timeout:g} s'
                                      ' after it was sent')
        self.events_pub.wait_for_all_acked(Duration(seconds=self.end_ack_timeout))

    def report(self, event, **fields):
        msg = convert.event_msg(event, **fields)
        msg.data = self.key.seal_event(msg.data)
        self.events_pub.publish(msg)


#: How often an agent says it is alive on /mtd/join (the agent's ALIVE_PERIOD_S, the same value).
ALIVE_PERIOD_S = 0.5
#: The most drop rows (topic, writer, kind) an agent's beacon may carry.
MAX_DROP_ROWS = 100


def run_description(scenario, case, algorithm, seed, run, steps, warmup):
    """What every node of a run must agree on, as the start event announces it; the scenario by its digest."""
    digest = hashlib.sha256(scenario.text.encode()).hexdigest()[:16]
    return {'scenario': digest, 'case': case, 'algorithm': algorithm, 'seed': seed, 'run': run, 'steps': steps,
            'warmup': warmup}


def nobody_joined_hint(map_readers):
    """The likely cause of an empty graph, from what reads the map and this node's own environment.

    An agent reads the obstacle map first and joins only once the map's seal
    verifies; readers of the map that never join hold another run key. (The
    evaluator reads the map too, and is the one reader of the ground truth.)
    """
    if map_readers > 0:
        return (f"{map_readers} node(s) read the obstacle map but never joined: do they hold this run's key file "
                '(run_key_file, --run-key-file)?')
    if os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '').upper() == 'LOCALHOST' and not os.environ.get(
            'ROS_DISCOVERY_SERVER'):
        return ('discovery is ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, which finds no node on another host '
                '(mtd launch --discovery subnet, or a discovery server); else check ROS_DOMAIN_ID and that the agents run')
    return 'check that the agents run, with the same ROS_DOMAIN_ID and discovery settings as this world'


def main(args=None):
    run_node(WorldNode, 'mtd_world', args, wrap_up=WorldNode.deliver_end)


if __name__ == '__main__':
    main()
