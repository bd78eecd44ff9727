"""Downwash-aware separation: ``limits.min_vertical_distance`` makes the drone-drone limit an
ellipsoid, ``sqrt(dx^2 + dy^2 + (dz d / v)^2) >= d``; every stage that keeps separation keeps it,
``check`` judges it in continuous time and names a violation that only the vertical limit breaks.
"""

import json

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from flight_helpers import constant_velocity_show
from skyform.core.downwash import ellipsoid_distance, squash, vertical_scale
from skyform.core.timed import TimedShow
from skyform.safety.check import check_show
from skyform.scenario.model import Limits

ELL = Limits(min_distance=2.0, min_vertical_distance=4.0)


def _sep(report):
    return next(c for c in report.checks if c.name == "separation")


def test_the_ellipsoid_distance_by_hand():
    s = vertical_scale(2.0, 4.0)
    assert s == 0.5
    # (3, 0, 0): 3; (0, 0, 3): 1.5; (1, 2, 4): sqrt(1 + 4 + 4) = 3
    rel = np.array([[3.0, 0, 0], [0, 0, 3.0], [1.0, 2.0, 4.0], [0, 0, -4.0]])
    assert ellipsoid_distance(rel, s).tolist() == [3.0, 1.5, 3.0, 2.0]
    # the squash makes it the sphere's distance
    assert np.linalg.norm(squash(rel, s), axis=1).tolist() == [3.0, 1.5, 3.0, 2.0]
    assert vertical_scale(2.0, None) == 1.0 and vertical_scale(2.0, 2.0) == 1.0
    same = np.ones((2, 3))
    assert squash(same, 1.0) is same  # a sphere: nothing is copied, nothing changes
    assert ELL.vertical_scale == 0.5 and Limits().vertical_scale == 1.0


def test_below_the_horizontal_distance_is_refused():
    with pytest.raises(ValueError, match=r"below limits\.min_distance = 2 m"):
        Limits(min_distance=2.0, min_vertical_distance=1.0)
    assert Limits(min_distance=2.0, min_vertical_distance=2.0).vertical_scale == 1.0


def _stacked_show(gap: float) -> TimedShow:
    # two drones fly east together, one gap metres straight above the other
    t = np.arange(0, 5.25, 0.25)
    return constant_velocity_show([[0, 0, 10], [0, 0, 10 + gap]], [[2, 0, 0], [2, 0, 0]], t,
                                  ["low", "high"])  # fmt: skip


def test_a_stacked_pair_fails_the_ellipsoid_and_is_called_vertical():
    show = _stacked_show(3.0)
    assert check_show(show, None, Limits(min_distance=2.0)).safe  # a sphere: 3 m >= 2 m
    rep = check_show(show, None, ELL)
    assert not rep.safe and [c.name for c in rep.failed()] == ["separation"]
    (v,) = rep.pairs
    assert v.drones == ("low", "high") and v.vertical is True
    assert v.worst == pytest.approx(1.5, abs=1e-9)  # 3 m x 2 / 4
    assert (v.start, v.end) == (0.0, 5.0)
    c = _sep(rep)
    assert c.worst == pytest.approx(1.5, abs=1e-9) and c.note.startswith("vertical")
    text = "\n".join(rep.summary_lines())
    assert "low and high" in text and "vertical" in text
    js = json.loads(json.dumps(rep.to_dict()))
    assert js["violations"][0]["vertical"] is True
    assert js["limits"]["min_vertical_distance"] == 4.0


def test_a_pair_too_close_sideways_is_not_called_vertical():
    # 1.5 m apart side by side: too close for the sphere as well
    t = np.arange(0, 2.25, 0.25)
    show = constant_velocity_show([[0, 0, 10], [0, 1.5, 10]], [[1, 0, 0], [1, 0, 0]], t)
    (v,) = check_show(show, None, ELL).pairs
    assert v.vertical is False and v.worst == pytest.approx(1.5, abs=1e-9)
    # the default (a sphere) says nothing about vertical, in its text or its JSON
    (w,) = check_show(show, None, Limits()).pairs
    assert w.vertical is None and "vertical" not in w.to_dict()


def test_four_metres_above_passes_the_ellipsoid():
    assert check_show(_stacked_show(4.0), None, ELL).safe
    assert _sep(check_show(_stacked_show(4.0), None, ELL)).worst == pytest.approx(2.0, abs=1e-9)


