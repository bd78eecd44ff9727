"""Timing: durations by hand, limits respected, one time base for all drones, safe smoothing."""

import numpy as np
import pytest

from flight_helpers import hand_result, line, segment_min, three_passing
from skyform import load_scenario, plan
from skyform.core import curve, timed
from skyform.flight import profile, smooth
from skyform.geometry.obstacles import Cylinder, ObstacleArrays, clearance
from skyform.scenario.model import Limits


def test_straight_line_duration_by_hand():
    # 100 m at <= 8 m/s with 4 m/s^2: 2 s to speed up over 8 m, 84 m at 8 m/s, 2 s to brake
    q = line([0, 0, 10], [100, 0, 10], 1001)[:, None]
    assert profile.path_profile(q, 8, 3, 4).duration == pytest.approx(2 + 84 / 8 + 2, abs=1e-9)
    # 30 m straight up at <= 3 m/s: 0.75 s over 1.125 m each way, 27.75 m at 3 m/s
    q = line([0, 0, 10], [0, 0, 40], 301)[:, None]
    assert profile.path_profile(q, 8, 3, 4).duration == pytest.approx(
        0.75 + 27.75 / 3 + 0.75, rel=1e-4
    )
    # too short to reach the speed limit: a triangle, 2 sqrt(L / a)
    q = line([0, 0, 10], [4, 0, 10], 41)[:, None]
    assert profile.path_profile(q, 8, 3, 4).duration == pytest.approx(2.0, abs=1e-9)


def test_timed_line_is_as_fast_as_the_margin_allows():
    res = hand_result(line([0, 0, 10], [100, 0, 10], 1001)[:, None])
    show = smooth.time_synchronous(res)
    assert show.times[0] == 0 and np.all(np.diff(show.times) > 0)
    assert show.duration == show.times[-1]
    # at most 3 % of each limit given away (fill 0.97), and one sample period of rounding
    assert 14.5 <= show.duration <= 14.5 / 0.97**1 + 2 / 0.97 + 0.2 + 1e-9
    np.testing.assert_allclose(show.positions[0, 0], [0, 0, 10])
    np.testing.assert_allclose(show.positions[-1, 0], [100, 0, 10], atol=1e-9)
    assert np.abs(show.velocities[[0, -1]]).max() == 0.0


def _sampled_maxima(show):
    dt = np.diff(show.times)[:, None]
    d = np.diff(show.positions, axis=0)
    vxy = np.hypot(d[..., 0], d[..., 1]) / dt
    vz = np.abs(d[..., 2]) / dt
    v = d / dt[..., None]
    acc = curve.norm(np.diff(v, axis=0)) / (0.5 * (dt[1:] + dt[:-1]))
    return vxy.max(), vz.max(), acc.max()


@pytest.fixture(scope="module")
def seed_plan():
    return plan(load_scenario("seed-triangle"))


def test_limits_respected_on_the_samples_and_the_curve(seed_plan):
    lim = Limits(max_speed_xy=6.0, max_speed_z=1.0, max_acceleration=2.0)
    show = smooth.time_synchronous(seed_plan, lim)
    vxy, vz, acc = _sampled_maxima(show)
    assert vxy <= 6.0 and vz <= 1.0 and acc <= 2.0
    # and between samples, on the cubic that flies (bounds)
    bxy, bz, bacc = profile.curve_maxima(show.times, show.positions, show.velocities)
    assert bxy <= 6.0 + 1e-9 and bz <= 1.0 + 1e-9 and bacc <= 2.0 + 1e-9
    # the limits bite: the drones are not dawdling
    assert bxy > 0.8 * 6.0


def test_scenario_limits_are_the_default(seed_plan):
    show = smooth.time_synchronous(seed_plan)
    assert show.info["limits"] == seed_plan.scenario.limits.model_dump()
    assert show.names == seed_plan.names and len(show.colors) == 6


