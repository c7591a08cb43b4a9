"""Compiled kernels of geometry.py and the world's moves: one loop over points and segments instead of many numpy calls.

Each does the IEEE operations of the numpy code it replaced, in the same
order, so the world's numbers are the same bits (tests/test_kernels.py
checks each against that numpy code on random and degenerate inputs):
`minimum`, `maximum` and `clip` are numpy's, zero signs and NaN included,
and `dot` is `np.dot` of two 2-vectors as OpenBLAS computed it on the Intel
hosts the kernels were made on (OpenBLAS picks its ddot by CPU, so np.dot
rounds otherwise on others; the kernels round so on every host). The rules
themselves (what crossing, sliding, bouncing and skirting mean) are
documented where the world uses them: geometry.py and world.py.
"""

import numpy as np

from .jit import fma, njit


@njit
def minimum(a, b):
    """`np.minimum` of two floats: NaN if either is, else `b` unless `a < b` (so minimum(0.0, -0.0) is -0.0)."""
    if a != a:
        return a
    return a if a < b else b


@njit
def maximum(a, b):
    """`np.maximum` of two floats: NaN if either is, else `b` unless `a > b`."""
    if a != a:
        return a
    return a if a > b else b


@njit
def clip(x, lo, hi):
    """`np.clip(x, lo, hi)`: x itself (NaN, -0.0) unless it is below lo or above hi."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit
def dot(a0, a1, b0, b1):
    """`np.dot` of (a0, a1) and (b0, b1) as Intel's OpenBLAS ddot rounds it: each multiply-add fused, 0.0 added."""
    return 0.0 + fma(a1, b1, fma(a0, b0, 0.0))


@njit
def crosses(px, py, qx, qy, ax, ay, bx, by):
    """Does segment pq meet segment ab (touching counts): `geometry.segments_cross` for one pair."""
    if not (minimum(px, qx) <= maximum(ax, bx) and minimum(ax, bx) <= maximum(px, qx)
            and minimum(py, qy) <= maximum(ay, by) and minimum(ay, by) <= maximum(py, qy)):
        return False
    ex, ey = bx - ax, by - ay
    ux, uy = qx - px, qy - py
    d1 = ex * (py - ay) - ey * (px - ax)
    d2 = ex * (qy - ay) - ey * (qx - ax)
    d3 = ux * (ay - py) - uy * (ax - px)
    d4 = ux * (by - py) - uy * (bx - px)
    return d1 * d2 <= 0 and d3 * d4 <= 0


@njit
def first_cross(px, py, qx, qy, segments):
    """Index of the first segment pq meets, -1 if none."""
    for m in range(segments.shape[0]):
        if crosses(px, py, qx, qy, segments[m, 0], segments[m, 1], segments[m, 2], segments[m, 3]):
            return m
    return -1


@njit
def cross_table(p, q, segments):
    """(N, M) bool: segment p[n]q[n] meets segment m."""
    n, m = p.shape[0], segments.shape[0]
    out = np.zeros((n, m), dtype=np.bool_)
    for i in range(n):
        for k in range(m):
            out[i, k] = crosses(p[i, 0], p[i, 1], q[i, 0], q[i, 1],
                                segments[k, 0], segments[k, 1], segments[k, 2], segments[k, 3])
    return out


@njit
def cross_any(p, q, segments):
    """(N,) bool: segment p[n]q[n] meets some segment."""
    out = np.zeros(p.shape[0], dtype=np.bool_)
    for i in range(p.shape[0]):
        out[i] = first_cross(p[i, 0], p[i, 1], q[i, 0], q[i, 1], segments) >= 0
    return out


@njit
def visible(sensors, points, square, reach, reach2, segments):
    """(S, N) bool: point n inside sensor s's FOV (a square of half side `reach`, or a circle of radius**2 `reach2`)
    and no segment on the line between them."""
    out = np.zeros((sensors.shape[0], points.shape[0]), dtype=np.bool_)
    for s in range(sensors.shape[0]):
        sx, sy = sensors[s, 0], sensors[s, 1]
        for n in range(points.shape[0]):
            dx, dy = abs(points[n, 0] - sx), abs(points[n, 1] - sy)
            inside = (dx <= reach and dy <= reach) if square else dx * dx + dy * dy <= reach2
            out[s, n] = inside and first_cross(sx, sy, points[n, 0], points[n, 1], segments) < 0
    return out


