"""Transitions past a solid that stands in the straight paths: the lines parted around it
(show.layers.parted_lines) and the layers' level flight parted (show.layers.normal_layers)."""

from __future__ import annotations

import numpy as np
import pytest

from skyform.core import curve
from skyform.geometry.obstacles import clearance
from skyform.show import layers
from skyform.show import straight as st

# 48 drones: a wall 8 wide, a ball of radius 6 behind a tower of radius 7 (the straight lines
# to the ball and back to the standby points run through it). At the commit before the
# parting, the landing of the second test (the ball to the standby points) found no timed
# option (layers along z, x and y without a level, the schedule's waves with a drone left) and
# fell back to the planner; so did the show's own landing.
TOWER_SHOW = {
    "fleet": 48,
    "transition": "timed",
    "spares": "stay",
    "homes": {"grid": {"spacing": 3, "origin": [0, -43]}},
    "scenes": [
        {
            "name": "wall",
            "formation": {"shape": "grid", "center": [0, -18, 25], "spacing": 3, "columns": 8},
        },
        {"name": "ball", "formation": {"shape": "sphere", "center": [0, 18, 25], "radius": 6}},
    ],
    "obstacles": [{"type": "cylinder", "x": 0, "y": 0, "radius": 7, "height": 80}],
}


def _show():
    from skyform.show import show_from_data

    return show_from_data(TOWER_SHOW)


def _wall_and_ball(show):
    from skyform.show.assign import assign

    a = show.scenes[0].points
    pts = show.scenes[1].points
    return a, pts[assign(a, pts)]


def _dense_pairs_and_clearance(m: st.Motions, duration: float, obstacles, k: int = 2001):
    """The exact motions' smallest pair distance and solid clearance at ``k`` instants (the
    profile formulas, evaluated independently of the samples and the pair checks)."""
    times = np.linspace(0.0, duration, k)
    ex = st.sample_exact(m, np.arange(m.n), times)
    i, j = np.triu_indices(m.n, 1)
    pair = min(float(curve.norm(ex[t : t + 200, i] - ex[t : t + 200, j]).min())
               for t in range(0, k, 200))  # fmt: skip
    return ex, pair, float(clearance(ex.reshape(-1, 3), obstacles).min())


def test_parted_lines_keep_each_sides_relative_motions_and_clear_the_tower():
    from skyform.show.transitions import segment_clearance

    show = _show()
    lim, obs = show.spec.limits, show.obstacles
    a, b = _wall_and_ball(show)
    cl, _ = segment_clearance(a, b, obs)
    assert (cl < lim.min_clearance).sum() >= 8  # the straight lines run through the tower
    tr = layers.parted_lines(a, b, lim, obs)
    assert tr.ok and tr.method == "detour"
    m = tr.motions
    s1, s2 = tr.info["s1"], tr.info["s2"]
    # the waypoints: each drone's line at s1 and s2, shifted by +-D horizontally across the
    # blocked lines' mean direction, D = r + clearance + 5 cm + 0.5 m
    d_shift = 7.0 + lim.min_clearance + st.MARGIN + layers.PART_MARGIN
    need = lim.min_clearance + st.MARGIN  # the blocked lines: undecided ones probed again
    blk = segment_clearance(a, b, obs, need=need)[0] < need
    t = (b - a)[blk, :2].mean(axis=0)
    across = np.array([-t[1], t[0], 0.0]) / np.hypot(t[0], t[1])
    off = m.way[:, 1] - (a + s1 * (b - a))
    np.testing.assert_allclose(np.abs(off @ across), d_shift, atol=1e-9)
    np.testing.assert_allclose(np.abs(off).sum(axis=1), np.abs(d_shift * across).sum(), atol=1e-9)
    np.testing.assert_allclose(m.way[:, 2] - (a + s2 * (b - a)), off, atol=1e-9)
    # every leg one trapezoid for all: the relative motion of two drones of one side is, leg
    # by leg, the synchronised lines' (the shift cancels)
    assert (m.na == m.na[0]).all() and (m.nc == m.nc[0]).all()
    left = np.nonzero(off[:, 0] < 0)[0]
    right = np.nonzero(off[:, 0] > 0)[0]
    assert left.size and right.size
    for side in (left, right):
        i, k = side[0], side[-1]
        for leg, (u0, u1) in enumerate(((0.0, s1), (s1, s2), (s2, 1.0))):
            rel = m.way[i, leg : leg + 2] - m.way[k, leg : leg + 2]
            want = [(a[i] - a[k]) + u * ((b[i] - a[i]) - (b[k] - a[k])) for u in (u0, u1)]
            np.testing.assert_allclose(rel, want, atol=1e-9)
    # continuous time, an independent evaluation: every pair, the tower's clearance
    ex, pair, clr = _dense_pairs_and_clearance(m, tr.duration, obs)
    np.testing.assert_allclose(ex[-1], b, atol=1e-9)
    assert pair >= lim.min_distance
    assert clr >= lim.min_clearance
    # and the samples the show flies are that motion
    k = np.arange(tr.samples.shape[0])
    np.testing.assert_allclose(st.sample_exact(m, np.arange(m.n), k * tr.dt), tr.samples,
                               atol=1e-9)  # fmt: skip


