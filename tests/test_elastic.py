"""Elastic relaxation of the frames (skyform.flight.elastic): straighter paths, flown evenly in
time,
and whatever it returns keeps every pair and every solid at the shortcuts' distances in
continuous time (checked here with the hand formula and dense sampling, not the module's own)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flight_helpers import line, segment_min, three_passing
from skyform.flight import elastic
from skyform.geometry.obstacles import Cylinder, ObstacleArrays, clearance


def _length(p):
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def _pair_ok(ref, q, thr=2.1):
    """Every pair's smallest segment distance in q is at least min(thr, its smallest in ref)."""
    n = q.shape[1]
    for i in range(n):
        for j in range(i + 1, n):
            had = segment_min(ref[:-1, i], ref[1:, i], ref[:-1, j], ref[1:, j]).min()
            got = segment_min(q[:-1, i], q[1:, i], q[:-1, j], q[1:, j]).min()
            if got < min(thr, had) - 1e-9:
                return False
    return True


def _dense_clearance(q, obs, per=8):
    """The smallest clearance on every straight piece, sampled ``per`` times per piece."""
    u = np.linspace(0, 1, per + 1)[:, None, None, None]
    pts = (1 - u) * q[None, :-1] + u * q[None, 1:]
    return clearance(pts.reshape(-1, 3), obs).min()


def test_a_zig_zag_becomes_a_straight_line_flown_evenly():
    # one drone alone: the path energy's minimiser is the straight line at constant speed, and
    # a drone that waited half the time now moves all the time
    frames = 301
    p = line([0, 0, 10], [20, 0, 10], 151)
    p[1:-1:2, 1] += 0.3
    p = np.concatenate([np.repeat(p[:1], 150, axis=0), p])  # 150 frames waiting at the start
    q, stats = elastic.relax(p[:, None], [], 2.0, 0.2)
    assert np.allclose(q[[0, -1], 0], p[[0, -1]])
    assert np.abs(q[:, 0, 1:] - [0, 10]).max() < 0.05  # on the straight line
    steps = np.linalg.norm(np.diff(q[:, 0], axis=0), axis=1)
    even = 20 / (frames - 1)
    assert 0.9 * even < steps.min() and steps.max() < 1.1 * even  # no wait is left
    assert stats["put_back"] == 0 and _length(q[:, 0]) < 0.7 * _length(p)


def test_three_drones_jittering_past_each_other_keep_their_distance():
    rng = np.random.default_rng(5)
    frames = 401
    base = three_passing(frames)  # 2.3 m apart, one head-on
    raw = base + rng.normal(0, 0.08, base.shape) * [1, 1, 0]
    raw[0], raw[-1] = base[0], base[-1]
    q, stats = elastic.relax(raw, [], 2.0, 0.2)
    assert stats["put_back"] == 0
    assert _pair_ok(raw, q)
    # the jitter is gone: the paths are about as long as the straight lines (30 m each)
    assert sum(_length(q[:, i]) for i in range(3)) < 1.02 * 90.0
    assert sum(_length(raw[:, i]) for i in range(3)) > 1.3 * 90.0


def test_a_detour_round_a_cylinder_is_tightened_but_never_cut():
    obs = ObstacleArrays.of([Cylinder(10.0, 0.0, 3.0, 30.0)])
    th = np.linspace(np.pi, 0.0, 301)
    arc = np.stack([10 + 5 * np.cos(th), 5 * np.sin(th), np.full(301, 10.0)], axis=1)
    head, tail = line([0, 0, 10], [5, 0, 10], 51)[:-1], line([15, 0, 10], [20, 0, 10], 51)[1:]
    p = np.concatenate([head, arc, tail])
    q, stats = elastic.relax(p[:, None], obs, 2.0, 0.2)
    assert stats["put_back"] == 0
    assert _dense_clearance(q[:, 0], obs) >= 0.3 - 1e-6  # min_clearance + margin
    assert _length(q[:, 0]) < _length(p) - 2.0  # pulled tight round the cylinder
    assert np.allclose(q[[0, -1], 0], p[[0, -1]])


def _arc_round(x0: float = 10.0) -> np.ndarray:
    """(401, 3) from (0, 0, 10) to (20, 0, 10), a half circle of 5 m round (x0, 0) between."""
    th = np.linspace(np.pi, 0.0, 301)
    arc = np.stack([x0 + 5 * np.cos(th), 5 * np.sin(th), np.full(301, 10.0)], axis=1)
    head, tail = line([0, 0, 10], [5, 0, 10], 51)[:-1], line([15, 0, 10], [20, 0, 10], 51)[1:]
    return np.concatenate([head, arc, tail])


