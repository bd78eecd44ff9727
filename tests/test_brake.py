"""The speed cap near walls (skyform.flight.brake): the free run of a stop line, the cap's speed,
the warped clock, and the return-to-home check before and after (docs/method.md, "Braking
beside a wall")."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import KDTree

from flight_helpers import constant_velocity_show
from skyform.contingency.rth import plan_rth
from skyform.flight.brake import SAFETY, SAMPLE_EPS, brake_for_rth, free_runs, short_stops
from skyform.flight.profile import curve_maxima, time_frames
from skyform.geometry.obstacles import Cylinder, ObstacleArrays, Prism, clearance
from skyform.safety.rth import SLICES, check_rth
from skyform.scenario.model import Limits

LIM = Limits()
A = float(LIM.max_acceleration)


def _runs(p, u, length, need, zlo=0.0, zhi=100.0, obstacles=()):
    obs = ObstacleArrays.of(list(obstacles))
    k = len(p)
    run, c0 = free_runs(np.asarray(p, float), np.asarray(u, float), np.full(k, float(length)),
                        np.full(k, float(need)), zlo, np.full(k, zhi), *obs.table)  # fmt: skip
    return run, c0


def test_a_stop_line_against_a_wall_by_hand():
    """From (0, 0, 5) along +x a cylinder of radius 2 at x = 10 is 8 m away: a stop line keeps
    0.2 m from it for 7.8 m. At 8 m/s and 4 m/s^2 the stop takes 8^2 / (2 * 4) = 8 m, so it is
    0.2 m short; at 7 m/s (6.125 m) it is clear. Down from 5 m the ground stops it at 5 m; a
    drone 0.1 m from the wall is itself nearer than the need."""
    wall = [Cylinder(x=10.0, y=0.0, radius=2.0, height=20.0)]
    stop8, stop7 = 8.0**2 / (2 * A), 7.0**2 / (2 * A)
    assert stop8 == 8.0
    run, c0 = _runs([[0, 0, 5]] * 2, [[1, 0, 0]] * 2, 20.0, 0.2, obstacles=wall)
    assert run == pytest.approx([7.8, 7.8], abs=1e-4)
    assert c0 == pytest.approx([8.0, 8.0])
    run, _ = _runs([[0, 0, 5]], [[1, 0, 0]], stop8, 0.2, obstacles=wall)
    assert run[0] == pytest.approx(7.8, abs=1e-4) and run[0] < stop8
    run, _ = _runs([[0, 0, 5]], [[1, 0, 0]], stop7, 0.2, obstacles=wall)
    assert run[0] == stop7
    run, _ = _runs([[0, 0, 5]], [[0, 0, -1]], 10.0, 0.2)
    assert run[0] == pytest.approx(5.0)
    run, c0 = _runs([[7.9, 0, 5]], [[1, 0, 0]], 1.0, 0.2, obstacles=wall)
    assert run[0] == -1.0 and c0[0] == pytest.approx(0.1)


def test_the_cap_speed_at_a_known_distance():
    """A drone at a constant 4 m/s along +x toward a cylinder (radius 1 at x = 4.561): its
    stop takes 16 / 8 = 2 m; the check's inflation at constant velocity is 4 / (2 * 40) =
    0.05 m, so the need is 0.2 + 0.05 + 0.011 m and the free run at t is 3.3 - 4 t. Where it is
    below 2 m the trigger is short, and the cap's speed there is SAFETY sqrt(2 a run): the stop
    distance of the capped speed fits in the run."""
    show = constant_velocity_show([[0.0, 0.0, 5.0]], [[4.0, 0.0, 0.0]], [0.0, 0.5])
    wall = ObstacleArrays.of([Cylinder(x=4.561, y=0.0, radius=1.0, height=20.0)])
    need = LIM.min_clearance + 4.0 / (2 * SLICES) + SAMPLE_EPS
    assert need == pytest.approx(0.261)
    t, rate = short_stops(show, wall, LIM)
    run = 4.561 - 1.0 - need - 4.0 * t
    trig = (np.arange(SLICES) + 0.5) / SLICES
    want = trig[(trig < 0.5) & (3.3 - 4.0 * trig < 2.0)]
    np.testing.assert_allclose(t, want)
    assert t.size == 7
    speed = rate * 4.0
    np.testing.assert_allclose(speed, SAFETY * np.sqrt(2 * A * run), rtol=1e-6)
    assert np.all(speed**2 / (2 * A) <= run)


def _arc_show():
    """One drone on an arc of radius 20 m (at the speed limit) that passes 0.5 m from a long
    flat wall and bends away from it: the straight stop before the closest point runs into the
    wall (its shortest free run sqrt(2 * 20 * (0.5 - need)) is about 2.6 m, the stop 8 m)."""
    th = np.linspace(-np.pi / 3, np.pi / 3, 200)
    path = np.stack([10 + 20 * np.sin(th), 17.5 - 20 * np.cos(th), np.full_like(th, 5.0)], axis=1)
    wall = Prism(vertices=((-30.0, -6.0), (50.0, -6.0), (50.0, -3.0), (-30.0, -3.0)), height=20.0)
    return time_frames(path[:, None, :], LIM), ObstacleArrays.of([wall])


@pytest.fixture(scope="module")
def arc():
    show, obs = _arc_show()
    return show, obs, brake_for_rth(show, obs, LIM)


def _dense_stop_clearance(show, obs, step=0.005):
    """The smallest clearance of the stop lines of commands every ``step`` s, recomputed from
    positions alone: the velocity by central differences of ``show.at`` (not the curve's own
    formula), each stop line sampled every 1 cm, the exact clearance of each point."""
    t = np.arange(step, show.duration, step)
    h = 1e-5
    p = show.at(t)[:, 0]
    v = (show.at(t + h)[:, 0] - show.at(t - h)[:, 0]) / (2 * h)
    w = np.linalg.norm(v, axis=1)
    s = p + v * (w / (2 * A))[:, None]
    parts = np.maximum(np.ceil(np.linalg.norm(s - p, axis=1) / 0.01), 1).astype(int)
    worst, low = np.inf, np.inf
    for k in range(t.size):
        u = np.linspace(0.0, 1.0, parts[k] + 1)[:, None]
        pts = p[k] + u * (s[k] - p[k])
        worst = min(worst, float(clearance(pts, obs).min()))
        low = min(low, float(s[k, 2]))
    return worst, low


@pytest.mark.slow  # about 28 s: the dense re-check of every stop line every 5 ms
def test_a_stop_beside_a_wall_fails_the_check_before_and_passes_after(arc):
    show, obs, braked = arc
    plan = plan_rth(show, obs, LIM)
    assert not check_rth(show, plan, obs, LIM).safe
    before, _ = _dense_stop_clearance(show, obs)
    assert before < LIM.min_clearance  # the stop line does run into the wall
    assert braked.info["brake"]["short_left"] == 0
    assert braked.duration > show.duration
    plan = plan_rth(braked, obs, LIM)
    rep = check_rth(braked, plan, obs, LIM)
    assert rep.safe, rep.failures
    # the independent re-check: every 5 ms, every stop line, 1 cm apart (0.5 cm of sampling)
    after, low = _dense_stop_clearance(braked, obs)
    assert after >= LIM.min_clearance - 0.005
    assert rep.worst_clearance <= after + 0.005  # the check's figure bounds it from below
    assert low >= 0.0


def test_the_warp_flies_the_same_path_within_the_limits(arc):
    """The slowed show passes the same points in the same order, slower, within the speed and
    acceleration limits; before the first slowed moment it is the given show exactly."""
    show, _, braked = arc
    dense = show.at(np.linspace(0.0, show.duration, 20001))[:, 0]
    got = braked.at(np.linspace(0.0, braked.duration, 4001))[:, 0]
    gap, _ = KDTree(dense).query(got)
    assert gap.max() < 0.01  # 20,001 points over about 42 m: 2 mm apart
    sxy, sz, acc = curve_maxima(braked.times, braked.positions, braked.curve_velocities())
    assert sxy <= LIM.max_speed_xy and sz <= LIM.max_speed_z and acc <= LIM.max_acceleration
    k = min(braked.n_samples, show.n_samples)
    first = int(np.argmax(np.abs(braked.times[:k] - show.times[:k]) > 1e-9))
    assert first > 2
    np.testing.assert_array_equal(braked.positions[:first], show.positions[:first])
    np.testing.assert_array_equal(braked.velocities[:first], show.velocities[:first])
    np.testing.assert_allclose(braked.positions[-1], show.positions[-1])
    # no piece shorter than the given ones or MIN_PIECE (the .skyc's 1 ms would skew it)
    from skyform.flight.brake import MIN_PIECE

    assert np.diff(braked.times).min() >= min(np.diff(show.times).min(), MIN_PIECE) - 1e-9


def test_a_show_with_nothing_short_is_returned_as_it_is():
    show = constant_velocity_show([[0.0, 0.0, 5.0]], [[4.0, 0.0, 0.0]], [0.0, 0.5])
    far = ObstacleArrays.of([Cylinder(x=40.0, y=0.0, radius=1.0, height=20.0)])
    out = brake_for_rth(show, far, LIM)
    assert out is show and out.info["brake"]["added_s"] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["trap-type1", "pocket-arc5", "pocket-cones"])
def test_the_builtins_beside_walls_pass_check_rth_slowed(name, tmp_path):
    """`check --rth` slows the flight and passes (it failed before on the stop lines); `check`
    without it judges the flight as timed, shorter."""
    import json

    from cli_helpers import in_process

    out = tmp_path / name
    assert in_process("run", name, "--out", str(out)).returncode == 0
    r = in_process("check", str(out), "--rth", "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(r.stdout)
    assert doc["rth"]["safe"] and doc["brake"]["used"] and doc["brake"]["short_left"] == 0
    plain = json.loads(in_process("check", str(out), "--json").stdout)
    assert "brake" not in plain
    assert plain["flight_duration_s"] + doc["brake"]["added_s"] == pytest.approx(
        doc["flight_duration_s"], abs=2e-3
    )
    assert doc["brake"]["added_s"] > 0


def test_the_slice_bounds_hold_a_dense_resampling():
    """The check's bounds of speed and acceleration over each 1/40 s slice (each piece's part
    within the slice) are never exceeded by the curve resampled every 1/4000 s: speeds from
    position differences, accelerations from second differences (away from the knots, where
    the acceleration jumps)."""
    from skyform.core.timed import TimedShow
    from skyform.safety.rth import slice_bounds

    rng = np.random.default_rng(3)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.15, 0.7, 9))])
    pos = np.cumsum(rng.normal(0.0, 1.5, (10, 2, 3)), axis=0)
    show = TimedShow(times=times, positions=pos, names=("a", "b"), colors=("#ffffff",) * 2,
                     duration=float(times[-1]))  # fmt: skip
    v_s = show.curve_velocities()
    h = 1e-4
    for T in range(int(times[-1])):
        vq, aq = slice_bounds(show, v_s, float(T), float(T + 1), SLICES)
        for m in range(SLICES):
            t = T + (m + np.linspace(0.0, 1.0, 101)[1:-1]) / SLICES
            t = t[np.min(np.abs(t[:, None] - times[None, :]), axis=1) > 2 * h]
            p0, p1, p2 = show.at(t - h), show.at(t), show.at(t + h)
            speed = np.linalg.norm((p2 - p0) / (2 * h), axis=-1).max(axis=0)
            acc = np.linalg.norm((p2 - 2 * p1 + p0) / h**2, axis=-1).max(axis=0)
            assert np.all(speed <= vq[m] + 1e-6)
            assert np.all(acc <= aq[m] + 1e-3)
            assert np.all(aq[m] <= 1.01 * acc + 0.05)  # and tight: exact at the part's ends


def test_a_pair_cap_by_hand():
    """Drone i at 4 m/s along +x towards drone j at rest 3 m ahead: i's stop takes 16 / 8 =
    2 m, so it would come to rest 1 m from j. Slowed by a rate rho its stop takes 2 rho^2, so
    the largest rate that keeps the need N is sqrt((3 - N) / 2); N is min_distance plus the
    check's braking sampling (half its step times the relative speed plus a_m times its step)
    plus the cap's own sampling (half its step times the relative speed, the step 0.01 m /
    4 m/s) plus the share of the padding. A pair flying apart, or side by side 2.5 m apart
    at one velocity, needs no cap."""
    from skyform.flight.brake import SHARES, pair_rates
    from skyform.safety.rth import BRAKE_STEP

    base = LIM.min_distance
    slop = 0.5 * BRAKE_STEP * (4.0 + A * BRAKE_STEP) + 0.5 * (0.01 / 4.0) * 4.0
    p = np.array([[0.0, 0.0, 5.0]])
    q = np.array([[3.0, 0.0, 5.0]])
    rest = np.zeros((1, 3))
    go = np.array([[4.0, 0.0, 0.0]])
    shares = np.asarray(SHARES)
    rate = pair_rates(p, go, q, rest, np.zeros(1), base, A, 1.0, shares)
    assert rate[0] == pytest.approx(np.sqrt((3.0 - base - slop) / 2.0), rel=1e-9)
    # with a padding of 0.1 m, slowed by rho <= f the padding is at most f 0.1: the largest
    # min(f, sqrt((3 - N - f 0.1) / 2)) over the shares (0.661 at f = 0.8)
    rate = pair_rates(p, go, q, rest, np.full(1, 0.1), base, A, 1.0, shares)
    want = max(min(f, np.sqrt((3.0 - base - slop - f * 0.1) / 2.0)) for f in SHARES)
    assert rate[0] == pytest.approx(want, rel=1e-9) and 0.66 < want < 0.67
    away = pair_rates(p, -go, q, rest, np.zeros(1), base, A, 1.0, shares)
    side = pair_rates(p, go, p + np.array([0.0, 2.5, 0.0]), go, np.zeros(1), base, A, 1.0, shares)
    assert away[0] == 1.0 and side[0] == 1.0
    # side by side nearer than the need (2 m plus 0.8 mm of the check's sampling at one
    # velocity): no rate helps
    near = pair_rates(
        p, go, p + np.array([0.0, 2.0005, 0.0]), go, np.zeros(1), base, A, 1.0, shares
    )
    assert near[0] == 0.0


def _crossing_pair_show():
    """Drone a at 7.6 m/s along +x, drone b at 4 m/s along -y crossing a's line ahead of it:
    the flight keeps 2.7 m, but their stop points (a's 7.2 m ahead, b's 2 m) come within
    1.11 m."""
    starts = [[-30.4, 0.0, 5.0], [2.0, 14.0, 5.0]]
    return constant_velocity_show(starts, [[7.6, 0.0, 0.0], [0.0, -4.0, 0.0]], [0.0, 5.0, 10.0])


def _dense_braking_distance(show, step=0.005, tau_step=0.002):
    """The smallest distance of the two drones braking from commands every ``step`` s,
    recomputed from positions alone: velocities by central differences of ``show.at``, each
    braking at max_acceleration along its velocity to rest sampled every ``tau_step`` s."""
    worst = np.inf
    for t in np.array_split(np.arange(step, show.duration - step, step), 8):
        h = 1e-5
        p = show.at(t)
        v = (show.at(t + h) - show.at(t - h)) / (2 * h)  # (k, 2, 3)
        w = np.linalg.norm(v, axis=-1)
        u = v / np.maximum(w, 1e-12)[..., None]
        tau = np.arange(0.0, w.max() / A + 2 * tau_step, tau_step)
        tt = np.minimum(tau[None, None, :], (w / A)[..., None])  # (k, 2, m)
        g = w[..., None] * tt - 0.5 * A * tt**2
        rel = (p[:, 0, None, :] + u[:, 0, None, :] * g[:, 0, :, None]
               - p[:, 1, None, :] - u[:, 1, None, :] * g[:, 1, :, None])  # fmt: skip
        worst = min(worst, float(np.sqrt((rel * rel).sum(axis=-1)).min()))
    return worst


def test_two_brakings_that_close_in_are_slowed_apart():
    """The crossing pair's brakings come within 1.11 m as flown; slowed (one clock for both),
    a re-simulation of their brakings from commands every 5 ms, independent of the cap's
    formulas, keeps min_distance; the paths are the same, the flight is longer, and the
    check's braking test finds nothing short."""
    from skyform.flight.brake import short_pairs

    show = _crossing_pair_show()
    before = _dense_braking_distance(show, step=0.05)
    assert before < 1.2
    braked = brake_for_rth(show, None, LIM)
    info = braked.info["brake"]
    assert info["short_left"] == 0 and info["added_s"] > 0
    assert short_pairs(braked, LIM)[0].size == 0
    after = _dense_braking_distance(braked)
    assert after >= LIM.min_distance - 0.009  # 1 ms at 8.6 m/s of relative speed: 9 mm
    dense = show.at(np.linspace(0.0, show.duration, 20001))
    got = braked.at(np.linspace(0.0, braked.duration, 4001))
    for d in range(2):
        gap, _ = KDTree(dense[:, d]).query(got[:, d])
        assert gap.max() < 0.01
    sxy, _, acc = curve_maxima(braked.times, braked.positions, braked.curve_velocities())
    assert sxy <= LIM.max_speed_xy and acc <= LIM.max_acceleration
    assert "over_limits" not in info
    # without the pairs' cap the same show is not slowed at all
    assert brake_for_rth(show, None, LIM, pairs=False) is show
