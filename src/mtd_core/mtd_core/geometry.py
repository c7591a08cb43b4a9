"""Planar geometry of sensors, targets and segment obstacles.

The hot paths (line of sight, crossing tests) are vectorised numpy over
arrays of points and segments; shapely builds the visible FOV polygon when a
polygon is wanted (Krishna's transit times, plots), and the two agree.
"""

import dataclasses
import functools
import math

import numpy as np
import shapely
from shapely.geometry import Point, Polygon, box

_EMPTY_SEGMENTS = np.zeros((0, 4))


@dataclasses.dataclass(frozen=True)
class Fov:
    """A sensor's field of view, centred on the sensor.

    `reach` is how far it extends from the sensor along each axis: the half
    side of an axis-aligned square, or the radius of a circle. Scenario
    files name it explicitly (`side`, `half_width` or `radius`).
    """

    shape: str
    reach: float

    @property
    def width(self):
        """The side of the FOV's bounding square (2 x reach)."""
        return 2.0 * self.reach

    @property
    def area(self):
        return self.width ** 2 if self.shape == 'square' else math.pi * self.reach ** 2

    @property
    def square_half(self):
        """Half side of the axis-aligned square of the same area (= reach for a square)."""
        return math.sqrt(self.area) / 2.0

    def contains(self, offsets):
        """Bool per offset (..., 2) from the sensor: inside the FOV (its edge included)."""
        d = np.abs(np.asarray(offsets, dtype=float))
        if self.shape == 'square':
            return (d[..., 0] <= self.reach) & (d[..., 1] <= self.reach)
        return d[..., 0] ** 2 + d[..., 1] ** 2 <= self.reach ** 2

    def describe(self):
        return (f'square of half-width {self.reach:g} (side {self.width:g})' if self.shape == 'square'
                else f'circle of radius {self.reach:g}')

    def as_dict(self):
        """The explicit scenario-file form."""
        return ({'shape': 'square', 'half_width': self.reach} if self.shape == 'square'
                else {'shape': 'circle', 'radius': self.reach})


def as_fov(fov):
    """A Fov; a bare number is the legacy reading, the side of a square."""
    if isinstance(fov, Fov):
        return fov
    return Fov('square', float(fov) / 2.0)


def as_segments(obstacles):
    """Obstacles as an (M, 4) float array of x1, y1, x2, y2."""
    seg = np.asarray(obstacles, dtype=float)
    return seg.reshape(-1, 4) if seg.size else _EMPTY_SEGMENTS


def _cross(ox, oy, ax, ay, bx, by):
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@functools.lru_cache(maxsize=64)
def _prepared(raw, m):
    """Columns of m segments given as their bytes: x1, y1, x2, y2, x2 - x1, y2 - y1 and the bounding boxes.

    segments_cross is called every step with the same few obstacles; what
    depends on them alone is computed once.
    """
    seg = np.frombuffer(raw, dtype=float).reshape(m, 4)
    ax, ay, bx, by = seg.T
    cols = np.stack([ax, ay, bx, by, bx - ax, by - ay,
                     np.minimum(ax, bx), np.maximum(ax, bx), np.minimum(ay, by), np.maximum(ay, by)])
    cols.setflags(write=False)
    return cols


def segments_cross(p, q, segments):
    """(N, M) bool: does segment p[n]q[n] meet obstacle m (touching counts).

    Touching counts as meeting so that a sensor can neither look along nor
    step onto an obstacle: the conservative reading of "cannot see through,
    cannot cross".
    """
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    q = np.asarray(q, dtype=float).reshape(-1, 2)
    segments = as_segments(segments)
    if len(segments) == 0 or len(p) == 0:
        return np.zeros((len(p), len(segments)), dtype=bool)
    cols = _prepared(np.ascontiguousarray(segments, dtype=float).tobytes(), len(segments))
    px, py, qx, qy = p[:, 0], p[:, 1], q[:, 0], q[:, 1]
    # Most moves are nowhere near an obstacle: disjoint bounding boxes settle them cheaply,
    # and the sign tests are done for the other pairs only.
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
    # The sign tests of _cross(a, b, p), _cross(a, b, q), _cross(p, q, a) and _cross(p, q, b).
    d1 = ex * (py - ay) - ey * (px - ax)
    d2 = ex * (qy - ay) - ey * (qx - ax)
    d3 = ux * (ay - py) - uy * (ax - px)
    d4 = ux * (by - py) - uy * (bx - px)
    # Collinear pieces pass the sign test even when disjoint: the bounding boxes decide those.
    near[n, m] = (d1 * d2 <= 0) & (d3 * d4 <= 0)
    return near


def in_fov(sensors, points, fov):
    """(S, N) bool: point n inside the FOV (a Fov, or a number: the side of a square) of sensor s."""
    sensors = np.asarray(sensors, dtype=float).reshape(-1, 2)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    return as_fov(fov).contains(points[None, :, :] - sensors[:, None, :])


def visible(sensors, points, fov, segments):
    """(S, N) bool: sensor s sees point n: inside its FOV with a clear line of sight."""
    sensors = np.asarray(sensors, dtype=float).reshape(-1, 2)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    seen = in_fov(sensors, points, fov)
    segments = as_segments(segments)
    if len(segments) == 0 or not seen.any():
        return seen
    s_idx, n_idx = np.nonzero(seen)
    blocked = segments_cross(sensors[s_idx], points[n_idx], segments).any(axis=1)
    seen[s_idx[blocked], n_idx[blocked]] = False
    return seen


