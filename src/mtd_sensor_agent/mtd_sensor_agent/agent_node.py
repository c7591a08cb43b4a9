"""One sensor's agent: runs the chosen algorithm on what this sensor observes.

It waits for the latched obstacle map, builds its algorithm, and from then
on answers each observation with a command. An algorithm that talks to its
peers (positions for Parker, plans for Krishna, target packets for
Sukhatme-Jung) publishes its message on /mtd/peers before its command, and
decides at step t only once it holds the step t - 1 messages of every peer
the world lists as live, so every run is deterministic.

Everything it reads must carry the run key's seal from the sender its topic
allows (`auth`), and belong to a step it has not decided yet: a stranger's
message, or a replay of an old one, is dropped and never replaces the step
the agent is deciding.

It stops, saying why, when the world declares it dead, aborts the run,
announces a run its own parameters disagree with, or goes silent for
`world_timeout` seconds (the first contact may take FIRST_CONTACT_S, the
world's own wait for the agents and more).
"""

import dataclasses
import hashlib
import json
import time
from functools import partial

from geometry_msgs.msg import TwistStamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from visualization_msgs.msg import Marker

from mtd_core import jit
from mtd_core.algorithms import REGISTRY, AlgorithmError, WorldInfo, algorithm_params, make_algorithm
from mtd_core.algorithms.base import Observation
from mtd_core.engine import agent_rng
from mtd_core.scenario import ScenarioError, load_scenario
from mtd_interfaces import auth, convert, topics
from mtd_interfaces.node_main import run_node

#: How long an agent waits for the world's first message: the world waits up to 120 s for its agents.
FIRST_CONTACT_S = 180.0
#: How long an agent that is done waits for its last command and peer message to be acknowledged.
LAST_WORDS_S = 5.0
#: How often an agent says it is alive (the world's ALIVE_PERIOD_S).
ALIVE_PERIOD_S = 0.5
#: How long a sharing agent waits to hear every peer's writer before it joins anyway.
PEER_MATCH_S = 10.0


