"""Sukhatme-Jung region-based tracking (paper section III.C): regions, densities, deployment."""

import numpy as np
import pytest

from mtd_core import engine
from mtd_core.algorithms import REGISTRY, WorldInfo
from mtd_core.algorithms.base import Observation
from mtd_core.algorithms.sj_regions import build_regions
from mtd_core.packets import PeerMessage
from mtd_core.scenario import load_scenario, with_overrides

AREA, FOV, SPEED = 600.0, 60.0, 3.0


def sj(position, obstacles=(), **params):
    info = WorldInfo(area=AREA, fov=FOV, sensor_speed=SPEED, target_speed=2.0,
                     obstacles=np.asarray(obstacles, dtype=float).reshape(-1, 4), n_sensors=3,
                     source_points=np.zeros((0, 2)), source_walls=(), emission_rate=0.025)
    cls = REGISTRY['sj']
    return cls(0, info, {**cls.defaults, **params}, np.random.default_rng(0)), np.asarray(position, dtype=float)


def rows(*targets):
    """(id, x, y) triples as (N, 5) target rows."""
    return np.array([[i, x, y, 0.0, 0.0] for i, x, y in targets], dtype=float).reshape(-1, 5)


def peer(sensor_id, position, goal=None, targets=()):
    return PeerMessage(sensor_id, 4, tuple(position), tuple(position if goal is None else goal), rows(*targets))


def observe(position, targets=(), peers=()):
    return Observation(step=5, sensor_id=0, position=position, targets=rows(*targets), peers=tuple(peers))


def test_wall_with_a_gap_makes_two_adjacent_regions():
    regions = build_regions(AREA, [[300.0, 0.0, 300.0, 400.0]], cells=1)
    assert len(regions) == 2
    left, right = regions.locate(np.array([[100.0, 100.0], [500.0, 100.0]]))
    assert left != right
    assert regions.locate(np.array([100.0, 550.0])) == left
    assert regions.adjacency[left, right] and regions.hops[left, right] == 1
    portal = regions.portals[left, right]
    assert portal[0] == pytest.approx(300.0, abs=3.0) and portal[1] == pytest.approx(500.0)
    assert regions.locate(portal) == right
    assert regions.areas == pytest.approx([180000.0, 180000.0])


def test_wall_without_a_gap_disconnects():
    regions = build_regions(AREA, [[300.0, 0.0, 300.0, 600.0]], cells=1)
    assert len(regions) == 2
    assert not regions.adjacency.any() and np.isinf(regions.hops[0, 1])


def test_single_obstacle_gives_four_trapezoids_above_and_below_not_adjacent():
    regions = build_regions(AREA, [[200.0, 300.0, 400.0, 300.0]], cells=1)
    assert len(regions) == 4
    left, right, above, below = regions.locate(np.array([[100, 300], [500, 300], [300, 450], [300, 150.0]]))
    assert len({left, right, above, below}) == 4
    adjacent = {frozenset(map(int, e)) for e in np.argwhere(regions.adjacency)}
    assert adjacent == {frozenset(e) for e in ((left, above), (left, below), (right, above), (right, below))}
    assert regions.hops[above, below] == 2


def test_no_obstacles_is_a_coarse_grid():
    regions = build_regions(AREA, [], cells=3)
    assert len(regions) == 9 and regions.areas == pytest.approx(np.full(9, 40000.0))
    assert regions.adjacency.sum() == 2 * 12
    corner, centre = regions.locate(np.array([[50.0, 50.0], [300.0, 300.0]]))
    assert regions.hops[corner, centre] == 2


def test_region_map_is_cached():
    obstacles = [[300.0, 0.0, 300.0, 400.0]]
    assert build_regions(AREA, obstacles, cells=1) is build_regions(AREA, np.array(obstacles), cells=1)


def test_slivers_merge_but_never_across_an_obstacle():
    scenario = load_scenario('standard')
    regions = build_regions(scenario.area, scenario.obstacles, cells=3, min_width=30.0)
    thick = [2.0 * p.area / p.length for p in regions.polygons]
    assert min(thick) >= 30.0
    assert sum(regions.areas) == pytest.approx(scenario.area ** 2)


