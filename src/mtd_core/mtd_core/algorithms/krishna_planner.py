"""The speed machinery behind krishna.py: windows of the lattice, cut once and kept.

A sensor plans over the (2T + 1)^2 lattice nodes it can reach in T steps.
The per-node arrays of the whole lattice are padded once, so a window is a
slice; windows, and the paths planned on static values alone, are kept in
caches because sensors come back to the same nodes. The FOV square
separates into an x and a y interval, so what the nodes of a window see of
a block of density cells is a small matrix product (`seen_value`), and the
cells higher-priority sensors see are one scatter (`covered_cells`). None of
this changes what is computed, only how fast: the paper's steps are in
krishna.py.
"""

import dataclasses
import functools

import numpy as np

from .. import geometry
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
    clear: np.ndarray          # (n,) no occlusion near the node
    hidden: np.ndarray         # (H,) the window nodes that are not clear
    reach: np.ndarray          # (T, H) a path can be at hidden node h after step t + 1
    reach_t: np.ndarray        # (K,) the steps t and
    reach_h: np.ndarray        # (K,) hidden nodes h of reach, np.nonzero(reach)
    reach_node: np.ndarray     # (K,) their window nodes, hidden[reach_h]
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
        self.steps = np.arange(1, T + 1)[:, None]
        # What a window needs of its rows alone (and of its columns alone) is kept per row (column):
        # the lattice columns, the density cells they cover and their weights (see _side).
        self._rows, self._cols = {}, {}
        # Sensors come back to the same nodes: the windows around them are kept (about 20 kB each).
        self.window = functools.lru_cache(maxsize=4096)(self._window)
        # The occluded nodes' weights of the last windows planned with a peer's plan (up to 1 MB each).
        self.sight_weights = functools.lru_cache(maxsize=32)(self._sight_weights)
        # What each node covers and sees of its block, weight_x x weight_y x sight, filled in as
        # nodes are met (untouched rows take no memory).
        self._node_weight = np.zeros((lat.n[0] * lat.n[1], lat.block, lat.block))
        self._weighted = np.zeros(lat.n[0] * lat.n[1], dtype=bool)
        # Sensors and their peers often hold still: what the peers' plans take from a window is kept.
        self._peer_loss = functools.lru_cache(maxsize=256)(self._peer_loss_of)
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
        rows, cols = slice(i0, i0 + w), slice(j0, j0 + w)          # padded indices
        nbr_t = np.where(self.moves[:, rows, cols].reshape(len(self.moves), n), self.template, n)
        gi, near_x, x0, x1, wx = self._side(i0, 0)
        gj, near_y, y0, y1, wy = self._side(j0, 1)
        clear = self.clear[rows, cols].ravel()
        hidden = np.nonzero(~clear)[0]
        reach = self.ring[hidden] <= self.steps
        reach_t, reach_h = np.nonzero(reach)
        return Window(gi=gi, gj=gj, inside=self.inside[rows, cols].ravel(),
                      xy=self.local_xy + np.array([i0, j0]) * lat.cell, clear=clear, hidden=hidden,
                      nbr_t=nbr_t, segments=self.segments[near_x & near_y],
                      reach=reach, reach_t=reach_t, reach_h=reach_h,
                      reach_node=hidden[reach_h], base=self.base[rows, cols].ravel(),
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

        The largest share over those sensors, step by step.
        """
        lat = self.lattice
        x0, x1, y0, y1 = win.cells
        rx = lat.origin_x[nodes_i][..., None] - x0 + self.ar             # (Q, T, B)
        ry = lat.origin_y[nodes_j][..., None] - y0 + self.ar
        share = self.node_weights(nodes_i, nodes_j)                      # (Q, T, B, B)
        ok = (share > 0) & ((rx >= 0) & (rx < x1 - x0))[..., :, None] & ((ry >= 0) & (ry < y1 - y0))[..., None, :]
        q, t, a, b = np.nonzero(ok)
        covered = np.zeros((self.horizon, x1 - x0, y1 - y0))
        np.maximum.at(covered, (t, rx[q, t, a], ry[q, t, b]), share[q, t, a, b])
        return covered

    def peer_loss(self, win, nodes_i, nodes_j):
        """(covered, lost) of higher-priority sensors at nodes (Q, T) for window win (both read-only).

        covered is covered_cells (None when they see none of the window's
        cells) and lost the D they see of it, seen from each window node
        (seen_value of covered x D: the value the node loses at overlap
        penalty 1).
        """
        return self._peer_loss(win.corner, np.ascontiguousarray(nodes_i, dtype=np.intp).tobytes(),
                               np.ascontiguousarray(nodes_j, dtype=np.intp).tobytes())

    def _peer_loss_of(self, corner, nodes_i, nodes_j):
        win = self.window(*corner)
        nodes_i = np.frombuffer(nodes_i, dtype=np.intp).reshape(-1, self.horizon)
        nodes_j = np.frombuffer(nodes_j, dtype=np.intp).reshape(-1, self.horizon)
        covered = self.covered_cells(win, nodes_i, nodes_j)
        if not covered.any():
            return None, None
        x0, x1, y0, y1 = win.cells
        lost = self.seen_value(win, covered * self.model.expected[x0:x1, y0:y1])
        covered.setflags(write=False)
        lost.setflags(write=False)
        return covered, lost

    def node_weights(self, i, j):
        """(..., B, B) what the nodes (i, j) cover and see of their blocks (the lattice's weights x sight)."""
        lat = self.lattice
        flat = i * lat.n[1] + j
        todo = flat[~self._weighted[flat]]
        if len(todo):
            ti, tj = np.divmod(todo, lat.n[1])
            self._node_weight[todo] = lat.weight_x[ti][:, :, None] * lat.weight_y[tj][:, None, :] * lat.sight[ti, tj]
            self._weighted[todo] = True
        return self._node_weight[flat]

    def _sight_weights(self, i0, j0):
        """What the occluded nodes of window (i0, j0) cover and see of their blocks, for seen_value.

        In the order of (win.reach_t, win.reach_h): the weights (K, B, B) and
        each node's block origin in window cells, x (K,) and y (K,). A weight
        is the node's own (its coverage weights already vanish on cells past
        the area, so the window's bounds would cut nothing).
        """
        win, lat = self.window(i0, j0), self.lattice
        x0, _, y0, _ = win.cells
        node = win.hidden[win.reach_h]
        gi, gj = win.gi[node // self.w], win.gj[node % self.w]
        weight = self.node_weights(gi, gj)
        x_lo, y_lo = lat.origin_x[gi] - x0, lat.origin_y[gj] - y0
        for a in (weight, x_lo, y_lo):
            a.setflags(write=False)
        return weight, x_lo, y_lo

    def seen_value(self, win, cell_values):
        """(T, n): cell_values (T, cx, cy) over win.cells, weighted by what each node covers and sees.

        The coverage weights separate, so it is wx @ values @ wy.T; nodes near
        obstacles instead sum over their blocks with their line-of-sight masks.
        Those sums are only done where the path can be (win.reach: the
        other entries cannot change the DP's path, so they keep the separable
        value).
        """
        T, cx, cy = cell_values.shape
        B = self.lattice.block
        out = (win.wx @ cell_values @ win.wy.T).reshape(T, -1)
        if not len(win.reach_t):
            return out
        weight, x_lo, y_lo = self.sight_weights(*win.corner)
        # Each node's block of the values, padded with zeros where it runs past them (where the
        # weight is 0), is a B x B window of the padded values: a strided view of them.
        padded = np.zeros((T, cx + B, cy + B))
        padded[:, :cx, :cy] = cell_values
        s0, s1, s2 = padded.strides
        blocks = np.ndarray((T, cx + 1, cy + 1, B, B), buffer=padded, strides=(s0, s1, s2, s1, s2))
        out[win.reach_t, win.reach_node] = (blocks[win.reach_t, x_lo, y_lo] * weight).sum(axis=(1, 2))
        return out


# --------------------------------------------------------------------------
# Compiled kernels (mtd_core.jit): the loops of a decide() over a window's nodes
# --------------------------------------------------------------------------

@njit
def crosses_any(px, py, qx, qy, segments):
    """Does segment pq meet any of segments (M, 4): geometry.segments_cross's test, one segment at a time."""
    ux, uy = qx - px, qy - py
    for m in range(segments.shape[0]):
        ax, ay, bx, by = segments[m, 0], segments[m, 1], segments[m, 2], segments[m, 3]
        if (min(px, qx) <= max(ax, bx) and min(ax, bx) <= max(px, qx)
                and min(py, qy) <= max(ay, by) and min(ay, by) <= max(py, qy)):
            ex, ey = bx - ax, by - ay
            d1 = ex * (py - ay) - ey * (px - ax)
            d2 = ex * (qy - ay) - ey * (qx - ax)
            d3 = ux * (ay - py) - uy * (ax - px)
            d4 = ux * (by - py) - uy * (bx - px)
            if d1 * d2 <= 0 and d3 * d4 <= 0:
                return True
    return False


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
                            and crosses_any(node_xy[node, 0], node_xy[node, 1], x, y, segments)):
                        counts[t, node] -= wt
    for k in range(w * w):
        if not inside[k]:
            for t in range(T):
                counts[t, k] = counts[t, k] * 0.0
    return counts
