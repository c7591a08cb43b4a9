"""The world node's own bookkeeping of what agents tell it, on a real node in this process (its leased domain)."""

import json
import time

import numpy as np
import pytest
import rclpy
from std_msgs.msg import String

from mtd_bringup.processes import ros_args
from mtd_interfaces import auth, topics
from mtd_world.world_node import MAX_DROP_ROWS, WorldNode


@pytest.fixture
def world(tmp_path):
    key_path = auth.write_key_file(tmp_path / 'run.key')
    rclpy.init(args=ros_args(None, {'scenario': 'standard', 'steps': 3, 'warmup': 10, 'run_key_file': key_path}))
    node = WorldNode()
    reported = []
    node.report = lambda event, **fields: reported.append({'event': event, **fields})
    try:
        yield node, auth.RunKey.from_file(str(key_path)), reported
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def beacon(key, sensor, count, **fields):
    """What agent `sensor` says on /mtd/join, sealed as the agent seals it."""
    text = json.dumps({'sensor': sensor, 'count': count, **fields})
    return String(data=key.seal_event(text, auth.sensor_name(sensor), topics.JOIN))


ROWS = [{'topic': topics.observation_topic(1), 'writer': 'world', 'kind': auth.STALE, 'count': 4}]


def test_an_agents_drop_counts_are_kept_from_its_last_beacon_for_the_end_event(world):
    node, key, _ = world
    node.on_join(beacon(key, 1, 1, event='alive', dropped=ROWS))
    node.on_join(beacon(key, 1, 2, event='alive', dropped=[dict(ROWS[0], count=9)]))
    assert node.agent_dropped == {1: [dict(ROWS[0], count=9)]}


def at_last_step_with_every_command(node):
    """The world deciding its last step, every live agent's command in (as `on_command` leaves it)."""
    while node.world.step_index < node.total_steps - 1:
        node.world.advance(np.zeros((node.scenario.n_sensors, 2)))
    node.evaluator_live = False
    node.step_started = node.stepping_since = time.monotonic()
    node.snapshot = node.world.observe()
    node.commands = {i: np.zeros(2) for i in node.live}


def test_the_run_ends_only_once_every_agent_has_said_its_last_word_with_its_final_drop_counts(world):
    node, key, reported = world
    at_last_step_with_every_command(node)
    node.try_advance()
    for i in sorted(node.live)[:-1]:
        node.on_join(beacon(key, i, 1, event='last', dropped=ROWS if i == 1 else []))
    assert not node.finished.done()
    node.on_join(beacon(key, max(node.live), 1, event='last', dropped=[]))
    assert node.finished.done()
    (end,) = [e for e in reported if e['event'] == 'end']
    assert end['dead'] == [] and end['agents_dropped'] == {'1': ROWS}


def test_an_agent_that_never_says_its_last_word_is_declared_dead(world):
    node, key, reported = world
    at_last_step_with_every_command(node)
    for i in sorted(node.live)[1:]:
        node.on_join(beacon(key, i, 1, event='last', dropped=[]))
    node.step_started -= node.agent_timeout + 1
    node.on_timer()
    timeout, end = [e for e in reported if e['event'] in ('timeout', 'end')]
    assert timeout['sensor'] == 0 and 'no last word' in timeout['reason'] and end['dead'] == [0]


@pytest.mark.parametrize('rows', [
    'not rows', [{'topic': 1}], [dict(ROWS[0], count=-1)], [dict(ROWS[0], count=1.5)], [dict(ROWS[0], extra=1)],
    [dict(ROWS[0], topic='x' * 201)], ROWS * (MAX_DROP_ROWS + 1)])
def test_drop_counts_that_are_not_rows_are_dropped_and_counted(world, rows):
    node, key, _ = world
    node.on_join(beacon(key, 2, 1, event='alive', dropped=rows))
    assert node.agent_dropped == {}
    assert node.dropped.counts[(topics.JOIN, 'sensor_2', auth.MALFORMED)] == 1


def test_a_short_step_becomes_a_run_event_and_a_malformed_one_is_dropped(world):
    node, key, reported = world
    node.on_join(beacon(key, 3, 1, event='short', step=12, missing=[2]))
    assert reported == [{'event': 'short', 'sensor': 3, 'step': 12, 'missing': [2]}]
    node.on_join(beacon(key, 3, 2, event='short', step='12', missing=[2]))
    assert len(reported) == 1 and node.dropped.counts[(topics.JOIN, 'sensor_3', auth.MALFORMED)] == 1


def test_a_short_step_said_for_another_sensor_is_a_wrong_sender(world):
    node, key, reported = world
    text = json.dumps({'sensor': 4, 'count': 1, 'event': 'short', 'step': 12, 'missing': [2]})
    node.on_join(String(data=key.seal_event(text, auth.sensor_name(3), topics.JOIN)))
    assert reported == [] and node.dropped.counts[(topics.JOIN, 'sensor_3', auth.WRONG_SENDER)] == 1


def test_the_drop_counter_counts_every_drop_and_logs_one_line_a_period():
    """rclpy's own throttle costs 1.5 ms a call: a flood must not reach the logger once per message."""
    class Logger:
        lines = []

        def warning(self, text, **kwargs):
            self.lines.append((text, kwargs))
    logger = Logger()
    counter = auth.DropCounter(logger)
    for _ in range(1000):
        counter.add(topics.PEERS, '?', auth.BAD_SEAL, 'junk')
    assert counter.counts[(topics.PEERS, '?', auth.BAD_SEAL)] == 1000
    assert logger.lines == [(f'dropped a message on {topics.PEERS} (bad seal): junk', {})]