def test_duplicate_target_ids_count_once():
    agent, here = sj((100.0, 100.0))
    regions = agent.regions
    peers = [peer(1, (500.0, 500.0), targets=[(1, 102.0, 101.0), (2, 150.0, 150.0)]),
             peer(2, (500.0, 100.0), goal=(300.0, 300.0), targets=[(2, 151.0, 150.0), (3, 350.0, 350.0)])]
    n_targets, n_sensors = agent.densities(observe(here, [(1, 100.0, 100.0)], peers))
    assert n_targets.sum() == 3
    assert n_targets[regions.locate(here)] == 2 and n_targets[regions.locate(np.array([300.0, 300.0]))] == 1
    expected = np.zeros(len(regions), dtype=int)
    for p in ((500.0, 500.0), (500.0, 100.0), (300.0, 300.0)):
        expected[regions.locate(np.array(p))] += 1
    assert np.array_equal(n_sensors, expected)


def test_moves_to_a_denser_region():
    agent, here = sj((100.0, 100.0), replan_probability=1.0)
    dense = [(i, 90.0 + 5 * i, 500.0) for i in range(4)]
    command = agent.decide(observe(here, peers=[peer(1, (500.0, 100.0), targets=dense)]))
    assert agent.goal == agent.regions.locate(np.array([100.0, 500.0]))
    assert command[1] > 0.5 * SPEED
    message = agent.message(observe(here))
    assert agent.regions.locate(np.array(message.goal)) == agent.goal


def test_hysteresis_keeps_the_region_for_a_small_gain():
    agent, here = sj((100.0, 100.0), margin=1.0, replan_probability=1.0)
    dense = [(i, 90.0 + 5 * i, 500.0) for i in range(4)]
    agent.decide(observe(here, peers=[peer(1, (500.0, 100.0), targets=dense)]))
    assert agent.goal == agent.regions.locate(here)


def test_replans_at_once_when_its_targets_leave_the_goal_region():
    agent, here = sj((190.0, 100.0), replan_probability=0.0)
    command = agent.decide(observe(here, [(1, 215.0, 100.0)]))
    assert agent.goal == agent.regions.locate(np.array([215.0, 100.0])) != agent.regions.locate(here)
    assert command == pytest.approx([SPEED, 0.0])
    quiet, _ = sj((190.0, 100.0), replan_probability=0.0)
    quiet.decide(observe(here, peers=[peer(1, (500.0, 500.0), targets=[(1, 300.0, 100.0), (2, 310.0, 100.0)])]))
    assert quiet.goal == quiet.regions.locate(here)


def test_inside_a_region_moves_toward_the_cog_of_targets_in_view():
    agent, here = sj((100.0, 100.0))
    command = agent.decide(observe(here, [(1, 125.0, 110.0), (2, 125.0, 90.0)]))
    assert command[0] == pytest.approx(SPEED) and command[1] == pytest.approx(0.0)
    message = agent.message(observe(here, [(1, 125.0, 110.0), (2, 125.0, 90.0)]))
    assert message.goal == pytest.approx((125.0, 100.0)) and len(message.targets) == 2


def test_keeps_half_the_sensing_range_from_the_cog():
    agent, here = sj((100.0, 100.0))
    command = agent.decide(observe(here, [(1, 105.0, 100.0)]))
    assert command == pytest.approx([-SPEED, 0.0])            # 5 away, wants 15


def test_repelled_by_a_teammate_while_following():
    agent, here = sj((100.0, 100.0))
    command = agent.decide(observe(here, [(1, 100.0, 115.0)], peers=[peer(1, (110.0, 100.0))]))
    assert command[0] < -0.5 * SPEED


def test_detours_round_an_obstacle_in_the_way():
    agent, here = sj((100.0, 100.0), obstacles=[[150.0, 50.0, 150.0, 120.0]])
    command = agent.toward(here, np.array([200.0, 100.0]))
    assert command[1] > 0.0                                   # heads for the upper tip at (150, 120)