def test_one_time_base_for_all_drones():
    # drone 0 flies 0.1 m per iteration along x, drone 1 0.05 m per iteration along y: at every
    # instant both are at the same iteration, so x0 / 0.1 == y1 / 0.05, and drone 0 sets the pace
    frames = 801
    a = line([0, 0, 10], [80, 0, 10], frames)
    b = line([0, 20, 10], [0, 60, 10], frames)
    res = hand_result(np.stack([a, b], axis=1))
    show = smooth.time_synchronous(res, smooth_m=0.0)
    it0 = show.positions[:, 0, 0] / 0.1
    it1 = (show.positions[:, 1, 1] - 20) / 0.05
    np.testing.assert_allclose(it0, it1, atol=1e-6)
    alone = smooth.time_synchronous(hand_result(a[:, None]), smooth_m=0.0)
    assert show.duration == alone.duration
    # make drone 1 the fast one (0.2 m per iteration): now it sets the pace, and drone 0 waits
    b2 = line([0, 20, 10], [0, 180, 10], frames)
    slow = smooth.time_synchronous(hand_result(np.stack([a, b2], axis=1)), smooth_m=0.0)
    assert slow.duration > 1.8 * alone.duration


def test_smoothing_shortens_a_zigzag():
    frames = 601
    base = line([0, 0, 10], [60, 0, 10], frames)
    zig = base.copy()
    zig[1:-1:2, 1] += 0.05  # 5 cm zig-zag every other iteration
    res = hand_result(zig[:, None])
    raw = smooth.time_synchronous(res, smooth_m=0.0)
    smoothed = smooth.time_synchronous(res, smooth_m=1.0)
    assert smoothed.duration < 0.5 * raw.duration
    assert smoothed.info["smoothing"]["within_corridor"]
    legacy = smooth.time_synchronous(res, smooth_m=1.0, corridor=False)
    assert legacy.duration < 0.5 * raw.duration
    assert legacy.info["smoothing"]["raw_fraction"] == 0.0


def _arc(radius, frames, z=5.0):
    ang = np.linspace(-np.pi / 2, np.pi / 2, frames)
    return np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full(frames, z)], axis=1)


def test_smoothing_never_cuts_into_an_obstacle():
    # a path hugging a cylinder 0.3 m off its surface: a Gaussian cuts the corner (inward)
    cyl = ObstacleArrays.of([Cylinder(0.0, 0.0, 3.0, 20.0)])
    raw = _arc(3.3, 160)[:, None]
    tol = 0.02
    free = curve.gaussian_frames(raw, 10.0)
    c_raw = clearance(raw.reshape(-1, 3), cyl).min()
    assert clearance(free.reshape(-1, 3), cyl).min() < c_raw - tol  # would cut in: test can fail
    q, stats = smooth.smooth_frames(raw, 10.0, cyl, tol, 3.0, 3.0)
    assert clearance(q.reshape(-1, 3), cyl).min() >= c_raw - tol - 1e-12
    assert stats["raw_fraction"] > 0


def test_smoothing_never_brings_two_drones_closer():
    # drone 0 circles drone 1 (hovering) at 3 m: a Gaussian would shrink the circle
    arc = _arc(3.0, 160)
    raw = np.stack([arc, np.zeros_like(arc) + np.array([0.0, 0.0, 5.0])], axis=1)
    none = ObstacleArrays.of([])
    free = curve.gaussian_frames(raw, 10.0)
    assert curve.norm(free[:, 0] - free[:, 1]).min() < 3.0 - 0.05  # would cut in: test can fail
    q, stats = smooth.smooth_frames(raw, 10.0, none, 0.02, 3.0, 3.0)
    assert curve.norm(q[:, 0] - q[:, 1]).min() >= 3.0 - 0.02 - 1e-12
    assert stats["raw_fraction"] > 0
    # beyond the guard distance the pair is not protected (the planner does not look there)
    q, stats = smooth.smooth_frames(raw, 10.0, none, 0.02, 2.0, 2.0)
    assert stats["raw_fraction"] == 0.0


def test_one_frame_plan_is_a_still_show():
    res = hand_result(np.array([[[0.0, 0.0, 5.0], [10.0, 0.0, 5.0]]]))
    show = smooth.time_synchronous(res)
    assert show.duration == 0.0 and show.positions.shape == (1, 2, 3)


def test_at_interpolates_the_flown_curve(seed_plan):
    show = smooth.time_synchronous(seed_plan)
    np.testing.assert_allclose(show.at(show.times), show.positions, atol=1e-12)
    mid = 0.5 * (show.times[:-1] + show.times[1:])
    d = curve.norm(show.at(mid) - 0.5 * (show.positions[:-1] + show.positions[1:]))
    assert d.max() < 0.05  # between samples the curve stays near the chord


