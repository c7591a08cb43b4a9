"""Krishna, Hexmoor and Sogani's T-step-ahead optimal detection, extended to obstacles.

K. Madhava Krishna, H. Hexmoor and S. Sogani, "A T-step ahead constrained
optimal target detection algorithm for a multi sensor surveillance system",
IROS 2005 (the compared paper's [15]), with the obstacle extension of the
compared paper's section III.A ("Krishna's algorithm" and "Extending
Krishna's Algorithm"). Where those leave a detail open, the choice made is
stated below and listed in docs/model.md. Read top to bottom, the module
follows the algorithm's own order; how windows of the lattice are cut and
cached for speed is in krishna_planner.py:

1. Target statistics -> expected targets per density cell (`target_model`).
   Every source s of WorldInfo emits Poisson(lambda_s) targets per step from
   its nominal point on its wall, at an angle uniform on [0, pi] measured
   into the area from the wall (exactly as world.py emits), and a target then
   travels in a straight line at the target speed u. For each square density
   cell c (side `density_cell`):

   - detection_rate_s(c) = lambda_s * p_s(c), the expected number of targets
     of source s entering c per step. p_s(c) is the fraction of emission
     angles whose ray from s reaches c; a ray stops at the first obstacle it
     meets (targets cannot cross obstacles) and at the edge of the area.
   - escape_time_s(c) = tau_s(c), the expected time a target spends in c
     before it leaves it (its transit time). With `polygon_transit` (the
     default) this is the paper's estimator: the mean transit time across
     the cell's polygon -- the cell square cut by the obstacles as seen from
     its centre, the construction of the paper's Fig. 1 -- by Monte Carlo
     over chords, Eqs. 3.1-3.6 (transit.py). It is the same for every source.
     Without it, tau_s(c) is the exact mean chord of source s's own rays
     through c divided by u (the directional transit time of straight-line
     targets), which makes D below exact for the straight-line model.
   - D(c) = sum_s detection_rate_s(c) * escape_time_s(c), the expected number
     of targets inside c at any instant (Little's law).

   p_s and the directional chords come from one ray trace per source over
   `rays` evenly spaced emission angles, with exact cell crossings.

2. Lattice of sensor positions (`Lattice`). Sensor positions are the nodes
   of a square lattice of spacing `cell`, anchored at the origin. The
   default cell = sensor_speed / sqrt(2) is the largest spacing at which all
   8 neighbours, diagonals included, are reachable in one step. For every
   node the lattice stores what the sensor sees of each density cell from
   there: the share of the cell's area inside its FOV square
   (`partial_cells`; off, a cell counts whole when its centre is inside,
   else not at all), if the line of sight to the middle of that share
   crosses no obstacle -- the FOV square minus obstacle shadows, the test of
   geometry.visible. It also stores which of the 9 moves (stay + 8
   neighbours) stay in the area and cross no obstacle
   (geometry.segments_cross). Model and
   lattice are computed once per (scenario statistics, parameters) and kept
   at module level: an experiment worker runs many runs x sensors of one
   scenario.

   A sensor that is not on a node (its start position, or after the world
   clamped a move) first steps onto the nearest node, at most half a step
   away; the plan counts that as its first move.

3. Value of a node at a future step t = 1..T (T = `horizon`): the expected
   number of targets it sees, that is D summed over the density cells it
   sees (times the share it sees), plus one for every target the sensor sees
   now whose constant-velocity path (bouncing off obstacles as world.py makes
   it) puts it in view from that node at t. The sum of D over what a node
   sees is the discrete form of the paper's detection rate times escape
   time of the visible FOV polygon: by Little's law expected counts add up
   over the cells that make up the polygon.

4. The space-time tree of depth T (9 moves per node) is solved exactly by
   backward dynamic programming over (node, t) (`optimal_path`): the same
   optimum as enumerating all 9^T paths. The first move is executed as a
   displacement command and the sensor replans every step. Ties go to the
   first move in `MOVES` (stay first), so runs are deterministic.

5. Implicit cooperation by priority (penalties for overlapping detections).
   A sensor holds fixed the plans of the higher-priority sensors (lower
   sensor_id) it received after the previous step: their PeerMessage `plan`
   holds waypoints for steps sent+1 .. sent+T, so read one step later it is
   shifted by one and its last waypoint is held for the final step. The
   value of a density cell (and of a seen target in it) that a higher-priority
   sensor plans to see at the same step is multiplied by
   1 - overlap_penalty * (the share of the cell that sensor sees), so with
   overlap_penalty = 1 a fully shared cell counts zero. Messages carry the
   position and the plan only: Krishna exchanges no target information.

In the unknown case the algorithm plans with the same assumed statistics
(WorldInfo is the same), as the paper does.
"""

