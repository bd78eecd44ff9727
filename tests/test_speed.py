"""The compiled planner against an independent transcription, and the cell grid against a k-d tree.

There is one implementation of each equation (``skyform.apf.kernels``,
``skyform.geometry.obstacles``); what is
checked here is that implementation, as the compiled step runs it, against the scalar reference of
``tests/reference.py`` (plain Python, written from the paper), one iteration at a time, guard
included.
"""

import numpy as np
import pytest
from scipy.spatial import KDTree

import reference as ref
from skyform.analysis.suites import large_formation
from skyform.apf.planner import Planner
from skyform.geometry.neighbours import pairs_within
from skyform.geometry.obstacles import inside
from skyform.scenario.load import scenario_from_data


def _spec(setup):
    """The scenario's obstacles in the reference's tuple form."""
    out = []
    for o in setup.obstacles.shapes:
        if o.kind == "prism":
            out.append(("prism", [tuple(v) for v in o.vertices], o.height))
        else:
            out.append((o.kind, o.x, o.y, o.radius, o.height))
    return out


def reference_step(pl: Planner) -> np.ndarray:
    """One iteration as the paper's five steps read, by the scalar reference: leaders' forces,
    leaders move d (landing on a static goal within a step), followers' goals from the formation
    leaders'
    new positions, followers' forces, followers move; the guard (ours) as documented: below the
    ground -> z = 0, inside a solid -> the horizontal part, else the vertical part, else stay.
    Returns the positions after it (the planner is not touched)."""
    s, prm = pl.setup, pl.params
    p, goals = pl.p.copy(), pl.goals.copy()
    spec = _spec(s)
    d = prm.model_dump()

    def move(rows):
        pos, gl = p.tolist(), goals.tolist()
        forces = [ref.total(i, pos, gl, spec, d, pl.method.value)[1] for i in rows]
        for i, f in zip(rows, forces, strict=True):
            f = np.array(f)
            to_goal = goals[i] - p[i]
            rg = np.linalg.norm(to_goal)
            nf = np.linalg.norm(f)
            delta = f * (prm.step / nf) if nf > 0 else np.zeros(3)
            static = np.array_equal(goals[i], s.goals[i])
            if static and rg <= prm.step and (nf == 0 or (rg > 0 and f @ to_goal > 0)):
                delta = to_goal
            before = p[i].copy()
            q = before + delta
            q[2] = max(q[2], 0.0)
            if inside([q], s.obstacles)[0]:
                step = q - before
                for keep in ((1.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)):
                    t = before + step * np.array(keep)
                    t[2] = max(t[2], 0.0)
                    if not inside([t], s.obstacles)[0]:
                        break
                q = t
            p[i] = q

    lead = np.nonzero(s.leader_of < 0)[0]
    move(lead)
    fol = np.nonzero(s.leader_of >= 0)[0]
    if fol.size:
        goals[fol] = p[s.leader_of[fol]] + s.offsets[fol]
        move(fol)
    return p


PRISM = {"type": "prism", "vertices": [[8, -9], [12, -9], [11, -5], [8, -6]], "height": 20}
SCENARIOS = {
    "formation": {
        **large_formation(16, 4, seed=3),
        "obstacles": [*large_formation(16, 4, seed=3)["obstacles"], PRISM],
    },
    "drones": {
        "drones": [
            {"start": [0, 0, 5], "goal": [12, 1, 5]},
            {"start": [12, 0, 5], "goal": [0, -1, 5]},
            {"start": [6, 3, 4], "goal": [6, -4, 6]},
            {"start": [3, 0.5, 6.5], "goal": [9.5, 4.5, 2]},  # over the prism's lid
        ],
        "obstacles": [
            {"type": "cone", "x": 6, "y": 4.5, "radius": 1.5, "height": 9},
            {"type": "prism", "vertices": [[5, -1], [8, -1], [8, 2], [5, 2]], "height": 6},
        ],
    },
}


@pytest.mark.parametrize("method", ["traditional", "improved"])
@pytest.mark.parametrize("kind", sorted(SCENARIOS))
def test_compiled_step_matches_reference_step(kind, method):
    # the escapes off: this compares the field, the motion and the guard (the escapes are in
    # tests/test_minima.py; the safety layer off too: tests/test_separation.py; and the follower
    # catch-up: the reference steps d, the catch-up is tests/test_formation.py)
    prm = {"escape": False, "weighted": False, "safety": False, "catch_up": 1.0}
    data = {**SCENARIOS[kind], "params": prm}
    scn = scenario_from_data(data)
    pl = Planner(scn, method)
    pairs = active = 0
    if kind == "formation":
        for _ in range(70):  # fly up to the obstacles (slots 3.2 m apart: no pair in range yet)
            pl.step()
    for _ in range(120):
        want = reference_step(pl)
        pl.step()
        pairs += pl.last_stats[1]
        active += pl.last_stats[2]
        np.testing.assert_allclose(pl.p, want, rtol=0, atol=1e-9)
        pl.p[:] = want  # no drift between the two: compare one iteration at a time
    assert active > 0 and pairs > 0  # both terms were exercised


def test_grid_pairs_are_the_kd_tree_pairs():
    rng = np.random.default_rng(5)
    for scale, radius, n in ((12, 3.0, 300), (1e4, 3.0, 400), (5, 0.2, 500), (40, 7.5, 200)):
        p = rng.uniform(-scale, scale, size=(n, 3))
        p[: n // 4] = p[0] + rng.normal(size=(n // 4, 3))  # a dense clump
        got, dist = pairs_within(p, radius)
        want = KDTree(p).query_pairs(radius, output_type="ndarray")
        assert {tuple(r) for r in got} == {tuple(r) for r in want}
        assert len(got) == len(want) > 0
        np.testing.assert_allclose(dist, np.linalg.norm(p[got[:, 0]] - p[got[:, 1]], axis=1))
