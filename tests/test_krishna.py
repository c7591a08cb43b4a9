"""Krishna's T-step-ahead planner: the DP, the per-cell target model, following, overlap, determinism."""

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from mtd_core import engine, geometry
from mtd_core.algorithms import REGISTRY, WorldInfo
from mtd_core.algorithms import krishna as K
from mtd_core.algorithms import krishna_planner as P
from mtd_core.algorithms.base import Observation
from mtd_core.packets import PeerMessage
from mtd_core.scenario import load_scenario, parse_scenario


def _info(area=200.0, fov=40.0, obstacles=(), walls=('top',), rate=0.025, sensors=1):
    points = np.array([{'top': (area / 2, area), 'left': (0.0, area / 2)}[w] for w in walls])
    return WorldInfo(area=area, fov=fov, sensor_speed=3.0, target_speed=2.0,
                     obstacles=geometry.as_segments(list(obstacles)), n_sensors=sensors,
                     source_points=points, source_walls=tuple(walls), emission_rate=rate)


def _agent(info, sensor_id=0, **params):
    return K.Krishna(sensor_id, info, dict(K.Krishna.defaults, **params), np.random.default_rng(0))


def _brute_force(values, nbr, start):
    horizon, n = values.shape
    best, best_path = -np.inf, None
    totals = []
    for moves in itertools.product(range(len(K.MOVES)), repeat=horizon):
        node, total, path = start, 0.0, []
        for t, m in enumerate(moves):
            node = nbr[node, m]
            if node == n:
                break
            total += values[t, node]
            path.append(node)
        else:
            totals.append(total)
            if total > best:
                best, best_path = total, path
    return best, best_path, np.array(totals)


# -- the space-time tree -------------------------------------------------------

def test_dp_on_a_hand_set_value_map():
    # T = 2 on a 5x5 window: one valuable node two steps east, reachable only by east-east.
    horizon = 2
    nbr = K.move_table(horizon).T
    values = np.zeros((horizon, 25))
    east2 = 4 * 5 + 2                              # window row 4 (x + 2), column 2 (y)
    values[1, east2] = 5.0
    values[0, 3 * 5 + 2] = 1.0                     # x + 1 on the way: worth 1 at step 1
    path, total = K.optimal_path(values, nbr, 12)
    assert list(path) == [3 * 5 + 2, east2] and total == 6.0
    # Nothing anywhere: stay (ties go to the first move, stay).
    path, total = K.optimal_path(np.zeros((horizon, 25)), nbr, 12)
    assert list(path) == [12, 12] and total == 0.0


@pytest.mark.parametrize('horizon, seed', [(2, 0), (3, 1), (4, 2)])
def test_dp_equals_brute_force_over_all_9_to_the_T_paths(horizon, seed):
    rng = np.random.default_rng(seed)
    nbr = K.move_table(horizon).T.copy()
    n = nbr.shape[0]
    # Random walls: forbid a third of the moves (never stay), and a few nodes altogether.
    blocked = rng.random(nbr.shape) < 0.33
    blocked[:, K.STAY] = False
    nbr[blocked] = n
    values = rng.random((horizon, n)) * (rng.random((horizon, n)) < 0.5)
    start = n // 2
    best, best_path, totals = _brute_force(values, nbr, start)
    path, total = K.optimal_path(values, nbr, start)
    assert total == pytest.approx(best, abs=1e-12)
    assert (total >= totals - 1e-12).all()
    # The DP's path is a legal path whose value is its total.
    node = start
    for t, nxt in enumerate(path):
        assert nxt in nbr[node] and nxt != n
        node = nxt
    assert sum(values[t, k] for t, k in enumerate(path)) == pytest.approx(best, abs=1e-12)


# -- the per-cell target model ---------------------------------------------------

