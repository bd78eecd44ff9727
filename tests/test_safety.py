"""The safety check: violations between samples, every pair with its times, true 3D clearance,
and bounds that never claim more than the flown curve does."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flight_helpers import constant_velocity_show, crossing_result
from skyform.core import curve
from skyform.core.timed import TimedShow
from skyform.flight.smooth import time_synchronous
from skyform.geometry.obstacles import Cone, Cylinder, ObstacleArrays, clearance
from skyform.safety.check import check_show
from skyform.scenario.model import Limits


def _check(report, name):
    return next(c for c in report.checks if c.name == name)


def test_pass_between_samples_is_caught_with_both_names_and_the_time():
    # head-on at 8 m/s each, 0.5 m apart sideways, closest at t = 5.25 s; at 2 Hz the samples
    # (t = 5.0 and 5.5) see the pair 4 m apart: only the check between samples can catch it
    times = np.arange(0, 10.5, 0.5)
    show = constant_velocity_show(
        [[0, 0, 10], [84, 0.5, 10]], [[8, 0, 0], [-8, 0, 0]], times, ["alpha", "bravo"]
    )
    d_samples = curve.norm(show.positions[:, 0] - show.positions[:, 1])
    assert d_samples.min() >= 2.0
    rep = check_show(show, None, Limits(max_speed_xy=10))
    assert not rep.safe
    assert [c.name for c in rep.failed()] == ["separation"]
    (pair,) = rep.pairs
    assert pair.drones == ("alpha", "bravo")
    assert pair.worst == pytest.approx(0.5, abs=1e-9)
    assert pair.time == pytest.approx(5.25, abs=1e-9)
    # one interval: the pieces from 5.0 s to 5.5 s, nothing else
    assert (pair.start, pair.end) == (5.0, 5.5)
    text = "\n".join(rep.summary_lines())
    assert "alpha and bravo" in text and "5.25" in text


def test_every_violating_pair_is_listed_not_only_the_closest():
    # three drones converge on a point from three sides and hover 1 m apart
    t = np.arange(0, 4.2, 0.2)
    p0 = np.array([[-10.0, 0, 10], [10.0, 0, 10], [0.0, 10, 10]])
    goal = np.array([[-0.5, 0, 10], [0.5, 0, 10], [0.0, 0.87, 10]])
    u = np.clip(t / 3.0, 0, 1)[:, None, None]
    pos = p0 + u * (goal - p0)
    show = TimedShow(t, pos, ("a", "b", "c"), ("#ffffff",) * 3, float(t[-1]))
    rep = check_show(show, None, Limits(max_speed_xy=100, max_acceleration=100))
    pairs = {v.drones for v in rep.pairs}
    assert pairs == {("a", "b"), ("a", "c"), ("b", "c")}
    for v in rep.pairs:  # each becomes too close before 3 s and stays so to the end
        assert v.start < 3.0 and v.end == pytest.approx(4.0)
        assert v.worst <= 1.0 + 1e-9


def test_consecutive_samples_merge_into_one_interval():
    t = np.arange(0, 10.2, 0.2)
    show = constant_velocity_show([[0, 0, 10]], [[9, 0, 0]], t, ["fast"])
    rep = check_show(show, None, Limits())
    (v,) = [v for v in rep.violations if v.check == "speed_xy"]
    assert (v.start, v.end) == (0.0, 10.0) and v.worst == pytest.approx(9.0)
    assert _check(rep, "speed_xy").violations == 1


def test_clearance_sees_above_the_top_of_a_cylinder_and_a_cone():
    # a drone 0.1 m over a cylinder's lid and one 0.1 m over a cone's apex: the paper's
    # distance is infinite there; the true distance is 0.1 m
    t = np.arange(0, 2.2, 0.2)
    show = constant_velocity_show([[0, 0, 10.1], [50, 0, 20.1]], [[0, 0, 0], [0, 0, 0]], t)
    obs = [Cylinder(0, 0, 3, 10), Cone(50, 0, 6, 20)]
    rep = check_show(show, obs, Limits(min_clearance=0.2))
    c = _check(rep, "clearance")
    assert not c.ok and c.worst == pytest.approx(0.1, abs=1e-9)
    assert {(v.drones[0], v.obstacle) for v in rep.violations} == {("d0", 0), ("d1", 1)}
    assert check_show(show, obs, Limits(min_clearance=0.05)).safe


def test_report_is_json_and_says_safe_only_when_it_is():
    rep = check_show(*_crossing_show())
    d = json.loads(json.dumps(rep.to_dict()))
    assert d["safe"] is False and d["total_violations"] >= 1
    assert {c["name"] for c in d["checks"]} == {
        "separation", "clearance", "altitude", "ground", "speed_xy", "speed_z", "acceleration",
    }  # fmt: skip
    sep = next(c for c in d["checks"] if c["name"] == "separation")
    assert sep["ok"] is False and sep["drones"] == ["alpha", "bravo"]


def _crossing_show():
    res = crossing_result(gap=0.5)
    return time_synchronous(res), res.setup.obstacles


def test_timed_crossing_time_is_the_middle():
    show, obs = _crossing_show()
    rep = check_show(show, obs, Limits())
    (pair,) = rep.pairs
    assert pair.worst == pytest.approx(0.5, abs=0.01)
    assert pair.time == pytest.approx(show.duration / 2, abs=0.05)


def test_altitude_and_ground():
    t = np.arange(0, 2.2, 0.2)
    show = constant_velocity_show([[0, 0, 151.0], [10, 0, -0.5]], [[0, 0, 0], [0, 0, 0]], t)
    rep = check_show(show, None, Limits())
    assert {c.name for c in rep.failed()} == {"altitude", "ground"}


def _dense(show, per=64):
    """Positions on the flown curve at `per` points per piece (brute force reference)."""
    v = show.curve_velocities()
    h = np.diff(show.times)[:, None, None, None]
    u = (np.arange(per + 1) / per)[None, :, None, None]
    p = show.positions
    return curve.hermite(p[:-1, None], p[1:, None], v[:-1, None], v[1:, None], h, u)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_bounds_hold_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    n, k = 8, 12
    t = np.arange(k) * 0.5
    pos = rng.uniform([-6, -6, 1], [6, 6, 8], size=(1, n, 3)) + np.cumsum(
        rng.normal(0, 1.0, size=(k, n, 3)), axis=0
    )
    show = TimedShow(t, pos, tuple(f"d{i}" for i in range(n)), ("#ffffff",) * n, float(t[-1]))
    obs = [Cylinder(0, 0, 2, 5), Cone(5, 5, 3, 6)]
    lim = Limits(min_distance=3.0, min_clearance=1.0, max_altitude=9.0, min_altitude=1.0)
    rep = check_show(show, obs, lim)
    dense = _dense(show)  # (k-1, per+1, n, 3)
    flat = dense.reshape(-1, n, 3)
    i, j = np.triu_indices(n, 1)
    d = curve.norm(flat[:, i] - flat[:, j])
    c = clearance(flat.reshape(-1, 3), ObstacleArrays.of(obs)).reshape(flat.shape[0], n, -1)
    vel = np.diff(dense, axis=1) / (np.diff(t)[:, None, None, None] / 64)
    truth = {
        "separation": d.min(),
        "clearance": c.min(),
        "altitude": flat[..., 2].max(),
        "ground": flat[..., 2].min(),
        "speed_xy": np.hypot(vel[..., 0], vel[..., 1]).max(),
        "speed_z": np.abs(vel[..., 2]).max(),
    }
    for ch in rep.checks:
        if ch.name not in truth or ch.worst is None:
            continue
        if ch.kind == "min":  # a lower bound: never above the truth
            assert ch.worst <= truth[ch.name] + 1e-9, ch.name
        else:  # an upper bound
            assert ch.worst >= truth[ch.name] * (1 - 1e-3) - 1e-9, ch.name
        # and a verdict of ok is true of the dense curve
        if ch.ok:
            bad = truth[ch.name] < ch.limit if ch.kind == "min" else truth[ch.name] > ch.limit
            assert not bad, ch.name
    # every pair that the dense curve brings within min_distance is reported
    close = {(f"d{a}", f"d{b}") for a, b, m in zip(i, j, d.min(axis=0), strict=True) if m < 3.0}
    assert close <= {v.drones for v in rep.pairs}


def test_many_drones_use_the_tree():
    # 2,500 drones on a 3 m grid flying together: no pair, one tree per piece, fast
    import time

    g = np.stack(np.meshgrid(np.arange(50) * 3.0, np.arange(50) * 3.0), axis=-1).reshape(-1, 2)
    p0 = np.column_stack([g, np.full(len(g), 20.0)])
    t = np.arange(0, 10.2, 0.2)
    show = constant_velocity_show(p0, np.tile([[5.0, 0, 0]], (len(g), 1)), t)
    t0 = time.perf_counter()
    rep = check_show(show, [Cylinder(-30, -30, 2, 10)], Limits())
    assert rep.safe and _check(rep, "separation").worst == pytest.approx(3.0)
    assert time.perf_counter() - t0 < 20
