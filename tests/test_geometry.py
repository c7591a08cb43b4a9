import numpy as np
import pytest
from shapely.geometry import Point

from mtd_core import geometry


def test_segments_cross_basic_cases():
    seg = np.array([[0.0, -1.0, 0.0, 1.0]])
    assert geometry.segments_cross([-1, 0], [1, 0], seg)[0, 0]
    assert not geometry.segments_cross([-1, 2], [1, 2], seg)[0, 0]
    assert geometry.segments_cross([-1, 1], [1, 1], seg)[0, 0], 'touching an end point counts'
    assert not geometry.segments_cross([0, 2], [0, 3], seg)[0, 0], 'collinear but disjoint'
    assert geometry.segments_cross([0, 0.5], [0, 3], seg)[0, 0], 'collinear and overlapping'


def test_shadow_of_a_segment_in_a_square_fov_has_the_known_area():
    # Sensor at the origin, FOV [-30, 30]^2, a segment y = 10 for x in [-10, 10]:
    # the shadow inside the FOV is the trapezoid from width 20 at y = 10 to 60 at y = 30.
    region = geometry.visible_region((0.0, 0.0), 60.0, [[-10.0, 10.0, 10.0, 10.0]])
    assert region.area == pytest.approx(3600.0 - (20.0 + 60.0) / 2 * 20.0)


def test_a_long_obstacle_next_to_the_sensor_hides_the_whole_half_plane():
    region = geometry.visible_region((0.0, 0.0), 60.0, [[-100.0, 0.5, 100.0, 0.5]])
    assert region.area == pytest.approx(60.0 * 30.5)


def test_obstacle_outside_the_fov_changes_nothing():
    region = geometry.visible_region((0.0, 0.0), 60.0, [[100.0, 100.0, 120.0, 130.0]])
    assert region.area == pytest.approx(3600.0)


def test_point_visibility_agrees_with_the_visible_polygon():
    rng = np.random.default_rng(3)
    obstacles = np.array([[-10.0, 10.0, 10.0, 10.0], [5.0, -20.0, 20.0, -5.0], [-25.0, -25.0, -15.0, 0.0]])
    sensor = np.array([[0.0, 0.0]])
    region = geometry.visible_region(sensor[0], 60.0, obstacles)
    points = rng.uniform(-35, 35, size=(3000, 2))
    seen = geometry.visible(sensor, points, 60.0, obstacles)[0]
    inside = np.array([region.contains(Point(p)) for p in points])
    on_edge = np.array([region.boundary.distance(Point(p)) < 1e-6 for p in points])
    assert (seen == inside)[~on_edge].all()
    assert 0 < seen.sum() < len(points)


def test_visible_respects_the_square_fov_and_several_sensors():
    sensors = np.array([[0.0, 0.0], [100.0, 0.0]])
    points = np.array([[29.0, 29.0], [31.0, 0.0], [100.0, 10.0]])
    seen = geometry.visible(sensors, points, 60.0, [])
    assert seen.tolist() == [[True, False, False], [False, False, True]]


def test_point_segment_distance():
    d = geometry.point_segment_distance([[0, 1], [3, 0], [-2, 0]], [[0, 0, 1, 0]])
    assert d[:, 0] == pytest.approx([1.0, 2.0, 2.0])