def test_expected_count_is_higher_near_the_sources():
    info = _info(area=200.0, walls=('top', 'left'))
    for polygon_transit in (True, False):
        model = K.target_model(info, density_cell=10.0, rays=4000, polygon_transit=polygon_transit,
                               transit_samples=2000)
        D = model.expected
        near_top, near_left, far = D[10, 18], D[1, 10], D[18, 1]       # (105, 185), (15, 105), (185, 15)
        assert near_top > 3 * far and near_left > 3 * far
        # D decreases along the source's axis away from it.
        column = D[10, ::-1]
        assert (np.diff(column[:15]) < 0).all()
        assert np.allclose(model.expected, (model.detection_rate * model.escape_time).sum(axis=0))


def test_expected_count_total_is_littles_law_for_the_whole_area():
    """No obstacles, directional transit: sum of D = lambda * mean path length / u (exact model)."""
    area, rate, speed = 200.0, 0.025, 2.0
    model = K.target_model(_info(area=area, rate=rate), density_cell=10.0, rays=20000, polygon_transit=False)
    theta = (np.arange(200000) + 0.5) * np.pi / 200000
    # Top source at (area/2, area), direction (cos, -sin): leaves through the bottom or a side.
    length = np.minimum(area / np.sin(theta), (area / 2) / np.maximum(np.abs(np.cos(theta)), 1e-300))
    assert model.expected.sum() == pytest.approx(rate * length.mean() / speed, rel=1e-3)


def test_obstacle_shadows_the_cells_behind_it_from_the_source():
    open_info = _info(area=200.0)
    walled = _info(area=200.0, obstacles=[[80.0, 150.0, 120.0, 150.0]])
    p_open = K.target_model(open_info, rays=4000, transit_samples=2000).reach[0]
    p_wall = K.target_model(walled, rays=4000, transit_samples=2000).reach[0]
    behind = (slice(9, 11), slice(6, 12))              # x in [90, 110], y in [60, 120]: straight below
    assert (p_open[behind] > 0).all()
    assert (p_wall[behind] == 0).all()
    assert (p_wall[behind] < p_open[behind]).all()
    assert p_wall[:, 16:].sum() == pytest.approx(p_open[:, 16:].sum(), rel=0.05)   # above: untouched


def test_lattice_sight_agrees_with_geometry_visible():
    """Centre rule (partial_cells off): a node counts cell c iff geometry.visible sees c's centre."""
    info = _info(area=200.0, obstacles=[[60.0, 90.0, 140.0, 110.0], [30.0, 40.0, 30.0, 80.0]])
    agent = _agent(info, partial_cells=False, rays=2000, transit_samples=2000)
    lat, model = agent.planner.lattice, agent.planner.model
    centres = np.stack(np.meshgrid(model.centres_x, model.centres_y, indexing='ij'), -1).reshape(-1, 2)
    rng = np.random.default_rng(4)
    for i, j in rng.integers(0, lat.n[0], size=(60, 2)):
        seen = geometry.visible(lat.xy(i, j), centres, info.fov, info.obstacles)[0].reshape(model.shape)
        mine = np.zeros(model.shape, dtype=bool)
        w = lat.weight_x[i][:, None] * lat.weight_y[j][None, :] * lat.sight[i, j]
        for a, b in zip(*np.nonzero(w)):
            mine[lat.origin_x[i] + a, lat.origin_y[j] + b] = True
        assert (mine == seen).all(), (i, j)


# -- behaviour -----------------------------------------------------------------

def test_sensor_follows_a_seen_target_leaving_its_view():
    info = _info(area=200.0, rate=1e-6)                  # the statistics say almost nothing
    agent = _agent(info, rays=2000, transit_samples=2000)
    cell = agent.planner.lattice.cell
    pos = np.array([47, 47]) * cell                      # on a node, about (100, 100)
    target = np.array([[7, pos[0] + 15.0, pos[1], 2.0, 0.0]])   # heading +x, out of view in 3 steps
    idle = agent.decide(Observation(0, 0, pos, np.zeros((0, 5))))
    chase = agent.decide(Observation(0, 0, pos, target))
    # Toward the target (+x); the faint pull of the top source may add a +y component.
    assert chase[0] > 0 and np.hypot(*chase) <= info.sensor_speed + 1e-9
    assert not np.allclose(idle, chase)
    # The target's predicted path sets the plan: every waypoint keeps it in view.
    path = target[0, 1:3] + np.arange(1, agent.horizon + 1)[:, None] * target[0, 3:5]
    assert (np.abs(agent.plan - path) <= info.fov / 2).all()


