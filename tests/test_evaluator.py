"""The evaluator's own bookkeeping, on a real node in this process (its leased domain): messages it never heard."""

import dataclasses

import numpy as np
import pytest
import rclpy

from mtd_bringup.launch import degraded_lines
from mtd_bringup.processes import ros_args
from mtd_core.engine import world_rng
from mtd_core.packets import PeerMessage
from mtd_core.world import World
from mtd_evaluator.evaluator_node import Evaluator
from mtd_interfaces import auth, convert, topics

STEPS, WARMUP = 3, 10


@pytest.fixture
def evaluator(tmp_path):
    key = auth.write_key_file(tmp_path / 'run.key')
    rclpy.init(args=ros_args(None, {'scenario': 'standard', 'algorithm': 'parker', 'steps': STEPS, 'warmup': WARMUP,
                                    'run_key_file': key, 'summary_path': tmp_path / 'summary.json'}))
    node = Evaluator()
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _send_all(node, skip=()):
    """Every step record and peer message of a whole run, as the world and the agents send them, less `skip`.

    A skipped command is one the world's record of that step does not hold.
    """
    world = World(node.scenario, 'known', world_rng(1, 0))
    for step in range(WARMUP, WARMUP + STEPS):
        snapshot = dataclasses.replace(world.observe(), step=step)
        commands = {i: np.array([1.0, 0.0]) for i in range(node.n) if ('cmd', i, step) not in skip}
        node.take(topics.STEP, auth.WORLD, convert.step_record(snapshot, commands, tuple(range(node.n))))
        for i in range(node.n):
            if ('peer', i, step) not in skip:
                message = PeerMessage(sensor_id=i, step=step, position=(1.0, 2.0))
                node.take(topics.PEERS, auth.sensor_name(i), convert.peer_cloud(message))
        world.advance(np.zeros((node.n, 2)))


def test_a_whole_run_misses_nothing(evaluator):
    _send_all(evaluator)
    assert evaluator.missing(complete=True) == []


def test_a_command_and_a_peer_message_that_never_came_are_named_and_make_the_run_degraded(evaluator):
    _send_all(evaluator, skip={('cmd', 3, WARMUP + 1), ('peer', 1, WARMUP + 2)})
    missing = evaluator.missing(complete=True)
    assert missing == [{'topic': topics.PEERS, 'sender': 'sensor_1', 'expected': STEPS, 'heard': STEPS - 1},
                       {'topic': topics.command_topic(3), 'sender': 'sensor_3', 'expected': STEPS, 'heard': STEPS - 1}]
    lines = degraded_lines({'complete': True, 'missing': missing})
    assert lines == [f'the evaluator heard 2 of the 3 messages sensor_1 sent on {topics.PEERS}: the bandwidth '
                     'figures and the bag lack the rest',
                     f'the evaluator heard 2 of the 3 messages sensor_3 sent on {topics.command_topic(3)}: the '
                     'bandwidth figures and the bag lack the rest']


def test_a_dead_sensor_or_a_cut_run_is_not_counted_twice(evaluator):
    _send_all(evaluator, skip={('cmd', 2, WARMUP + 2), ('peer', 2, WARMUP + 2)})
    assert evaluator.missing(complete=False) == []        # a cut run says so already
    evaluator.events.append({'event': 'timeout', 'sensor': 2, 'step': WARMUP + 2, 'reason': 'no command'})
    assert evaluator.missing(complete=True) == []         # and so does a lost sensor


def test_the_meter_counts_what_was_taken(evaluator):
    _send_all(evaluator, skip={('peer', 0, WARMUP)})
    rows = {(r['topic'], r['sender']): r['messages'] for r in evaluator.meter.rows(STEPS, 0.3)}
    assert rows[(topics.PEERS, 0)] == STEPS - 1 and rows[(topics.command_topic(0), 0)] == STEPS
    assert rows[(topics.observation_topic(0), 0)] == STEPS
    assert np.isclose(sum(r['messages'] for r in evaluator.meter.rows(STEPS, 0.3)), 3 * 5 * STEPS - 1)


def test_the_meter_charges_each_observation_and_command_the_bytes_the_world_and_the_agents_sent(evaluator):
    """The step record stands for 2 S messages; the meter charges each the size of the bytes that travelled."""
    world = World(evaluator.scenario, 'known', world_rng(1, 0))
    snapshot = dataclasses.replace(world.observe(), step=WARMUP)
    commands = {i: np.array([0.5 * i, -1.0]) for i in range(evaluator.n)}
    evaluator.take(topics.STEP, auth.WORLD, convert.step_record(snapshot, commands, (0, 2)))
    sent = convert.observation_messages(snapshot, (0, 2)) + [
        (topics.command_topic(i), convert.command_msg(WARMUP, i, commands[i])) for i in range(evaluator.n)]
    tallies = {topic: tally.bytes for (_, topic, _), tally in evaluator.meter.tallies.items()}
    assert tallies == {topic: len(data) for topic, data in sent}
    assert evaluator.counted.tolist() == [True] + [False] * (evaluator.steps - 1)
    assert evaluator.counts[0].tolist() == snapshot.detection_counts().tolist()


def test_a_step_record_that_lies_about_what_it_holds_is_dropped_as_malformed(evaluator):
    world = World(evaluator.scenario, 'known', world_rng(1, 0))
    snapshot = dataclasses.replace(world.observe(), step=WARMUP)
    fewer_sensors = dataclasses.replace(snapshot, sensors=snapshot.sensors[:3], seen=snapshot.seen[:3])
    with pytest.raises(convert.MessageError, match='sensors 0..4'):
        evaluator.take(topics.STEP, auth.WORLD, convert.step_record(fewer_sensors, {}, ()))
    with pytest.raises(convert.MessageError, match='a sensor twice or one the run does not have'):
        evaluator.take(topics.STEP, auth.WORLD, convert.step_record(snapshot, {7: np.zeros(2)}, ()))
    assert not evaluator.counted.any()
