"""The region map of Sukhatme and Jung's algorithm: regions from topological landmarks.

Jung and Sukhatme (IROS 2002; Autonomous Robots 13(3), 2002) split the
environment into disjoint regions whose boundaries are set by topological
landmarks, and keep a graph of which regions adjoin. They give no
construction for an open area cut by segments, so this is the one used here:

The obstacle end points are the landmarks: a vertical trapezoidal
decomposition shoots a ray up and down from every end point to the first
obstacle or wall, so each obstacle becomes a region boundary. A coarse grid
of `cells` x `cells` is laid over it, which caps the region size (a 600-wide
strip would make a density meaningless) and is the whole decomposition when
there are no obstacles. Slivers (thinner than `min_width`, thickness =
2 area / perimeter) are merged into the neighbour they share the longest
free boundary with, never across an obstacle. Two regions are adjacent when
they share a boundary of positive length not covered by an obstacle.

The map is built once per obstacle map and cached, with shapely; the
per-step path only indexes a raster and precomputed tables.
"""

import collections
import dataclasses

import numpy as np
import shapely
from shapely.geometry import LineString, MultiLineString

from .. import geometry
from ..jit import njit
from .base import unit

_CACHE = {}


@dataclasses.dataclass(frozen=True, eq=False)
class RegionMap:
    """Regions of the free square, their graph, and a raster for `locate`."""

    polygons: tuple            # shapely Polygons
    areas: np.ndarray          # (R,)
    centers: np.ndarray        # (R, 2) a point inside each region (its centroid when inside)
    adjacency: np.ndarray      # (R, R) bool, shared free boundary of positive length
    hops: np.ndarray           # (R, R) float BFS distances, inf when unreachable
    next_hop: np.ndarray       # (R, R) int, the first region on a shortest path a -> b, -1 if none
    portals: np.ndarray        # (R, R, 2) midpoint of the free boundary a|b, just inside b
    raster: np.ndarray         # (n, n) region index of each pixel
    resolution: float          # pixel side

    def __len__(self):
        return len(self.polygons)

    def locate(self, points):
        """Region index of each point, by the raster pixel it falls in (clamped to the raster); an int for one point."""
        p = np.asarray(points, dtype=float)
        if p.ndim == 1:
            return _locate_point(p[0], p[1], self.raster, self.resolution)
        # One array type for the kernel, whatever the caller holds (a strided slice, or an agent's read-only
        # decoded rows): a type it has not met would be compiled at a run's first step.
        rows = np.array(p.reshape(-1, 2), dtype=float, order='C')
        return _locate_rows(rows, self.raster, self.resolution)


def build_regions(area, obstacles, cells=3, min_width=0.0, pixels=600):
    """The region map of the square [0, area]^2 with segment obstacles (cached).

    `cells` grid cells per side are laid over the trapezoidal decomposition;
    regions thinner than `min_width` are merged into a neighbour.
    """
    segments = geometry.as_segments(obstacles)
    key = (float(area), segments.tobytes(), int(cells), float(min_width), int(pixels))
    if key not in _CACHE:
        _CACHE[key] = _build(float(area), segments, max(1, int(cells)), float(min_width), int(pixels))
    return _CACHE[key]


def _build(area, segments, cells, min_width, pixels):
    lines = [seg.reshape(2, 2) for seg in segments]
    lines += _vertical_extensions(area, segments)
    lines += [np.array([[x, 0.0], [x, area]]) for x in np.linspace(0.0, area, cells + 1)]
    lines += [np.array([[0.0, y], [area, y]]) for y in np.linspace(0.0, area, cells + 1)]
    noded = shapely.union_all([LineString(line) for line in lines])
    faces = [f for f in shapely.get_parts(shapely.polygonize(shapely.get_parts(noded))) if f.area > 0]
    walls = MultiLineString([seg.reshape(2, 2) for seg in segments]).buffer(1e-6 * area) if len(segments) else None
    polygons = _merge_slivers(faces, walls, min_width, area)
    n = len(polygons)
    shared = {}
    for a in range(n):
        for b in range(a + 1, n):
            piece = _free_boundary(polygons[a], polygons[b], walls)
            if piece is not None and piece.length > 1e-3 * area:
                shared[a, b] = shared[b, a] = piece
    adjacency = np.zeros((n, n), dtype=bool)
    for a, b in shared:
        adjacency[a, b] = True
    hops = _all_pairs_bfs(adjacency)
    next_hop = np.full((n, n), -1, dtype=np.intp)
    for a in range(n):
        for b in range(n):
            if a != b and np.isfinite(hops[a, b]):
                closer = np.nonzero(adjacency[a] & (hops[:, b] == hops[a, b] - 1))[0]
                next_hop[a, b] = closer[0]
    resolution = area / pixels
    portals = np.full((n, n, 2), np.nan)
    for (a, b), piece in shared.items():
        portals[a, b] = _portal(piece, polygons[b], 2.0 * resolution)
    centers = np.array([_inside_point(p) for p in polygons]).reshape(-1, 2)
    return RegionMap(polygons=tuple(polygons), areas=np.array([p.area for p in polygons]), centers=centers,
                     adjacency=adjacency, hops=hops, next_hop=next_hop, portals=portals,
                     raster=_rasterize(polygons, area, pixels), resolution=resolution)


