"""The vectorised field against the scalar reference, hand values, and finite differences."""

import numpy as np
import pytest

import reference as ref
from skyform import Cone, Cylinder, Params, Prism, field_terms
from skyform.apf.field import field

PRISM_V = ((4.0, 2.0), (7.0, 3.0), (6.0, 5.0), (3.5, 4.0))
OBS = [
    Cylinder(2.0, 1.0, 1.5, 9.0),
    Cone(-3.0, -2.0, 3.0, 12.0),
    Cylinder(6, -5, 1.0, 4.0),
    Prism(PRISM_V, 7.0),
]
SPEC = [
    ("cylinder", 2.0, 1.0, 1.5, 9.0),
    ("cone", -3.0, -2.0, 3.0, 12.0),
    ("cylinder", 6, -5, 1.0, 4.0),
    ("prism", list(PRISM_V), 7.0),
]


def random_state(rng, n=8):
    """Positions spread near the obstacles (many inside rho_obs and rho_rep), outside them."""
    from skyform.geometry.obstacles import clearance

    pts = []
    while len(pts) < n:
        p = rng.uniform([-7, -8, 0], [9, 5, 11])
        if clearance([p], OBS).min() > 0.05:
            pts.append(p)
    goals = rng.uniform([-7, -8, 0], [9, 5, 11], size=(n, 3))
    return np.array(pts), goals


@pytest.mark.parametrize("method", ["traditional", "improved"])
@pytest.mark.parametrize("m", [2.0, 1.5])
def test_vectorised_agrees_with_scalar_reference(method, m):
    rng = np.random.default_rng(7)
    prm = Params(m=m)
    d = prm.model_dump()
    for _ in range(40):
        p, g = random_state(rng)
        U, F = field(p, g, OBS, prm, method)
        t = field_terms(p, g, OBS, prm, method)  # the per-term form of the same kernels
        np.testing.assert_allclose(t.u, U, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(t.f, F, rtol=1e-12, atol=1e-12)
        for i in range(p.shape[0]):
            u_ref, f_ref = ref.total(i, p.tolist(), g.tolist(), SPEC, d, method)
            assert U[i] == pytest.approx(u_ref, rel=1e-9, abs=1e-9)
            np.testing.assert_allclose(F[i], f_ref, rtol=1e-9, atol=1e-9)


def test_hand_values_traditional():
    # drone 2 m from a cylinder's surface: U = 1/2 * 10 * (1/2 - 1/3)^2, F = 10 (1/6) / 4 outward
    p = np.array([[4.0, 0.0, 1.0]])
    g = np.array([[4.0, 0.0, 1.0]])  # at its goal: no attraction
    U, F = field(p, g, [Cylinder(0, 0, 2, 5)], Params(), "traditional")
    assert U[0] == pytest.approx(5 / 36)
    np.testing.assert_allclose(F[0], [10 / 24, 0, 0])


def test_hand_values_improved():
    # same drone, goal 4 m away along +y: factor rho_g^0.7 and the pull F_obs2 toward the goal
    p = np.array([[4.0, 0.0, 1.0]])
    g = np.array([[4.0, 4.0, 1.0]])
    U, F = field(p, g, [Cylinder(0, 0, 2, 5)], Params(), "improved")
    s = 4.0**0.7
    assert U[0] == pytest.approx(0.5 * 16 + 5 / 36 * s)
    f_obs1 = np.array([10 / 24 * s, 0, 0])
    f_obs2 = -0.35 * 10 * (1 / 6) ** 2 * 4.0**-0.3 * np.array([0, -1.0, 0])
    np.testing.assert_allclose(F[0], np.array([0, 4.0, 0]) + f_obs1 + f_obs2)


def test_inter_drone_repulsion_by_hand_and_symmetric():
    p = np.array([[0.0, 0, 5], [2.0, 0, 5], [10.0, 0, 5]])
    U, F = field(p, p, [], Params(), "traditional")
    # pair at 2 m: U = 5 (1/2 - 1/3)^2 each; F = 10 (1/6) / 4 apart; third drone untouched
    np.testing.assert_allclose(U, [5 / 36, 5 / 36, 0])
    np.testing.assert_allclose(F, [[-10 / 24, 0, 0], [10 / 24, 0, 0], [0, 0, 0]])


def numeric_gradient(fn, p, i, h=1e-6):
    g = np.zeros(3)
    for c in range(3):
        e = np.zeros_like(p)
        e[i, c] = h
        g[c] = (fn(p + e)[i] - fn(p - e)[i]) / (2 * h)
    return g


@pytest.mark.parametrize("method", ["traditional", "improved"])
def test_forces_are_negative_gradients(method):
    """F_all^i = -dU_all^i/dX_i for every term, away from the tops (Z = h), where the paper's
    rho jumps to infinity and U_obs is discontinuous, and away from the goal (rho_g = 0)."""
    rng = np.random.default_rng(3)
    prm = Params()
    tops = np.array([o.height for o in OBS])
    checked = 0
    for _ in range(60):
        p, g = random_state(rng, n=5)
        near_top = np.abs(p[:, 2:3] - tops).min(axis=1) < 1e-3
        near_goal = np.linalg.norm(p - g, axis=1) < 1e-3
        t = field_terms(p, g, OBS, prm, method)
        for i in np.nonzero(~(near_top | near_goal))[0]:
            for name, fi in (
                ("att", t.f_att[i]),
                ("obs", t.f_obs[i].sum(axis=0)),
                ("rep", t.f_rep[i]),
            ):

                def u_term(q, name=name, g=g):
                    tt = field_terms(q, g, OBS, prm, method)
                    return {"att": tt.u_att, "obs": tt.u_obs.sum(axis=1), "rep": tt.u_rep}[name]

                num = -numeric_gradient(u_term, p, i)
                np.testing.assert_allclose(fi, num, rtol=1e-5, atol=1e-5, err_msg=name)
                checked += 1
    assert checked > 500


def test_improved_repulsion_vanishes_at_goal():
    # At the goal the improved obstacle potential is zero: the goal is a minimum of U_all.
    p = np.array([[4.0, 0.0, 1.0]])
    t = field_terms(p, p, [Cylinder(0, 0, 2, 5)], Params(), "improved")
    assert t.u_obs[0, 0] == 0.0
    np.testing.assert_array_equal(t.f_obs[0, 0], 0.0)


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="allowed: traditional, improved"):
        field([[0, 0, 1]], [[1, 1, 1]], [], Params(), "magic")