def point_segment_distance(points, segments):
    """(N, M) distance from point n to the nearest point of segment m."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    segments = as_segments(segments)
    a = segments[None, :, 0:2]
    b = segments[None, :, 2:4]
    p = points[:, None, :]
    ab = b - a
    length2 = np.maximum((ab ** 2).sum(axis=-1), 1e-300)
    t = np.clip(((p - a) * ab).sum(axis=-1) / length2, 0.0, 1.0)
    nearest = a + t[..., None] * ab
    return np.linalg.norm(p - nearest, axis=-1)


def nearest_points_on_segments(points, segments):
    """(N, M, 2) nearest point of segment m to point n."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    segments = as_segments(segments)
    a = segments[None, :, 0:2]
    ab = segments[None, :, 2:4] - a
    length2 = np.maximum((ab ** 2).sum(axis=-1), 1e-300)
    t = np.clip(((points[:, None, :] - a) * ab).sum(axis=-1) / length2, 0.0, 1.0)
    return a + t[..., None] * ab


def wall_midpoint(wall, area):
    """The middle of a wall of the square [0, area]^2: where a source stands."""
    half = area / 2.0
    return {'top': (half, area), 'left': (0.0, half), 'bottom': (half, 0.0), 'right': (area, half)}[wall]


EMISSION_FRAMES = ('wall', 'screen')


def wall_frame(wall, frame='wall'):
    """(tangent, normal) emission angles on [0, pi] are measured from: cos(a) tangent + sin(a) normal.

    `wall`: the wall's own tangent and inward normal, so every source emits
    into the area. `screen`: the x-axis of the paper's Qt screen, whose y
    axis points down, for every source: headings point down the area (to
    lower y here), and a source's targets heading out of the area leave at once.
    """
    if frame == 'screen':
        return ((1.0, 0.0), (0.0, -1.0))
    return {
        'top': ((1.0, 0.0), (0.0, -1.0)),
        'left': ((0.0, -1.0), (1.0, 0.0)),
        'bottom': ((-1.0, 0.0), (0.0, 1.0)),
        'right': ((0.0, 1.0), (-1.0, 0.0)),
    }[wall]


def direction(segment):
    """Unit vector along a segment (x1, y1, x2, y2), from its first end to its second."""
    d = segment[2:4] - segment[0:2]
    d /= np.hypot(*d)
    return d


def mirror(velocity, segment):
    """The velocity mirrored about the line of a segment: how a target bounces off an obstacle."""
    d = direction(segment)
    return 2.0 * np.dot(velocity, d) * d - velocity


def bounce_step(start, velocity, segments):
    """One straight step of each point at its velocity; a step that would meet an obstacle bounces.

    A bouncing point keeps its place for the step and its velocity is
    mirrored about the first obstacle its step meets (`mirror`). Returns the
    new positions; `velocity` (N, 2) is updated in place.
    """
    new = start + velocity
    if len(segments):
        hits = segments_cross(start, new, segments)
        for i in np.nonzero(hits.any(axis=1))[0]:
            velocity[i] = mirror(velocity[i], segments[np.argmax(hits[i])])
            new[i] = start[i]
    return new


def fov_box(sensor, fov):
    """The FOV as a shapely polygon (a square, or a 64-gon circle), centred on the sensor."""
    fov = as_fov(fov)
    x, y = float(sensor[0]), float(sensor[1])
    if fov.shape == 'circle':
        return Point(x, y).buffer(fov.reach, quad_segs=16)
    half = fov.reach
    return box(x - half, y - half, x + half, y + half)


def shadow(sensor, segment, reach):
    """The region an obstacle hides from a sensor, cut off `reach` away.

    The segment's end points and its midpoint are pushed radially away from
    the sensor; the middle ray keeps the far edge outside the FOV even when
    the sensor is close to a long obstacle (an angle near pi). None when the
    sensor is collinear with the segment: it hides nothing but the segment.
    """
    s = np.asarray(sensor, dtype=float)
    a = np.asarray(segment[0:2], dtype=float)
    b = np.asarray(segment[2:4], dtype=float)
    if abs(_cross(s[0], s[1], a[0], a[1], b[0], b[1])) < 1e-12:
        return None
    far = []
    for end in (b, (a + b) / 2.0, a):
        ray = end - s
        norm = max(float(np.hypot(*ray)), 1e-12)
        far.append(tuple(s + ray / norm * (norm + reach)))
    return Polygon([tuple(a), tuple(b), *far])


def visible_region(sensor, fov, segments):
    """The FOV minus the shadows obstacles cast from the sensor (shapely)."""
    region = fov_box(sensor, fov)
    reach = 2.0 * as_fov(fov).width
    shadows = []
    for seg in as_segments(segments):
        if not region.intersects(shapely.LineString([seg[0:2], seg[2:4]])):
            continue
        shade = shadow(sensor, seg, reach)
        if shade is not None:
            shadows.append(shade)
    if shadows:
        region = region.difference(shapely.union_all(shadows))
    return region