def _vertical_extensions(area, segments):
    """Rays up and down from every endpoint to the first obstacle above / below, or the wall."""
    rays = []
    for i, seg in enumerate(segments):
        for x, y in (seg[0:2], seg[2:4]):
            up, down = area, 0.0
            for j, other in enumerate(segments):
                x1, y1, x2, y2 = other
                if j == i or x1 == x2 or not min(x1, x2) <= x <= max(x1, x2):
                    continue
                yc = y1 + (x - x1) * (y2 - y1) / (x2 - x1)
                if y < yc < up:
                    up = yc
                elif down < yc < y:
                    down = yc
            rays += [np.array([[x, y], [x, up]]), np.array([[x, y], [x, down]])]
    return [r for r in rays if r[0, 1] != r[1, 1]]


def _free_boundary(a, b, walls):
    """The longest straight piece of the a|b boundary not on an obstacle, or None."""
    common = a.boundary.intersection(b.boundary)
    pieces = [g for g in shapely.get_parts(shapely.line_merge(_lines_of(common))) if g.length > 0]
    if walls is not None:
        pieces = [g for p in pieces for g in shapely.get_parts(p.difference(walls)) if g.length > 0]
    pieces = [p.simplify(0.0) for p in pieces if isinstance(p, LineString)]
    straight = [LineString(np.asarray(p.coords)[k:k + 2]) for p in pieces for k in range(len(p.coords) - 1)]
    return max(straight, key=lambda g: g.length, default=None)


def _lines_of(geom):
    """The line parts of a geometry (boundary intersections mix points and lines), as one MultiLineString."""
    parts, stack = [], [geom]
    while stack:
        g = stack.pop()
        if g.is_empty:
            continue
        if g.geom_type == 'LineString':
            parts.append(g)
        elif g.geom_type in ('MultiLineString', 'GeometryCollection'):
            stack.extend(shapely.get_parts(g))
    return MultiLineString(parts) if parts else MultiLineString()


def _shared_lengths(a, b, walls):
    """(free, blocked) length of the a|b boundary: blocked is the part on an obstacle."""
    common = _lines_of(a.boundary.intersection(b.boundary))
    blocked = common.intersection(walls).length if walls is not None and not common.is_empty else 0.0
    return common.length - blocked, blocked


def _merge_slivers(faces, walls, min_width, area):
    """Merge regions thinner than `min_width` into the neighbour with the longest free shared boundary."""
    polygons = list(faces)
    stuck = set()
    while True:
        thickness = [2.0 * p.area / p.length for p in polygons]
        order = [i for i in np.argsort(thickness) if thickness[i] < min_width and polygons[i].wkb not in stuck]
        if not order:
            return polygons
        i = order[0]
        best, best_len = None, 1e-3 * area
        for j, other in enumerate(polygons):
            if j == i or not polygons[i].intersects(other):
                continue
            free, blocked = _shared_lengths(polygons[i], other, walls)
            if blocked < 1e-3 * area and free > best_len:
                best, best_len = j, free
        if best is None:
            stuck.add(polygons[i].wkb)
            continue
        merged = shapely.union(polygons[i], polygons[best])
        polygons = [p for k, p in enumerate(polygons) if k not in (i, best)] + [merged]


def _all_pairs_bfs(adjacency):
    n = len(adjacency)
    hops = np.full((n, n), np.inf)
    for source in range(n):
        hops[source, source] = 0
        queue = collections.deque([source])
        while queue:
            a = queue.popleft()
            for b in np.nonzero(adjacency[a])[0]:
                if hops[source, b] == np.inf:
                    hops[source, b] = hops[source, a] + 1
                    queue.append(b)
    return hops


def _portal(piece, into, inset):
    """The midpoint of a straight boundary piece, moved `inset` into the region `into`."""
    (x1, y1), (x2, y2) = piece.coords
    mid = np.array([(x1 + x2) / 2.0, (y1 + y2) / 2.0])
    normal = unit(np.array([y1 - y2, x2 - x1]))
    for candidate in (mid + inset * normal, mid - inset * normal):
        if into.contains(shapely.Point(candidate)):
            return candidate
    return mid


def _inside_point(polygon):
    c = polygon.centroid
    return (c.x, c.y) if polygon.contains(c) else polygon.representative_point().coords[0]


def _rasterize(polygons, area, pixels):
    """Region index at every pixel centre (first polygon covering it wins)."""
    raster = np.full((pixels, pixels), -1, dtype=np.int32)
    res = area / pixels
    for k, poly in enumerate(polygons):
        x0, y0, x1, y1 = poly.bounds
        i0, i1 = max(0, int(x0 / res) - 1), min(pixels, int(x1 / res) + 2)
        j0, j1 = max(0, int(y0 / res) - 1), min(pixels, int(y1 / res) + 2)
        xs, ys = np.meshgrid((np.arange(i0, i1) + 0.5) * res, (np.arange(j0, j1) + 0.5) * res)
        inside = shapely.intersects_xy(poly, xs, ys)
        window = raster[j0:j1, i0:i1]
        window[inside & (window < 0)] = k
    missing = np.argwhere(raster < 0)
    if len(missing):
        points = shapely.points((missing[:, ::-1] + 0.5) * res)
        distances = np.array([shapely.distance(poly, points) for poly in polygons])
        raster[missing[:, 0], missing[:, 1]] = distances.argmin(axis=0)
    return raster


# --------------------------------------------------------------------------
# Compiled kernels of `RegionMap.locate` (numba: one loop instead of five numpy calls; the same integers)


@njit
def _locate_point(x, y, raster, resolution):
    last = raster.shape[0] - 1
    i = min(max(int(x / resolution), 0), last)
    j = min(max(int(y / resolution), 0), last)
    return raster[j, i]


@njit
def _locate_rows(points, raster, resolution):
    out = np.empty(points.shape[0], dtype=raster.dtype)
    for k in range(points.shape[0]):
        out[k] = _locate_point(points[k, 0], points[k, 1], raster, resolution)
    return out
