"""The speed machinery behind krishna.py: windows of the lattice, cut once and kept.

A sensor plans over the (2T + 1)^2 lattice nodes it can reach in T steps.
The per-node arrays of the whole lattice are padded once, so a window is a
slice; windows, and the paths planned on static values alone, are kept in
caches because sensors come back to the same nodes. The FOV square
separates into an x and a y interval, so what the nodes of a window see of
a block of density cells is a small matrix product (`seen_value`), and the
cells higher-priority sensors see are one scatter (`covered_cells`). The
loops of a decision over the window's nodes and the seen targets are
compiled kernels (the end of this module). None of this changes what is
computed, only how fast: the paper's steps are in krishna.py.
"""

import dataclasses
import functools

import numpy as np

from .. import geometry
from ..geometry_kernels import first_cross
from ..jit import njit


@dataclasses.dataclass(frozen=True)
class Window:
    """The lattice nodes a sensor can reach within T steps of node (i0, j0), in window order.

    Node k is window row k // w, column k % w (w = 2T + 1). `cells` is the
    block of density cells any of them covers; wx and wy are the per-axis
    coverage weights of the window's rows and columns over that block.
    """

    gi: np.ndarray             # (w,) lattice column of each window row (clipped to the lattice)
    gj: np.ndarray             # (w,)
    inside: np.ndarray         # (n,) the node exists (lies in the area)
    xy: np.ndarray             # (n, 2) node positions
    xs: np.ndarray             # (w,) x of the window's rows
    ys: np.ndarray             # (w,) y of its columns
    clear: np.ndarray          # (n,) no occlusion near the node
    hidden: np.ndarray         # (H,) the window nodes that are not clear
    reach: np.ndarray          # (T, H) a path can be at hidden node h after step t + 1
    segments: np.ndarray       # (M, 4) the obstacles a line of sight from a window node may meet
    nbr_t: np.ndarray          # (9, n) legal moves as window nodes, n = illegal
    base: np.ndarray           # (n,) the nodes' static values
    cells: tuple               # (x0, x1, y0, y1) the density cells any window node covers
    wx: np.ndarray             # (w, x1 - x0)
    wy: np.ndarray             # (w, y1 - y0)
    centre: int                # window index of (i0, j0)
    corner: tuple              # (i0, j0) as padded indices: the window's key


