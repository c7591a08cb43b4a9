"""The compiled kernels equal, bit for bit, the numpy code they replaced, on random and degenerate inputs.

Each `_numpy_*` function here is that numpy code as it was, kept only as
the reference, with one change: its `np.dot` of two 2-vectors is `dot2`, the
rounding of the host the kernels were made on, since OpenBLAS picks its ddot
by CPU and np.dot is not one function across hosts (`test_dot_...`).
Coordinates are drawn from a few small values as well as from any finite
float, so collinear, touching and zero-length segments, points on FOV edges,
signed zeros and empty arrays all come up. Equal means the same bytes: -0.0
and 0.0 differ. Every NaN counts as one: IEEE 754 leaves a NaN's sign to the
hardware, and which operand's NaN an operation passes on varies with the
order of instructions, which differs between BLAS kernels.
"""

import dataclasses
import fractions
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

from mtd_core import geometry, geometry_kernels, mobile_ceiling
from mtd_core.algorithms import REGISTRY, WorldInfo, parker, parker_kernels, sj_regions
from mtd_core.algorithms.base import Observation
from mtd_core.encoding import Encoding
from mtd_core.engine import observation, transmit, warm_up
from mtd_core.jit import interpreted
from mtd_core.packets import PeerMessage
from mtd_core.scenario import load_scenario
from mtd_core.world import World

EXAMPLES = max(200, hsettings.default.max_examples)
COORD = st.one_of(st.sampled_from([0.0, -0.0, 1.0, -1.0, 2.0, 0.5, 3.0, 1e-300]),
                  st.floats(-1e3, 1e3, allow_nan=False), st.floats(-1e300, 1e300, allow_nan=False))
POINTS = st.lists(st.tuples(COORD, COORD), max_size=12).map(lambda p: np.array(p, dtype=float).reshape(-1, 2))
SEGMENTS = st.lists(st.tuples(COORD, COORD, COORD, COORD), max_size=6).map(
    lambda s: np.array(s, dtype=float).reshape(-1, 4))


def same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind == 'f' and b.dtype == a.dtype:
        a, b = (np.where(np.isnan(x), np.nan, x) for x in (a, b))
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def fma(x, y, z):
    """x * y + z rounded once, exactly (Python 3.11 has no math.fma); IEEE's infinities and NaNs as x * y + z."""
    if not np.isfinite(x) or not np.isfinite(y):
        with np.errstate(all='ignore'):
            return float(np.float64(x) * y + z)
    if not np.isfinite(z):
        return z        # the exact product is finite, however large
    exact = fractions.Fraction(x) * fractions.Fraction(y) + fractions.Fraction(z)
    try:
        return float(exact)
    except OverflowError:
        return np.inf if exact > 0 else -np.inf


def dot2(u, v):
    """np.dot of two 2-vectors as OpenBLAS's Haswell and SkylakeX ddot round it, 0.0 + fma(u1, v1, u0 v0): the
    numpy code's rounding on the Intel hosts the kernels were made on, and the kernels' on every host."""
    with np.errstate(all='ignore'):
        return np.float64(0.0 + fma(float(u[1]), float(v[1]), float(np.float64(u[0]) * v[0])))


def pairs(draw, n=None):
    """Two (N, 2) point arrays of one length."""
    p = draw(POINTS if n is None else st.just(n))
    q = draw(st.lists(st.tuples(COORD, COORD), min_size=len(p), max_size=len(p)))
    return p, np.array(q, dtype=float).reshape(-1, 2)


