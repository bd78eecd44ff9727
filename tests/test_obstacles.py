import math

import numpy as np
import pytest

from skyform.obstacles import (
    Cone,
    Cylinder,
    ObstacleArrays,
    clearance,
    paper_distance,
    radius_at_height,
)


def test_cylinder_distance_by_hand():
    rho, grad = paper_distance([[4.0, 3.0, 1.0]], [Cylinder(1.0, -1.0, 2.0, 5.0)])
    # horizontal offset (3, 4): |.| = 5, minus radius 2
    assert rho[0, 0] == pytest.approx(3.0)
    np.testing.assert_allclose(grad[0, 0], [0.6, 0.8, 0.0])


def test_cone_distance_by_hand():
    # cone r = 4, h = 8; at Z = 2 its radius is (8 - 2) / 8 * 4 = 3
    rho, grad = paper_distance([[5.0, 0.0, 2.0]], [Cone(0.0, 0.0, 4.0, 8.0)])
    assert rho[0, 0] == pytest.approx(2.0)
    np.testing.assert_allclose(grad[0, 0], [1.0, 0.0, 0.5])


def test_infinite_above_the_top():
    rho, grad = paper_distance(
        [[0.5, 0.0, 5.01], [0.5, 0.0, 8.01]], [Cylinder(0, 0, 1, 5), Cone(0, 0, 1, 8)]
    )
    assert math.isinf(rho[0, 0]) and math.isinf(rho[1, 1])
    assert not np.isinf(rho[0, 1])
    assert np.all(grad[0, 0] == 0)


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(1)
    obs = [Cylinder(1, 2, 1.5, 10), Cone(-3, 1, 4, 12)]
    p = rng.uniform([-10, -10, 0], [10, 10, 9], size=(200, 3))
    _, grad = paper_distance(p, obs)
    h = 1e-6
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        fd = (paper_distance(p + e, obs)[0] - paper_distance(p - e, obs)[0]) / (2 * h)
        np.testing.assert_allclose(grad[..., c], fd, atol=1e-6)


def test_radius_at_height():
    obs = ObstacleArrays.of([Cylinder(0, 0, 2, 10), Cone(0, 0, 4, 8)])
    r = radius_at_height(np.array([0.0, 4.0, 9.0]), obs)
    np.testing.assert_allclose(r, [[2, 4], [2, 2], [2, 0]])


@pytest.mark.parametrize(
    ("point", "obstacle", "expected"),
    [
        ((0, 0, 6), Cylinder(0, 0, 2, 5), 1.0),  # above the lid: the paper's model says inf
        ((3, 0, 6), Cylinder(0, 0, 2, 5), math.sqrt(2)),  # diagonal to the rim
        ((5, 0, 2), Cylinder(0, 0, 2, 5), 3.0),  # beside the wall
        ((0, 0, 4), Cylinder(0, 0, 2, 5), -1.0),  # inside, 1 m below the lid
        ((0, 0, 9), Cone(0, 0, 3, 8), 1.0),  # above the apex
        # beside a cone r = 3, h = 4 (slope 3-4-5): from (3, 0) outward along the normal
        ((3 + 0.8, 0, 0.6), Cone(0, 0, 3, 4), 1.0),
        ((5, 0, -1), Cone(0, 0, 3, 4), math.sqrt(5)),  # below the base rim
    ],
)
def test_true_clearance_by_hand(point, obstacle, expected):
    assert clearance([point], [obstacle])[0, 0] == pytest.approx(expected)


def test_clearance_sign_agrees_with_inside_test():
    rng = np.random.default_rng(2)
    obs = [Cylinder(0, 0, 2, 5), Cone(0, 0, 3, 6)]
    p = rng.uniform([-4, -4, 0], [4, 4, 8], size=(2000, 3))
    c = clearance(p, obs)
    d = np.hypot(p[:, 0], p[:, 1])
    inside_cyl = (d < 2) & (p[:, 2] < 5)
    inside_cone = d < 3 * (6 - p[:, 2]) / 6
    assert np.array_equal(c[:, 0] < 0, inside_cyl)
    assert np.array_equal(c[:, 1] < 0, inside_cone)


def test_invalid_shapes_are_refused():
    with pytest.raises(ValueError, match="radius"):
        Cylinder(0, 0, 0, 5)
    with pytest.raises(ValueError, match="finite"):
        Cone(float("nan"), 0, 1, 5)