import dataclasses
import functools
import math

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry import box

from .. import geometry, transit
from ..jit import njit
from ..packets import PeerMessage
from .base import Algorithm
from .krishna_planner import Planner, node_values, straight_paths

#: The 9 moves of the space-time tree in lattice steps; ties go to the first.
MOVES = np.array([(0, 0), (1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, 1), (-1, -1), (1, -1)])
STAY = 0
_TIE = 1e-9          # values within this of the best count as tied
_ON_NODE = 1e-6      # a sensor this close to a node is on it
_NO_COVER, _NO_LOSS = np.zeros((0, 0, 0)), np.zeros((0, 0))     # no higher-priority plan nearby


# --------------------------------------------------------------------------
# 1. Target statistics -> expected targets per density cell
# --------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class TargetModel:
    """The per-cell expectations of step 1; arrays are indexed [s, ix, iy] or [ix, iy]."""

    density_cell: float
    edges_x: np.ndarray            # (nx + 1,) cell boundaries (the last clipped to the area)
    edges_y: np.ndarray
    centres_x: np.ndarray          # (nx,) cell centres
    centres_y: np.ndarray
    reach: np.ndarray              # (S, nx, ny) p_s(c): fraction of emission angles reaching c
    detection_rate: np.ndarray     # (S, nx, ny) lambda_s p_s(c), targets entering c per step
    escape_time: np.ndarray        # (S, nx, ny) tau_s(c), steps spent in c (0 where p_s = 0)
    expected: np.ndarray           # (nx, ny) D(c) = sum_s detection_rate * escape_time

    @property
    def shape(self):
        return self.expected.shape


def _grid(area, step):
    n = max(1, int(math.ceil(area / step - 1e-9)))
    edges = np.minimum(np.arange(n + 1) * step, area)
    return n, edges, (edges[:-1] + edges[1:]) / 2.0


def _exit_distance(point, d, area):
    """Distance along unit directions d (R, 2) from `point` to the edge of [0, area]^2."""
    with np.errstate(divide='ignore', invalid='ignore'):
        tx = np.where(d[:, 0] > 0, (area - point[0]) / d[:, 0],
                      np.where(d[:, 0] < 0, -point[0] / d[:, 0], np.inf))
        ty = np.where(d[:, 1] > 0, (area - point[1]) / d[:, 1],
                      np.where(d[:, 1] < 0, -point[1] / d[:, 1], np.inf))
    return np.minimum(tx, ty)


def _first_hit(point, d, segments):
    """Distance along each ray (R,) to the first obstacle it meets (touching counts), inf if none."""
    a = segments[None, :, 0:2]
    e = segments[None, :, 2:4] - a
    ap = a - point
    dd = d[:, None, :]
    denom = dd[..., 0] * e[..., 1] - dd[..., 1] * e[..., 0]
    with np.errstate(divide='ignore', invalid='ignore'):
        t = (ap[..., 0] * e[..., 1] - ap[..., 1] * e[..., 0]) / denom
        u = (ap[..., 0] * dd[..., 1] - ap[..., 1] * dd[..., 0]) / denom
    hit = (denom != 0) & (t > 1e-9) & (u >= 0) & (u <= 1)
    return np.where(hit, t, np.inf).min(axis=1)


