"""A sensor agent's own start, on a real node in this process (its leased domain) with real DDS peers."""

import json
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from visualization_msgs.msg import Marker

from mtd_bringup.processes import ros_args
from mtd_core.scenario import load_scenario
from mtd_interfaces import auth, convert, topics
from mtd_sensor_agent.agent_node import SensorAgent


@pytest.fixture
def agent(tmp_path):
    key_path = auth.write_key_file(tmp_path / 'run.key')
    rclpy.init(args=ros_args(None, {'scenario': 'standard', 'algorithm': 'sj', 'sensor_id': 0, 'run_key_file': key_path}))
    node = SensorAgent()
    world = rclpy.create_node('fake_world')
    executor = SingleThreadedExecutor()
    for n in (node, world):
        executor.add_node(n)
    try:
        yield node, world, executor, auth.RunKey.from_file(str(key_path))
    finally:
        executor.shutdown(timeout_sec=0)
        for n in (node, world):
            n.destroy_node()
        rclpy.try_shutdown()


def spin_for(executor, seconds):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def test_a_sharing_agent_joins_only_once_it_hears_every_peers_writer(agent):
    """Joined before discovery matched a peer, it could wait past peer_timeout for that peer's first message."""
    node, world, executor, key = agent
    said = []
    world.create_subscription(String, topics.JOIN, lambda msg: said.append(json.loads(key.open_event_from(
        msg.data, None, topics.JOIN)[1])['event']), topics.LOCKSTEP_IN)
    obstacles = world.create_publisher(Marker, topics.OBSTACLES, topics.LATCHED)
    scenario = load_scenario('standard')
    obstacles.publish(key.seal(serialize_message(convert.obstacles_marker(scenario.obstacles, 0)), topics.OBSTACLES,
                               auth.WORLD))
    spin_for(executor, 3.0)
    assert node.algorithm is not None and said == []         # built, but only its own writer on /mtd/peers
    peers = [world.create_publisher(PointCloud2, topics.PEERS, topics.LOCKSTEP) for _ in range(scenario.n_sensors - 1)]
    deadline = time.monotonic() + 10.0
    while 'join' not in said and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert said[:1] == ['join'] and len(peers) == 4