def test_with_nothing_in_sight_the_kept_static_path_is_the_dp_optimum():
    info = _info(area=200.0)
    agent = _agent(info, rays=2000, transit_samples=2000)
    planner, cell = agent.planner, agent.planner.lattice.cell
    for node in [(47, 47), (3, 90), (60, 12)]:
        pos = np.array(node) * cell
        agent.decide(Observation(0, 0, pos, np.zeros((0, 5))))
        win = planner.window(*node)
        values = np.repeat(win.base[None, :], agent.horizon, axis=0)
        best, _ = K.optimal_path(values, win.nbr_t.T, win.centre)
        assert np.array_equal(agent.plan, win.xy[best])
        assert np.array_equal(planner.static_path(*node, None), best)


def test_overlap_penalty_steers_off_a_higher_priority_plan():
    info = _info(area=200.0, sensors=2)
    cell = K.Krishna.defaults['cell'] or info.sensor_speed / math.sqrt(2)
    pos = np.array([47, 40]) * cell                      # about (100, 85): the source is up (+y)
    horizon = K.Krishna.defaults['horizon']
    peer_at = np.array([pos[0], pos[1] + 25.0])          # the peer hovers just above, covering the way up
    peer = PeerMessage(sensor_id=0, step=9, position=tuple(peer_at), goal=tuple(peer_at),
                       plan=np.repeat(peer_at[None], horizon, axis=0))
    obs = Observation(step=10, sensor_id=1, position=pos, targets=np.zeros((0, 5)), peers=(peer,))
    free = _agent(info, 1, overlap_penalty=0.0, rays=2000, transit_samples=2000)
    shy = _agent(info, 1, overlap_penalty=1.0, rays=2000, transit_samples=2000)
    up = free.decide(obs)
    away = shy.decide(obs)
    assert up[1] > 0                                      # no penalty: climb toward the source
    assert away[1] <= 0 and not np.allclose(free.plan, shy.plan)
    # Only higher priority counts: the same plan from sensor 2 changes nothing.
    low = dataclasses.replace(peer, sensor_id=2)
    assert np.allclose(shy.decide(dataclasses.replace(obs, peers=(low,))), up)


def test_message_carries_position_and_plan_only():
    info = _info(area=200.0)
    agent = _agent(info, rays=2000, transit_samples=2000)
    pos = np.array([101.3, 99.1])                        # off the lattice: first step onto a node
    target = np.array([[3, 110.0, 100.0, 0.0, 2.0]])
    obs = Observation(0, 0, pos, target)
    command = agent.decide(obs)
    msg = agent.message(obs)
    assert np.hypot(*command) <= info.sensor_speed / 2 + 1e-9
    lat = agent.planner.lattice
    assert np.allclose(pos + command, np.round((pos + command) / lat.cell) * lat.cell)
    assert msg.plan.shape == (agent.horizon, 2) and len(msg.targets) == 0
    assert msg.goal == tuple(msg.plan[0]) and msg.position == tuple(pos) and msg.step == 0
    steps = np.diff(np.vstack([pos + command, msg.plan]), axis=0)
    assert (np.hypot(steps[:, 0], steps[:, 1]) <= info.sensor_speed + 1e-9).all()


def test_scenario_parameters_are_type_checked():
    base = load_scenario('standard').text
    ok = parse_scenario(base + '\nalgorithms:\n  krishna: {horizon: 4, overlap_penalty: 0.5, polygon_transit: false}\n')
    assert ok.algorithms['krishna']['horizon'] == 4
    with pytest.raises(ValueError, match='horizon'):
        parse_scenario(base + '\nalgorithms:\n  krishna: {horizon: 2.5}\n')
    with pytest.raises(ValueError, match='polygon_transit'):
        parse_scenario(base + '\nalgorithms:\n  krishna: {polygon_transit: 1}\n')
    assert REGISTRY['krishna'] is K.Krishna
    assert K.Krishna.cooperation == 'implicit' and K.Krishna.shares == ('position', 'plan')