@njit
def direction(segment):
    """`geometry.direction`: the unit vector along a segment, as (x, y)."""
    dx, dy = segment[2] - segment[0], segment[3] - segment[1]
    norm = np.hypot(dx, dy)
    return dx / norm, dy / norm


@njit
def step(start, velocity, new, i, segments):
    """Point i's straight step, written to new[i]; the first segment it meets, -1 if none."""
    new[i, 0], new[i, 1] = start[i, 0] + velocity[i, 0], start[i, 1] + velocity[i, 1]
    return first_cross(start[i, 0], start[i, 1], new[i, 0], new[i, 1], segments)


@njit
def bounce(start, velocity, segments):
    """`geometry.bounce_step`: the new positions; a point whose step meets a segment stays and its velocity
    (updated in place) is mirrored about the first such segment."""
    new = np.empty_like(start)
    for i in range(start.shape[0]):
        m = step(start, velocity, new, i, segments)
        if m >= 0:
            x, y = start[i, 0], start[i, 1]
            vx, vy = velocity[i, 0], velocity[i, 1]
            dx, dy = direction(segments[m])
            twice = 2.0 * dot(vx, vy, dx, dy)
            velocity[i, 0], velocity[i, 1] = twice * dx - vx, twice * dy - vy
            new[i, 0], new[i, 1] = x, y
    return new


@njit
def move_sensor(sx, sy, cx, cy, area, vmax, segments, fused):
    """One sensor's move from (sx, sy) by command (cx, cy) under `World._move_sensors`'s rule: the command clamped
    to `vmax`, the move clipped to the area; a move that meets an obstacle slides along the first one it meets,
    or stays if the slide meets one too. The slide's length is the move's dot product with the obstacle's
    direction: `fused` as `np.dot` rounds it (the world), else each product rounded and added to 0.0 in turn
    (the mobile ceiling's rollouts, as numpy sums `((target - start) * d).sum(axis=1)`)."""
    norm = np.hypot(cx, cy)
    scale = vmax / maximum(norm, 1e-300) if norm > vmax else 1.0
    tx, ty = clip(sx + cx * scale, 0.0, area), clip(sy + cy * scale, 0.0, area)
    m = first_cross(sx, sy, tx, ty, segments)
    if m >= 0:
        dx, dy = direction(segments[m])
        along = dot(tx - sx, ty - sy, dx, dy) if fused else (0.0 + (tx - sx) * dx) + (ty - sy) * dy
        tx, ty = clip(sx + dx * along, 0.0, area), clip(sy + dy * along, 0.0, area)
        if first_cross(sx, sy, tx, ty, segments) >= 0:
            tx, ty = sx, sy
    return tx, ty


@njit
def move_sensors(start, commands, area, vmax, segments, fused):
    """`World._move_sensors` (`move_sensor` of each row)."""
    out = np.empty_like(start)
    for i in range(start.shape[0]):
        out[i, 0], out[i, 1] = move_sensor(start[i, 0], start[i, 1], commands[i, 0], commands[i, 1], area, vmax,
                                           segments, fused)
    return out


@njit
def skirt(start, velocity, follow, segments):
    """`World._skirt_obstacles`: the new positions; `velocity` (the steps taken) and `follow` (the walking
    direction along the obstacle, 0 when free) are updated in place."""
    new = np.empty_like(start)
    for i in range(start.shape[0]):
        m = step(start, velocity, new, i, segments)
        if m < 0:
            follow[i] = 0.0
            continue
        x, y = start[i, 0], start[i, 1]
        vx, vy = velocity[i, 0], velocity[i, 1]
        dx, dy = direction(segments[m])
        sign = follow[i]
        if sign == 0:
            sign = 1.0 if dot(vx, vy, dx, dy) >= 0 else -1.0
        length = sign * np.hypot(vx, vy)
        wx, wy = x + length * dx, y + length * dy
        if first_cross(x, y, wx, wy, segments) >= 0:
            sign = -sign
            wx, wy = x, y
        follow[i] = sign
        velocity[i, 0], velocity[i, 1] = wx - x, wy - y
        new[i, 0], new[i, 1] = wx, wy
    return new