def test_a_landing_past_the_tower_flies_layers_with_the_level_flight_parted():
    show = _show()
    lim, obs = show.spec.limits, show.obstacles
    _, ball = _wall_and_ball(show)
    tr = layers.normal_layers(ball, show.standby, lim, obs)
    assert tr.ok and tr.method == "layered"
    # the unparted directions found no level (the tower crosses every level flight)
    plain = [r for r in tr.info["tried"] if not r.get("parted")]
    assert plain and all(r.get("failed") == "some drone found no level" for r in plain)
    assert "parted" in tr.info["phases"] or "sides apart" in tr.info["phases"]
    ex, pair, clr = _dense_pairs_and_clearance(tr.motions, tr.duration, obs)
    np.testing.assert_allclose(ex[-1], show.standby, atol=1e-9)
    assert pair >= lim.min_distance
    assert clr >= lim.min_clearance


@pytest.mark.slow  # about 4 s: the whole show planned, timed and checked
def test_the_show_past_the_tower_is_timed_near_its_bound_and_passes_the_check():
    from skyform.safety.check import Limits, check_show
    from skyform.show import plan_show, time_show

    show = _show()
    res = plan_show(show)
    scenes = {r["name"]: r for r in res.scenes}
    for name in ("ball", "landing"):
        rec = scenes[name]
        assert rec["method"] != "planned" and rec["timed_dt"] > 0
        assert rec["bound_s"] <= rec["duration_s"] <= 1.3 * rec["bound_s"] + 10.0
    timed = time_show(res)
    lim = show.spec.limits
    report = check_show(timed, res.setup.obstacles, Limits.from_scenario(lim))
    assert report.safe, [c.name for c in report.failed()]
    # the flown curve itself, sampled densely over the landing: every pair and the tower
    t0, t1 = timed.segment("scene:landing") or (0.0, timed.duration)
    p = timed.at(np.linspace(t0, t1, 1500))
    i, j = np.triu_indices(show.n, 1)
    assert min(float(curve.norm(q[i] - q[j]).min()) for q in p) >= lim.min_distance - 1e-6
    assert clearance(p.reshape(-1, 3), show.obstacles).min() >= lim.min_clearance - 1e-6


@pytest.mark.parametrize("blocked", [False, True])
def test_part_ways_refuses_solids_too_close_together_or_none_in_the_way(blocked):
    from skyform.geometry.obstacles import Cylinder
    from skyform.scenario.model import ObstacleArrays

    a = np.array([[0.0, -20, 20], [3, -20, 20]])
    b = a + np.array([0.0, 40, 0])
    # two posts, each in one line's way, 3 m apart (no room to part between them); or none in
    # the way at all
    posts = [Cylinder(0.0, 0.0, 1.0, 60.0), Cylinder(3.0, 0.0, 1.0, 60.0)]
    if not blocked:
        posts = [Cylinder(50.0, 0.0, 1.0, 60.0)]
    way, off, info = layers.part_ways(a, b, np.ones(2, bool), ObstacleArrays.of(posts), 0.25, 2.0)
    assert way is None and off is None
    want = "two solids too close across the lines to part between them"
    assert info["failed"] == (want if blocked else "no solid blocks the lines")


def test_lines_parted_around_two_towers_hand_computed_and_in_continuous_time():
    # a row of 21 drones 3 m apart along x flies 40 m along +y past two towers of radius 2 at
    # x = -15 and x = +15: the lines at x = -15 and +15 run through them. Across p = (-1, 0)
    # (the left of +y) the towers sit at q = +15 (west) and -15 (east); D = 2 + 0.25 + 0.5 =
    # 2.75 m. Shifts across p: beyond the towers -D and +D; between them linear in the offset,
    # from +D at one axis to -D at the other, so a line at x = 0 stays put and every shifted
    # line lies at least D from both axes
    from skyform.geometry.obstacles import Cylinder
    from skyform.scenario.model import Limits, ObstacleArrays

    lim = Limits(min_clearance=0.2)
    towers = ObstacleArrays.of([Cylinder(-15.0, 0.0, 2.0, 60.0), Cylinder(15.0, 0.0, 2.0, 60.0)])
    x = np.arange(-30.0, 31.0, 3.0)
    a = np.column_stack([x, np.full(x.size, -20.0), np.full(x.size, 20.0)])
    b = a + np.array([0.0, 40.0, 0.0])
    need = lim.min_clearance + st.MARGIN
    way, off, info = layers.part_ways(a, b, np.ones(x.size, bool), towers, need, 2.0)
    assert way is not None
    d = 2.0 + need + layers.PART_MARGIN
    assert info["shift_m"] == [pytest.approx(d, abs=1e-3)] * 2
    w = -x  # offsets across p
    # (a line through an axis goes to the side of +p, as with one solid)
    want = np.where(w < -15, -d, np.where(w >= 15, d, d - 2 * d * (w - (-15)) / 30))
    # across p = (-1, 0): x shifts by -f
    np.testing.assert_allclose(off[:, 0], -want, atol=1e-9)
    np.testing.assert_allclose(off[:, 1:], 0.0, atol=1e-12)
    assert off[x == 0.0, 0] == pytest.approx(0.0, abs=1e-9)
    shifted = x + off[:, 0]
    assert (np.diff(shifted) > 0).all()  # the order across the lines is kept
    assert (np.abs(shifted[:, None] - np.array([-15.0, 15.0])[None]) >= d - 1e-9).all()
    # the whole transition: the parted lines pass the exact checks; independently, dense
    # sampling of the exact motions keeps every pair and the towers' clearance
    tr = layers.parted_lines(a, b, lim, towers)
    assert tr.ok and tr.method == "detour"
    _, pair, clr = _dense_pairs_and_clearance(tr.motions, tr.duration, towers)
    assert pair >= lim.min_distance
    assert clr >= lim.min_clearance
