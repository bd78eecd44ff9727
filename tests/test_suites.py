"""The compare suites: deterministic, valid, what their documentation says."""

import numpy as np
import pytest

from skyform import ScenarioError
from skyform.analysis import suites as S
from skyform.scenario.load import scenario_from_data


def test_cases_are_deterministic_and_independent_of_run_count():
    a = S.generate("seed-10x5", 7, 3)
    b = list(S.suite("seed-10x5", 5, seed=7))[3]
    assert a == b
    assert S.generate("seed-10x5", 8, 3) != a
    assert S.generate("seed-10x5", 7, 4) != a
    assert a.name == "seed-10x5-s7-003"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_seed_10x5_is_what_it_says(seed):
    for scn in S.suite("seed-10x5", 4, seed):
        s = scn.setup()
        assert s.starts.shape == (10, 3)
        assert (s.leader_of[1:] == 0).all() and s.leader_of[0] == -1
        kinds = [o.type for o in scn.obstacles]
        assert len(kinds) == 5 and {"cylinder", "cone"} <= set(kinds)
        # every obstacle stands between start and goal (20-80 % along, <= 6 m aside)
        a, b = np.array(scn.leader.start[:2]), np.array(scn.leader.goal[:2])
        axis = (b - a) / np.linalg.norm(b - a)
        for o in scn.obstacles:
            v = np.array([o.x, o.y]) - a
            t = v @ axis / np.linalg.norm(b - a)
            assert 0.2 - 1e-3 <= t <= 0.8 + 1e-3
            assert abs(v[0] * axis[1] - v[1] * axis[0]) <= 6.0 + 1e-3
        assert scn.params == type(scn.params)()  # the paper's table, untouched


def test_seed_50_has_50_drones_and_8_obstacles():
    scn = S.generate("seed-50", 0, 0)
    assert scn.n_drones == 50 and len(scn.obstacles) == 8


def test_an_invalid_draw_is_redrawn_deterministically(monkeypatch):
    calls = []
    real = S.SUITES["seed-10x5"]

    def flaky(rng, name):
        calls.append(name)
        d = real(rng, name)
        if len(calls) % 2:  # every other draw puts the formation leader's goal inside an obstacle
            o = d["obstacles"][0]
            d["leader"]["goal"] = [o["x"], o["y"], 1.0]
        return d

    monkeypatch.setitem(S.SUITES, "seed-10x5", flaky)
    a = S.generate("seed-10x5", 0, 0)
    n_a = len(calls)
    b = S.generate("seed-10x5", 0, 0)
    assert a == b and n_a == 2 and len(calls) == 4
    with pytest.raises(ScenarioError):
        scenario_from_data(flaky(np.random.default_rng([0, 0]), "x"))


def test_unknown_suite():
    with pytest.raises(ValueError, match="known: moving-10, seed-10x5, seed-50"):
        S.generate("seed-11", 0, 0)


@pytest.mark.parametrize("n", [1, 2, 10, 100, 1000])
def test_large_formation_slots_are_spaced_and_valid(n):
    d = S.large_formation(n, 20, seed=1)
    scn = scenario_from_data(d)  # validation checks slots >= rho_rep apart, outside solids
    s = scn.setup()
    assert s.starts.shape == (n, 3) and len(scn.obstacles) == 20
    if n > 1:
        from scipy.spatial import KDTree

        dist, _ = KDTree(s.goals).query(s.goals, k=2)
        assert dist[:, 1].min() >= 3.2 - 1e-5
