"""Planar geometry of sensors, targets and segment obstacles.

The hot paths (line of sight, crossing tests, the bounce) are compiled loops
over points and segments (geometry_kernels.py); shapely builds the visible FOV
polygon when a polygon is wanted (Krishna's transit times, plots), and the two
agree.
"""

import dataclasses
import math

import numpy as np
import shapely
from shapely.geometry import Point, Polygon, box

from . import geometry_kernels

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


def segments_cross(p, q, segments):
    """(N, M) bool: does segment p[n]q[n] meet obstacle m (touching counts).

    Touching counts as meeting so that a sensor can neither look along nor
    step onto an obstacle: the conservative reading of "cannot see through,
    cannot cross". Two segments meet when their bounding boxes overlap and
    each one's ends are not strictly on one side of the other's line
    (collinear pieces pass the side test even when disjoint: the boxes
    decide those).
    """
    p = np.ascontiguousarray(p, dtype=float).reshape(-1, 2)
    q = np.ascontiguousarray(q, dtype=float).reshape(-1, 2)
    return geometry_kernels.cross_table(p, q, as_segments(segments))


def in_fov(sensors, points, fov):
    """(S, N) bool: point n inside the FOV (a Fov, or a number: the side of a square) of sensor s."""
    sensors = np.asarray(sensors, dtype=float).reshape(-1, 2)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    return as_fov(fov).contains(points[None, :, :] - sensors[:, None, :])


def visible(sensors, points, fov, segments):
    """(S, N) bool: sensor s sees point n: inside its FOV (`Fov.contains`) with a clear line of sight."""
    sensors = np.ascontiguousarray(sensors, dtype=float).reshape(-1, 2)
    points = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
    fov = as_fov(fov)
    return geometry_kernels.visible(sensors, points, fov.shape == 'square', fov.reach, fov.reach ** 2,
                                    as_segments(segments))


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


def bounce_step(start, velocity, segments):
    """One straight step of each point at its velocity; a step that would meet an obstacle bounces.

    A bouncing point keeps its place for the step and its velocity is
    mirrored about the line of the first obstacle its step meets: with d the
    unit vector along it, v becomes 2 (v . d) d - v. Returns the new
    positions; `velocity` (N, 2) is updated in place.
    """
    return geometry_kernels.bounce(start, velocity, as_segments(segments))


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