def trace_source(point, wall, area, segments, density_cell, rays):
    """Ray trace of one source: (hits, chords), both (nx, ny).

    `wall` is a wall name (its own frame) or a (tangent, normal) pair from
    geometry.wall_frame (the scenario's emission frame).

    hits[c] = number of the `rays` emission angles whose ray reaches cell c,
    chords[c] = the summed length of those rays inside c. Angles are the
    midpoints of `rays` equal parts of [0, pi], measured from the wall's
    tangent into the area (geometry.wall_frame, as world.py emits); a ray
    ends at the first obstacle or the edge of the area. A straight ray
    visits a (convex) cell at most once, so its pieces between consecutive
    grid-line crossings are exactly its chords, one per cell.
    """
    point = np.asarray(point, dtype=float)
    frame = geometry.wall_frame(wall) if isinstance(wall, str) else wall
    tangent, normal = (np.asarray(v, dtype=float) for v in frame)
    nx, edges_x, _ = _grid(area, density_cell)
    ny, edges_y, _ = _grid(area, density_cell)
    hits = np.zeros(nx * ny)
    chords = np.zeros(nx * ny)
    theta_all = (np.arange(rays) + 0.5) * (np.pi / rays)
    for start in range(0, rays, 4096):
        theta = theta_all[start:start + 4096]
        d = np.cos(theta)[:, None] * tangent + np.sin(theta)[:, None] * normal
        stop = _exit_distance(point, d, area)
        if len(segments):
            stop = np.minimum(stop, _first_hit(point, d, segments))
        with np.errstate(divide='ignore', invalid='ignore'):
            tx = (edges_x[None, :] - point[0]) / d[:, 0:1]
            ty = (edges_y[None, :] - point[1]) / d[:, 1:2]
        params = np.concatenate([np.zeros((len(d), 1)), tx, ty, stop[:, None]], axis=1)
        params = np.where(np.isfinite(params) & (params > 0) & (params < stop[:, None]), params, stop[:, None])
        params[:, 0] = 0.0
        params.sort(axis=1)
        length = np.diff(params, axis=1)
        mid = (params[:, :-1] + params[:, 1:]) / 2.0
        px = point[0] + mid * d[:, 0:1]
        py = point[1] + mid * d[:, 1:2]
        ix = np.clip(np.searchsorted(edges_x, px, side='right') - 1, 0, nx - 1)
        iy = np.clip(np.searchsorted(edges_y, py, side='right') - 1, 0, ny - 1)
        keep = length > 1e-9
        flat = (ix * ny + iy)[keep]
        hits += np.bincount(flat, minlength=nx * ny)
        chords += np.bincount(flat, weights=length[keep], minlength=nx * ny)
    return hits.reshape(nx, ny), chords.reshape(nx, ny)


def cell_transit_times(area, segments, density_cell, speed, samples):
    """(nx, ny) mean transit time across each cell's polygon (Eqs. 3.1-3.6, transit.py).

    A cell no obstacle touches is a plain square; a cell an obstacle cuts is
    the part of it its centre sees (geometry.visible_region, the paper's
    Fig. 1 construction applied to the cell). Polygons are moved to the
    cell's corner before keying the cache, so all plain squares share one
    Monte Carlo estimate.
    """
    nx, edges_x, cx = _grid(area, density_cell)
    ny, edges_y, cy = _grid(area, density_cell)

    def estimate(poly, x0, y0):
        local = shapely.affinity.translate(poly, -x0, -y0)
        return transit.cached_mean_transit_time(transit.polygon_key(local), float(speed), int(samples))

    # Whole cells: one estimate per cell size (all but the last row and column are equal squares).
    wx, wy = np.diff(edges_x), np.diff(edges_y)
    sizes = {(a, b): estimate(box(0, 0, a, b), 0, 0) for a in set(wx.tolist()) for b in set(wy.tolist())}
    out = np.array([[sizes[(a, b)] for b in wy.tolist()] for a in wx.tolist()])

    # Cells an obstacle cuts: the part the centre sees.
    for seg in segments:
        line = shapely.LineString([seg[0:2], seg[2:4]])
        i_lo, i_hi = np.searchsorted(edges_x, [min(seg[0], seg[2]), max(seg[0], seg[2])], side='right') - 1
        j_lo, j_hi = np.searchsorted(edges_y, [min(seg[1], seg[3]), max(seg[1], seg[3])], side='right') - 1
        for i in range(max(i_lo - 1, 0), min(i_hi + 1, nx - 1) + 1):
            for j in range(max(j_lo - 1, 0), min(j_hi + 1, ny - 1) + 1):
                cell = box(edges_x[i], edges_y[j], edges_x[i + 1], edges_y[j + 1])
                if not cell.intersects(line):
                    continue
                region = geometry.visible_region((cx[i], cy[j]), density_cell, segments).intersection(cell)
                pieces = [g for g in getattr(region, 'geoms', [region]) if g.geom_type == 'Polygon' and g.area > 0]
                if pieces:
                    try:
                        out[i, j] = estimate(max(pieces, key=lambda g: g.area), edges_x[i], edges_y[j])
                    except ValueError:      # a degenerate sliver: keep the whole cell's value
                        pass
    return out