def test_deterministic():
    scenario = load_scenario('standard')
    a = engine.run_once(scenario, 'unknown', 'sj', seed=1, steps=50, warmup=20)
    b = engine.run_once(scenario, 'unknown', 'sj', seed=1, steps=50, warmup=20)
    assert np.array_equal(a.counts, b.counts)
    assert np.array_equal(a.peer_bytes, b.peer_bytes)


def test_the_urgency_readings_surplus_and_ratio_and_the_remembered_counts():
    algo, pos = sj((100.0, 100.0))
    here = algo.regions.locate(pos)
    targets = [(i, 100.0 + i, 100.0) for i in range(6)]
    obs = observe(pos, targets, peers=[peer(1, (110.0, 110.0))])
    u = algo.urgency(obs)
    assert u[here] == pytest.approx((6 - 1 - 1) * algo.urgency_scale[here])          # the default, surplus
    ratio, _ = sj((100.0, 100.0), urgency='ratio')
    assert ratio.urgency(obs)[here] == pytest.approx(6 / 2)                           # targets per sensor
    keeps, _ = sj((100.0, 100.0), memory=10.0)
    keeps.decide(observe(pos, targets))
    for _ in range(10):
        keeps.decide(observe(pos))                                                    # the targets are gone
    assert keeps.remembered[here] == pytest.approx(6 * 0.5, rel=1e-9)                 # half of them after a half-life
    assert keeps.urgency(observe(pos))[here] == pytest.approx((3 - 0 - 1) * keeps.urgency_scale[here])


def test_remembering_what_was_seen_keeps_a_count_only_where_no_sensor_stands():
    algo, pos = sj((100.0, 100.0), memory=10.0, remember='seen')
    here = algo.regions.locate(pos)
    far = np.array([500.0, 500.0])
    there = algo.regions.locate(far)
    assert here != there
    algo.decide(observe(pos, [(1, 100.0, 100.0)], peers=[peer(1, far, targets=[(7, 500.0, 500.0), (8, 510.0, 500.0)])]))
    assert algo.remembered[here] == 1 and algo.remembered[there] == 2
    for _ in range(10):
        algo.decide(observe(pos))                  # its own region is seen empty; the peer's is no longer seen
    assert algo.remembered[here] == 0 and algo.remembered[there] == pytest.approx(1.0, rel=1e-9)


def test_without_packets_it_decides_as_if_no_peer_had_sent_any_and_sends_no_targets():
    """`peers: ignore` (the ablation of the broadcast): the peers' targets, positions and goals change nothing."""
    targets = [(1, 125.0, 110.0), (2, 125.0, 90.0)]
    peers = [peer(1, (110.0, 100.0), targets=[(1, 125.0, 110.0), (9, 100.0, 500.0), (10, 105.0, 500.0)]),
             peer(2, (130.0, 95.0), goal=(100.0, 500.0), targets=[(11, 110.0, 500.0)])]
    alone, here = sj((100.0, 100.0), peers='ignore', replan_probability=1.0)
    heard, _ = sj((100.0, 100.0), replan_probability=1.0)
    lonely, _ = sj((100.0, 100.0), replan_probability=1.0)
    differs = 0
    for _ in range(20):
        command = alone.decide(observe(here, targets, peers))
        assert command == pytest.approx(lonely.decide(observe(here, targets)))
        differs += heard.decide(observe(here, targets, peers)) != pytest.approx(command)
    assert differs                                                       # the default does hear them
    message = alone.message(observe(here, targets))
    assert message.targets.shape == (0, 5) and message.position == (100.0, 100.0)
    assert len(heard.message(observe(here, targets)).targets) == 2
    scenario = load_scenario('standard')
    default = engine.run_once(scenario, 'unknown', 'sj', seed=1, steps=200, warmup=300)
    ablated = engine.run_once(with_overrides(scenario, {'algorithms.sj.peers': 'ignore'}), 'unknown', 'sj',
                              seed=1, steps=200, warmup=300)
    assert not np.array_equal(default.counts, ablated.counts)
    assert (ablated.peer_bytes == ablated.peer_bytes[0]).all()          # positions and goals only, no target rows
    assert ablated.peer_bytes.sum() < default.peer_bytes.sum()