def test_timed_show_rejects_bad_arrays():
    with pytest.raises(ValueError, match="times"):
        timed.TimedShow(np.array([0.0, 0.0]), np.zeros((2, 1, 3)), ("a",), ("#ffffff",), 0.0)
    with pytest.raises(ValueError, match="positions"):
        timed.TimedShow(np.array([0.0, 1.0]), np.zeros((3, 1, 3)), ("a",), ("#ffffff",), 1.0)


def test_progress_is_reported_in_order(seed_plan):
    from skyform.safety.check import check_show

    calls = []
    show = smooth.time_synchronous(seed_plan, progress=lambda d, t, *a: calls.append((d, t)))
    check_show(show, seed_plan.setup.obstacles, progress=lambda d, t, *a: calls.append((d, t)))
    assert calls and all(t == 100 and 0 <= d <= 100 for d, t in calls)
    timing_calls = calls[: calls.index((100, 100)) + 1]
    assert [d for d, _ in timing_calls] == sorted(d for d, _ in timing_calls)


def test_time_frames_is_rest_to_rest_and_skips_still_frames():
    q = line([0, 0, 10], [4, 0, 10], 41)[:, None]
    still = np.repeat(q[:1], 30, axis=0)  # 30 frames where nothing moves take no time
    show = profile.time_frames(np.concatenate([still, q]), Limits(), rate_hz=10)
    # 4 m, triangle profile at 4 m/s^2: 2 s at the fill of the acceleration limit used
    fill = show.info["profile"]["fill_acceleration"]
    assert 0.5 < fill <= 0.97
    assert 2.0 <= show.duration <= 2.0 / fill**0.5 + 0.1 + 1e-9
    assert show.segments == (("show", 0.0, show.duration),)
    np.testing.assert_allclose(show.positions[[0, -1], 0], [[0, 0, 10], [4, 0, 10]], atol=1e-9)
    assert np.abs(show.curve_velocities()[[0, -1]]).max() == 0.0


def test_concat_holds_and_shifts_segments_and_lights():
    a = profile.time_frames(line([0, 0, 10], [4, 0, 10], 41)[:, None], rate_hz=10)
    b = profile.time_frames(line([4, 0, 10], [4, 4, 10], 41)[:, None], rate_hz=10, segment="b")
    rgb = np.array([[[255, 0, 0]], [[0, 0, 255]]], np.uint8)
    b = b.with_(lights=timed.Lights(np.array([0.0, 1.0]), rgb))
    show = timed.concat([a, b], [3.0])
    assert show.duration == pytest.approx(a.duration + 3.0 + b.duration)
    assert np.all(np.diff(show.times) > 0)
    t_b = a.duration + 3.0
    assert show.segment("b") == pytest.approx((t_b, t_b + b.duration))
    # hovering during the hold: the flown curve stays at the end of a
    mid = show.at([a.duration + 0.5, a.duration + 2.5])
    np.testing.assert_allclose(mid[:, 0], [[4, 0, 10]] * 2, atol=1e-9)
    # lights: a's constant white, then b's keyframes shifted by a + hold
    np.testing.assert_allclose(show.lights.times, [0.0, t_b, t_b + 1.0])
    assert show.lights.colors[0, 0].tolist() == [255, 255, 255]
    with pytest.raises(ValueError, match="starts"):
        timed.concat([a, a], [1.0])


def test_one_limits_model_validates_overrides():
    from pydantic import ValidationError

    from skyform.scenario.model import Limits

    assert Limits is Limits
    lim = Limits(min_distance=3.0).with_overrides(min_clearance=0.5, max_speed_xy=None)
    assert (lim.min_distance, lim.min_clearance, lim.max_speed_xy) == (3.0, 0.5, 8.0)
    with pytest.raises(ValidationError):
        lim.with_overrides(min_distance=-1.0)
    assert lim.skyc_validation()["minDistance"] == 3.0