# -- whole runs ------------------------------------------------------------------

def test_runs_are_deterministic():
    scenario = load_scenario('standard')
    a = engine.run_once(scenario, 'known', 'krishna', seed=1, steps=50, warmup=20, keep_trails=True)
    b = engine.run_once(scenario, 'known', 'krishna', seed=1, steps=50, warmup=20, keep_trails=True)
    assert np.array_equal(a.counts, b.counts)
    assert np.array_equal(a.trails, b.trails)
    assert (a.peer_bytes > 0).all()


def test_beats_the_random_baseline_in_the_known_case():
    scenario = load_scenario('standard')
    krishna, _ = engine.run_many(scenario, 'known', 'krishna', seed=7, runs=3, steps=300)
    random, _ = engine.run_many(scenario, 'known', 'random', seed=7, runs=3, steps=300)
    k1, r1 = krishna.k[1], random.k[1]
    print(f'known, 3 runs x 300 steps: k=1 fraction krishna {k1:.3f}, random {r1:.3f}')
    assert k1 > r1


# -- the compiled kernels against the numpy they stand for ---------------------

@given(hnp.arrays(np.float64, st.integers(0, 700), elements=st.floats(-1e6, 1e6, allow_nan=False)))
def test_pairwise_sum_is_numpys_sum_to_the_bit(values):
    assert P.pairwise_sum(values, 0, len(values)) == values.sum()


def _numpy_sight_sums(out, cell_values, win, lat):
    """Planner.seen_value's line-of-sight sums as numpy code: each (t, node) of win.reach, block times weight, summed."""
    T, cx, cy = cell_values.shape
    B, w = lat.block, len(win.gi)
    padded = np.zeros((T, cx + B, cy + B))
    padded[:, :cx, :cy] = cell_values
    for t, h in zip(*np.nonzero(win.reach)):
        node = win.hidden[h]
        i, j = win.gi[node // w], win.gj[node % w]
        x, y = lat.origin_x[i] - win.cells[0], lat.origin_y[j] - win.cells[2]
        weight = lat.weight_x[i][:, None] * lat.weight_y[j][None, :] * np.where(lat.sight[i, j], 1.0, 0.0)
        out[t, node] = (padded[t, x:x + B, y:y + B] * weight).ravel().sum()
    return out


@pytest.mark.parametrize('seed', range(6))
def test_seen_value_near_obstacles_equals_the_numpy_sums(seed):
    """The line-of-sight block sums of the window nodes near obstacles (the kernel sight_sums) are numpy's to the bit."""
    scenario = load_scenario('obstacles8')
    agent = REGISTRY['krishna'](0, WorldInfo.from_scenario(scenario), dict(K.Krishna.defaults),
                                np.random.default_rng(0))
    planner, lat = agent.planner, agent.planner.lattice
    rng = np.random.default_rng(seed)
    tried = 0
    while tried < 5:
        win = planner.window(*rng.integers(0, lat.n[0], 2))
        if not len(win.hidden):
            continue
        tried += 1
        x0, x1, y0, y1 = win.cells
        values = rng.uniform(0, 1, (agent.horizon, x1 - x0, y1 - y0)) * (rng.uniform(0, 1, (x1 - x0, y1 - y0)) > 0.3)
        if seed % 2:            # as the cells higher-priority sensors see: a patch, zero (and a -0.0) elsewhere
            a, b = rng.integers(0, x1 - x0), rng.integers(0, y1 - y0)
            patch = np.zeros_like(values)
            patch[:, a:a + 4, b:b + 4] = values[:, a:a + 4, b:b + 4]
            patch[rng.integers(0, agent.horizon), rng.integers(0, x1 - x0), rng.integers(0, y1 - y0)] = -0.0
            values = patch
        expected = (win.wx @ values @ win.wy.T).reshape(agent.horizon, -1)
        assert planner.seen_value(win, values).tobytes() == _numpy_sight_sums(expected, values, win, lat).tobytes()