class SensorAgent(Node):

    def __init__(self, node_name='mtd_sensor_agent', peer_reader=None, **kwargs):
        """`kwargs` go to Node (`agents` passes each node's sensor_id as a parameter override).

        `peer_reader`: the process's one /mtd/peers reader (`agents`), which
        hands this agent every peer message through `take_peer`; None: its own.
        """
        super().__init__(node_name, **kwargs)
        self.peer_reader = peer_reader
        scenario_name = self.declare_parameter('scenario', 'standard').value
        self.algorithm_name = self.declare_parameter('algorithm', 'random').value
        self.sensor_id = self.declare_parameter('sensor_id', 0).value
        self.seed = self.declare_parameter('seed', 1).value
        self.run = self.declare_parameter('run', 0).value
        self.peer_timeout = self.declare_parameter('peer_timeout', 5.0).value
        self.world_timeout = self.declare_parameter('world_timeout', 15.0).value
        self.key = auth.RunKey.from_file(self.declare_parameter('run_key_file', '').value)
        try:
            algorithm_class = REGISTRY.get_class(self.algorithm_name)
        except AlgorithmError as exc:
            raise ScenarioError(f'parameter algorithm: {exc}') from None
        self.scenario = load_scenario(scenario_name)
        if not 0 <= self.sensor_id < self.scenario.n_sensors:
            raise ScenarioError(f'parameter sensor_id: {self.sensor_id} is not a sensor of '
                                f'{self.scenario.name} (0 .. {self.scenario.n_sensors - 1})')
        self.shares = bool(algorithm_class.shares)
        self.algorithm = None
        self.pending = None
        self.pending_since = None
        self.decided = -1
        self.last_step = None        # the run's last step, from the world's start event
        self.heard_world = None
        self.started = time.monotonic()
        self.forged_world = 0
        self.inbox = {}
        self.name = auth.sensor_name(self.sensor_id)
        self.dropped = auth.DropCounter(self.get_logger())
        self.finished = Future()
        self.obstacles_sub = self.create_subscription(Marker, topics.OBSTACLES, self.on_obstacles, topics.LATCHED_IN,
                                                      raw=True)
        self.events_sub = self.create_subscription(String, topics.EVENTS, self.on_event, topics.LOCKSTEP_IN,
                                                   event_callbacks=topics.QUIET_SUB)
        # A watchdog in wall time: sim time stands still while the world waits for this agent.
        self.timer = self.create_timer(0.05, self.on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_obstacles(self, data):
        if self.algorithm is not None:
            return
        try:
            obstacles = convert.decode_obstacles(deserialize_message(self.open(data, topics.OBSTACLES)[1], Marker))
        except auth.SealError:
            return
        except (convert.MessageError, ValueError, TypeError) as exc:
            self.dropped.add(topics.OBSTACLES, auth.WORLD, auth.MALFORMED, str(exc))
            return
        info = dataclasses.replace(WorldInfo.from_scenario(self.scenario), obstacles=obstacles)
        self.algorithm = make_algorithm(self.algorithm_name, self.sensor_id, info,
                                        algorithm_params(self.scenario, self.algorithm_name),
                                        agent_rng(self.seed, self.run, self.sensor_id))
        if self.algorithm.compiled:
            jit.load()      # before this agent says it is ready: its first step has the agent timeout to keep
        lockstep_pub = partial(self.create_publisher, qos_profile=topics.LOCKSTEP, event_callbacks=topics.QUIET_PUB)
        lockstep_sub = partial(self.create_subscription, qos_profile=topics.LOCKSTEP_IN,
                               event_callbacks=topics.QUIET_SUB, raw=True)
        if self.shares:
            self.peer_pub = lockstep_pub(PointCloud2, topics.PEERS)
            if self.peer_reader is None:
                self.peer_sub = lockstep_sub(PointCloud2, topics.PEERS, self.on_peer)
            else:
                self.peer_reader.adopt(self)
        self.command_pub = lockstep_pub(TwistStamped, topics.command_topic(self.sensor_id))
        self.observation_sub = lockstep_sub(PointCloud2, topics.observation_topic(self.sensor_id), self.on_observation)
        # Ready: the world starts once every agent has said so under the run key (a stranger's
        # publisher on this command topic must not look like this agent).
        self.join_pub = lockstep_pub(String, topics.JOIN)
        self.said = 0
        self.built_at = time.monotonic()
        self.alive_timer = None
        self.join_when_matched()

    def join_when_matched(self):
        """Say 'join' (and start the beacons) once this agent hears every peer's writer on /mtd/peers.

        The world starts when every agent has joined; an agent that joined
        before it had matched a peer's writer could wait past `peer_timeout`
        for that peer's first message while discovery catches up (10 % loss
        between hosts did it). After PEER_MATCH_S it joins with what it has.
        """
        if self.alive_timer is not None:
            return
        if self.shares and time.monotonic() - self.built_at < PEER_MATCH_S:
            reader = self.peer_sub if self.peer_reader is None else self.peer_reader.peer_sub
            if reader.get_publisher_count() < self.scenario.n_sensors:
                return
        self.say('join')
        self.alive_timer = self.create_timer(ALIVE_PERIOD_S, lambda: self.say('alive', dropped=self.dropped.rows()),
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

    def say(self, event, **fields):
        """'join' once, then 'alive' twice a second: the world tells a cut agent from a busy one by them.

        An 'alive' beacon carries what this agent has dropped so far, which the
        world passes on in its end event: nobody else reads an observation topic.

        'last' once its last command is out: its final drop counts, which the
        world waits for before it ends the run.

        Also 'short': a step decided without some live peer's message, which
        makes the run another than the one `mtd sim` gives; the world
        reports it to the evaluator.
        """
        self.said += 1                        # counted, so a replayed beacon is told from a new one
        text = json.dumps({'event': event, 'sensor': self.sensor_id, 'count': self.said, **fields})
        self.join_pub.publish(String(data=self.key.seal_event(text, self.name, topics.JOIN)))
        if event == 'join':                   # not every beacon: 50 agents would log 100 lines a second
            self.get_logger().info(f'sensor {self.sensor_id} runs {self.algorithm_name}')

    def open(self, data, topic, sender=auth.WORLD):
        """(sender, the bytes as sealed) by `sender` (None: any, for the caller to check); SealError is counted."""
        try:
            opened = self.key.open(data, topic, sender=sender)
        except auth.SealError as exc:
            self.dropped.add(topic, exc.sender, exc.kind, str(exc))
            if exc.sender == auth.WORLD and exc.kind == auth.BAD_SEAL and self.heard_world is None:
                self.forged_world += 1
                if self.forged_world in (1, 20):
                    self.get_logger().error(f"{self.forged_world} message(s) claim to be the world's and none "
                                            "verifies under this node's key: is run_key_file the run's key file?")
            raise
        if topic != topics.OBSTACLES:          # the map comes long before the first step: not a sign of life
            self.heard_world = time.monotonic()
        return opened

    def on_observation(self, data):
        topic = topics.observation_topic(self.sensor_id)
        try:
            step, sensor_id, position, targets, live = convert.decode_observation(self.open(data, topic)[1])
        except auth.SealError:
            return
        except convert.MessageError as exc:
            self.dropped.add(topic, auth.WORLD, auth.MALFORMED, str(exc))
            return
        if sensor_id != self.sensor_id:
            self.dropped.add(topic, auth.WORLD, auth.MALFORMED, f'an observation addressed to sensor {sensor_id}')
            return
        if step <= self.decided or (self.pending is not None and step <= self.pending[0]):
            self.dropped.add(topic, auth.WORLD, auth.STALE, f'an observation of step {step}, already decided or deciding')
            return
        self.pending = (step, position, targets, live)
        self.pending_since = time.monotonic()
        self.try_decide()

    def on_peer(self, data):
        got = self.read_peer(data, own=self.name)
        if got is not None:
            self.take_peer(*got)

    def read_peer(self, data, own=None):
        """(sender, message) of a sealed peer message whose sender speaks for itself; None (counted) otherwise.

        A message sealed by `own` (the agent's own, back from the topic) is
        verified and then left undecoded: `take_peer` would drop it anyway.
        """
        try:
            sender, inner = self.open(data, topics.PEERS, sender=None)
            if sender == own:
                return None
            message = convert.decode_peer(inner)
        except auth.SealError:
            return None
        except convert.MessageError as exc:
            self.dropped.add(topics.PEERS, '?', auth.MALFORMED, str(exc))
            return None
        if sender != auth.sensor_name(message.sensor_id) or not 0 <= message.sensor_id < self.scenario.n_sensors:
            self.dropped.add(topics.PEERS, sender, auth.WRONG_SENDER, f'sealed by {sender}, speaks for {message.sensor_id}')
            return None
        return sender, message

    def take_peer(self, sender, message):
        """Keep a verified peer message for the step it informs, unless it is this agent's own or stale."""
        if message.sensor_id == self.sensor_id:
            return
        if message.step < self.decided or message.sensor_id in self.inbox.get(message.step, {}):
            self.dropped.add(topics.PEERS, sender, auth.STALE, f'a peer message of step {message.step}')
            return
        self.inbox.setdefault(message.step, {})[message.sensor_id] = message
        self.try_decide()

    def on_event(self, msg):
        try:
            event = convert.decode_event(String(data=self.key.open_event(msg.data)))
        except auth.SealError as exc:
            self.dropped.add(topics.EVENTS, exc.sender, exc.kind, str(exc))
            return
        except convert.MessageError as exc:
            self.dropped.add(topics.EVENTS, auth.WORLD, auth.MALFORMED, str(exc))
            return
        self.heard_world = time.monotonic()
        if self.finished.done():
            return
        if event['event'] == 'start':
            self.check_run(event.get('run'))
            if isinstance(event.get('steps'), int):
                self.last_step = event['steps'] - 1
        if event['event'] == 'abort':
            self.finished.set_result(f'the world aborted the run: {event.get("reason", "no reason given")}')
        if event['event'] == 'timeout' and event.get('sensor') == self.sensor_id and not self.finished.done():
            self.finished.set_result(f'the world declared sensor {self.sensor_id} dead at step {event.get("step")} '
                                     f'({event.get("reason", "no reason given")}): stopping')
        if event['event'] == 'end' and not self.finished.done():
            self.finished.set_result(True)

    def check_run(self, run):
        """Stop if the run the world announces is not the one this agent's parameters describe."""
        if not isinstance(run, dict):
            return
        mine = {'scenario': hashlib.sha256(self.scenario.text.encode()).hexdigest()[:16], 'seed': self.seed,
                'run': self.run, 'algorithm': self.algorithm_name}
        unnamed = {'algorithm': ''}           # a world started without `algorithm` does not announce it
        differ = [f'{key} {mine[key]!r} here, {run.get(key)!r} in the world' for key in mine
                  if run.get(key) != mine[key] and run.get(key) != unnamed.get(key, mine[key])]
        if differ:
            self.finished.set_result(f'this agent\'s parameters disagree with the run: {"; ".join(differ)}')

    def on_timer(self):
        if self.algorithm is not None:
            self.join_when_matched()
        if not self.finished.done():
            since = self.heard_world if self.heard_world is not None else self.started
            limit = self.world_timeout if self.heard_world is not None else max(self.world_timeout, FIRST_CONTACT_S)
            if time.monotonic() - since > limit:
                self.finished.set_result(f'no word from the world for {limit:g} s: stopping')
                return
        if self.pending is not None and time.monotonic() - self.pending_since > self.peer_timeout:
            step = self.pending[0]
            have = set(self.inbox.get(step - 1, {}))
            missing = sorted(set(self.pending[3]) - have)
            self.get_logger().error(f'step {step}: no message from peers {missing}; deciding without them')
            self.say('short', step=step, missing=missing)
            self.try_decide(force=True)

    def try_decide(self, force=False):
        if self.pending is None:
            return
        step, position, targets, live = self.pending
        received = self.inbox.get(step - 1, {})
        needed = sorted(live) if self.shares else []
        if not force and not all(j in received for j in needed):
            return
        self.pending = None
        self.decided = step
        obs = Observation(step=step, sensor_id=self.sensor_id, position=position, targets=targets,
                          peers=tuple(received[j] for j in needed if j in received))
        displacement = self.algorithm.decide(obs)
        message = self.algorithm.message(obs)
        if message is not None:
            self.peer_pub.publish(self.key.seal(convert.peer_cloud(message), topics.PEERS, self.name))
        self.command_pub.publish(self.key.seal(convert.command_msg(step, self.sensor_id, displacement),
                                               topics.command_topic(self.sensor_id), self.name))
        if step == self.last_step:
            self.say('last', dropped=self.dropped.rows())
        for old in [s for s in self.inbox if s < step]:
            del self.inbox[old]


def deliver_last(node):
    """Stay until every reader has acknowledged the agent's last messages: exiting at once can take them along.

    The world has them (it stepped on them); the evaluator, which meters and
    records them, may not yet, and a writer that is gone repairs nothing. A
    reader that was killed never acknowledges, hence the bound.
    """
    for name in ('command_pub', 'peer_pub'):
        publisher = getattr(node, name, None)
        if publisher is not None:
            publisher.wait_for_all_acked(Duration(seconds=LAST_WORDS_S))


def main(args=None):
    run_node(SensorAgent, 'mtd_sensor_agent', args, wrap_up=deliver_last)


if __name__ == '__main__':
    main()
