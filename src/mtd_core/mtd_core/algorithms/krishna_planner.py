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
        # Sensors come back to the same nodes: the windows around them are kept (about 20 kB each).
        self.window = functools.lru_cache(maxsize=4096)(self._window)
        # The occluded nodes' weights of the last windows planned with a peer's plan (about 300 kB each).
        self.sight_weights = functools.lru_cache(maxsize=32)(self._sight_weights)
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
        gi, gj = self.column[rows], self.row[cols]
        clear = self.clear[rows, cols].ravel()
        hidden = np.nonzero(~clear)[0]
        xy = self.local_xy + np.array([i0, j0]) * lat.cell
        lo, hi = xy.min(axis=0) - self.half - 1.0, xy.max(axis=0) + self.half + 1.0
        seg = self.segments
        near = ((np.minimum(seg[:, 0], seg[:, 2]) <= hi[0]) & (np.maximum(seg[:, 0], seg[:, 2]) >= lo[0])
                & (np.minimum(seg[:, 1], seg[:, 3]) <= hi[1]) & (np.maximum(seg[:, 1], seg[:, 3]) >= lo[1]))
        x0, y0 = int(lat.origin_x[gi[0]]), int(lat.origin_y[gj[0]])
        x1 = min(int(lat.origin_x[gi[-1]]) + lat.block, self.model.shape[0])
        y1 = min(int(lat.origin_y[gj[-1]]) + lat.block, self.model.shape[1])
        return Window(gi=gi, gj=gj, inside=self.inside[rows, cols].ravel(),
                      xy=xy, clear=clear, hidden=hidden, nbr_t=nbr_t, segments=seg[near],
                      reach=self.ring[hidden] <= np.arange(1, self.horizon + 1)[:, None],
                      base=self.base[rows, cols].ravel(), cells=(x0, x1, y0, y1),
                      wx=self._axis(lat.origin_x[gi] - x0, lat.weight_x[gi], x1 - x0),
                      wy=self._axis(lat.origin_y[gj] - y0, lat.weight_y[gj], y1 - y0),
                      centre=n // 2, corner=(i0, j0))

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
        share = (lat.weight_x[nodes_i][..., :, None] * lat.weight_y[nodes_j][..., None, :]
                 * lat.sight[nodes_i, nodes_j])                          # (Q, T, B, B)
        ok = (share > 0) & ((rx >= 0) & (rx < x1 - x0))[..., :, None] & ((ry >= 0) & (ry < y1 - y0))[..., None, :]
        q, t, a, b = np.nonzero(ok)
        covered = np.zeros((self.horizon, x1 - x0, y1 - y0))
        np.maximum.at(covered, (t, rx[q, t, a], ry[q, t, b]), share[q, t, a, b])
        return covered

    def _sight_weights(self, i0, j0):
        """What the occluded nodes of window (i0, j0) cover and see of their blocks, for seen_value.

        Returns the weights (H, B, B), each node's block origin in window cells
        (H, 2), the distinct origins (O, 2) and which of them each node has (H,).
        """
        win, lat = self.window(i0, j0), self.lattice
        x0, x1, y0, y1 = win.cells
        gi, gj = win.gi[win.hidden // self.w], win.gj[win.hidden % self.w]
        rx = lat.origin_x[gi][:, None] - x0 + self.ar                         # (H, B)
        ry = lat.origin_y[gj][:, None] - y0 + self.ar
        okx = rx < x1 - x0
        oky = ry < y1 - y0
        weight = ((lat.weight_x[gi] * okx)[:, :, None] * (lat.weight_y[gj] * oky)[:, None, :]
                  * lat.sight[gi, gj])
        lo = np.stack([rx[:, 0], ry[:, 0]], axis=1)
        keys, which = np.unique(lo[:, 0] * (y1 - y0 + 1) + lo[:, 1], return_inverse=True)
        corners = np.stack(np.divmod(keys, y1 - y0 + 1), axis=1)
        for a in (weight, lo, corners, which):
            a.setflags(write=False)
        return weight, lo, corners, which

    def seen_value(self, win, cell_values):
        """(T, n): cell_values (T, cx, cy) over win.cells, weighted by what each node covers and sees.

        The coverage weights separate, so it is wx @ values @ wy.T; nodes near
        obstacles instead sum over their blocks with their line-of-sight masks.
        Those sums are only done where the path can be (win.reach: the
        other entries cannot change the DP's path, so they keep the separable
        value) and where the block holds a nonzero value (else the sum is 0).
        """
        T, cx, cy = cell_values.shape
        B = self.lattice.block
        out = (win.wx @ cell_values @ win.wy.T).reshape(T, -1)
        t, h = np.nonzero(win.reach)
        if not len(t):
            return out
        weight, lo, corners, which = self.sight_weights(*win.corner)
        # Rows and columns of each step's values holding a nonzero, counted up to each index.
        nonzero_x = np.zeros((T, cx + 1), dtype=np.intp)
        nonzero_y = np.zeros((T, cy + 1), dtype=np.intp)
        np.cumsum(cell_values.any(axis=2), axis=1, out=nonzero_x[:, 1:])
        np.cumsum(cell_values.any(axis=1), axis=1, out=nonzero_y[:, 1:])
        x_lo, y_lo = lo[h, 0], lo[h, 1]
        x_hi, y_hi = np.minimum(x_lo + B, cx), np.minimum(y_lo + B, cy)
        some = (nonzero_x[t, x_hi] > nonzero_x[t, x_lo]) & (nonzero_y[t, y_hi] > nonzero_y[t, y_lo])
        out[t[~some], win.hidden[h[~some]]] = 0.0
        t, h = t[some], h[some]
        # The window's nodes share a few block origins: their blocks, padded with zeros where
        # they run past the values (where the weight is 0), are cut once per step.
        padded = np.zeros((T, cx + B, cy + B))
        padded[:, :cx, :cy] = cell_values
        blocks = np.stack([padded[:, a:a + B, b:b + B] for a, b in corners.tolist()], axis=1)     # (T, O, B, B)
        out[t, win.hidden[h]] = (blocks[t, which[h]] * weight[h]).sum(axis=(1, 2))
        return out