def target_model(info, density_cell=10.0, rays=20000, polygon_transit=True, transit_samples=20000):
    """Step 1: p_s, detection_rate, escape_time and D for every density cell of `info`'s area."""
    return _target_model(_info_key(info), float(density_cell), int(rays), bool(polygon_transit),
                         int(transit_samples))


@functools.lru_cache(maxsize=16)
def _target_model(key, density_cell, rays, polygon_transit, transit_samples):
    area, fov, target_speed, segments, points, walls, rate = _unkey(key)
    nx, edges_x, cx = _grid(area, density_cell)
    ny, edges_y, cy = _grid(area, density_cell)
    reach, rate_s, tau = [], [], []
    polygon_tau = (cell_transit_times(area, segments, density_cell, target_speed, transit_samples)
                   if polygon_transit else None)
    for point, wall in zip(points, walls):
        hits, chords = trace_source(point, wall, area, segments, density_cell, rays)
        p = hits / rays
        reach.append(p)
        rate_s.append(rate * p)
        if polygon_transit:
            tau.append(np.where(hits > 0, polygon_tau, 0.0))
        else:
            with np.errstate(divide='ignore', invalid='ignore'):
                tau.append(np.where(hits > 0, chords / np.maximum(hits, 1) / target_speed, 0.0))
    reach, rate_s, tau = np.array(reach), np.array(rate_s), np.array(tau)
    expected = (rate_s * tau).sum(axis=0)
    for a in (reach, rate_s, tau, expected, edges_x, edges_y, cx, cy):
        a.setflags(write=False)
    return TargetModel(density_cell, edges_x, edges_y, cx, cy, reach, rate_s, tau, expected)


def _info_key(info):
    segments = geometry.as_segments(info.obstacles)
    points = np.asarray(info.source_points, dtype=float).reshape(-1, 2)
    return (float(info.area), geometry.as_fov(info.fov), float(info.target_speed),
            tuple(map(tuple, segments.tolist())), tuple(map(tuple, points.tolist())),
            tuple(geometry.wall_frame(w, info.emission_frame) for w in info.source_walls), float(info.emission_rate))


def _unkey(key):
    area, fov, target_speed, segments, points, walls, rate = key
    return area, fov, target_speed, geometry.as_segments(segments), np.array(points).reshape(-1, 2), walls, rate


# --------------------------------------------------------------------------
# 2. Lattice of sensor positions: visible density cells and legal moves per node
# --------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Lattice:
    """Node (i, j) sits at (i * cell, j * cell).

    The FOV square separates into an x and a y interval, so what a node's
    FOV covers of each density cell is weight_x[i, a] * weight_y[j, b] for
    cell (origin_x[i] + a, origin_y[j] + b) of its block; `sight` then says
    whether the node sees that covered part (obstacles).
    """

    cell: float
    n: tuple                   # (nx, ny) nodes
    block: int                 # side of the block of density cells a FOV can touch
    origin_x: np.ndarray       # (nx,) first density cell of the block of the nodes in column i
    origin_y: np.ndarray       # (ny,)
    weight_x: np.ndarray       # (nx, block) share of each block cell the FOV covers along x
    weight_y: np.ndarray       # (ny, block)
    sight: np.ndarray          # (nx, ny, block, block) bool: line of sight to the covered part
    clear: np.ndarray          # (nx, ny) bool: no obstacle near the FOV (sight is all True)
    moves: np.ndarray          # (9, nx, ny) bool: MOVES[m] from the node is legal
    base: np.ndarray           # (nx, ny) D summed over what the node sees (its static value)

    def xy(self, i, j):
        return np.stack([np.asarray(i) * self.cell, np.asarray(j) * self.cell], axis=-1)