def _numpy_segments_cross(p, q, segments):
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    q = np.asarray(q, dtype=float).reshape(-1, 2)
    segments = geometry.as_segments(segments)
    if len(segments) == 0 or len(p) == 0:
        return np.zeros((len(p), len(segments)), dtype=bool)
    ax, ay, bx, by = segments.T
    cols = np.stack([ax, ay, bx, by, bx - ax, by - ay,
                     np.minimum(ax, bx), np.maximum(ax, bx), np.minimum(ay, by), np.maximum(ay, by)])
    px, py, qx, qy = p[:, 0], p[:, 1], q[:, 0], q[:, 1]
    near = np.minimum(px, qx)[:, None] <= cols[7]
    near &= cols[6] <= np.maximum(px, qx)[:, None]
    near &= np.minimum(py, qy)[:, None] <= cols[9]
    near &= cols[8] <= np.maximum(py, qy)[:, None]
    n, m = np.nonzero(near)
    if not len(n):
        return near
    px, py, qx, qy = px[n], py[n], qx[n], qy[n]
    ax, ay, bx, by, ex, ey = cols[:6, m]
    ux, uy = qx - px, qy - py
    d1 = ex * (py - ay) - ey * (px - ax)
    d2 = ex * (qy - ay) - ey * (qx - ax)
    d3 = ux * (ay - py) - uy * (ax - px)
    d4 = ux * (by - py) - uy * (bx - px)
    near[n, m] = (d1 * d2 <= 0) & (d3 * d4 <= 0)
    return near


def _numpy_visible(sensors, points, fov, segments):
    sensors = np.asarray(sensors, dtype=float).reshape(-1, 2)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    seen = geometry.in_fov(sensors, points, fov)
    segments = geometry.as_segments(segments)
    if len(segments) == 0 or not seen.any():
        return seen
    s_idx, n_idx = np.nonzero(seen)
    blocked = _numpy_segments_cross(sensors[s_idx], points[n_idx], segments).any(axis=1)
    seen[s_idx[blocked], n_idx[blocked]] = False
    return seen


def _numpy_direction(segment):
    d = segment[2:4] - segment[0:2]
    d /= np.hypot(*d)
    return d


def _numpy_bounce_step(start, velocity, segments):
    new = start + velocity
    if len(segments):
        hits = _numpy_segments_cross(start, new, segments)
        for i in np.nonzero(hits.any(axis=1))[0]:
            d = _numpy_direction(segments[np.argmax(hits[i])])
            velocity[i] = 2.0 * dot2(velocity[i], d) * d - velocity[i]
            new[i] = start[i]
    return new


def _numpy_move_sensors(start, commands, area, vmax, obstacles):
    norm = np.hypot(commands[:, 0], commands[:, 1])
    scale = np.where(norm > vmax, vmax / np.maximum(norm, 1e-300), 1.0)
    moves = commands * scale[:, None]
    target = np.clip(start + moves, 0.0, area)
    if len(obstacles):
        hits = _numpy_segments_cross(start, target, obstacles)
        for i in np.nonzero(hits.any(axis=1))[0]:
            direction = _numpy_direction(obstacles[np.argmax(hits[i])])
            slide = np.clip(start[i] + direction * dot2(target[i] - start[i], direction), 0.0, area)
            if _numpy_segments_cross(start[i], slide, obstacles).any():
                slide = start[i]
            target[i] = slide
    return target


def _numpy_skirt_obstacles(t, follow, obstacles):
    start = t[:, 1:3].copy()
    new = start + t[:, 3:5]
    if not len(obstacles):
        return new
    hits = _numpy_segments_cross(start, new, obstacles)
    blocked = hits.any(axis=1)
    follow[~blocked] = 0.0
    idx = np.nonzero(blocked)[0]
    if not len(idx):
        return new
    d = obstacles[np.argmax(hits[idx], axis=1)]
    d = d[:, 2:4] - d[:, 0:2]
    d /= np.hypot(d[:, 0], d[:, 1])[:, None]
    v = t[idx, 3:5]
    sign = follow[idx]
    for n in np.nonzero(sign == 0)[0]:
        sign[n] = 1.0 if dot2(v[n], d[n]) >= 0 else -1.0
    walk = start[idx] + (sign * np.hypot(v[:, 0], v[:, 1]))[:, None] * d
    back = _numpy_segments_cross(start[idx], walk, obstacles).any(axis=1)
    sign[back] = -sign[back]
    walk[back] = start[idx[back]]
    follow[idx] = sign
    t[idx, 3:5] = walk - start[idx]
    new[idx] = walk
    return new


