"""The fast planner against a plain transcription of one iteration, the two obstacle layouts
against each other, and the Verlet neighbour list against a fresh k-d tree."""

import numpy as np
import pytest
from scipy.spatial import KDTree

from skyform import Cone, Cylinder, Params, field_terms
from skyform.field import ObstacleField
from skyform.obstacles import clearance
from skyform.planner import NeighbourList, Planner
from skyform.scenario import scenario_from_data
from skyform.suites import large_formation

OBS = [Cylinder(2.0, 1.0, 1.5, 9.0), Cone(-3.0, -2.0, 3.0, 12.0), Cylinder(6, -5, 1.0, 4.0)]


def random_state(rng, n):
    pts = []
    while len(pts) < n:
        p = rng.uniform([-7, -8, 0], [9, 5, 13])
        if clearance([p], OBS).min() > 0.05:
            pts.append(p)
    return np.array(pts), rng.uniform([-7, -8, 0], [9, 5, 11], size=(n, 3))


@pytest.mark.parametrize("goal_scaled", [False, True])
def test_dense_and_sparse_obstacle_layouts_agree(goal_scaled):
    rng = np.random.default_rng(11)
    prm = Params()
    for _ in range(20):
        n = int(rng.integers(1, 30))
        p, g = random_state(rng, n)
        dense = ObstacleField(OBS, prm, n, dense=True)
        sparse = ObstacleField(OBS, prm, n, dense=False)
        diff = p - g
        r2 = (diff * diff).sum(axis=1)
        s = np.sqrt(r2) ** prm.re if goal_scaled else None
        pull = (prm.re * s / r2)[:, None] * diff if goal_scaled else None
        for of in (dense, sparse):
            of.update(np.ones((n, 3)) * 100.0)  # a previous iteration's entries must not leak
            of.update(p)
        for rows in (slice(0, n), slice(1, n), np.arange(0, n, 2)):
            if isinstance(rows, slice):
                ss = None if s is None else s[rows]
                pp = None if pull is None else pull[rows]
            else:
                ss = None if s is None else s[rows]
                pp = None if pull is None else pull[rows]
            a = dense.terms(rows, ss, pp)
            b = sparse.terms(rows, ss, pp)
            for x, y in zip(a, b, strict=True):
                np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
        # and against the plain dense field (the tested reference of tests/test_field.py)
        t = field_terms(p, g, OBS, prm, "improved" if goal_scaled else "traditional")
        u, f, rho, grad, f_obs = sparse.terms(slice(0, n), s, pull)
        np.testing.assert_allclose(u, t.u_obs.sum(axis=1), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(f, t.f_obs.sum(axis=1), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(f_obs, t.f_obs, rtol=1e-12, atol=1e-12)
        act = t.rho_obs <= prm.rho_obs
        np.testing.assert_allclose(rho, t.rho_obs, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(grad[act], t.grad_obs[act], rtol=1e-12, atol=1e-12)
        assert not grad[~act].any()


def plain_step(pl: Planner) -> np.ndarray:
    """One iteration as the paper's five steps read, on the plain dense field: the positions
    after it (the planner's state is not touched)."""
    s, prm = pl.setup, pl.params
    p, goals = pl.p.copy(), pl.goals.copy()

    def move(rows, f):
        step = prm.step
        to_goal = goals[rows] - p[rows]
        rg = np.linalg.norm(to_goal, axis=1)
        nf = np.linalg.norm(f, axis=1)
        delta = np.where((nf > 0)[:, None], f * (step / np.where(nf > 0, nf, 1))[:, None], 0)
        static = np.all(goals[rows] == s.goals[rows], axis=1)
        land = static & (rg <= step) & ((np.einsum("ij,ij->i", f, to_goal) > 0) | (nf == 0))
        delta[land] = to_goal[land]
        p[rows] += delta

    lead = s.leader_of < 0
    t = field_terms(p, goals, s.obstacles, prm, pl.method)
    move(lead, t.f[lead])
    if (~lead).any():
        fol = ~lead
        goals[fol] = p[s.leader_of[fol]] + s.offsets[fol]
        t = field_terms(p, goals, s.obstacles, prm, pl.method)
        move(fol, t.f[fol])
    return p


SCENARIOS = {
    "formation": large_formation(40, 6, seed=3),
    "drones": {
        "drones": [
            {"start": [0, 0, 5], "goal": [12, 1, 5]},
            {"start": [12, 0, 5], "goal": [0, -1, 5]},
            {"start": [6, 3, 4], "goal": [6, -4, 6]},
        ],
        "obstacles": [{"type": "cone", "x": 6, "y": 0.5, "radius": 1.5, "height": 9}],
    },
}


@pytest.mark.parametrize("dense", [True, False])
@pytest.mark.parametrize("method", ["traditional", "improved"])
@pytest.mark.parametrize("kind", sorted(SCENARIOS))
def test_fast_step_matches_plain_step(kind, method, dense):
    # the escapes off: this compares the field and the motion (tests/test_minima.py the escapes);
    # the safety layer off too (tests/test_separation.py)
    data = {**SCENARIOS[kind], "params": {"escape": False, "weighted": False, "safety": False}}
    scn = scenario_from_data(data)
    pl = Planner(scn, method)
    pl.obstacle_field = ObstacleField(pl.obs, pl.params, pl.n, dense=dense)
    checked_active = checked_pairs = 0
    for _ in range(150):
        want = plain_step(pl)
        pairs = pl.neighbours.pairs(pl.p)
        checked_pairs += pairs.i.size
        pl.step()
        checked_active += int(pl.obstacle_field.any_active)
        np.testing.assert_allclose(pl.p, want, rtol=0, atol=1e-12)
        pl.p[:] = want  # no drift between the two: compare one iteration at a time
        pl._update_follower_goals()
    assert checked_active > 0 and checked_pairs > 0  # both terms were exercised


def test_verlet_list_gives_exactly_the_kd_tree_pairs():
    rng = np.random.default_rng(5)
    p = rng.uniform(0, 12, size=(300, 3))
    nl = NeighbourList(3.0, 1.0)
    for _ in range(60):
        pr = nl.pairs(p)
        want = KDTree(p).query_pairs(3.0, output_type="ndarray")
        got = np.stack([pr.i, pr.k], axis=1)
        assert {tuple(r) for r in got} == {tuple(r) for r in want}
        np.testing.assert_allclose(pr.dist, np.linalg.norm(p[pr.i] - p[pr.k], axis=1))
        p = p + rng.normal(size=p.shape) * 0.08  # random moves, some > step
    assert 1 < nl.rebuilds < 60  # the tree is reused, and rebuilt when drones moved enough
