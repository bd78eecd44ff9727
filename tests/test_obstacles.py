import math

import numpy as np
import pytest

from skyform.geometry.obstacles import (
    Cone,
    Cylinder,
    ObstacleArrays,
    Prism,
    clearance,
    clearance_normal,
    inside,
    paper_distance,
    polygon_problem,
    radius_at_height,
    tangent_one,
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


# --- the prism --------------------------------------------------------------------------------
SQUARE = Prism(((0, 0), (4, 0), (4, 2), (0, 2)), 10.0)  # 4 x 2 m, 10 m tall
TRI = Prism(((0, 0), (6, 0), (0, 3)), 5.0)


@pytest.mark.parametrize(
    ("point", "rho", "grad"),
    [
        ((6, 1, 3), 2.0, (1, 0, 0)),  # beside the east wall
        ((7, 6, 3), 5.0, (0.6, 0.8, 0)),  # off the corner (4, 2): offset (3, 4)
        ((2, 0.5, 3), -0.5, (0, -1, 0)),  # inside, nearest the south wall
        ((3.5, 1, 9.9), -0.5, (1, 0, 0)),  # inside, nearest the east wall
        ((2, 1, 10.5), math.inf, (0, 0, 0)),  # above the top
    ],
)
def test_prism_paper_distance_by_hand(point, rho, grad):
    r, g = paper_distance([point], [SQUARE])
    assert r[0, 0] == pytest.approx(rho)
    np.testing.assert_allclose(g[0, 0], grad, atol=1e-12)


def test_prism_gradient_and_normal_match_finite_differences():
    rng = np.random.default_rng(4)
    obs = [SQUARE, TRI, Cylinder(-4, 4, 1.5, 7), Cone(8, -3, 3, 9)]
    p = rng.uniform([-8, -8, -1], [12, 8, 12], size=(3000, 3))
    rho, grad = paper_distance(p, obs)
    _, nrm = clearance_normal(p, obs)
    h = 1e-6
    for c_ in range(3):
        e = np.zeros(3)
        e[c_] = h
        with np.errstate(invalid="ignore"):  # inf - inf above the tops
            fd = (paper_distance(p + e, obs)[0] - paper_distance(p - e, obs)[0]) / (2 * h)
        ok = np.isfinite(fd) & np.isfinite(rho)
        # away from kinks (the medial axis inside, where the nearest wall switches)
        kink = np.abs(fd) > 1 + 1e-6
        np.testing.assert_allclose(grad[..., c_][ok & ~kink], fd[ok & ~kink], atol=1e-5)
        fdc = (clearance(p + e, obs) - clearance(p - e, obs)) / (2 * h)
        smooth = np.abs(np.linalg.norm(nrm, axis=-1) - 1) < 1e-9
        agree = np.isclose(nrm[..., c_], fdc, atol=1e-5)
        assert agree[smooth].mean() > 0.99  # all but points on a kink (edges, medial axes)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=-1), 1.0, atol=1e-12)


def test_prism_clearance_and_inside():
    assert clearance([(6, 1, 3)], [SQUARE])[0, 0] == pytest.approx(2.0)
    assert clearance([(2, 1, 13)], [SQUARE])[0, 0] == pytest.approx(3.0)  # above the lid
    assert clearance([(7, 6, 14)], [SQUARE])[0, 0] == pytest.approx(math.sqrt(9 + 16 + 16))
    c, n = clearance_normal([(2, 1.8, 5)], [SQUARE])
    assert c[0, 0] == pytest.approx(-0.2)
    np.testing.assert_allclose(n[0, 0], [0, 1, 0])
    c, n = clearance_normal([(2, 1, 9.5)], [SQUARE])  # inside, nearest the lid
    assert c[0, 0] == pytest.approx(-0.5)
    np.testing.assert_allclose(n[0, 0], [0, 0, 1])
    assert list(inside([(2, 1, 5), (2, 1, 10.5), (4.01, 1, 5), (1, 1, 3)], [SQUARE, TRI])) == [
        True,
        False,
        False,
        True,
    ]


def test_prism_tangent_runs_through_the_extreme_vertex():
    o = ObstacleArrays.of([SQUARE])
    oi, of, poly = o.table
    # from (-6, 1) the corners (0, 2) (left, seen toward +x) and (0, 0) (right) are extreme
    ex, ey, live = tangent_one(oi, of, poly, 0, -6.0, 1.0, 3.0, 1.0)
    assert live
    np.testing.assert_allclose([ex, ey], np.array([6, 1]) / math.hypot(6, 1))
    ex, ey, live = tangent_one(oi, of, poly, 0, -6.0, 1.0, 3.0, -1.0)
    np.testing.assert_allclose([ex, ey], np.array([6, -1]) / math.hypot(6, 1))
    assert not tangent_one(oi, of, poly, 0, 2.0, 1.0, 3.0, 1.0)[2]  # inside: none
    assert not tangent_one(oi, of, poly, 0, -6.0, 1.0, 11.0, 1.0)[2]  # above: none


def test_prism_bounding_circle_holds_the_polygon_and_mesh_is_closed():
    for pr in (SQUARE, TRI):
        x, y, r = pr.bounding_circle()
        v = np.array(pr.vertices)
        assert np.all(np.hypot(v[:, 0] - x, v[:, 1] - y) <= r)
        verts, faces = pr.mesh()
        edges = {}
        for f in faces:
            for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
                edges[(a, b)] = edges.get((a, b), 0) + 1
        # closed and consistently oriented: every directed edge once, its reverse once
        assert all(edges.get((b, a)) == 1 for (a, b) in edges)
        assert verts[:, 2].max() == pr.height


@pytest.mark.parametrize(
    ("vertices", "why"),
    [
        (((0, 0), (4, 0)), "at least 3 vertices"),
        (((0, 0), (0, 4), (4, 4), (4, 0)), "counter-clockwise"),
        (((0, 0), (4, 0), (2, 1), (4, 4), (0, 4)), "not convex"),
        (((0, 0), (2, 0), (4, 0), (2, 3)), "not convex"),  # a straight vertex
        (((0, 0), (4, 0), (4, 0), (0, 3)), "same point"),
    ],
)
def test_bad_polygons_are_refused(vertices, why):
    assert why in polygon_problem(vertices)
    with pytest.raises(ValueError, match=why):
        Prism(vertices, 5.0)


def test_a_prism_wall_traps_traditional_and_the_tangent_escape_gets_round_it():
    from skyform import plan
    from skyform.scenario.load import scenario_from_data

    d = {
        "drones": [{"start": [0, 0, 5], "goal": [30, 0, 5]}],
        "obstacles": [
            {"type": "prism", "vertices": [[13, -3], [17, -3], [17, 3], [13, 3]], "height": 20}
        ],
        "stop": {"max_iterations": 3000},
    }
    t = plan(scenario_from_data(d), "traditional")
    assert not t.reached.any() and [(e.type, e.escape) for e in t.events] == [(1, "none")]
    i = plan(scenario_from_data(d), "improved")
    assert i.reached.all() and [e.escape for e in i.events] == ["tangent-left"]
    assert clearance(i.trajectory.reshape(-1, 3), i.setup.obstacles).min() > 0.3


def test_the_buildings_example_plans_and_clears_every_solid():
    from pathlib import Path

    from skyform import load_scenario, plan

    scn = load_scenario(Path(__file__).parents[1] / "examples" / "buildings.yaml")
    assert [o.type for o in scn.obstacles] == ["prism", "prism", "cylinder"]
    r = plan(scn)
    assert r.reached.all()
    assert clearance(r.trajectory.reshape(-1, 3), r.setup.obstacles).min() > 0.2