@hsettings(max_examples=EXAMPLES)
@given(st.floats(allow_nan=False, width=64), st.floats(allow_nan=False), st.floats(allow_nan=False),
       st.floats(allow_nan=False))
def test_dot_is_one_fused_multiply_add_after_a_product_and_np_dot_rounds_it_so_or_unfused(a0, a1, b0, b1):
    """The kernel's dot is 0.0 + fma(a1, b1, a0 b0) on every host. np.dot of 2-vectors is OpenBLAS's ddot, which
    OpenBLAS picks by CPU: it rounds so on Intel (Haswell, SkylakeX kernels) and a0 b0 + a1 b1 on AMD EPYC (Zen)."""
    assert same(geometry_kernels.dot(a0, a1, b0, b1), dot2((a0, a1), (b0, b1)))
    with np.errstate(all='ignore'):
        here = np.dot(np.array([a0, a1]), np.array([b0, b1]))
        unfused = np.float64(a0) * b0 + np.float64(a1) * b1
    assert same(here, dot2((a0, a1), (b0, b1))) or same(here, unfused)


@pytest.mark.parametrize('a, b', [(0.0, -0.0), (-0.0, 0.0), (1.0, np.nan), (np.nan, 1.0), (-1.0, 2.0), (2.0, -1.0)])
def test_minimum_maximum_and_clip_are_numpys(a, b):
    assert same(geometry_kernels.minimum(a, b), np.minimum(a, b))
    assert same(geometry_kernels.maximum(a, b), np.maximum(a, b))
    assert same(geometry_kernels.clip(a, 0.0, 1.0), np.clip(np.float64(a), 0.0, 1.0))


@hsettings(max_examples=EXAMPLES)
@given(st.data(), SEGMENTS)
def test_segments_cross_equals_the_numpy_code(data, segments):
    p, q = pairs(data.draw)
    with np.errstate(all='ignore'):
        expected = _numpy_segments_cross(p, q, segments)
    assert same(geometry.segments_cross(p, q, segments), expected)