class Planner:
    """The padded per-node arrays windows are cut from, for one model, lattice and horizon.

    `template` is the window's move table (krishna.move_table) and `solve`
    the dynamic programme (krishna's `_dp`), handed in so that this module
    needs nothing from the algorithm's.
    """

    def __init__(self, model, lattice, horizon, segments, target_speed, half, template, solve):
        self.segments = segments
        # The FOV the planner counts with: the square itself, or for a circular FOV the square
        # of the same area (the separable sums need a square; the world tests the circle).
        self.half = half
        self.horizon = T = horizon
        self.model = model
        self.lattice = lat = lattice
        self.template = template
        self.solve = solve
        self.w = 2 * T + 1
        pad = ((T, T), (T, T))
        self.inside = np.pad(np.ones(lat.n, dtype=bool), pad)
        self.moves = np.pad(lat.moves, ((0, 0),) + pad)
        self.clear = np.pad(lat.clear, pad, constant_values=True)
        self.base = np.pad(lat.base, pad)
        self.column = np.clip(np.arange(-T, lat.n[0] + T), 0, lat.n[0] - 1)   # padded -> lattice index
        self.row = np.clip(np.arange(-T, lat.n[1] + T), 0, lat.n[1] - 1)
        a, b = np.meshgrid(np.arange(-T, T + 1), np.arange(-T, T + 1), indexing='ij')
        self.local_xy = np.stack([a.ravel(), b.ravel()], axis=1) * lat.cell
        # After step t + 1 a path from the window's centre is at most t + 1 moves away (sup norm).
        self.ring = np.maximum(np.abs(a), np.abs(b)).ravel()
        self.ar = np.arange(lat.block)
        # What a window needs of its rows alone (and of its columns alone) is kept per row (column):
        # the lattice columns, the density cells they cover and their weights (see _side).
        self._rows, self._cols = {}, {}
        # Sensors come back to the same nodes: the windows around them are kept (about 15 kB each; a
        # 1600-step run of five sensors meets about 2400, a lone sensor's agent fewer than 1000).
        self.window = functools.lru_cache(maxsize=2048)(self._window)
        # A sensor with nothing in sight and no peer nearby plans on the static values alone.
        self.static_path = functools.lru_cache(maxsize=16384)(self._static_path)
        # Density cells from which a target may meet an obstacle within T steps.
        m = self.model
        centres = np.stack(np.meshgrid(m.centres_x, m.centres_y, indexing='ij'), axis=-1).reshape(-1, 2)
        if len(self.segments):
            gap = geometry.point_segment_distance(centres, self.segments).min(axis=1)
            self.near_obstacle = (gap <= T * target_speed + m.density_cell).reshape(m.shape)
        else:
            self.near_obstacle = np.zeros(m.shape, dtype=bool)

    def _window(self, i0, j0):
        lat, w = self.lattice, self.w
        n = w * w
        nbr_t, inside, clear, base, hidden, reach = window_tables(self.moves, self.clear, self.inside, self.base,
                                                                  self.template, self.ring, i0, j0, w, self.horizon)
        gi, near_x, x0, x1, wx = self._side(i0, 0)
        gj, near_y, y0, y1, wy = self._side(j0, 1)
        xy = self.local_xy + np.array([i0, j0]) * lat.cell
        return Window(gi=gi, gj=gj, inside=inside, xy=xy, xs=xy[::w, 0].copy(), ys=xy[:w, 1].copy(), clear=clear,
                      hidden=hidden, nbr_t=nbr_t, segments=self.segments[near_x & near_y], reach=reach, base=base,
                      cells=(x0, x1, y0, y1), wx=wx, wy=wy, centre=n // 2, corner=(i0, j0))

    def _side(self, i0, axis):
        """What a window with padded corner i0 needs of its rows alone (axis 0, x) or columns (1, y).

        Their lattice indices; which obstacles reach, along the axis, into the
        span of the window's nodes widened by the FOV's half side and 1 (a line
        of sight from a window node may meet only those that do along both
        axes); the density cells c0 .. c1 the nodes cover, and their weights.
        """
        cache = self._rows if axis == 0 else self._cols
        if i0 not in cache:
            lat, w, seg = self.lattice, self.w, self.segments
            g = (self.column if axis == 0 else self.row)[i0:i0 + w]
            origin, weight = (lat.origin_x, lat.weight_x) if axis == 0 else (lat.origin_y, lat.weight_y)
            xs = self.local_xy[:, axis] + np.float64(i0) * lat.cell
            lo, hi = xs.min() - self.half - 1.0, xs.max() + self.half + 1.0
            near = ((np.minimum(seg[:, axis], seg[:, axis + 2]) <= hi)
                    & (np.maximum(seg[:, axis], seg[:, axis + 2]) >= lo))
            c0 = int(origin[g[0]])
            c1 = min(int(origin[g[-1]]) + lat.block, self.model.shape[axis])
            cache[i0] = (g, near, c0, c1, self._axis(origin[g] - c0, weight[g], c1 - c0))
        return cache[i0]

    def _static_path(self, i0, j0, first_move):
        win = self.window(i0, j0)
        path, _ = self.solve(np.repeat(win.base[None, :], self.horizon, axis=0), win.nbr_t, win.centre, first_move)
        path.flags.writeable = False
        return path

    def _axis(self, origin, weight, size):
        """(len(origin), size) per-axis weights of block cells origin + a, in window cell coordinates."""
        out = np.zeros((len(origin), size + self.lattice.block))
        out[np.arange(len(origin))[:, None], origin[:, None] + self.ar] = weight
        return out[:, :size]

    def covered_cells(self, win, nodes_i, nodes_j):
        """(T, cx, cy) over win.cells: share of each cell higher-priority sensors at nodes (Q, T) see.

        The largest share over those sensors, step by step (the kernel `cover_shares`).
        """
        lat = self.lattice
        x0, x1, y0, y1 = win.cells
        return cover_shares(nodes_i, nodes_j, x0, x1 - x0, y0, y1 - y0, lat.origin_x, lat.origin_y,
                            lat.weight_x, lat.weight_y, lat.sight)

    def peer_loss(self, win, nodes_i, nodes_j):
        """(covered, lost) of higher-priority sensors at nodes (Q, T) for window win.

        covered is covered_cells (None when they see none of the window's
        cells) and lost the D they see of it, seen from each window node
        (seen_value of covered x D: the value the node loses at overlap
        penalty 1).
        """
        covered = self.covered_cells(win, nodes_i, nodes_j)
        if not covered.any():
            return None, None
        x0, x1, y0, y1 = win.cells
        return covered, self.seen_value(win, covered * self.model.expected[x0:x1, y0:y1])

    def seen_value(self, win, cell_values):
        """(T, n): cell_values (T, cx, cy) over win.cells, weighted by what each node covers and sees.

        The coverage weights separate, so it is wx @ values @ wy.T; nodes near
        obstacles instead sum over their blocks with their line-of-sight masks
        (the kernel `sight_sums`). Those sums are only done where the path can
        be (win.reach: the other entries cannot change the DP's path, so they
        keep the separable value).
        """
        T = cell_values.shape[0]
        out = (win.wx @ cell_values @ win.wy.T).reshape(T, -1)
        if not len(win.hidden):
            return out
        lat = self.lattice
        sight_sums(out, cell_values, win.hidden, win.reach, win.gi, win.gj, win.cells[0], win.cells[2],
                   lat.origin_x, lat.origin_y, lat.weight_x, lat.weight_y, lat.sight)
        return out

# --------------------------------------------------------------------------
# Compiled kernels (mtd_core.jit): the loops of a decide() over a window's nodes
# --------------------------------------------------------------------------

@njit
def window_tables(moves, clear, inside, base, template, ring, i0, j0, w, horizon):
    """The per-node tables of the window with padded corner (i0, j0) (Planner._window): nbr_t (9, n), the
    template's move where MOVES[m] is legal and n where not; inside, clear and base, the padded arrays' w x w
    block in window order; hidden, the window nodes that are not clear; reach (T, H), ring[hidden[h]] <= t + 1."""
    n = w * w
    n_moves = moves.shape[0]
    nbr_t = np.empty((n_moves, n), dtype=np.int32)
    inside_w = np.empty(n, dtype=np.bool_)
    clear_w = np.empty(n, dtype=np.bool_)
    base_w = np.empty(n)
    hidden_count = 0
    for a in range(w):
        for b in range(w):
            k = a * w + b
            for m in range(n_moves):
                nbr_t[m, k] = template[m, k] if moves[m, i0 + a, j0 + b] else n
            inside_w[k] = inside[i0 + a, j0 + b]
            clear_w[k] = clear[i0 + a, j0 + b]
            base_w[k] = base[i0 + a, j0 + b]
            if not clear_w[k]:
                hidden_count += 1
    hidden = np.empty(hidden_count, dtype=np.intp)
    h = 0
    for k in range(n):
        if not clear_w[k]:
            hidden[h] = k
            h += 1
    reach = np.empty((horizon, hidden_count), dtype=np.bool_)
    for t in range(horizon):
        for h in range(hidden_count):
            reach[t, h] = ring[hidden[h]] <= t + 1
    return nbr_t, inside_w, clear_w, base_w, hidden, reach


@njit
def target_counts(path, weight, xs, ys, half, hidden, reach, node_xy, segments, inside):
    """(T, n): the summed weight of the predicted targets path (T, N, 2) each window node sees.

    Node a * w + b sees a point when |x - xs[a]| and |y - ys[b]| are both
    within `half` (the FOV square); the hidden nodes then drop the points
    whose line of sight from them meets one of `segments`, where `reach`
    (T, H) says a path can be. Nodes outside the area (`inside` False) count 0.
    """
    T, N = weight.shape
    w = len(xs)
    counts = np.zeros((T, w * w))
    for t in range(T):
        for k in range(N):
            wt = weight[t, k]
            if wt == 0.0:
                continue
            x, y = path[t, k, 0], path[t, k, 1]
            for a in range(w):
                if abs(x - xs[a]) <= half:
                    for b in range(w):
                        if abs(y - ys[b]) <= half:
                            counts[t, a * w + b] += wt
    if segments.shape[0]:
        for t in range(T):
            for k in range(N):
                wt = weight[t, k]
                if wt == 0.0:
                    continue
                x, y = path[t, k, 0], path[t, k, 1]
                for h in range(len(hidden)):
                    node = hidden[h]
                    if (reach[t, h] and abs(x - xs[node // w]) <= half and abs(y - ys[node % w]) <= half
                            and first_cross(node_xy[node, 0], node_xy[node, 1], x, y, segments) >= 0):
                        counts[t, node] -= wt
    for k in range(w * w):
        if not inside[k]:
            for t in range(T):
                counts[t, k] = counts[t, k] * 0.0
    return counts


@njit
def density_cell_of(coordinate, density_cell, n):
    """The density cell a coordinate falls in along one axis, clipped to the n cells of the grid."""
    return min(max(int(np.floor(coordinate / density_cell)), 0), n - 1)


@njit
def straight_paths(targets, horizon, segments, near_obstacle, density_cell):
    """(T, N, 2) targets (N, 5) moved t = 1..T steps along their velocity, and (N,) bool: the target is in a
    density cell near an obstacle (near_obstacle) and its line meets one within T steps (it bounces)."""
    N = targets.shape[0]
    nx, ny = near_obstacle.shape
    path = np.empty((horizon, N, 2))
    bounces = np.zeros(N, dtype=np.bool_)
    for k in range(N):
        x, y, vx, vy = targets[k, 1], targets[k, 2], targets[k, 3], targets[k, 4]
        for t in range(horizon):
            path[t, k, 0] = x + (t + 1) * vx
            path[t, k, 1] = y + (t + 1) * vy
        i, j = density_cell_of(x, density_cell, nx), density_cell_of(y, density_cell, ny)
        if near_obstacle[i, j] and segments.shape[0]:
            bounces[k] = first_cross(x, y, path[horizon - 1, k, 0], path[horizon - 1, k, 1], segments) >= 0
    return path, bounces


@njit
def node_values(base, lost, penalty, path, area, covered, x0, y0, density_cell, nx, ny, xs, ys, half, hidden, reach,
                node_xy, segments, inside):
    """(T, n): base - penalty x lost (lost (T, n), or (0, 0): no higher-priority plan nearby), plus the targets
    on their predicted paths (T, N, 2) each node sees while they are in the area, each weighted by
    cover_weights (covered (T, cx, cy) from cell (x0, y0), or (0, 0, 0)) and counted by target_counts."""
    T, N = path.shape[0], path.shape[1]
    n = base.shape[0]
    values = np.empty((T, n))
    for t in range(T):
        for k in range(n):
            values[t, k] = base[k]
            if lost.shape[0]:
                values[t, k] -= penalty * lost[t, k]
    if N:
        alive = np.empty((T, N), dtype=np.bool_)
        for k in range(N):
            on = True
            for t in range(T):
                x, y = path[t, k, 0], path[t, k, 1]
                on = on and 0 <= x <= area and 0 <= y <= area
                alive[t, k] = on
        if covered.shape[0]:
            weight = cover_weights(path, alive, covered, x0, y0, density_cell, nx, ny, penalty)
        else:
            weight = np.where(alive, 1.0, 0.0)
        values += target_counts(path, weight, xs, ys, half, hidden, reach, node_xy, segments, inside)
    return values


@njit
def cover_weights(path, alive, covered, x0, y0, density_cell, nx, ny, penalty):
    """(T, N): 1 - penalty x the share higher-priority sensors see (covered (T, cx, cy) from cell (x0, y0)) of the
    density cell each predicted target is in, 0 once it has left the area (alive False)."""
    T, N = alive.shape
    cx, cy = covered.shape[1], covered.shape[2]
    weight = np.empty((T, N))
    for t in range(T):
        for k in range(N):
            i = density_cell_of(path[t, k, 0], density_cell, nx) - x0
            j = density_cell_of(path[t, k, 1], density_cell, ny) - y0
            share = covered[t, i, j] if 0 <= i < cx and 0 <= j < cy else 0.0
            weight[t, k] = (1.0 if alive[t, k] else 0.0) * (1.0 - penalty * share)
    return weight


@njit
def node_weight(i, j, a, b, weight_x, weight_y, sight):
    """What lattice node (i, j) covers and sees of cell (a, b) of its block: weight_x x weight_y x sight."""
    return weight_x[i, a] * weight_y[j, b] * (1.0 if sight[i, j, a, b] else 0.0)


@njit
def cover_shares(nodes_i, nodes_j, x0, cx, y0, cy, origin_x, origin_y, weight_x, weight_y, sight):
    """(T, cx, cy): the largest share of each cell x0 + a, y0 + b that the nodes (Q, T) see at each step."""
    Q, T = nodes_i.shape
    B = weight_x.shape[1]
    covered = np.zeros((T, cx, cy))
    for q in range(Q):
        for t in range(T):
            i, j = nodes_i[q, t], nodes_j[q, t]
            for a in range(B):
                x = origin_x[i] - x0 + a
                if x < 0 or x >= cx:
                    continue
                for b in range(B):
                    y = origin_y[j] - y0 + b
                    if 0 <= y < cy:
                        share = node_weight(i, j, a, b, weight_x, weight_y, sight)
                        if share > 0 and share > covered[t, x, y]:
                            covered[t, x, y] = share
    return covered


@njit
def _block_sum(a, lo, n):
    """numpy's pairwise summation of a[lo:lo + n] for n <= 128: eight running sums, then the rest."""
    res = 0.0
    if n < 8:
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3], a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = lo + 8
    end = lo + n - n % 8
    while i < end:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < lo + n:
        res += a[i]
        i += 1
    return res


@njit
def pairwise_sum(a, lo, n):
    """a[lo:lo + n] summed as numpy sums a contiguous array, so that both give the same number.

    numpy halves a run longer than 128 (at a multiple of 8) and adds the two
    halves' sums; that recursion is unrolled here onto a stack of frames
    (numba cannot reload a cached caller of a recursive kernel).
    """
    return _pairwise(a, lo, n, pairwise_frames())


@njit
def pairwise_frames():
    """The stack `_pairwise` works on (64 frames), made once by a caller that sums many runs."""
    return (np.empty(64, dtype=np.int64), np.empty(64, dtype=np.int64), np.empty(64, dtype=np.int64),
            np.empty(64))


@njit
def _pairwise(a, lo, n, frames):
    """`pairwise_sum` on the stack `frames` (pairwise_frames: each frame's start, length, stage and left sum)."""
    frame_lo, frame_n, frame_stage, frame_left = frames
    frame_lo[0], frame_n[0], frame_stage[0], top, value = lo, n, 0, 1, 0.0
    while top:
        f = top - 1
        size = frame_n[f]
        if size <= 128:
            value = _block_sum(a, frame_lo[f], size)
            top -= 1
            continue
        half = size // 2
        half -= half % 8
        if frame_stage[f] == 0:
            frame_stage[f] = 1
            frame_lo[top], frame_n[top], frame_stage[top] = frame_lo[f], half, 0
            top += 1
        elif frame_stage[f] == 1:
            frame_left[f], frame_stage[f] = value, 2
            frame_lo[top], frame_n[top], frame_stage[top] = frame_lo[f] + half, size - half, 0
            top += 1
        else:
            value = frame_left[f] + value
            top -= 1
    return value


@njit
def sight_sums(out, cell_values, hidden, reach, gi, gj, x0, y0, origin_x, origin_y, weight_x, weight_y, sight):
    """out[t, node] for each hidden node of a window and each step t a path can be there (reach (T, H)): the
    node's block of cell_values (T, cx, cy, zero past its edge) times what the node covers and sees of it,
    summed (Planner.seen_value). What a node covers and sees (node_weight) is the same at every step, so it
    is taken once per node."""
    T, cx, cy = cell_values.shape
    B = weight_x.shape[1]
    w = len(gi)
    weights = np.empty(B * B)
    terms = np.empty(B * B)
    frames = pairwise_frames()
    for h in range(len(hidden)):
        node = hidden[h]
        i, j = gi[node // w], gj[node % w]
        x_lo, y_lo = origin_x[i] - x0, origin_y[j] - y0
        for a in range(B):
            for b in range(B):
                weights[a * B + b] = node_weight(i, j, a, b, weight_x, weight_y, sight)
        for t in range(T):
            if not reach[t, h]:
                continue
            for a in range(B):
                x = x_lo + a
                for b in range(B):
                    y = y_lo + b
                    value = cell_values[t, x, y] if x < cx and y < cy else 0.0
                    terms[a * B + b] = value * weights[a * B + b]
            out[t, node] = _pairwise(terms, 0, B * B, frames)