def _moving_clearance(q, tau, knots_t, knots_y, per=8):
    """The smallest horizontal clearance of the path ``q`` (F, 3), frame k at ``tau[k]`` and
    straight between frames, from a 3 m cylinder at (10, y(t)) with y piecewise linear in t
    through the knots, at the same instant, sampled ``per`` times per piece."""
    u = np.linspace(0, 1, per + 1)[:, None]
    t = ((1 - u) * tau[None, :-1] + u * tau[None, 1:]).ravel()
    x = ((1 - u) * q[None, :-1, 0] + u * q[None, 1:, 0]).ravel()
    y = ((1 - u) * q[None, :-1, 1] + u * q[None, 1:, 1]).ravel()
    return float((np.hypot(x - 10.0, y - np.interp(t, knots_t, knots_y)) - 3.0).min())


def test_the_relaxation_sees_a_moving_solid_where_it_is_when_each_piece_is_flown():
    from skyform.geometry.motion import Motion

    p = _arc_round()[:, None]
    tau = np.arange(p.shape[0]) * 0.1  # 40 s
    # a mast that comes in from y = -30 by t = 5 s and stays on the straight line: the arc is
    # what keeps the drone clear of it, and the relaxation, which pushes only from standing
    # solids, would cut it; the verification at the same instant puts the drone back
    kt, ky = np.array([0.0, 5.0]), np.array([-30.0, 0.0])
    stays = ObstacleArrays.of([Cylinder(10.0, 0.0, 3.0, 30.0)], (Motion(kt, ky[:, None] * [0, 1]),))
    with pytest.raises(ValueError, match=r"^relax: a solid moves; give the frames' clock"):
        elastic.relax(p, stays, 2.0, 0.2)
    q, stats = elastic.relax(p, stays, 2.0, 0.2, clock=tau)
    assert stats["put_back"] == 1 and np.array_equal(q, p)
    assert _moving_clearance(q[:, 0], tau, kt, ky) >= 0.3 - 1e-6
    # the same mast passing x = 10 before the drone is near (gone south at 10 m/s from t = 0):
    # the detour is straightened, and the straight flight is clear of the mast at every instant
    kt, ky = np.array([0.0, 6.0]), np.array([0.0, -60.0])
    gone = ObstacleArrays.of([Cylinder(10.0, 0.0, 3.0, 30.0)], (Motion(kt, ky[:, None] * [0, 1]),))
    q, stats = elastic.relax(p, gone, 2.0, 0.2, clock=tau)
    assert stats["put_back"] == 0 and _length(q[:, 0]) < _length(p[:, 0]) - 5.0
    assert np.abs(q[:, 0, 1]).max() < 0.5  # near the straight line
    assert _moving_clearance(q[:, 0], tau, kt, ky) >= 0.3 - 1e-6


def test_the_coarse_moves_are_interpolated_as_np_interp_does():
    rng = np.random.default_rng(2)
    idx = np.array([0, 3, 4, 10, 17])
    vals = rng.normal(size=(idx.size, 4, 3))
    k = np.arange(18)
    got = elastic.interpolate_frames(k, idx, vals)
    for i in range(4):
        for a in range(3):
            assert np.allclose(got[:, i, a], np.interp(k, idx, vals[:, i, a]))


def test_followers_are_pulled_to_their_slots_where_the_formation_is_held():
    # a leader flying straight and a follower 1.5 m off its slot (4 m behind) for the whole way
    frames = 201
    lead = line([0, 0, 10], [40, 0, 10], frames)
    fol = lead + np.array([-4.0, 1.5, 0.0])
    fol[0], fol[-1] = lead[0] + [-4, 0, 0], lead[-1] + [-4, 0, 0]
    p = np.stack([lead, fol], axis=1)
    args = ([], 2.0, 0.2)
    free, _ = elastic.relax(p, *args)
    held, _ = elastic.relax(
        p, *args, leader_of=np.array([-1, 0]), offsets=np.array([[0, 0, 0], [-4.0, 0, 0]]),
        hold_from=0,
    )  # fmt: skip
    err = lambda q: np.linalg.norm(q[:, 1] - q[:, 0] - [-4, 0, 0], axis=1)  # noqa: E731
    assert err(held).mean() < 0.1 < err(p).mean()
    assert err(held).mean() <= err(free).mean() + 1e-9


