"""Compiled kernels of the mobile ceiling's rollouts (mobile_ceiling.py): loops over ways and steps, not numpy calls.

Each does the IEEE operations of the numpy code it replaced, in the same
order (tests/test_mobile_ceiling.py checks them bit for bit). A way's move
is `geometry_kernels.move_sensor` with the rollout's own rounding of the
slide (`fused` off: products added to 0.0 in turn, as numpy's sum over the
rows of an (N, 2) array does).
"""

import numpy as np

from .geometry_kernels import first_cross, move_sensor
from .jit import njit


@njit
def step_ways(ways, anchors, tau, aim, start, area, vmax, segments):
    """`MobileCeiling.step_ways` in place: from step start[r] on, way r moves towards aim[r] while the step is
    before its interception step tau[r], then towards its anchor's next point anchors[r, u + 1]."""
    horizon = ways.shape[1] - 1
    for r in range(ways.shape[0]):
        for u in range(start[r], horizon):
            x, y = ways[r, u, 0], ways[r, u, 1]
            if u + 1 < tau[r]:
                gx, gy = aim[r, 0], aim[r, 1]
            else:
                gx, gy = anchors[r, u + 1, 0], anchors[r, u + 1, 1]
            ways[r, u + 1, 0], ways[r, u + 1, 1] = move_sensor(x, y, gx - x, gy - y, area, vmax, segments, False)


@njit
def seen_table(ways, tried, samples, points, weight, square, reach, reach2, segments):
    """(S, C, U, P) float32: 1 where the way of sensor s to candidate c (tried[s, c]) sees point n at sample i
    (step samples[i] of the way), for the points of weight[i, n] > 0, else 0. Seeing is
    `geometry_kernels.visible`: inside the FOV (a square of half side `reach`, or a circle of radius**2
    `reach2`) with no segment in between."""
    n_s, n_c = tried.shape
    n_u, n_p = points.shape[0], points.shape[1]
    seen = np.zeros((n_s, n_c, n_u, n_p), dtype=np.float32)
    for s in range(n_s):
        for c in range(n_c):
            if not tried[s, c]:
                continue
            for i in range(n_u):
                sx, sy = ways[s, c, samples[i], 0], ways[s, c, samples[i], 1]
                for n in range(n_p):
                    if not weight[i, n] > 0:
                        continue
                    px, py = points[i, n, 0], points[i, n, 1]
                    dx, dy = abs(px - sx), abs(py - sy)
                    inside = (dx <= reach and dy <= reach) if square else dx * dx + dy * dy <= reach2
                    if inside and first_cross(sx, sy, px, py, segments) < 0:
                        seen[s, c, i, n] = 1.0
    return seen