def _crossing_show(seed: int) -> TimedShow:
    """Eight drones on random smooth paths through a 12 m cube, many passing over each other."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 12.0, 25)
    knots = rng.uniform([0, 0, 5], [12, 12, 17], size=(5, 8, 3))
    pos = CubicSpline(np.linspace(0, 12, 5), knots, axis=0)(t)
    return TimedShow(t, pos, tuple(f"d{i}" for i in range(8)), ("#ffffff",) * 8, 12.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_check_agrees_with_a_dense_evaluation_of_the_ellipsoid(seed):
    show = _crossing_show(seed)
    # the flown curve evaluated independently: the clamped C2 spline through the samples
    tt = np.linspace(0.0, 12.0, 24001)
    dense = CubicSpline(show.times, show.positions, axis=0, bc_type="clamped")(tt)
    i, j = np.triu_indices(8, 1)
    rel = dense[:, i] - dense[:, j]
    ell = ellipsoid_distance(rel, 0.5).min()
    lim = Limits(min_distance=6.0, min_vertical_distance=12.0, max_speed_xy=100,
                 max_speed_z=100, max_acceleration=1000)  # fmt: skip
    rep = check_show(show, None, lim)
    c = _sep(rep)
    assert c.worst is not None
    # a vertical violation: the pair keeps the sphere over its whole interval, densely sampled
    names = list(show.names)
    assert any(v.vertical for v in rep.pairs) or seed == 1
    for v in rep.pairs:
        a, b = names.index(v.drones[0]), names.index(v.drones[1])
        inside = (tt >= v.start) & (tt <= v.end)
        d_true = np.linalg.norm(dense[inside, a] - dense[inside, b], axis=1).min()
        d_ell = ellipsoid_distance(dense[inside, a] - dense[inside, b], 0.5).min()
        assert d_ell < 6.0 + 1e-9  # it is a violation
        if v.vertical:
            assert d_true >= 6.0 - 1e-9
    # a lower bound of the flown minimum ...
    assert c.worst <= ell + 1e-9
    # ... within its stated slack: 2 h^2 / 8 (|a_i| + |a_j|) on an unrefined piece (h = 0.5 s),
    # plus what the dense sampling can miss (relative speed x half its step)
    spline = CubicSpline(show.times, show.positions, axis=0, bc_type="clamped")
    amax = 2 * np.linalg.norm(spline(tt, 2), axis=2).max()
    vrel = 2 * np.linalg.norm(spline(tt, 1), axis=2).max()
    assert ell - c.worst <= 2 * 0.5**2 / 8 * amax + vrel * (tt[1] - tt[0]) / 2
    # the sphere's minimum is larger or equal, and the check's sphere value bounds it the same way
    sph = np.linalg.norm(rel, axis=2).min()
    cs = _sep(check_show(show, None, lim.with_overrides(min_vertical_distance=6.0)))
    assert ell <= sph + 1e-12 and cs.worst <= sph + 1e-9


def test_the_layer_keeps_the_ellipsoid_over_every_step():
    from skyform.core.curve import closest_approach
    from skyform.geometry.obstacles import ObstacleArrays
    from skyform.safety.layer import constrain

    rng = np.random.default_rng(4)
    # a column of drones 4.2 m apart vertically (2.1 m squashed) and a row beside it, each
    # desiring a random step of up to 3 m: many would close in vertically
    col = np.array([[0.0, 0.0, 5 + 4.2 * k] for k in range(6)])
    row = np.array([[2.3 * k + 2.3, 0.0, 5.0] for k in range(6)])
    P = np.vstack([col, row])
    Q = P + rng.uniform(-3, 3, P.shape)
    Q[:, 2] = np.maximum(Q[:, 2], 1.0)
    obs = ObstacleArrays.of([])
    out, changed = constrain(P, Q, obs, 2.0, 0.2, anticipate=False, vertical_scale=0.5)
    assert changed > 0
    i, j = np.triu_indices(P.shape[0], 1)
    sq0, sq1 = squash(P, 0.5), squash(out, 0.5)
    ell = closest_approach(sq0[i] - sq0[j], sq1[i] - sq1[j])
    assert ell.min() >= 2.0 - 1e-9
    # the sphere layer lets some pair come closer than that ellipsoid: the test has teeth
    sph, _ = constrain(P, Q, obs, 2.0, 0.2, anticipate=False)
    s1 = squash(sph, 0.5)
    assert closest_approach(sq0[i] - sq0[j], s1[i] - s1[j]).min() < 2.0


def _crossing_scenario(vertical=None):
    from skyform.scenario.model import Scenario

    lim = {"min_distance": 2.0}
    if vertical is not None:
        lim["min_vertical_distance"] = vertical
    return Scenario.model_validate({
        "name": "over-and-under",
        "limits": lim,
        "drones": [{"start": [0, 0, 6], "goal": [24, 0, 6]},
                   {"start": [24, 0, 9], "goal": [0, 0, 9]}],
    })  # fmt: skip


def test_a_plan_under_the_ellipsoid_passes_the_check_that_the_sphere_plan_fails():
    from skyform.apf.planner import plan
    from skyform.pipeline import fly

    # two drones cross 3 m above each other: the sphere (2 m) lets them, the ellipsoid (4 m) not
    sphere = plan(_crossing_scenario(), "improved")
    ell = _crossing_scenario(4.0)
    assert fly(sphere).report.safe
    rep = fly(sphere, limits=ell.limits).report  # the sphere's plan judged as the ellipsoid
    assert not rep.safe and rep.pairs and any(v.vertical for v in rep.pairs)
    got = plan(ell, "improved")
    assert got.metrics["reached"] == 2 and got.metrics["safe"]
    assert got.metrics["min_separation_continuous_m"] >= 2.0
    f = fly(got)
    assert f.report.safe, f.report.summary_lines()
    # independently: the timed show's ellipsoid distance, densely sampled, is at least 2 m
    tt = np.linspace(0.0, f.show.duration, 20001)
    pos = CubicSpline(f.show.times, f.show.positions, axis=0, bc_type="clamped")(tt)
    assert ellipsoid_distance(pos[:, 0] - pos[:, 1], 0.5).min() >= 2.0 - 1e-6


def test_the_default_plans_exactly_as_an_explicit_sphere():
    from skyform.apf.planner import plan

    a = plan(_crossing_scenario(), "improved")
    b = plan(_crossing_scenario(2.0), "improved")
    c = plan(_crossing_scenario(4.0), "improved")
    assert np.array_equal(a.trajectory, b.trajectory)
    assert not np.array_equal(a.trajectory, c.trajectory)  # the limit reaches the planner


def test_starts_stacked_closer_than_the_vertical_distance_are_refused():
    from skyform.scenario.errors import ScenarioError
    from skyform.scenario.model import Scenario

    data = {"limits": {"min_distance": 2, "min_vertical_distance": 4},
            "drones": [{"start": [0, 0, 5], "goal": [10, 0, 5]},
                       {"start": [0, 0, 8], "goal": [10, 6, 8]}]}  # fmt: skip
    with pytest.raises(ScenarioError, match=r"starts 1\.5 m from drones"):
        Scenario.model_validate(data)
    data["drones"][1]["start"] = [0, 0, 9]  # 4 m above: exactly the ellipsoid
    Scenario.model_validate(data)


def test_straight_transitions_and_landing_layers_use_the_vertical_distance():
    from skyform.flight.takeoff import LAND_MARGIN, return_home_legs
    from skyform.geometry.obstacles import ObstacleArrays
    from skyform.show.transitions import straight_verdict

    # two drones fly straight and level, one 3 m above the other
    a = np.array([[0.0, 0, 10], [0.0, 0, 13]])
    b = a + np.array([10.0, 0, 0])
    none = ObstacleArrays.of([])
    assert straight_verdict(a, b, none, 2.0, 0.2)["safe"]
    v = straight_verdict(a, b, none, 2.0, 0.2, 0.5)
    assert not v["safe"] and v["min_pair_distance_m"] == pytest.approx(1.5)
    # landing: two drones whose ways home cross fly in layers the vertical distance apart
    last = np.array([[0.0, 0, 10], [10.0, 0, 10]])
    homes = np.array([[10.0, 0, 0], [0.0, 0, 0]])
    for lim, gap in ((Limits(), 2.0), (ELL, 4.0)):
        legs, info = return_home_legs(last, homes, [], lim)
        assert info["layers"] == 2
        z = legs[1][0][:, 2]
        assert abs(z[0] - z[1]) == pytest.approx(gap + LAND_MARGIN)


def test_rth_separates_a_flight_under_a_hold_only_for_the_ellipsoid():
    from skyform.contingency.rth import plan_rth
    from skyform.safety.rth import check_rth

    # A flies home along y = 0 at 10 m, under B's hold point (5, 0, 13) 3 m above its path;
    # B flies home along x = 5 at 13 m
    p = np.array([[0.0, 0, 10], [5.0, 0, 13]])
    show = TimedShow(np.array([0.0, 6.0]), np.stack([p, p]), ("A", "B"), ("#ffffff",) * 2, 6.0,
                     velocities=np.zeros((2, 2, 3)))  # fmt: skip
    homes = np.array([[10.0, 0.0], [5.0, 20.0]])
    sphere = plan_rth(show, None, Limits(), homes, max_delay_s=None)
    assert check_rth(show, sphere, None, Limits(), search_m=8.0).safe
    rep = check_rth(show, sphere, None, ELL, search_m=8.0)
    assert not rep.safe and set(rep.worst_pair) == {"A", "B"}
    assert rep.worst_distance < 2.0
    ell = plan_rth(show, None, ELL, homes, max_delay_s=None)
    good = check_rth(show, ell, None, ELL, search_m=8.0)
    assert good.safe, good.failures


def test_a_check_override_above_the_vertical_distance_is_one_line_and_exit_2(tmp_path):
    from cli_helpers import in_process

    src = tmp_path / "ell.yaml"
    src.write_text(
        "limits: {min_distance: 2, min_vertical_distance: 4}\ndrones:\n"
        "  - {start: [0, 0, 6], goal: [8, 0, 6]}\n  - {start: [0, 5, 6], goal: [8, 5, 6]}\n"
    )
    assert in_process("run", str(src), "--out", str(tmp_path / "R")).returncode == 0
    done = in_process("check", str(tmp_path / "R"), "--min-distance", "5")
    assert done.returncode == 2 and done.stdout == ""
    (line,) = done.stderr.strip().splitlines()
    assert "limits.min_vertical_distance: 4 m is below limits.min_distance = 5 m" in line