def test_a_relaxation_that_breaks_a_requirement_is_put_back(monkeypatch):
    # the relaxation is not trusted: a drone it moved into a solid goes back to its own frames
    obs = ObstacleArrays.of([Cylinder(10.0, 5.0, 1.0, 30.0)])
    p = np.stack([line([0, 0, 10], [20, 0, 10], 101), line([0, 10, 10], [20, 10, 10], 101)], 1)
    real = elastic._run

    def bad_run(q, fixed, *a):
        real(q, fixed, *a)
        if not fixed[1]:
            q[40:60, 1] = [10.0, 5.0, 10.0]  # inside the cylinder

    monkeypatch.setattr(elastic, "_run", bad_run)
    q, stats = elastic.relax(p, obs, 2.0, 0.2)
    assert stats["put_back"] >= 1
    assert np.array_equal(q[:, 1], p[:, 1])
    bad, _ = elastic.violations(q, elastic.Requirements(p, obs, 2.0, 0.2, 0.0, 1e9))
    assert not bad.any()


def test_violations_finds_a_close_pair_and_a_long_step():
    p = np.stack([line([0, 0, 10], [20, 0, 10], 101), line([0, 3, 10], [20, 3, 10], 101)], 1)
    req = elastic.Requirements(p, [], 2.0, 0.2, 0.0, 1e9)
    assert not elastic.violations(p, req)[0].any()
    close = p.copy()
    close[50, 1, 1] = 1.0  # one frame 1 m from the other drone's path
    assert elastic.violations(close, req)[0].tolist() == [True, True]
    jump = p.copy()
    jump[50, 0, 2] += 0.5  # a step far longer than any of the plan's
    assert elastic.violations(jump, req)[0].tolist() == [True, False]


@st.composite
def _lanes(draw):
    """n drones in lanes 1.8-2.6 m apart, every other one flying the other way (head-on
    passes), at random rates (waits), jittering sideways, with a cylinder beside the lanes. The
    frames need not keep any distance: what is asked is relative to them."""
    n = draw(st.integers(2, 5))
    gap = draw(st.floats(1.8, 2.6))
    frames = draw(st.integers(40, 160))
    jitter = draw(st.floats(0.0, 0.15))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 1, (frames, n)), axis=0)
    t[0], t[-1] = 0.0, 1.0
    t[:, 1::2] = 1.0 - t[:, 1::2]
    x = 15.0 * t
    y = np.arange(n) * gap + rng.uniform(-jitter, jitter, (frames, n))
    y[0], y[-1] = np.arange(n) * gap, np.arange(n) * gap
    q = np.stack([x, y, np.full_like(x, 10.0)], axis=2)
    cyl = Cylinder(7.5, -1.0 - draw(st.floats(0.35, 1.0)), 1.0, 20.0)
    return q, ObstacleArrays.of([cyl])


@settings(max_examples=40, deadline=None)
@given(_lanes())
def test_property_the_result_keeps_the_distances_in_continuous_time(case):
    ref, obs = case
    q, _ = elastic.relax(ref, obs, 2.0, 0.2, levels=(4, 1), iterations=(30, 30))
    assert np.array_equal(q[[0, -1]], ref[[0, -1]])
    assert _pair_ok(ref, q)
    c = clearance(ref.reshape(-1, 3), obs).reshape(ref.shape[:2])
    had = (0.5 * (c[:-1] + c[1:] - np.linalg.norm(np.diff(ref, axis=0), axis=2))).min()
    assert _dense_clearance(q, obs) >= min(0.3, had) - 1e-9
    steps = np.linalg.norm(np.diff(q, axis=0), axis=2)
    assert steps.max() <= np.linalg.norm(np.diff(ref, axis=0), axis=2).max() + 1e-9


@pytest.mark.parametrize("n", [0, 1])
def test_degenerate_inputs(n):
    p = np.zeros((2, n, 3))
    q, stats = elastic.relax(p, [], 2.0, 0.2)
    assert q.shape == p.shape and stats["put_back"] == 0


def test_the_relaxed_show_is_shorter_and_passes_check():
    # a seed-10x5 plan (the paper's table setting, improved method, the layer on): the shortcuts
    # leave its followers' step-scale dodges where neighbours stand in the way of every chord;
    # relaxed, the show flies in 11.8 s instead of 17.4 s (ideal 11.0 s), and both pass the
    # continuous-time check
    from skyform.analysis.suites import generate
    from skyform.apf.planner import plan
    from skyform.pipeline import TimingOptions, fly

    res = plan(generate("seed-10x5", 0, 2), "improved")
    plain = fly(res, timing=TimingOptions(elastic=False, fit_tolerance_m=None))
    relaxed = fly(res, timing=TimingOptions(fit_tolerance_m=None))
    assert relaxed.report.safe and plain.report.safe
    d_plain = plain.report.extra["flight"]["duration_s"]
    d_relaxed = relaxed.report.extra["flight"]["duration_s"]
    assert d_relaxed < 0.8 * d_plain
    assert relaxed.show.info["shortcut"]["elastic"]["put_back"] == 0