def test_corridor_smoothing_keeps_the_limits_on_every_straight_segment():
    from skyform.flight.corridor import corridor_radii, corridor_smooth, corridor_smooth_multiscale

    rng = np.random.default_rng(3)
    frames = 300
    # three drones zig-zagging past each other and a cylinder, 2.0-2.6 m apart at places
    base = three_passing(frames)
    raw = base + rng.normal(0, 0.05, base.shape) * [1, 1, 0]
    raw[0], raw[-1] = base[0], base[-1]
    obs = ObstacleArrays.of([Cylinder(15.0, -2.0, 1.5, 20.0)])
    radii = corridor_radii(raw, obs, 2.0, 0.2, r_max=2.0, margin=0.1)
    for smoother in (corridor_smooth, corridor_smooth_multiscale):
        q, stats = smoother(raw, radii, 10.0)
        assert stats["within_corridor"] and stats["max_shift_m"] > 0.02  # it did smooth
        for i, j in ((0, 1), (1, 2), (0, 2)):
            m_raw = segment_min(raw[:-1, i], raw[1:, i], raw[:-1, j], raw[1:, j])
            m_new = segment_min(q[:-1, i], q[1:, i], q[:-1, j], q[1:, j])
            # never below the limit + margin where the plan was above it, never worse elsewhere
            assert np.all(m_new >= np.minimum(m_raw, 2.1) - 1e-9)
        # clearance: 1-Lipschitz bound on each segment
        c = clearance(q.reshape(-1, 3), obs).reshape(frames, 3)
        length = np.linalg.norm(np.diff(q, axis=0), axis=2)
        assert (0.5 * (c[:-1] + c[1:] - length)).min() >= 0.2


def test_grouped_time_laws_beat_a_shared_one_and_stay_checked():
    from skyform.flight import retime
    from skyform.safety.check import check_show

    # two independent drones 40 m apart: one flies straight, the other stops halfway for
    # 300 iterations (stalled) and zig-zags: alone each needs its own time only
    frames = 801
    a = line([0, 0, 10], [80, 0, 10], frames)
    b = np.concatenate([line([0, 40, 10], [40, 40, 10], 401), np.repeat([[40, 40, 10]], 300, 0)])
    b = np.concatenate([b, line([40, 40, 10], [80, 40, 10], frames - b.shape[0] + 1)[1:]])
    b[401:700:2, 0] += 0.05  # jitter while stalled
    res = hand_result(np.stack([a, b], axis=1))
    sync = smooth.time_synchronous(res, smooth_m=0.0)
    fast = retime.time_grouped(res, shortcut=False)  # grouping alone (shortcuts would
    # straighten the stall away, see test_shortcut.py)
    assert fast.info["method"] == "grouped" and fast.info["groups"] == 2
    assert fast.duration < 0.9 * sync.duration
    assert check_show(fast, None, res.scenario.limits).safe
    # a crossing that the plan keeps apart (the second drone waits 400 iterations, then passes
    # 10 m behind the first): the result passes the check whatever the grouping
    c = np.concatenate([np.repeat([[40, -20, 10]], 400, 0), line([40, -20, 10], [40, 60, 10], 401)])
    res2 = hand_result(np.stack([a, c], axis=1))
    fast2 = retime.time_grouped(res2)
    assert check_show(fast2, None, res2.scenario.limits).safe


def test_followers_keep_their_leader_s_time_law():
    from skyform.flight.retime import formation_groups

    assert formation_groups(np.array([-1, 0, 0, -1, 3, -1])).tolist() == [0, 0, 0, 1, 1, 2]


def test_viewer_shows_the_formation_error_over_time(seed_plan, tmp_path):
    pytest.importorskip("plotly")
    from skyform.flight.metrics import formation_error_series
    from skyform.viz import write_viewer

    show = smooth.time_synchronous(seed_plan)
    t, err = formation_error_series(seed_plan, show)
    # on the 5 Hz metric grid of the whole flight, whatever the show's own samples
    assert t[0] == 0.0 and t[-1] == pytest.approx(show.duration)
    assert np.allclose(np.diff(t)[:-1], 0.2)
    # by hand at one grid time: the largest follower distance to leader + offset
    s = seed_plan.setup
    k = t.size // 2
    p = show.at(t[k : k + 1])[0]
    hand = max(np.linalg.norm(p[i] - p[s.leader_of[i]] - s.offsets[i]) for i in range(1, 6))
    assert err[k] == pytest.approx(hand)
    # a show with ten times fewer samples (as an exported one, at the fit's knots) is drawn on
    # the same grid, not at its own samples
    idx = np.unique(np.r_[0 : show.n_samples : 10, show.n_samples - 1])
    v = None if show.velocities is None else show.velocities[idx]
    sparse = show.with_(times=show.times[idx], positions=show.positions[idx], velocities=v)
    t2, _ = formation_error_series(seed_plan, sparse)
    assert np.array_equal(t2, t)
    text = write_viewer(seed_plan, tmp_path / "v.html", show=show, check=False).read_text()
    assert 'id="formation-error"' in text and f"max {err.max():.2f} m" in text


