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
