"""The camera: pinhole projection against hand-computed pixels, what a pixel covers, and the motion bound."""

import math

import numpy as np
import pytest

from treesway.forest.camera import Camera
from treesway.lod import pixel_tolerance_to_metres
from treesway.values import BadValueError


def test_projection_matches_hand_computed_pixels():
    # looking along +y: right = +x, up = +z; 90 degrees vertical over 100 px: f = 50 px
    cam = Camera((0.0, 0.0, 0.0), (0.0, 10.0, 0.0), math.radians(90.0), 200, 100)
    assert cam.focal_px == pytest.approx(50.0)
    uv = cam.project([[1.0, 10.0, 2.0], [0.0, 5.0, 0.0], [0.0, -1.0, 0.0]])
    np.testing.assert_allclose(uv[0], [105.0, 40.0])  # u = 100 + 50 * 1/10, v = 50 - 50 * 2/10
    np.testing.assert_allclose(uv[1], [100.0, 50.0])  # the target: the image centre
    assert np.all(np.isnan(uv[2]))  # behind the camera
    assert cam.in_view([[1.0, 10.0, 2.0], [100.0, 1.0, 0.0], [0.0, -1.0, 0.0]]).tolist() == [True, False, False]
    assert cam.distance([3.0, 4.0, 0.0]) == pytest.approx(5.0)
    assert cam.metres_per_pixel(10.0) == pytest.approx(0.2)
    # looking diagonally at (1, 1, 0): right = (1, -1, 0)/sqrt 2, up = z; the point (2, 0, 1) is at
    # X = sqrt 2, Y = 1, Z = sqrt 2: u = 50 + 50, v = 50 - 50 / sqrt 2
    cam2 = Camera((0.0, 0.0, 0.0), (1.0, 1.0, 0.0), math.radians(90.0), 100, 100)
    np.testing.assert_allclose(cam2.project([[2.0, 0.0, 1.0]])[0], [100.0, 50.0 - 50.0 / math.sqrt(2.0)])
    # one pixel at distance d on the axis is what treesway.lod's conversion says (1080 px, 40 degrees)
    cam3 = Camera((0.0, 0.0, 1.0), (5.0, 3.0, 1.5), math.radians(40.0), 1920, 1080)
    assert cam3.metres_per_pixel(37.0) == pytest.approx(pixel_tolerance_to_metres(37.0, 1.0))


def test_pixels_per_metre_bound_holds_over_a_sphere():
    cam = Camera((0.0, -5.0, 1.5), (3.0, 60.0, 0.0), math.radians(50.0), 1280, 720)
    rng = np.random.default_rng(1)
    centre = np.array([[4.0, 30.0, 3.0], [-10.0, 12.0, 2.0]])
    radius = np.array([2.0, 3.0])
    bound = cam.pixels_per_metre_bound(centre, radius)
    for c, r, b in zip(centre, radius, bound):
        p = c + r * rng.uniform(-1, 1, size=(200, 3)) / math.sqrt(3.0)
        d = rng.normal(size=(200, 3))
        d *= 1e-4 / np.linalg.norm(d, axis=1, keepdims=True)  # 0.1 mm moves
        moved = np.linalg.norm(cam.project(p + d) - cam.project(p), axis=1)
        assert moved.max() <= b * 1e-4 * (1 + 1e-3)
        assert moved.max() >= 0.3 * b * 1e-4  # and is not loose by much
    assert np.isinf(cam.pixels_per_metre_bound([[0.0, -5.0, 1.5]], [1.0])[0])  # the camera inside the sphere
    assert cam.sphere_in_view(centre, radius).tolist() == [True, True]
    assert cam.sphere_in_view([[0.0, -40.0, 0.0], [200.0, 10.0, 0.0]], [2.0, 2.0]).tolist() == [False, False]


def test_bad_cameras_are_refused():
    with pytest.raises(BadValueError, match="target"):
        Camera((1.0, 2.0, 3.0), (1.0, 2.0, 3.0), 0.7, 100, 100)
    with pytest.raises(BadValueError, match="straight up or down"):
        Camera((0.0, 0.0, 0.0), (0.0, 0.0, 5.0), 0.7, 100, 100)
    with pytest.raises(BadValueError, match="vertical_fov"):
        Camera((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), math.pi, 100, 100)
    with pytest.raises(BadValueError, match="height_px"):
        Camera((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 0.7, 100, 0)
    with pytest.raises(BadValueError, match="position"):
        Camera((0.0, math.inf, 0.0), (1.0, 0.0, 0.0), 0.7, 100, 100)