def test_a_plan_that_never_moves_still_takes_off_and_lands():
    from skyform.pipeline import fly

    res = hand_result(np.array([[[0.0, 0.0, 5.0], [10.0, 0.0, 5.0]]]))
    f = fly(res)
    assert f.report.safe and f.show.segment("show")[1] == f.show.segment("show")[0]
    np.testing.assert_allclose(f.show.positions[[0, -1], :, 2], 0.0)
    # 5 m up at 3 m/s, 4 m/s^2: 0.75 s (1.125 m) to speed up and to brake, 2.75 m at 3 m/s;
    # at most 3 % slower (fill 0.97) and one sample period of rounding; then flown 1.5 x
    # slower (the firmware's 2 m/s takeoff) after a 1 s wait on the ground
    t_up = (f.show.segment("takeoff")[1] - 1.0) / 1.5
    assert 0.75 * 2 + 2.75 / 3 <= t_up <= (0.75 * 2 + 2.75 / 3) / 0.97 + 0.2 + 1e-9
    assert f.show.info["firmware_start"] == {"ground_wait_s": 1.0, "takeoff_slowdown": 1.5}


def test_curvature_share_caps_the_speed_on_a_curve():
    # every segment: |P'| <= 1 m/iteration, |P''| = 1 m/iteration^2; speeds no limit; 4 m/s^2.
    # On the curve x = (ds/dt)^2 <= share * a_max / |P''| = 0.95 * 4 = 3.8 (the default share),
    # 0.5 * 4 = 2 with the old share; a long path reaches the cap in the middle
    from skyform.flight.profile import CURVE_SHARE, speed_profile

    k = 400
    one = np.ones(k)
    prof = speed_profile(one, 0 * one, one, one, 1e9, 1e9, 4.0)
    assert CURVE_SHARE == 0.95
    assert prof.x.max() == pytest.approx(3.8)
    assert speed_profile(one, 0 * one, one, one, 1e9, 1e9, 4.0, curve_share=0.5).x.max() == (
        pytest.approx(2.0)
    )
    # and it still starts and ends at rest
    assert prof.x[0] == 0.0 and prof.x[-1] == 0.0


def test_per_drone_bounds_take_a_curving_drone_and_a_fast_one_apart():
    """speed_profile with every drone's own bounds. Two drones on every segment: one curves
    (|P''| = 1, |P'| = 0) and one flies straight (|P''| = 0, |P'| = 1 m/iteration); 4 m/s^2,
    ds = 1/2, so b = |P'| / (2 ds) = 1. The combined bound (largest |P''| and |P'| as if one
    drone) allows x_{j+1} <= (4 + x_j) / 2: speeding up stalls at x = 4 and is slow. Per drone:
    the curving one needs x <= 4 / 1 (and the curvature cap 0.95 * 4 = 3.8), the straight one
    x_{j+1} <= 4 + x_j: the profile reaches the cap 3.8 in one interval."""
    from skyform.flight.profile import speed_profile

    k = 50
    one, zero = np.ones(k), np.zeros(k)
    b3 = np.stack([zero, one], axis=1)  # (segs, n): drone 0 curves, drone 1 is fast
    a = np.stack([one, zero], axis=1)
    per = speed_profile(one, zero, b3, a, 1e9, 1e9, 4.0)
    comb = speed_profile(one, zero, one, one, 1e9, 1e9, 4.0)
    assert per.x[1] == pytest.approx(3.8) and comb.x[1] == pytest.approx(2.0)
    assert per.duration < comb.duration
    # every drone's own bound holds on every interval, forward and backward
    x = per.x
    grow = np.maximum(x[1:], x[:-1])
    w = np.abs(np.diff(x)) / (2 * 0.5)
    seg = np.repeat(np.arange(k), 2)
    for i in range(2):
        assert (a[seg, i] * grow + b3[seg, i] * w <= 4.0 + 1e-9).all()