def _fov_weights(coords, edges, half, block, partial_cells):
    """Per coordinate: the block's first cell, the share of each block cell in [c - half, c + half],
    and the point the line of sight is checked to (the middle of the covered part).

    With partial_cells off a cell counts whole when its centre is inside, else not at all.
    """
    n = len(edges) - 1
    dc = edges[1] - edges[0]
    origin = np.clip(np.floor((coords - half) / dc), 0, n - 1).astype(np.int64)
    cells = origin[:, None] + np.arange(block)[None, :]
    valid = cells < n
    c = np.minimum(cells, n - 1)
    lo_edge, hi_edge = edges[c], edges[c + 1]
    if partial_cells:
        lo = np.maximum(lo_edge, coords[:, None] - half)
        hi = np.minimum(hi_edge, coords[:, None] + half)
        weight = np.clip(hi - lo, 0.0, None) / (hi_edge - lo_edge)
        point = (lo + hi) / 2.0
    else:
        point = (lo_edge + hi_edge) / 2.0
        weight = (np.abs(point - coords[:, None]) <= half).astype(float)
    return origin, weight * valid, point


@functools.lru_cache(maxsize=16)
def _lattice(key, cell, partial_cells, *model_args):
    """The lattice of spacing `cell` over the scenario `key`, valued by _target_model(key, *model_args)."""
    model = _target_model(key, *model_args)
    area, fov, _, segments, _, _, _ = _unkey(key)
    half = fov.square_half
    dc = model.density_cell
    nxc, nyc = model.shape
    nx = ny = int(math.floor(area / cell + 1e-9)) + 1
    block = int(math.floor(2 * half / dc)) + 2
    coords = np.arange(nx) * cell
    origin_x, weight_x, point_x = _fov_weights(coords, model.edges_x, half, block, partial_cells)
    origin_y, weight_y, point_y = _fov_weights(coords, model.edges_y, half, block, partial_cells)
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing='ij')
    ii, jj = ii.ravel(), jj.ravel()
    nodes = np.stack([ii * cell, jj * cell], axis=1)

    # Occlusion: the line of sight to the covered part of a cell must cross no obstacle
    # (the test of geometry.visible). Far from every obstacle there is nothing to check.
    sight = np.ones((nx * ny, block, block), dtype=bool)
    if len(segments):
        dist = geometry.point_segment_distance(nodes, segments).min(axis=1)
        clear = dist > half * math.sqrt(2.0) + 1e-9
    else:
        dist = np.full(len(nodes), np.inf)
        clear = np.ones(len(nodes), dtype=bool)
    todo = np.nonzero(~clear)[0]
    for start in range(0, len(todo), 1024):
        idx = todo[start:start + 1024]
        covered = (weight_x[ii[idx]][:, :, None] > 0) & (weight_y[jj[idx]][:, None, :] > 0)
        k, a, b = np.nonzero(covered)
        node = idx[k]
        target = np.stack([point_x[ii[node], a], point_y[jj[node], b]], axis=1)
        blocked = geometry.segments_cross(nodes[node], target, segments).any(axis=1)
        sight[node[blocked], a[blocked], b[blocked]] = False

    # Legal moves: stay in the lattice (the area) and cross no obstacle.
    moves = np.zeros((len(MOVES), nx * ny), dtype=bool)
    near = dist <= cell * math.sqrt(2.0) + 1e-9
    for m, (dx, dy) in enumerate(MOVES):
        ti, tj = ii + dx, jj + dy
        ok = (ti >= 0) & (ti < nx) & (tj >= 0) & (tj < ny)
        if m != STAY and near.any():
            sel = np.nonzero(near & ok)[0]
            crossed = geometry.segments_cross(nodes[sel], nodes[sel] + np.array([dx, dy]) * cell,
                                              segments).any(axis=1)
            ok[sel[crossed]] = False
        moves[m] = ok

    # The static value of every node: D weighted by what it covers and sees, 16 lattice columns at a time
    # (the blocks of all of them at once are nx * ny * block^2 floats, 125 MB for the standard scenario).
    sight = sight.reshape(nx, ny, block, block)
    padded = np.zeros((nxc + block, nyc + block))
    padded[:nxc, :nyc] = model.expected
    cols = origin_y[:, None] + np.arange(block)                                 # (ny, block)
    base = np.empty((nx, ny))
    for i0 in range(0, nx, 16):
        i = slice(i0, i0 + 16)
        rows = padded[origin_x[i, None] + np.arange(block)]                     # (16, block, nyc + block)
        base[i] = np.einsum('ia,jb,ijab,iajb->ij', weight_x[i], weight_y, sight[i], rows[:, :, cols])

    lat = Lattice(cell=cell, n=(nx, ny), block=block, origin_x=origin_x, origin_y=origin_y,
                  weight_x=weight_x, weight_y=weight_y, sight=sight, clear=clear.reshape(nx, ny),
                  moves=moves.reshape(len(MOVES), nx, ny), base=base)
    for a in dataclasses.astuple(lat)[3:]:
        a.setflags(write=False)
    return lat


