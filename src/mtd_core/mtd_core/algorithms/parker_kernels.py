"""Compiled kernels of Parker's forces (parker.py): one loop per force sum instead of a dozen numpy calls.

Each does the IEEE operations of the numpy code it replaced, in the same
order (tests/test_kernels.py checks them bit for bit): `interp` is
`np.interp`'s arithmetic, and a force sum adds its terms one by one from
0.0, as numpy's sum over the rows of an (N, 2) array does.
"""

import numpy as np

from ..geometry_kernels import clip, maximum
from ..jit import njit


@njit
def interp(x, xp, fp, right):
    """`np.interp(x, xp, fp, right=right)` for one x and a non-decreasing xp (left of it: fp[0])."""
    last = len(xp) - 1
    if x != x:
        return x
    if x > xp[last]:
        return right
    if x < xp[0]:
        return fp[0]
    j = 0                           # the last corner at or before x
    while j < last and xp[j + 1] <= x:
        j += 1
    if j == last or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    value = slope * (x - xp[j]) + fp[j]
    if value != value:
        value = slope * (x - xp[j + 1]) + fp[j + 1]
        if value != value and fp[j] == fp[j + 1]:
            value = fp[j]
    return value


@njit
def profile(d, xp, fp):
    """The piecewise-linear force magnitude at each distance of `d`: corners (xp, fp), 0 beyond the last."""
    out = np.empty(len(d))
    for i in range(len(d)):
        out[i] = interp(d[i], xp, fp, 0.0)
    return out


@njit
def force_sum(pos, points, xp, fp, weights):
    """Sum over the points of the profile's force at their distance, times their weight (None: 1), along the
    unit vector from `pos` to them (positive pulls towards them)."""
    fx, fy = 0.0, 0.0
    for i in range(points.shape[0]):
        vx, vy = points[i, 0] - pos[0], points[i, 1] - pos[1]
        d = np.hypot(vx, vy)
        magnitude = interp(d, xp, fp, 0.0)
        if weights is not None:
            magnitude = magnitude * weights[i]
        k = magnitude / maximum(d, 1e-12)
        fx += vx * k
        fy += vy * k
    out = np.empty(2)
    out[0], out[1] = fx, fy
    return out


@njit
def shared_weights(targets, peers, square, reach, reach2, w_shared):
    """`w_shared` for each target inside some peer's FOV (a square of half side `reach` or a circle of
    radius**2 `reach2` around it), 1 for the others."""
    out = np.ones(targets.shape[0])
    for i in range(targets.shape[0]):
        for k in range(peers.shape[0]):
            dx, dy = abs(targets[i, 0] - peers[k, 0]), abs(targets[i, 1] - peers[k, 1])
            if (dx <= reach and dy <= reach) if square else dx * dx + dy * dy <= reach2:
                out[i] = w_shared
                break
    return out


@njit
def nearest_points(pos, segments, lo, hi):
    """The nearest point to `pos` of each segment whose box (lo, hi) holds it, in their order."""
    near = np.zeros(segments.shape[0], dtype=np.bool_)
    for m in range(segments.shape[0]):
        near[m] = lo[m, 0] <= pos[0] <= hi[m, 0] and lo[m, 1] <= pos[1] <= hi[m, 1]
    out = np.empty((near.sum(), 2))
    k = 0
    for m in range(segments.shape[0]):
        if near[m]:
            ax, ay = segments[m, 0], segments[m, 1]
            abx, aby = segments[m, 2] - ax, segments[m, 3] - ay
            length2 = maximum(abx * abx + aby * aby, 1e-300)
            t = clip((0.0 + (pos[0] - ax) * abx + (pos[1] - ay) * aby) / length2, 0.0, 1.0)
            out[k, 0], out[k, 1] = ax + t * abx, ay + t * aby
            k += 1
    return out