def test_segments_cross_of_touching_collinear_and_zero_length_segments():
    seg = np.array([[0.0, 0.0, 2.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    p = np.array([[2.0, 0.0], [3.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 2.0], [-0.0, -1.0]])
    q = np.array([[4.0, 0.0], [5.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 3.0], [-0.0, 1.0]])
    got = geometry.segments_cross(p, q, seg)
    assert same(got, _numpy_segments_cross(p, q, seg))
    assert got.tolist() == [[True, False], [False, False], [True, False], [False, True], [False, False],
                            [True, False]]
    assert geometry.segments_cross(np.zeros((0, 2)), np.zeros((0, 2)), seg).shape == (0, 2)
    assert geometry.segments_cross(p, q, []).shape == (6, 0)


@hsettings(max_examples=EXAMPLES)
@given(st.data(), SEGMENTS)
def test_the_interpreted_crossing_test_equals_the_compiled_one(data, segments):
    """A scenario's random layout runs `crosses` without numba: its Python code must give the kernel's answers."""
    p, q = pairs(data.draw)
    crosses = interpreted(geometry_kernels.crosses)
    with np.errstate(all='ignore'):
        got = [[crosses(*a, *b, *seg) for seg in segments.tolist()] for a, b in zip(p.tolist(), q.tolist())]
    assert same(np.array(got, dtype=bool).reshape(len(p), len(segments)), geometry.segments_cross(p, q, segments))


def test_a_kernel_that_calls_an_intrinsic_cannot_be_interpreted():
    with pytest.raises(TypeError, match='intrinsic fma'):
        interpreted(geometry_kernels.dot)


NO_NUMBA = '''
import sys
from mtd_core.scenario import load_scenario, scenario_names
for name in scenario_names():
    load_scenario(name)
import mtd_bringup.cli, mtd_evaluator.evaluator_node, mtd_sensor_agent.agent_node, mtd_world.world_node
assert 'numba' not in sys.modules, 'numba loaded before any kernel ran'
from mtd_core import geometry
import numpy as np
print(geometry.segments_cross(np.zeros((1, 2)), np.ones((1, 2)), [[0.0, 1.0, 1.0, 0.0]]).tolist(), 'numba' in sys.modules)
'''


A_CALL_WHILE_NUMBA_LOADS = '''
import threading, time
from mtd_core import geometry_kernels, jit
loading = threading.Event()
first = jit._PENDING[0]             # made first: while it is, no other kernel is
make = first.make

def slow_make(numba):
    loading.set()
    time.sleep(1.0)
    return make(numba)

first.make = slow_make
results = []
a = threading.Thread(target=lambda: results.append(geometry_kernels.minimum(1.0, 2.0)))
a.start()
loading.wait()
try:
    results.append(geometry_kernels.maximum(1.0, 2.0))     # another kernel, in another thread, mid-load
except Exception as exc:
    results.append(repr(exc))
a.join()
print(sorted(results, key=str))
'''


def test_a_kernel_called_while_another_thread_loads_numba_waits_for_it():
    """A Dask worker with several threads runs several runs at once: a second thread's first kernel call can come
    while the first thread is making the kernels."""
    proc = subprocess.run([sys.executable, '-c', A_CALL_WHILE_NUMBA_LOADS], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == '[1.0, 2.0]'


def test_numba_loads_at_the_first_kernel_call_not_with_the_modules_or_the_scenarios():
    """Importing numba costs about 0.5 s of CPU in each process that a run starts, and most never run a kernel."""
    proc = subprocess.run([sys.executable, '-c', NO_NUMBA], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ['[[True]]', 'True']


@hsettings(max_examples=EXAMPLES)
@given(POINTS, POINTS, SEGMENTS, st.sampled_from(['square', 'circle']),
       st.one_of(st.sampled_from([0.0, 1.0, 2.0]), st.floats(0.0, 1e3)))
def test_visible_equals_the_numpy_code(sensors, points, segments, shape, reach):
    fov = geometry.Fov(shape, reach)
    with np.errstate(all='ignore'):
        expected = _numpy_visible(sensors, points, fov, segments)
    assert same(geometry.visible(sensors, points, fov, segments), expected)


@hsettings(max_examples=EXAMPLES)
@given(st.data(), SEGMENTS)
def test_bounce_step_equals_the_numpy_code(data, segments):
    start, velocity = pairs(data.draw)
    v_kernel, v_numpy = velocity.copy(), velocity.copy()
    with np.errstate(all='ignore'):
        expected = _numpy_bounce_step(start.copy(), v_numpy, segments)
        got = geometry.bounce_step(start, v_kernel, segments)
    assert same(got, expected) and same(v_kernel, v_numpy)


def world_with(segments, area=600.0, vmax=3.0, case='unknown'):
    scenario = dataclasses.replace(load_scenario('standard'), area=area, sensor_speed=vmax)
    world = World(scenario, case, np.random.default_rng(0))
    world.obstacles = segments
    return world


@hsettings(max_examples=EXAMPLES)
@given(st.data(), SEGMENTS, st.sampled_from([1.0, 600.0]), st.sampled_from([0.0, 0.5, 1.0, 3.0]))
def test_move_sensors_equals_the_numpy_code(data, segments, area, vmax):
    start, commands = pairs(data.draw)
    world = world_with(segments, area, vmax)
    world.sensors = start.copy()
    with np.errstate(all='ignore'):
        expected = _numpy_move_sensors(start, commands, area, vmax, segments) if commands.any() else start
        world._move_sensors(commands)
    assert same(world.sensors, expected)


@hsettings(max_examples=EXAMPLES)
@given(st.data(), SEGMENTS)
def test_skirt_obstacles_equals_the_numpy_code(data, segments):
    start, velocity = pairs(data.draw)
    follow = np.array(data.draw(st.lists(st.sampled_from([0.0, -0.0, 1.0, -1.0]), min_size=len(start),
                                         max_size=len(start))), dtype=float)
    t = np.column_stack([np.arange(len(start)), start, velocity]).reshape(-1, 5)
    t_numpy, follow_numpy = t.copy(), follow.copy()
    world = world_with(segments)
    world.target_follow = follow
    with np.errstate(all='ignore'):
        expected = _numpy_skirt_obstacles(t_numpy, follow_numpy, segments)
        got = world._skirt_obstacles(t)
    assert same(got, expected) and same(t, t_numpy) and same(world.target_follow, follow_numpy)


# --- The mobile ceiling's rollouts (mobile_ceiling.py) ----------------------------------

def _numpy_mobile_move_sensors(start, commands, area, vmax, obstacles):
    norm = np.hypot(commands[:, 0], commands[:, 1])
    scale = np.where(norm > vmax, vmax / np.maximum(norm, 1e-300), 1.0)
    target = np.clip(start + commands * scale[:, None], 0.0, area)
    if not len(obstacles):
        return target
    hits = _numpy_segments_cross(start, target, obstacles)
    rows = np.nonzero(hits.any(axis=1))[0]
    if not len(rows):
        return target
    seg = obstacles[np.argmax(hits[rows], axis=1)]
    d = seg[:, 2:4] - seg[:, 0:2]
    d /= np.hypot(d[:, 0], d[:, 1])[:, None]
    along = ((target[rows] - start[rows]) * d).sum(axis=1)
    slide = np.clip(start[rows] + d * along[:, None], 0.0, area)
    stuck = _numpy_segments_cross(start[rows], slide, obstacles).any(axis=1)
    slide[stuck] = start[rows][stuck]
    target[rows] = slide
    return target


def _numpy_step_ways(ways, a, tau, aim, start, area, vmax, obstacles):
    ways = ways.copy()
    for u in range(int(start.min()), ways.shape[1] - 1):
        live = np.nonzero(start <= u)[0]
        x = ways[live, u]
        goal = np.where((u + 1 < tau[live])[:, None], aim[live], a[live, u + 1])
        ways[live, u + 1] = _numpy_mobile_move_sensors(x, goal - x, area, vmax, obstacles)
    return ways


@hsettings(max_examples=EXAMPLES)
@given(st.data(), SEGMENTS, st.sampled_from([1.0, 600.0]), st.sampled_from([0.0, 0.5, 1.0, 3.0]))
def test_the_mobile_ceilings_move_sensors_equals_its_numpy_code(data, segments, area, vmax):
    start, commands = pairs(data.draw)
    with np.errstate(all='ignore'):
        expected = _numpy_mobile_move_sensors(start, commands, area, vmax, segments)
        got = mobile_ceiling.move_sensors(start, commands, area, vmax, segments)
    assert same(got, expected)


@hsettings(max_examples=EXAMPLES)
@given(st.data(), SEGMENTS, st.sampled_from([1.0, 600.0]), st.sampled_from([0.5, 3.0]))
def test_the_mobile_ceilings_stepped_ways_equal_the_numpy_loop(data, segments, area, vmax):
    """Ways stepped from their own start step, towards their aim before tau and along their anchor after."""
    n, h = data.draw(st.integers(1, 5)), data.draw(st.integers(1, 6))
    cell = st.one_of(st.sampled_from([0.0, -0.0, 0.5, 1.0, 3.0]), st.floats(-10.0, 610.0))
    grid = st.lists(cell, min_size=n * (h + 1) * 2, max_size=n * (h + 1) * 2)
    ways = np.array(data.draw(grid), dtype=float).reshape(n, h + 1, 2)
    anchors = np.array(data.draw(grid), dtype=float).reshape(n, h + 1, 2)
    aim = np.array(data.draw(st.lists(cell, min_size=2 * n, max_size=2 * n)), dtype=float).reshape(n, 2)
    tau = np.array(data.draw(st.lists(st.integers(0, h + 1), min_size=n, max_size=n)), dtype=np.int64)
    start = np.array(data.draw(st.lists(st.integers(0, h), min_size=n, max_size=n)), dtype=np.int64)
    planner = mobile_ceiling.MobileCeiling(dataclasses.replace(load_scenario('standard'), area=area, sensor_speed=vmax),
                                           'known')
    planner.obstacles = segments
    with np.errstate(all='ignore'):
        expected = _numpy_step_ways(ways, anchors, tau, aim, start, area, vmax, segments)
        got = planner.step_ways(ways, anchors, tau, aim, start)
    assert same(got, expected)


# --- Parker's forces (algorithms/parker.py) ----------------------------------------------

def _numpy_repel(vec, dr):
    d = np.hypot(vec[:, 0], vec[:, 1])
    magnitude = np.interp(d, (0.0, *dr), (-1.0, -1.0, 0.0), right=0.0)
    return (vec * (magnitude / np.maximum(d, 1e-12))[:, None]).sum(axis=0)


def _numpy_attraction(pos, targets, peers, do, fov, w_shared):
    vec = targets - pos
    d = np.hypot(vec[:, 0], vec[:, 1])
    weights = 1.0
    if len(peers) and w_shared != 1.0:
        weights = np.where(fov.contains(targets[:, None, :] - peers[None, :, :]).any(axis=1), w_shared, 1.0)
    magnitude = np.interp(d, (0.0, *do), (-1.0, 0.0, 1.0, 1.0, 0.0), right=0.0) * weights
    return (vec * (magnitude / np.maximum(d, 1e-12))[:, None]).sum(axis=0)


def _numpy_sensor_force(pos, peers, dr):
    return np.zeros(2) if not len(peers) else _numpy_repel(peers - pos, dr)


def _numpy_obstacle_force(pos, obstacles, lo, hi, dr):
    if not len(obstacles):
        return np.zeros(2)
    near = ((pos >= lo) & (pos <= hi)).all(axis=1)
    if not near.any():
        return np.zeros(2)
    a = obstacles[near][None, :, 0:2]
    ab = obstacles[near][None, :, 2:4] - a
    length2 = np.maximum((ab ** 2).sum(axis=-1), 1e-300)
    t = np.clip(((pos[None, None, :] - a) * ab).sum(axis=-1) / length2, 0.0, 1.0)
    nearest = (a + t[..., None] * ab)[0]
    return _numpy_repel(nearest - pos, dr)


#: Distances and offsets around Parker's corners at a reach of 30 (do = 4, 8, 30, 48; dr = 12.5, 20).
NEAR = st.one_of(st.sampled_from([0.0, -0.0, 4.0, -8.0, 12.5, 20.0, 30.0, 48.0, -48.0, 1e-13]),
                 st.floats(-60.0, 60.0, allow_nan=False))
OFFSETS = st.lists(st.tuples(NEAR, NEAR), max_size=12).map(lambda p: np.array(p, dtype=float).reshape(-1, 2))
CORNERS = st.lists(st.one_of(st.sampled_from([0.0, 1.0, 4.0]), st.floats(0.0, 100.0)), min_size=4, max_size=4)


@hsettings(max_examples=EXAMPLES)
@given(CORNERS, st.lists(st.one_of(NEAR, st.floats(0.0, 200.0)), max_size=20))
def test_force_profiles_equal_np_interp_even_with_equal_corners(corners, d):
    do = sorted(corners)
    d = np.abs(np.array(d, dtype=float))
    d = np.concatenate([d, do])
    assert same(parker.target_force(d, *do), np.interp(d, (0.0, *do), (-1.0, 0.0, 1.0, 1.0, 0.0), right=0.0))
    assert same(parker.repulsive_force(d, *do[1:3]), np.interp(d, (0.0, *do[1:3]), (-1.0, -1.0, 0.0), right=0.0))


@hsettings(max_examples=EXAMPLES)
@given(st.tuples(COORD, COORD), OFFSETS, OFFSETS, SEGMENTS, st.sampled_from([0.0, 0.25, 1.0]),
       st.sampled_from(['square', 'circle']), st.sampled_from(['parker', 'local']))
def test_parker_forces_equal_the_numpy_code(pos, targets, peers, obstacles, w_shared, shape, name):
    pos = np.array(pos)
    targets, peers = pos + targets, pos + peers
    info = WorldInfo(area=600.0, fov=geometry.Fov(shape, 30.0), sensor_speed=3.0, target_speed=2.0,
                     obstacles=obstacles, n_sensors=2, source_points=np.zeros((0, 2)), source_walls=(),
                     emission_rate=0.025)
    cls = REGISTRY[name]
    agent = cls(0, info, {**cls.defaults, **({'w_shared': w_shared} if name == 'parker' else {})},
                np.random.default_rng(0))
    with np.errstate(all='ignore'):
        attraction = _numpy_attraction(pos, targets, peers, agent.do, agent.fov, agent.w_shared)
        sensor = _numpy_sensor_force(pos, peers, agent.dr)
        obstacle = _numpy_obstacle_force(pos, agent.obstacles, *agent.obstacle_box, agent.dr)
        assert same(agent.attraction(pos, targets, peers), attraction)
        assert same(agent.sensor_force(pos, peers), sensor)
        assert same(agent.obstacle_force(pos), obstacle)
        rows = np.column_stack([np.arange(len(targets)), targets, np.zeros((len(targets), 2))]).reshape(-1, 5)
        assert same(agent.attraction(pos, rows[:, 1:3], peers), attraction), 'a column view of the targets'


@pytest.mark.parametrize('shape', ['square', 'circle'])
def test_a_target_on_a_peers_fov_edge_is_shared(shape):
    fov = geometry.Fov(shape, 30.0)
    targets = np.array([[30.0, 0.0], [0.0, -30.0], [30.0, 30.0], [30.000000000000004, 0.0]])
    got = parker_kernels.shared_weights(targets, np.zeros((1, 2)), shape == 'square', 30.0, 900.0, 0.25)
    assert same(got, np.where(fov.contains(targets), 0.25, 1.0))
    assert got.tolist() == [0.25, 0.25, 0.25 if shape == 'square' else 1.0, 1.0]


# --- SJ's region raster (algorithms/sj_regions.py) ----------------------------------------

def _numpy_locate(regions, points):
    p = np.asarray(points, dtype=float)
    last = regions.raster.shape[0] - 1
    if p.ndim == 1:
        i = min(max(int(p[0] / regions.resolution), 0), last)
        j = min(max(int(p[1] / regions.resolution), 0), last)
        return int(regions.raster[j, i])
    ij = (p.reshape(-1, 2) / regions.resolution).astype(np.intp)
    np.minimum(ij, last, out=ij)
    np.maximum(ij, 0, out=ij)
    return regions.raster[ij[:, 1], ij[:, 0]]


AREA_POINT = st.tuples(*[st.one_of(st.sampled_from([0.0, -0.0, 1.0, 299.0, 300.0, 599.0, 600.0, -5.0, 700.0]),
                                   st.floats(-100.0, 700.0))] * 2)


@hsettings(max_examples=EXAMPLES)
@given(st.lists(AREA_POINT, max_size=20), st.sampled_from(['standard', 'obstacles8']))
def test_locate_equals_the_numpy_code(points, config):
    scenario = load_scenario(config)
    regions = sj_regions.build_regions(scenario.area, scenario.obstacles, cells=3, min_width=30.0)
    rows = np.array(points, dtype=float).reshape(-1, 2)
    assert same(regions.locate(rows), _numpy_locate(regions, rows))
    assert same(regions.locate(rows.T.copy().T), _numpy_locate(regions, rows)), 'a strided array'
    for p in rows:
        got = regions.locate(p)
        assert type(got) is int and got == _numpy_locate(regions, p)


def _numpy_encode(encoding, obs):
    """The flat encoding of one Observation as encoding.py computed it in numpy, a distance sort per sensor."""
    vector = np.zeros(encoding.size)
    part = {k: vector[a:b].reshape(shape) for k, a, b, shape in encoding._layout}
    part['position'][:] = obs.position
    part['n_targets'][0] = len(obs.targets)
    for msg in obs.peers:
        slot = msg.sensor_id - (msg.sensor_id > obs.sensor_id)
        part['peers'][slot] = msg.position
        part['peer_mask'][slot] = 1.0

    def slots(rows, position, slots, mask):
        if len(rows):
            d = np.hypot(rows[:, 1] - position[0], rows[:, 2] - position[1])
            keep = np.argsort(d, kind='stable')[:encoding.target_slots]
            slots[:len(keep)] = rows[keep, 1:5]
            mask[:len(keep)] = 1.0

    slots(np.asarray(obs.targets, dtype=float).reshape(-1, 5), part['position'], part['targets'], part['target_mask'])
    if encoding.share == 'targets':
        seen = [np.asarray(m.targets, dtype=float).reshape(-1, 5) for m in obs.peers]
        seen = np.concatenate(seen) if seen else np.zeros((0, 5))
        _, first = np.unique(seen[:, 0], return_index=True)
        slots(seen[np.sort(first)], part['position'], part['peer_targets'], part['peer_target_mask'])
    return vector


# Targets crowd a few spots, so equal and nearly equal distances (ties for the stable sort) come up; inf and NaN too.
SPOT = st.one_of(st.sampled_from([0.0, -0.0, 1.0, -1.0, 2.0, 3.0, np.inf, np.nan]), st.floats(-1e3, 1e3),
                 st.floats(-1e300, 1e300))
TARGET_ROWS = st.lists(st.tuples(st.integers(0, 9).map(float), SPOT, SPOT, COORD, COORD), max_size=14).map(
    lambda rows: np.array(rows, dtype=float).reshape(-1, 5))


@hsettings(max_examples=EXAMPLES)
@given(st.data(), st.integers(1, 4), st.sampled_from([1, 3, 8]), st.sampled_from(['position', 'targets']))
def test_encode_equals_the_numpy_code(data, n_sensors, target_slots, share):
    info = dataclasses.replace(WorldInfo.from_scenario(load_scenario('standard')), n_sensors=n_sensors)
    encoding = Encoding(info, target_slots, share)
    me = data.draw(st.integers(0, n_sensors - 1))
    others = data.draw(st.lists(st.sampled_from([j for j in range(n_sensors) if j != me] or [None]), unique=True))
    peers = tuple(PeerMessage(sensor_id=j, step=3, position=data.draw(st.tuples(COORD, COORD)),
                              targets=data.draw(TARGET_ROWS)) for j in others if j is not None)
    obs = Observation(step=4, sensor_id=me, position=np.array(data.draw(st.tuples(COORD, COORD))),
                      targets=data.draw(TARGET_ROWS), peers=peers)
    with np.errstate(all='ignore'):
        expected = _numpy_encode(encoding, obs)
        flat, mapping = encoding.encode(obs, flat=True), encoding.encode(obs)
    assert same(flat, expected)
    assert list(mapping) == list(encoding.keys) and same(encoding.flatten(mapping), expected)


@pytest.mark.parametrize('case', ['known', 'unknown'])
def test_encode_step_equals_the_numpy_code_of_each_observation_of_a_world(case):
    scenario = load_scenario('obstacles8')
    world = World(scenario, case, np.random.default_rng(4))
    warm_up(world, 500)
    rng = np.random.default_rng(5)
    encoding = Encoding(WorldInfo.from_scenario(scenario), 1, 'targets')
    inbox, seen = [], 0
    for _ in range(200):
        snap = world.observe()
        observations = [observation(snap, i, inbox) for i in range(scenario.n_sensors)]
        got = encoding.encode_step(snap, inbox, flat=True)
        for o, vector in zip(observations, got):
            assert same(vector, _numpy_encode(encoding, o))
        seen += sum(len(o.targets) > 1 for o in observations)
        inbox = transmit([encoding.message(o) for o in observations if rng.random() < 0.7])
        world.advance(rng.uniform(-scenario.sensor_speed, scenario.sensor_speed, (scenario.n_sensors, 2)))
    assert seen, 'no sensor ever saw more targets than the slots'
