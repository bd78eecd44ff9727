"""Re-planning around a lost drone: the lost drone's motion by hand, identical before T, the
spare rules, the check of the new show, bad input on the command line."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from skyform.contingency.replan import ReplanInputError, brake_and_descend, replan
from skyform.core.timed import Lights, TimedShow
from skyform.safety.check import check_show
from skyform.scenario.model import Limits

LIM = Limits()  # 8 m/s, 3 m/s, 4 m/s^2, 2 m


def _show(start, end, duration=20.0, lit=None) -> TimedShow:
    """Drones flying straight at constant velocity from ``start`` to ``end`` (n, 3), lit
    (white) unless ``lit`` is False for them (black)."""
    a, b = np.asarray(start, float), np.asarray(end, float)
    n = a.shape[0]
    v = (b - a) / duration
    times = np.linspace(0.0, duration, 5)
    pos = a[None] + times[:, None, None] * v[None]
    on = np.ones(n, bool) if lit is None else np.asarray(lit)
    rgb = np.where(on[:, None], 255, 0).astype(np.uint8).repeat(3, axis=1)
    return TimedShow(
        times=times,
        positions=pos,
        names=tuple(f"d{i}" for i in range(n)),
        colors=("#ffffff",) * n,
        duration=duration,
        velocities=np.repeat(v[None], times.size, axis=0),
        lights=Lights(np.zeros(1), rgb[None]),
    )


def test_braking_and_descent_by_hand():
    # 4 m/s along x at 20 m: brakes v^2 / (2 a) = 2 m in v / a = 1 s; then descends 20 m at
    # 3 m/s with 4 m/s^2 ramps: a trapezoid (20 >= 3^2 / 4) of 20 / 3 + 3 / 4 s
    ph = brake_and_descend([0, 0, 20], [4, 0, 0], 5.0, LIM, "descend")
    rel = 1e-5  # the limits times 1 - 1e-6
    assert ph.t[1] - 5.0 == pytest.approx(1.0, rel=rel)
    assert ph.p[1] == pytest.approx([2.0, 0.0, 20.0], rel=rel)
    assert ph.t[-1] - ph.t[1] == pytest.approx(20 / 3 + 3 / 4, rel=rel)
    p, v = ph.state(np.array([5.5, ph.t[-1] + 1.0]))
    assert p[0] == pytest.approx([4 * 0.5 - 0.5 * 4 * 0.25, 0, 20], rel=rel)  # x = vt - at^2/2
    assert v[0] == pytest.approx([2.0, 0, 0], rel=rel)
    assert p[1] == pytest.approx([2.0, 0.0, 0.0], rel=rel, abs=1e-9) and not v[1].any()
    # below vz^2 / a = 2.25 m the descent is a triangle: 2 sqrt(h / a)
    low = brake_and_descend([0, 0, 1], [0, 0, 0], 0.0, LIM, "descend")
    assert low.t[-1] == pytest.approx(2 * math.sqrt(1 / 4), rel=rel)
    # hover: at rest at the stop point for ever
    hv = brake_and_descend([0, 0, 20], [4, 0, 0], 5.0, LIM, "hover")
    p, v = hv.state(np.array([100.0]))
    assert p[0] == pytest.approx([2.0, 0.0, 20.0], rel=rel) and not v.any()


def _line():
    # five drones 6 m apart fly 40 m along y at 2 m/s, 20 m up; two dark spares at 5 m
    start = [[6.0 * i, 0, 20] for i in range(5)] + [[-12, 0, 5], [60, 0, 5]]
    end = [[6.0 * i, 40, 20] for i in range(5)] + [[-12, 0, 5], [60, 0, 5]]
    return _show(start, end, 20.0, lit=[True] * 5 + [False, False])


def test_identical_before_T_and_the_lost_drone_after_it():
    show = _line()
    r = replan(show, None, LIM, "d2", 7.3, mode="descend")
    new = r.show
    before = show.times < 7.3
    k = int(before.sum())
    assert np.array_equal(new.times[:k], show.times[before])
    assert np.array_equal(new.positions[:k], show.positions[before])
    assert np.array_equal(new.velocities[:k], show.velocities[before])
    # d2 at (12, 14.6, 20) with 2 m/s along y: stops 0.5 m further at 7.8 s, then descends
    lost = new.at(7.3 + 0.5)[0, 2]
    assert lost == pytest.approx([12.0, 14.6 + 0.5, 20.0], abs=1e-5)
    t_land = 7.8 + 20 / 3 + 3 / 4
    assert r.info["landed_s"] == pytest.approx(t_land, abs=1e-4)
    assert new.at(t_land + 0.5)[0, 2] == pytest.approx([12.0, 15.1, 0.0], abs=1e-5)
    # the others fly on unchanged (nobody below d2): the old curve at any later time
    t = np.linspace(7.3, 20.0, 37)
    others = [0, 1, 3, 4]
    assert np.allclose(new.at(t)[:, others], show.at(t)[:, others], atol=1e-9)
    assert r.safe and check_show(new, None, LIM).safe


def test_the_nearest_dark_drone_is_the_spare_and_takes_the_lost_drones_curve_and_lights():
    show = _line()
    r = replan(show, None, LIM, "d0", 2.0)
    assert r.info["spare"] == "d5" and r.info["spare_rule"] == "dark"  # at (-12, 0, 5)
    tj = r.info["join_s"]
    t = np.linspace(tj, 20.0, 11)
    assert np.allclose(r.show.at(t)[:, 5], show.at(t)[:, 0], atol=1e-9)
    from skyform.show.timed import colors_at

    assert (colors_at(r.show, [tj + 0.01])[0, 5] == 255).all()  # lit as d0 was
    assert (colors_at(r.show, [2.5])[0, 5] == 0).all()  # dark on its way
    assert (colors_at(r.show, [3.0])[0, 0] == 0).all()  # the lost drone dark
    assert r.safe and check_show(r.show, None, LIM).safe


def test_the_named_spare_wins_and_a_lit_spare_or_unknown_names_are_refused():
    show = _line()
    r = replan(show, None, LIM, "d4", 2.0, spare="d6")
    assert r.info["spare"] == "d6" and r.info["spare_rule"] == "named"
    with pytest.raises(ReplanInputError, match="--spare: d1 is lit at t = 2 s"):
        replan(show, None, LIM, "d0", 2.0, spare="d1")
    with pytest.raises(ReplanInputError, match="--lost: no drone 'x9'"):
        replan(show, None, LIM, "x9", 2.0)
    with pytest.raises(ReplanInputError, match="--at: must be within the flight"):
        replan(show, None, LIM, "d0", 25.0)
    with pytest.raises(ReplanInputError, match="--at"):
        replan(show, None, LIM, "d0", -1.0)


def test_no_dark_drone_goes_on_one_point_short():
    show = _show([[0, 0, 20], [6, 0, 20]], [[0, 40, 20], [6, 40, 20]])
    r = replan(show, None, LIM, "d0", 5.0)
    assert r.info["spare"] is None and r.info["spare_rule"] == "none"
    assert r.safe


def test_a_drone_below_the_lost_one_steps_aside_and_the_show_passes_the_check():
    # a column: d1 hovers 6 m below d0; d0 lost at 1 s descends through d1's place
    show = _show([[0, 0, 30], [0, 0, 24], [10, 0, 24]], [[0, 0, 30], [0, 0, 24], [10, 0, 24]])
    r = replan(show, None, LIM, "d0", 1.0)
    assert "d1" in r.info["stepped_aside"]
    # d1 is at least min_distance from the falling d0 at every moment (independent sampling)
    t = np.linspace(1.0, r.show.duration, 4001)
    p = r.show.at(t)
    assert np.linalg.norm(p[:, 0] - p[:, 1], axis=1).min() >= LIM.min_distance
    assert r.safe and check_show(r.show, None, LIM).safe
    # without the side-step the fall would pass through d1
    q = show.at(t)[:, 1]
    assert np.linalg.norm(p[:, 0] - q, axis=1).min() < LIM.min_distance


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    from cli_helpers import planned_line_of_three

    return planned_line_of_three(tmp_path_factory.mktemp("replan"))


def test_replan_on_the_command_line_writes_a_show_that_check_passes(result, tmp_path):
    from cli_helpers import in_process
    from skyform.pipeline import fly

    flight = fly(result)
    name = flight.show.names[1]
    at = round(flight.show.duration / 2, 1)
    out = tmp_path / "R2"
    r = in_process("replan", str(result), "--lost", name, "--at", str(at), "--out", str(out),
                   "--json")  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(r.stdout)
    assert doc["safe"] and doc["replan"]["lost"] == name and doc["replan"]["spare"] is None
    r = in_process("check", str(out), "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["safe"]
    again = fly(out)
    k = int((flight.show.times < at).sum())
    assert np.array_equal(again.show.positions[:k], flight.show.positions[:k])


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--lost", "nobody", "--at", "5"], "--lost: no drone 'nobody'"),
        (["--lost", "FIRST", "--at", "1e6"], "--at: must be within the flight"),
        (["--lost", "FIRST", "--at", "5", "--spare", "SECOND"], "is lit at t = 5 s"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(result, tmp_path, args, words):
    from cli_helpers import in_process
    from skyform.pipeline import load

    names = load(result).names
    args = [a.replace("FIRST", names[0]).replace("SECOND", names[1]) for a in args]
    out = tmp_path / "R2"
    r = in_process("replan", str(result), *args, "--out", str(out))
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in r.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_a_folder_that_is_not_a_result_is_exit_2(tmp_path):
    from cli_helpers import in_process

    (tmp_path / "junk").mkdir()
    r = in_process("replan", str(tmp_path / "junk"), "--lost", "a", "--at", "1", "--out",
                   str(tmp_path / "R2"))  # fmt: skip
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "not a skyform result" in r.stderr
    assert not (tmp_path / "R2").exists()


def test_a_tampered_flown_show_is_one_line_exit_2(result, tmp_path):
    from cli_helpers import in_process
    from skyform.pipeline import load

    out = tmp_path / "R2"
    name = load(result).names[0]
    r = in_process("replan", str(result), "--lost", name, "--at", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "flown.json").read_text())
    meta["names"] = meta["names"][:-1]
    (out / "flown.json").write_text(json.dumps(meta))
    r = in_process("check", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "flown.json: unreadable" in lines[0]


def _lane_of(times, y, vy, gap, lights=None):
    """Three drones in one lane 20 m up, ``gap`` m apart along y, at ``y`` (k,) [m] with
    velocity ``vy`` (k,) [m/s] at ``times``, and a bystander 10 m aside; white lights, or
    ``lights``."""
    x0 = np.array([0.0, 0.0, 0.0, 10.0])
    y0 = np.array([0.0, -gap, -2 * gap, 0.0])
    pos = np.zeros((times.size, 4, 3))
    pos[:, :, 0] = x0
    pos[:, :, 1] = y0[None] + np.asarray(y)[:, None]
    pos[:, :, 2] = 20.0
    vel = np.zeros_like(pos)
    vel[:, :, 1] = np.asarray(vy)[:, None]
    white = Lights(np.zeros(1), np.full((1, 4, 3), 255, np.uint8))
    return TimedShow(
        times=times,
        positions=pos,
        names=tuple(f"d{i}" for i in range(4)),
        colors=("#ffffff",) * 4,
        duration=20.0,
        velocities=vel,
        lights=lights if lights is not None else white,
    )


def _lane(gap=2.3, speed=3.0, lights=None):
    """Three drones in one lane 20 m up, ``gap`` m apart along y, flying at ``speed`` m/s for
    10 s, braking at 1.5 m/s^2 to rest in 2 s, resting to 20 s; a bystander 10 m aside. The
    samples are the motion exactly (each piece a polynomial of degree <= 2). Lights: white, or
    ``lights``."""
    times = np.array([0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 11.0, 12.0, 14.0, 20.0])
    y = np.where(times <= 10, speed * times, 0.0)
    dec = speed / 2.0
    late = (times > 10) & (times <= 12)
    y[late] = speed * 10 + speed * (times[late] - 10) - dec / 2 * (times[late] - 10) ** 2
    y[times > 12] = speed * 10 + speed * 2 - dec / 2 * 4
    vy = np.where(times <= 10, speed, 0.0)
    vy[late] = speed - dec * (times[late] - 10)
    return _lane_of(times, y, vy, gap, lights)


def _dense_min_distance(show, t0, step=0.005):
    t = np.arange(t0, show.duration, step)
    p = show.at(t)
    i, j = np.triu_indices(p.shape[1], 1)
    return float(np.linalg.norm(p[:, i] - p[:, j], axis=2).min())


def test_the_drones_behind_a_braking_lost_drone_slow_down_along_their_own_paths(monkeypatch):
    import skyform.contingency.replan as rp

    show = _lane()
    # d0 is lost at 3 s and brakes at 4 m/s^2: the drone 2.3 m behind it, at 3 m/s, would
    # close 3 * 0.75 - 1.125 = 1.125 m in the 0.75 s of braking, far too soon for a step aside
    monkeypatch.setattr(rp, "WARP_HOLDS", ())
    before = replan(show, None, LIM, "d0", 3.0)
    assert not before.safe and not check_show(before.show, None, LIM).safe
    monkeypatch.undo()
    r = replan(show, None, LIM, "d0", 3.0)
    new = r.show
    assert r.safe and check_show(new, None, LIM).safe
    assert r.info["slowed"] == ["d1", "d2"]  # the one behind, and the cascade behind it
    # braking about as fast as the lost drone: |v| / a = 0.75 s at the limit times 1 - 1e-6,
    # rounded up to the 0.05-s samples of the clock's ramps
    assert r.info["slowed_brake_s"] == pytest.approx(
        math.ceil(3.0 / (4.0 * (1 - 1e-6)) / 0.05) * 0.05
    )
    # independent: every pair at least min_distance apart, sampled every 5 ms
    assert _dense_min_distance(new, 3.0) >= LIM.min_distance
    # the same path, a new timing: x and z unchanged, y never goes back, the old y values
    t = np.arange(3.0, 20.0, 0.005)
    p, q = new.at(t), show.at(t)
    for k in (1, 2):
        assert np.allclose(p[:, k, [0, 2]], q[:, k, [0, 2]], atol=1e-9)
        assert (np.diff(p[:, k, 1]) >= -1e-9).all()
        assert q[0, k, 1] - 1e-9 <= p[:, k, 1].min() and p[:, k, 1].max() <= q[-1, k, 1] + 1e-9
    # the lag is caught up while the lane rests (from 12 s): the old show again by 15 s
    late = t >= 15.0
    assert np.allclose(p[late][:, 1:3], q[late][:, 1:3], atol=1e-9)
    # within the limits, by finite differences of the dense samples
    dt = 0.005
    v = np.diff(p[:, 1:3], axis=0) / dt
    a = np.diff(v, axis=0) / dt
    assert np.linalg.norm(v, axis=2).max() <= 3.0 + 1e-6  # never faster than the old 3 m/s
    assert np.linalg.norm(a, axis=2).max() <= LIM.max_acceleration * (1 + 1e-3)
    # before T the show is the old one, and the bystander flies its old curve
    k = int((show.times < 3.0).sum())
    assert np.array_equal(new.positions[:k], show.positions[:k])
    assert np.allclose(p[:, 3], q[:, 3], atol=1e-9)


def _speeding_lane(gap=2.3):
    """The lane of :func:`_lane`, but from 3.5 s the drones speed up at 1 m/s^2 to 5 m/s (by
    5.5 s), cruise, brake at 2 m/s^2 to rest by 12.5 s and rest to 20 s; the samples are the
    motion exactly (polynomial pieces of degree <= 2 between them)."""
    times = np.array([0.0, 1.0, 2.0, 3.0, 3.5, 4.5, 5.5, 7.0, 8.5, 10.0, 11.0, 12.5, 14.0, 20.0])

    def y_v(t):
        if t <= 3.5:
            return 3.0 * t, 3.0
        if t <= 5.5:
            u = t - 3.5
            return 10.5 + 3.0 * u + 0.5 * u * u, 3.0 + u
        if t <= 10.0:
            return 18.5 + 5.0 * (t - 5.5), 5.0
        u = min(t, 12.5) - 10.0
        return 41.0 + 5.0 * u - u * u, 5.0 - 2.0 * u

    yv = np.array([y_v(t) for t in times])
    return _lane_of(times, yv[:, 0], yv[:, 1], gap)


def test_a_slowed_drone_starts_again_within_the_acceleration_limit():
    # d0 lost at 3 s: d1 and d2 behind it slow down. Braking alone allows tau = 0.8 s, but the
    # start again runs through the stretch where the old show speeds up at 1 m/s^2: along the
    # path x'' sigma'^2 + x' sigma'' reaches 1 + v / tau there (at the ramp's end sigma' = 1,
    # sigma'' = 1 / tau, v = 2.5 + tau m/s), within 4 m/s^2 from tau = 1.30 s (a multiple of
    # 0.05 s; 1.25 s gives 4.0, over 4 (1 - 1e-6)). 3 m apart: d1 then stops 1.95 - 1.125 m
    # nearer d0, 2.18 m from it
    show = _speeding_lane(gap=3.0)
    assert check_show(show, None, LIM).safe
    r = replan(show, None, LIM, "d0", 3.0)
    assert r.safe and check_show(r.show, None, LIM).safe
    assert r.info["slowed"] == ["d1", "d2"]
    assert r.info["slowed_brake_s"] == pytest.approx(1.30)
    # independent: finite differences of dense samples of the slowed drones
    dt = 0.002
    t = np.arange(3.0, 20.0, dt)
    p = r.show.at(t)[:, 1:3]
    a = np.diff(p, n=2, axis=0) / dt**2
    assert np.linalg.norm(a, axis=2).max() <= LIM.max_acceleration * (1 + 1e-3)


def test_a_slowed_drone_shows_the_colours_of_the_points_it_flies_through():
    from skyform.show.timed import colors_at

    # red until 4 s, fading to blue by 9 s while the lane flies at 3 m/s, green from 16 s
    kt = np.array([0.0, 4.0, 9.0, 16.0])
    rgb = np.array([[255, 0, 0], [255, 0, 0], [0, 0, 255], [0, 255, 0]], np.uint8)
    show = _lane(lights=Lights(kt, np.repeat(rgb[:, None], 4, axis=1)))
    r = replan(show, None, LIM, "d0", 3.0)
    assert r.safe and r.info["slowed"] == ["d1", "d2"]
    new = r.show
    t = np.append(np.arange(3.0, 20.0, 0.01), 20.0)
    p, q = new.at(t), show.at(t)
    got, old_now = colors_at(new, t).astype(int), colors_at(show, t).astype(int)
    y0 = show.positions[0, :, 1]
    for k in (1, 2):
        # independent: the old time of each point from the old lane's y = y0 + 3 s (4 <= s <= 9)
        s = (p[:, k, 1] - y0[k]) / 3.0
        on = (s >= 4.0) & (s <= 9.0)
        want = colors_at(show, s[on])[:, k].astype(int)
        assert np.abs(got[on, k] - want).max() <= 1
        assert np.abs(got[on, k] - old_now[on, k]).max() > 20  # not the show's clock
    # the bystander keeps its lights (to the rounding of the keyframes added inside a fade);
    # after the catch-up every drone is on the show's clock
    assert np.abs(got[:, 3] - old_now[:, 3]).max() <= 1
    back = t >= r.info["slowed_caught_up_s"]  # the lane's rest ends with the show, at 20 s
    assert back.sum() == 1
    assert np.abs(got[back][:, 1:] - old_now[back][:, 1:]).max() <= 1
    assert np.allclose(p[back][:, 1:3], q[back][:, 1:3], atol=1e-9)
    assert (got[t >= 3.05, 0] == 0).all()  # the lost drone dark


def test_a_lost_drone_above_a_solid_moves_level_to_a_clear_column_before_it_descends():
    from skyform.geometry.obstacles import Cylinder, clearance

    # d0 hovers 12 m above the top of a mast of radius 1 m (10 m high); d1 far away
    show = _show([[0, 0, 22], [30, 0, 22]], [[0, 0, 22], [30, 0, 22]])
    mast = [Cylinder(0.0, 0.0, 1.0, 10.0)]
    r = replan(show, mast, LIM, "d0", 2.0)
    # the shortest move (0.5 m steps) whose column keeps min_clearance + 0.1 m + half the
    # 0.25-m probe spacing from the mast: d - 1 >= 0.425, so d = 1.5 m
    assert r.info["descent_moved_m"] == pytest.approx(1.5)
    t = np.arange(2.0, r.show.duration, 0.005)
    p = r.show.at(t)[:, 0]
    assert clearance(p, mast).min() >= LIM.min_clearance
    assert np.hypot(*p[-1, :2]) == pytest.approx(1.5) and p[-1, 2] == pytest.approx(0.0)
    assert r.safe and check_show(r.show, mast, LIM).safe
    # straight down it would land on the mast
    hv = brake_and_descend([0, 0, 22], [0, 0, 0], 2.0, LIM, "descend")
    assert clearance(hv.state(np.linspace(2.0, hv.t[-1], 200))[0], mast).min() < 0


def test_the_paper_formation_re_planned_where_a_clock_crosses_an_old_sample():
    # seed-triangle, f003 lost at 37 s: its leader and f001 slow down; the start of their
    # clocks runs across an old sample where the path's acceleration jumps (the end of the
    # formation flight). With no new sample there, the cubic piece across it overshot:
    # 4.5 m/s^2 against the limit of 4
    import skyform

    flight = skyform.fly(skyform.plan(skyform.load_scenario("seed-triangle"), method="improved"))
    show, lim = flight.show, flight.limits
    r = replan(show, flight.result.setup.obstacles, lim, "f003", 37.0)
    assert r.info["slowed"] == ["leader", "f001"]
    assert r.safe and check_show(r.show, flight.result.setup.obstacles, lim).safe
    dt = 0.002  # independent: finite differences of dense samples of the slowed drones
    t = np.arange(37.0, r.show.duration, dt)
    a = np.diff(r.show.at(t)[:, :2], n=2, axis=0) / dt**2
    assert np.linalg.norm(a, axis=2).max() <= lim.max_acceleration * (1 + 1e-3)
