"""Show storyboards with moving solids: the phases wait on the show's clock until the solid has
passed, the show passes check, and the same show timed as if the solid stood still fails it."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from skyform import pipeline
from skyform.core.timed import TimedShow
from skyform.geometry.motion import Motion
from skyform.geometry.obstacles import Cylinder, ObstacleArrays, Prism, clearance_to
from skyform.safety.check import check_show
from skyform.scenario.model import Limits
from skyform.show import moving
from skyform.show.model import show_from_data
from skyform.show.plan import plan_show

BOAT_FILE = Path(__file__).resolve().parents[1] / "examples" / "show-boat.yaml"


def boat_data() -> dict:
    return yaml.safe_load(BOAT_FILE.read_text())


def planned(data: dict):
    return plan_show(show_from_data(data, "show.yaml", BOAT_FILE.parent))


def dense_clearance(show: TimedShow, obs: ObstacleArrays, j: int, step: float = 0.005):
    """The smallest clearance of every drone from moving solid ``j`` at the same instant, on a
    grid of ``step`` seconds (independent of the check's bound): (value, time)."""
    mo = obs.motions[j]
    assert mo is not None
    t = np.arange(0.0, show.duration, step)
    on = mo.active(t)
    t = t[on]
    q = show.at(t)
    q[..., :2] -= mo.offset(t)[:, None, :]
    n = q.shape[1]
    c = clearance_to(q.reshape(-1, 3), obs, np.full(q.shape[0] * n, j)).reshape(-1, n)
    k = int(np.argmin(c.min(axis=1)))
    return float(c[k].min()), float(t[k])


def test_the_boat_show_waits_for_the_boat_and_passes_check():
    result = planned(boat_data())
    assert all(r["reached"] == 16 for r in result.scenes)
    fl = pipeline.fly(result)
    info = fl.show.info["moving_solids"]
    assert info["clear"] and info["waited_s"] > 0
    east = [r for r in info["phases"] if r["record"] == "east"]
    assert east[0]["wait_s"] > 0  # the transition across the boat's course waited
    home = [r for r in info["phases"] if r["record"] == "landing"]
    assert home[0]["start_s"] >= 36.0  # and the flight home until the corridor (to 40 s) opens
    assert fl.report.safe
    # the check's bound is a lower bound of the clearance at the same instant, sampled densely
    lim = result.scenario.limits
    obs = result.setup.obstacles
    cl = next(c for c in fl.report.checks if c.name == "clearance")
    for j in (0, 1):
        got, _ = dense_clearance(fl.show, obs, j)
        assert got >= lim.min_clearance
        assert cl.worst <= got + 1e-9
    # and every drone ends at its home
    np.testing.assert_allclose(fl.show.positions[-1], fl.show.positions[0], atol=1e-6)


def test_the_boat_show_timed_as_if_the_boat_stood_still_fails_check():
    data = boat_data()
    boat = data["obstacles"][0]
    _, x0, y0 = boat["motion"]["path"][0]
    still = {k: v for k, v in boat.items() if k != "motion"}
    data["obstacles"][0] = {**still, "x": x0, "y": y0}  # where its path begins, standing
    result = planned(data)
    show = pipeline.time_plan(result)
    east = [r for r in show.info["moving_solids"]["phases"] if r["record"] == "east"]
    assert east[0]["wait_s"] == 0.0  # the boat stands still far south: nothing to wait for
    moving_obs = planned(boat_data()).setup.obstacles
    report = check_show(show, moving_obs, result.scenario.limits)
    assert not report.safe
    cl = next(c for c in report.checks if c.name == "clearance")
    assert not cl.ok and cl.obstacle == 0
    got, _ = dense_clearance(show, moving_obs, 0)
    assert got < result.scenario.limits.min_clearance  # it really does come too close


def _crossing(wait: float, start: float) -> TimedShow:
    """One drone at rest until ``start + wait`` [s], then flying 20 m east in 4 s
    (a quintic rest to rest), times on the flown clock."""
    s = np.linspace(0.0, 1.0, 41)
    x = -10.0 + 20.0 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = 20.0 * (30 * s**2 - 60 * s**3 + 30 * s**4) / 4.0
    p = np.zeros((41, 1, 3))
    p[:, 0, 0], p[:, 0, 2] = x, 5.0
    vel = np.zeros_like(p)
    vel[:, 0, 0] = v
    return TimedShow(times=start + wait + 4.0 * s, positions=p, names=("a",), colors=("#ffffff",),
                     duration=4.0, velocities=vel)  # fmt: skip


def test_a_phase_waits_until_a_corridor_closes():
    # a wall across x = 0, there from t = 0 to 10 s; one drone at rest at x = -10 until its phase
    wall = Prism(((-1.0, -5.0), (1.0, -5.0), (1.0, 5.0), (-1.0, 5.0)), 20.0)
    obs = ObstacleArrays.of([wall], (Motion(np.zeros(0), np.zeros((0, 2)), (0.0, 10.0)),))
    phase = _crossing(0.0, 0.0)
    phase = phase.with_(times=phase.times - phase.times[0])
    lim = Limits()
    lead = TimedShow(times=np.array([0.0, 2.0]), positions=phase.positions[[0, 0]],
                     names=("a",), colors=("#ffffff",), duration=2.0,
                     velocities=np.zeros((2, 1, 3)))  # fmt: skip
    waits, recs, _ = moving.schedule([lead, phase], [0.0, 0.0], obs, lim, firmware=False)
    assert waits[0] == 0.0 and recs[1]["clear"]
    w = waits[1]
    # the drone reaches x = -1 - need (the wall's face less the margin) at some t_a > 0 of its
    # phase: it must not be there before t = 10 s, so the wait is the first grid step with
    # 2 + w + t_a > 10, hand-computed from the quintic s(t_a)
    need = lim.min_clearance + moving.MARGIN
    u = np.linspace(0.0, 1.0, 400_001)
    xs = -10.0 + 20.0 * (10 * u**3 - 15 * u**4 + 6 * u**5)
    t_a = 4.0 * float(u[np.argmax(xs >= -1.0 - need)])
    want = math.ceil((10.0 - 2.0 - t_a) / moving.WAIT_STEP) * moving.WAIT_STEP
    assert w == pytest.approx(want)
    assert recs[1]["start_s"] == pytest.approx(2.0 + w)


def test_rest_clearance_is_a_hovering_drone_s_distance_from_a_passing_mast():
    # a mast 1 m in radius passes 3 m from a hovering drone: the closest is 2 m, at t = 5 s
    mast = Cylinder(3.0, -10.0, 1.0, 20.0)
    obs = ObstacleArrays.of([mast], (Motion(np.array([0.0, 10.0]), np.array([[0, 0], [0, 20]])),))
    lb, drone, j, t = moving.rest_clearance(np.array([[0.0, 0.0, 5.0]]), 0.0, 10.0, obs, 3.0)
    assert (drone, j) == (0, 0)
    assert 2.0 - 0.05 <= lb <= 2.0  # a lower bound, refined three times (as the check)
    assert t == pytest.approx(5.0, abs=0.05)


def test_the_flown_clock_is_the_firmware_start():
    from skyform.flight.firmware import GROUND_WAIT, slowdown

    lim = Limits()
    c = moving.FlownClock(slowdown(lim), GROUND_WAIT, 4.0)
    k = slowdown(lim)
    np.testing.assert_allclose(c([0.0, 4.0, 10.0]), [GROUND_WAIT, GROUND_WAIT + 4 * k,
                                                     GROUND_WAIT + 4 * k + 6.0])  # fmt: skip


def test_the_swept_prisms_contain_every_position_of_the_moving_solid():
    from skyform.geometry.obstacles import clearance
    from skyform.geometry.swept import SIDES, swept

    mo = Motion(np.array([0.0, 4.0, 10.0]), np.array([[0.0, 0.0], [8.0, 0.0], [8.0, 12.0]]))
    tri = Prism(((0.0, 0.0), (3.0, 0.0), (0.0, 2.0)), 15.0)
    still = Cylinder(40.0, 40.0, 2.0, 10.0)
    for solid in (Cylinder(0.0, 0.0, 1.5, 20.0), tri):
        obs = ObstacleArrays.of([solid, still], (mo, None))
        sw = swept(obs)
        assert sw.m == 3 and not sw.motions  # two legs, and the standing solid as it is
        rng = np.random.default_rng(7)
        pts = rng.uniform([-5, -5, 0], [15, 18, 25], size=(400, 3))
        ts = np.linspace(0.0, 10.0, 2001)
        q = np.repeat(pts[None], ts.size, axis=0)
        q[..., :2] -= mo.offset(ts)[:, None, :]
        moving_min = clearance_to(q.reshape(-1, 3), obs, np.zeros(q.size // 3, np.int64))
        moving_min = moving_min.reshape(ts.size, -1).min(axis=0)  # over the whole motion
        got = clearance(pts, sw)[:, :2].min(axis=1)
        assert (got <= moving_min + 1e-9).all()  # contains every position: never further
        # outside, the distance to a union is the smallest distance to its parts: no closer
        # than the polygon's corners and the time grid (5 ms x 3 m/s) allow
        slack = 1.5 * (1 / math.cos(math.pi / SIDES) - 1) + 0.02
        out = moving_min > 0
        assert out.sum() > 300 and (got[out] >= moving_min[out] - slack).all()
        np.testing.assert_allclose(clearance(pts, sw)[:, 2], clearance(pts, obs)[:, 1])


def test_without_the_ground_start_the_waits_follow_the_show_s_own_clock():
    # no takeoff from the ground, so no firmware start: the flown clock is the show's own
    result = planned(boat_data())
    fl = pipeline.fly(result, timing=pipeline.TimingOptions(ground=False))
    assert "firmware_start" not in fl.show.info
    assert fl.show.info["moving_solids"]["clear"] and fl.report.safe
    got, _ = dense_clearance(fl.show, result.setup.obstacles, 0)
    assert got >= result.scenario.limits.min_clearance


@pytest.mark.slow
def test_a_boat_that_stops_in_the_way_is_planned_around_where_it_stops():
    data = boat_data()
    data["obstacles"][0]["motion"] = {"path": [[0, 0, -40], [16, 0, 0]]}  # then it stays there
    result = planned(data)
    east = next(r for r in result.scenes if r["name"] == "east")
    assert east["transition"].startswith("planned") and east["reached"] == 16
    assert east["moving_fallback"] == "planned around where the moving solids stop"
    fl = pipeline.fly(result)
    info = fl.show.info["moving_solids"]
    assert info["clear"] and fl.report.safe
    got, _ = dense_clearance(fl.show, result.setup.obstacles, 0)
    assert got >= result.scenario.limits.min_clearance


@pytest.mark.slow
def test_a_boat_that_stops_in_a_formation_cannot_be_waited_out_and_check_says_so():
    data = boat_data()
    # it sails into the west grid's middle while the drones hold there, and stays
    data["obstacles"][0]["motion"] = {"path": [[0, -20, -40], [16, -20, 0]]}
    result = planned(data)
    east = next(r for r in result.scenes if r["name"] == "east")
    assert east["moving_fallback"].startswith("not planned around the stopped solids: ")
    fl = pipeline.fly(result)
    info = fl.show.info["moving_solids"]
    bad = next(r for r in info["phases"] if r["record"] == "east")
    assert not info["clear"] and not bad["clear"] and bad["rest_hit"]
    assert bad["min_clearance_m"] < 0.2  # inside the mast: never reported as clear
    assert not fl.report.safe
    lines = fl.report.summary_lines()
    assert any(x.startswith("  NOT clear of moving solids at any wait: east") for x in lines)


def test_a_solid_that_passes_through_the_drones_at_rest_is_never_waited_out():
    # a mast 1 m in radius sails through the drone's resting place at t = 5 s, while it holds
    # (a hold of 3 s after the first phase, which ends at 2 s): no wait clears the rest
    phase = _crossing(0.0, 0.0)
    phase = phase.with_(times=phase.times - phase.times[0])
    mast = Cylinder(-10.0, -10.0, 1.0, 20.0)
    obs = ObstacleArrays.of([mast], (Motion(np.array([0.0, 10.0]), np.array([[0, 0], [0, 20]])),))
    lead = TimedShow(times=np.array([0.0, 2.0]), positions=phase.positions[[0, 0]],
                     names=("a",), colors=("#ffffff",), duration=2.0,
                     velocities=np.zeros((2, 1, 3)))  # fmt: skip
    _, recs, _ = moving.schedule([lead, phase], [3.0, 0.0], obs, Limits(), firmware=False)
    r = recs[1]
    assert not r["clear"] and r["rest_hit"]
    # the first phase is clear: at rest from 0 to 2 s, closest at 2 s, the axis 6 m away: 5 m
    assert recs[0]["clear"] and 5.0 - 0.05 <= recs[0]["min_clearance_m"] <= 5.0


def test_the_takeoff_waits_on_the_ground_for_a_boat_passing_the_homes():
    # the boat's side passes 0.3 m east of the homes' east column (x = -35.5) at t = 3 s: the
    # climbs there would keep 0.3 m, less than min_clearance + MARGIN, so the takeoff waits
    data = boat_data()
    data["obstacles"][0]["motion"] = {"path": [[0, -33.2, -7.5], [32, -33.2, 72.5]]}
    fl = pipeline.fly(planned(data))
    take = fl.show.info["moving_solids"]["phases"][0]
    assert take["record"] == "takeoff" and take["wait_s"] > 0 and take["clear"]
    # the takeoff segment holds the wait, flown k times slower after the ground wait
    from skyform.flight.firmware import GROUND_WAIT, slowdown

    k = slowdown(fl.limits)
    assert take["start_s"] == pytest.approx(GROUND_WAIT + k * take["wait_s"])
    assert fl.report.safe
    # the closest is on the ground, before the climb: the boat's side 0.3 m from the homes
    # (homes need min_clearance at every time of the motion)
    got, when = dense_clearance(fl.show, fl.result.setup.obstacles, 0)
    assert got == pytest.approx(0.3, abs=0.01) and when < take["start_s"]


def test_a_wait_before_the_first_transition_is_flown_in_the_slower_takeoff_segment():
    # the boat crosses the first transition's way (x = -30) at t = 7 s: the transition waits,
    # at the standby points, inside the takeoff segment, which the firmware flies k times slower
    from skyform.flight.firmware import GROUND_WAIT, slowdown

    data = boat_data()
    data["obstacles"][0]["motion"] = {"path": [[0, -30, -17.5], [32, -30, 62.5]]}
    fl = pipeline.fly(planned(data))
    take, west = fl.show.info["moving_solids"]["phases"][:2]
    assert take["wait_s"] == 0.0 and west["wait_s"] > 0 and west["clear"]
    # the schedule's start of the transition is where the flown takeoff segment ends: the
    # ground wait, then k x (the climb and the wait)
    assert fl.show.segment("takeoff")[1] == pytest.approx(west["start_s"], abs=1e-3)
    assert take["start_s"] == pytest.approx(GROUND_WAIT) and slowdown(fl.limits) > 1
    assert fl.report.safe
    got, _ = dense_clearance(fl.show, fl.result.setup.obstacles, 0)
    assert got >= fl.limits.min_clearance


def test_the_grouped_and_the_synchronous_timing_refuse_a_plan_against_moving_solids():
    from skyform import load_scenario
    from skyform.apf.planner import plan
    from skyform.flight.retime import time_grouped
    from skyform.flight.smooth import time_synchronous

    result = plan(load_scenario(BOAT_FILE.parent / "moving-mast.yaml"))
    for timing in (time_grouped, time_synchronous):
        name = timing.__name__
        with pytest.raises(ValueError, match=rf"^{name}: a solid moves; time the plan on its"):
            timing(result)


def test_each_phase_s_bound_is_below_its_dense_clearance_on_the_flown_clock():
    # the schedule's bound of every phase, against the timed (unfitted) show sampled every 5 ms
    # between the phase's start and end on the flown clock, drone and solids at the same instant
    result = planned(boat_data())
    show = pipeline.time_plan(result, timing=pipeline.TimingOptions(fit_tolerance_m=None))
    obs = result.setup.obstacles
    t_all = np.arange(0.0, show.duration, 0.005)
    for rec in show.info["moving_solids"]["phases"]:
        t = t_all[(t_all >= rec["start_s"]) & (t_all <= rec["end_s"])]
        q_all = show.at(t)
        best = math.inf
        for j in (0, 1):
            mo = obs.motions[j]
            on = mo.active(t)
            q = q_all[on]
            q[..., :2] -= mo.offset(t[on])[:, None, :]
            if q.size:
                c = clearance_to(q.reshape(-1, 3), obs, np.full(q.shape[0] * q.shape[1], j))
                best = min(best, float(c.min()))
        assert rec["min_clearance_m"] <= best + 1e-3, rec  # rounded to 1 mm
    # and the phases tile the flown show: each starts after the previous one ends
    ph = show.info["moving_solids"]["phases"]
    assert all(b["start_s"] >= a["end_s"] - 1e-9 for a, b in itertools.pairwise(ph))
    assert ph[-1]["end_s"] == pytest.approx(show.duration, abs=1e-3)


@pytest.mark.slow
def test_a_fly_to_past_a_boat_that_stops_in_its_way_is_flown_around_where_it_stops():
    data = boat_data()
    data["scenes"][1] = {"name": "east", "fly_to": [20, 0, 12], "hold_s": 5}
    data["obstacles"][0]["motion"] = {"path": [[0, 0, -40], [16, 0, 0]]}
    result = planned(data)
    east = next(r for r in result.scenes if r["name"] == "east")
    assert east["transition"].startswith("formation") and east["reached"] == 16
    assert east["moving_fallback"] == "planned around where the moving solids stop"
    fl = pipeline.fly(result)
    assert fl.show.info["moving_solids"]["clear"] and fl.report.safe
    got, _ = dense_clearance(fl.show, result.setup.obstacles, 0)
    assert got >= result.scenario.limits.min_clearance


def _bump() -> np.ndarray:
    """(101, 1, 3) one drone from x = 0 to 20 at 5 m, detouring to y = 4 around x = 10."""
    x = np.linspace(0.0, 20.0, 101)
    y = 4.0 * np.exp(-(((x - 10.0) / 2.0) ** 2))
    return np.stack([x, y, np.full_like(x, 5.0)], axis=1)[:, None, :]


def test_a_clocked_shortcut_keeps_the_detour_only_while_the_mast_is_there():
    from skyform.flight.shortcut import shortcut
    from skyform.safety.moving import plan_clearance

    frames, tau = _bump(), np.linspace(0.0, 10.0, 101)  # frame k at 0.1 k s
    mast = Cylinder(10.0, 0.0, 1.0, 20.0)
    length = float(np.linalg.norm(np.diff(frames, axis=0), axis=2).sum())
    for window, kept in (((4.0, 6.0), True), ((20.0, 30.0), False)):
        mo = Motion(np.zeros(0), np.zeros((0, 2)), window)
        obs = ObstacleArrays.of([mast], (mo,))
        q, _ = shortcut(frames, obs, 2.0, 0.2, clock=tau)
        new = float(np.linalg.norm(np.diff(q, axis=0), axis=2).sum())
        c, *_ = plan_clearance(q, tau, obs)
        if kept:  # the mast stands at x = 10 while the drone passes: the bump stays clear of it
            assert c >= 0.2 + 0.1 - 1e-9 and np.abs(q[40:61, 0, 1]).max() > 1.2
        else:  # it comes after the drone has passed: the chord goes straight through its place
            assert new < length - 1.0 and np.abs(q[:, 0, 1]).max() < 1.0
    with pytest.raises(ValueError, match="shortcut: a solid moves; give the frames' clock"):
        shortcut(frames, obs, 2.0, 0.2)


def test_the_swept_prisms_of_a_span_contain_the_places_passed_then_only():
    from skyform.geometry.obstacles import clearance
    from skyform.geometry.swept import swept

    mo = Motion(np.array([0.0, 10.0]), np.array([[0.0, 0.0], [20.0, 0.0]]))  # 2 m/s east
    obs = ObstacleArrays.of([Cylinder(0.0, 0.0, 1.0, 10.0)], (mo,))
    sw = swept(obs, 5.0, 7.5)  # from x = 10 to 15
    assert sw.m == 1
    pts = np.array([[10.0, 0.0, 5.0], [15.0, 0.0, 5.0], [5.0, 0.0, 5.0], [20.0, 0.0, 5.0]])
    c = clearance(pts, sw)[:, 0]
    assert c[0] < 0 and c[1] < 0  # inside: passed then
    # outside: the places before 5 s and after 7.5 s are not in it (4 m and 4 m from the ends)
    np.testing.assert_allclose(c[2:], [4.0, 4.0], atol=0.01)
    # a window that misses the span: left out; one that meets it: kept
    gone = ObstacleArrays.of([Cylinder(0.0, 0.0, 1.0, 10.0)],
                             (Motion(np.zeros(0), np.zeros((0, 2)), (0.0, 4.0)),))  # fmt: skip
    assert swept(gone, 5.0, 7.5).m == 0 and swept(gone, 3.0, 7.5).m == 1