def test_local_fill_lowers_only_the_segments_around_an_excess():
    """profile._lower_locally: a profile at constant ds/dt = 1 (x = 1, ds = 1/2: one segment per
    second), samples every 1 s. Interval 5 (t = 5..6 s) is 25 % over its limit: the segments
    passed from sample 4 to sample 7 (s = 4..7) get fill 0.99 / 1.25, every other one keeps 1."""
    from skyform.flight.profile import Profile, _lower_locally

    segs = 12
    prof = Profile(0.5, np.ones(2 * segs + 1), np.arange(2 * segs + 1) * 0.5)
    ts = np.arange(segs + 1, dtype=np.float64)
    ratio = np.full(segs, 0.9)
    ratio[5] = 1.25
    f = np.ones(segs)
    _lower_locally(f, ratio, prof, ts)
    want = np.ones(segs)
    want[4:7] = 0.99 / 1.25
    assert np.allclose(f, want)


def test_slot_warp_puts_a_trailing_follower_on_its_slot_along_its_own_path():
    # leader along x at 0.1 m per frame; the follower's slot is 2 m behind it, but the follower
    # flies 3 m behind (1 m = 10 frames late). Shifted by +10 frames along its own path it is
    # on its slot: at frame 40 the slot is x = 4 - 2 = 2, the follower's path is there at 50.
    from skyform.flight.retime import slot_warp

    k = np.arange(101) * 0.1
    q = np.zeros((101, 2, 3))
    q[:, 0, 0] = k
    q[:, 1, 0] = k - 3.0
    leader_of = np.array([-1, 0])
    offsets = np.array([[0.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
    w = slot_warp(q, leader_of, offsets)
    assert w[40, 1, 0] == pytest.approx(2.0)
    assert np.array_equal(w[:, 0], q[:, 0])  # the formation leader is untouched
    assert np.array_equal(w[0], q[0]) and np.array_equal(w[-1], q[-1])
    # the path is the follower's own (on its line, within its extent), flown forward only
    assert np.all(w[:, 1, 1:] == 0.0) and w[:, 1, 0].min() >= -3.0 and w[:, 1, 0].max() <= 7.0
    assert np.all(np.diff(w[:, 1, 0]) >= -1e-12)


def test_within_corridor_never_leaves_the_balls():
    from skyform.flight.corridor import within_corridor

    rng = np.random.default_rng(3)
    q = rng.normal(size=(80, 5, 3))
    target = q + rng.normal(scale=2.0, size=q.shape)
    radii = rng.uniform(0.0, 1.0, size=(80, 5))
    out = within_corridor(q, target, radii, 4.0)
    assert np.all(curve.norm(out - q) <= radii + 1e-12)
    # with room everywhere the target is reached
    assert np.allclose(within_corridor(q, target, np.full((80, 5), 1e3), 4.0), target)


def test_clear_columns_moves_a_spot_off_a_solid_base_and_leaves_clear_ones():
    from skyform.flight.takeoff import clear_columns

    obs = ObstacleArrays.of([Cylinder(0.0, 0.0, 2.0, 5.0)])
    xy = clear_columns(np.array([[0.5, 0.0], [10.0, 0.0]]), obs, 0.5)
    np.testing.assert_array_equal(xy[1], [10.0, 0.0])  # clear: where it was
    d = np.hypot(*xy[0])
    assert 2.5 <= d <= 2.5 + 0.5 + 1e-9  # the nearest ring whose column clears the base by 0.5


def test_a_drone_starting_above_a_lid_takes_off_beside_it_and_passes_check():
    """Its home below its start would be inside the cylinder, and the climb through it; the
    home moves off the base and the whole flight, ground to ground, passes the check."""
    from skyform.pipeline import fly
    from skyform.scenario.load import scenario_from_data

    scn = scenario_from_data(
        {
            "drones": [{"start": [0, 0, 8], "goal": [12, 0, 8]}],
            "obstacles": [{"type": "cylinder", "x": 0, "y": 0, "radius": 1, "height": 5}],
        }
    )
    f = fly(plan(scn, "improved"))
    home = np.asarray(f.show.info["ground"]["homes"][0])
    assert home[2] == 0.0 and np.hypot(home[0], home[1]) >= 1.0 + 0.2
    assert f.report.safe, f.report.summary_lines()