# --------------------------------------------------------------------------
# 3.-4. The space-time tree around the sensor, solved by dynamic programming
# --------------------------------------------------------------------------

def move_table(horizon):
    """(9, n) window-local node each move leads to, over a (2T+1)^2 window; n = off the window."""
    w = 2 * horizon + 1
    a, b = np.meshgrid(np.arange(w), np.arange(w), indexing='ij')
    ta = a.ravel()[None, :] + MOVES[:, 0:1]
    tb = b.ravel()[None, :] + MOVES[:, 1:2]
    inside = (ta >= 0) & (ta < w) & (tb >= 0) & (tb < w)
    return np.where(inside, ta * w + tb, w * w)


def optimal_path(values, nbr, start, first_move=None):
    """The best T-step path through the space-time tree, by backward dynamic programming.

    values: (T, n) value of being at node k after step t + 1 (t = 0 .. T - 1);
    nbr: (n, 9) the node each move of MOVES leads to, n where it is illegal;
    start: the node the sensor is at now. `first_move` forces the first move
    (a sensor stepping onto the lattice). Returns (path, total): the T nodes
    visited and their summed value, the maximum over all 9^T move sequences.
    """
    return _dp(np.asarray(values, dtype=float), np.ascontiguousarray(np.asarray(nbr).T), start, first_move)


def _dp(values, nbr_t, start, first_move):
    """optimal_path on nbr_t = nbr.T (first_move None: the best move)."""
    return _dp_kernel(values, nbr_t, start, -1 if first_move is None else first_move)


@njit
def _dp_kernel(values, nbr_t, start, first_move):
    """Backward: J_{T-1} = values[T-1] and J_t(k) = values[t, k] + max_m J_{t+1}(nbr[k, m]),
    the best value collected from step t + 1 on when at k after step t + 1
    (illegal moves lead to the sentinel node n of value -inf). Forward: from
    the start take the best move; only the path's nodes need one, so it is
    picked there rather than kept for every node. Among moves within _TIE of
    the best the first in MOVES wins (stay first). first_move >= 0 forces
    the first move.
    """
    horizon, n = values.shape
    moves = nbr_t.shape[0]
    J = np.empty((horizon, n + 1))
    J[:, n] = -np.inf
    J[horizon - 1, :n] = values[horizon - 1]
    for t in range(horizon - 2, -1, -1):
        for k in range(n):
            best = J[t + 1, nbr_t[0, k]]
            for m in range(1, moves):
                best = max(best, J[t + 1, nbr_t[m, k]])
            J[t, k] = values[t, k] + best
    path = np.empty(horizon, dtype=np.intp)
    node = start
    for t in range(horizon):
        if t == 0 and first_move >= 0:
            move = first_move
        else:
            best = J[t, nbr_t[0, node]]
            for m in range(1, moves):
                best = max(best, J[t, nbr_t[m, node]])
            move = 0
            while J[t, nbr_t[move, node]] < best - _TIE:
                move += 1
        node = nbr_t[move, node]
        path[t] = node
    return path, J[0, path[0]]


@functools.lru_cache(maxsize=16)
def _planner(key, horizon, cell, partial_cells, density_cell, rays, polygon_transit, transit_samples):
    """The Planner of one scenario and parameter set, shared by every sensor and run of a worker."""
    model = _target_model(key, density_cell, rays, polygon_transit, transit_samples)
    lattice = _lattice(key, cell, partial_cells, density_cell, rays, polygon_transit, transit_samples)
    _, fov, target_speed, segments, _, _, _ = _unkey(key)
    return Planner(model, lattice, horizon, segments, target_speed, fov.square_half, move_table(horizon), _dp)


# --------------------------------------------------------------------------
# The algorithm
# --------------------------------------------------------------------------

class Krishna(Algorithm):
    """Krishna et al.'s T-step-ahead optimal detection with implicit, priority-based cooperation.

    Parameters (`defaults`, overridable per scenario):
      horizon          T, the depth of the space-time tree (steps looked ahead).
      cell             lattice spacing; 0 means sensor_speed / sqrt(2), the
                       largest at which a diagonal step is one step's move.
      density_cell     side of the density cells D is computed on.
      overlap_penalty  in [0, 1]: share of a cell's value lost when a
                       higher-priority sensor plans to see it at the same
                       step (1 = all of it).
      transit_samples  Monte Carlo pairs per cell polygon for the escape times.
      rays             emission angles traced per source for p_s.
      polygon_transit  escape time from the cell polygon (transit.py, the
                       paper's estimator) rather than each source's exact
                       directional chords.
      partial_cells    a cell the FOV square covers in part counts with the
                       covered share of its area (False: it counts whole
                       when its centre is in the FOV, else not at all).
    """

    name = 'krishna'
    cooperation = 'implicit'
    shares = ('position', 'plan')
    defaults = {'horizon': 6, 'cell': 0.0, 'density_cell': 10.0, 'overlap_penalty': 1.0,
                'transit_samples': 20000, 'rays': 20000, 'polygon_transit': True, 'partial_cells': True}

    def __init__(self, sensor_id, info, params, rng):
        super().__init__(sensor_id, info, params, rng)
        p = dict(self.defaults, **params)
        horizon = int(p['horizon'])
        if horizon < 1:
            raise ValueError(f'krishna: horizon must be at least 1, got {horizon}')
        cell = float(p['cell']) or info.sensor_speed / math.sqrt(2.0)
        if not 0 < cell <= info.sensor_speed / math.sqrt(2.0) + 1e-9:
            raise ValueError(f'krishna: cell must be in (0, sensor_speed / sqrt(2)] so that a diagonal '
                             f'is one step, got {cell}')
        if not 0.0 <= float(p['overlap_penalty']) <= 1.0:
            raise ValueError(f'krishna: overlap_penalty must be in [0, 1], got {p["overlap_penalty"]}')
        if float(p['density_cell']) <= 0 or int(p['rays']) < 1 or int(p['transit_samples']) < 1:
            raise ValueError('krishna: density_cell, rays and transit_samples must be positive')
        self.planner = _planner(_info_key(info), horizon, cell, bool(p['partial_cells']), float(p['density_cell']),
                                int(p['rays']), bool(p['polygon_transit']), int(p['transit_samples']))
        self.horizon = horizon
        self.penalty = float(p['overlap_penalty'])
        self.plan = None
        self.ahead = np.arange(horizon)          # a plan read at step s has steps s + 1 .. s + T at s - sent + ahead
        self._rows_held = {}                     # _held's rows by (age, plan length)
        # A peer farther than this (sup norm) cannot see what this sensor may see within T steps.
        self.reach = geometry.as_fov(info.fov).width + 2 * horizon * info.sensor_speed + 2 * float(p['density_cell'])

    # -- where the sensor is on the lattice -------------------------------

    def _snap(self, pos):
        """(i, j, on_node): the node to plan from; off the lattice the sensor first steps onto it.

        That is the nearest node (at most half a step away) unless an obstacle
        is in between, then the nearest corner of its lattice square that is
        not; on_node is None when there is none (the sensor holds still).
        """
        lat = self.planner.lattice
        cell, x, y = lat.cell, float(pos[0]), float(pos[1])
        i = min(max(int(round(x / cell)), 0), lat.n[0] - 1)
        j = min(max(int(round(y / cell)), 0), lat.n[1] - 1)
        if abs(i * cell - x) <= _ON_NODE and abs(j * cell - y) <= _ON_NODE:
            return i, j, True
        top = np.array(lat.n) - 1
        node = np.array([i, j])
        segments = self.planner.segments
        base = np.floor(pos / lat.cell)
        corners = [np.clip(c, 0, top).astype(int) for c in (node, base, base + (1, 0), base + (0, 1), base + (1, 1))]
        corners.sort(key=lambda c: float(np.hypot(*(c * lat.cell - pos))))
        for c in corners:
            if not len(segments) or not geometry.segments_cross(pos, c * lat.cell, segments).any():
                return int(c[0]), int(c[1]), False
        return int(node[0]), int(node[1]), None

    # -- the peers' plans: where higher-priority sensors will be -----------

    def _peer_nodes(self, obs, pos):
        """(Q, T) node indices i, j of relevant higher-priority sensors at steps step+1 .. step+T."""
        lat, T = self.planner.lattice, self.horizon
        x, y = float(pos[0]), float(pos[1])
        rows = []
        for msg in obs.peers:
            if msg.sensor_id >= self.sensor_id:
                continue
            if max(abs(msg.position[0] - x), abs(msg.position[1] - y)) > self.reach:
                continue
            plan = np.asarray(msg.plan, dtype=float).reshape(-1, 2)
            if len(plan):
                rows.append(plan[self._held(obs.step - msg.step, len(plan))])
            else:
                rows.append(np.repeat(np.asarray(msg.position, dtype=float)[None], T, axis=0))
        if not rows:
            return None
        nodes = np.rint(np.array(rows) / lat.cell).astype(np.intp)
        return (np.minimum(np.maximum(nodes[..., 0], 0), lat.n[0] - 1),
                np.minimum(np.maximum(nodes[..., 1], 0), lat.n[1] - 1))

    def _held(self, age, length):
        """(T,) the plan rows for steps step+1 .. step+T of a plan sent `age` steps ago with `length` rows.

        plan[k] is for step sent + k + 1 (read one step stale, it is shifted by one); the last is held.
        """
        key = (age, length)
        if key not in self._rows_held:
            self._rows_held[key] = np.minimum(np.maximum(age + self.ahead, 0), length - 1)
        return self._rows_held[key]

    # -- values of the window's nodes at steps 1..T ------------------------

    def _values(self, obs, win, pos):
        """(T, n): expected targets seen from each window node after each of the next T steps.

        The window's static values, less what the higher-priority sensors'
        plans take of them, plus the seen targets each node sees on their
        predicted paths (the kernel krishna_planner.node_values). None when
        they are the static values alone (no target in sight, no
        higher-priority plan nearby): the planner keeps those paths.
        """
        planner = self.planner
        covered = None
        peers = self._peer_nodes(obs, pos) if self.penalty > 0 else None
        if peers is not None:
            covered, lost = planner.peer_loss(win, *peers)
        targets = np.asarray(obs.targets, dtype=float).reshape(-1, 5)
        if covered is None:
            if not len(targets):
                return None
            covered, lost = _NO_COVER, _NO_LOSS
        model = planner.model
        return node_values(win.base, lost, self.penalty, self._predict(targets), self.info.area, covered,
                           win.cells[0], win.cells[2], model.density_cell, model.shape[0], model.shape[1],
                           win.xs, win.ys, planner.half, win.hidden, win.reach, win.xy, win.segments, win.inside)

    def _predict(self, targets):
        """(T, N, 2) positions of the seen targets at steps 1..T.

        Constant velocity (vx, vy) as world.py moves them in the known case:
        a step that would cross an obstacle mirrors the velocity about it and
        the target keeps its place. The straight lines are a kernel
        (krishna_planner.straight_paths); the few targets near an obstacle
        whose line meets one are stepped as the world steps them
        (geometry.bounce_step), so both bounce alike.
        """
        planner, T = self.planner, self.horizon
        path, bounces = straight_paths(targets, T, planner.segments, planner.near_obstacle, planner.model.density_cell)
        k = np.nonzero(bounces)[0]
        if len(k):
            p, v = targets[k, 1:3].copy(), targets[k, 3:5].copy()
            for t in range(T):
                p = geometry.bounce_step(p, v, planner.segments)
                path[t, k] = p
        return path

    # -- decide and tell -----------------------------------------------------

    def decide(self, obs):
        pos = np.asarray(obs.position, dtype=float)
        i0, j0, on_node = self._snap(pos)
        if on_node is None:
            self.plan = np.repeat(pos[None], self.horizon, axis=0)
            return np.zeros(2)
        win = self.planner.window(i0, j0)
        values = self._values(obs, win, pos)
        first_move = None if on_node else STAY
        if values is None:
            path = self.planner.static_path(i0, j0, first_move)
        else:
            path, _ = _dp(values, win.nbr_t, win.centre, first_move)
        self.plan = win.xy[path]
        return self.plan[0] - pos

    def message(self, obs):
        pos = np.asarray(obs.position, dtype=float)
        plan = self.plan if self.plan is not None else np.repeat(pos[None], self.horizon, axis=0)
        return PeerMessage(sensor_id=self.sensor_id, step=obs.step, position=(float(pos[0]), float(pos[1])),
                           goal=(float(plan[0, 0]), float(plan[0, 1])), plan=np.array(plan))
