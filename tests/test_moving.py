"""Obstacles that move during the show: the schema, its checks, the check's bound, the planner."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from skyform import ScenarioError, load_scenario, pipeline
from skyform.analysis.suites import suite
from skyform.apf.clock import nominal_clock
from skyform.apf.planner import Planner, plan
from skyform.core import curve
from skyform.core.timed import TimedShow
from skyform.geometry.motion import FAR, Motion
from skyform.geometry.obstacles import Cone, Cylinder, ObstacleArrays, Prism, clearance_to
from skyform.safety.check import check_show
from skyform.scenario.load import scenario_from_data
from skyform.scenario.model import Limits, Scenario

TWO = {
    "drones": [{"start": [0, 0, 5], "goal": [30, 0, 5]}, {"start": [0, 5, 5], "goal": [30, 5, 5]}]
}
MAST = {"type": "cylinder", "radius": 1, "height": 20}


def bad(data) -> ScenarioError:
    with pytest.raises(ScenarioError) as e:
        scenario_from_data(data, "f.yaml")
    line = e.value.line()
    assert "\n" not in line and line.startswith("f.yaml: ")
    return e.value


# --- the schema ---------------------------------------------------------------------------


def test_motion_is_piecewise_linear_and_held_at_the_ends():
    mo = Motion(np.array([2.0, 4.0, 8.0]), np.array([[0.0, 0.0], [2.0, -2.0], [2.0, 6.0]]))
    got = mo.offset([0.0, 2.0, 3.0, 4.0, 6.0, 8.0, 100.0])
    want = [[0, 0], [0, 0], [1, -1], [2, -2], [2, 2], [2, 6], [2, 6]]
    np.testing.assert_allclose(got, want)
    assert mo.speed == pytest.approx(2.0)  # 8 m in 4 s on the second leg
    assert mo.breakpoints().tolist() == [2.0, 4.0, 8.0]


def test_a_scenario_motion_is_offsets_from_the_first_point_and_a_window():
    obs = {**MAST, "motion": {"path": [[1, 15, -20], [11, 15, 20]]}, "active": [3, 9]}
    s = scenario_from_data({**TWO, "obstacles": [obs]}, "f.yaml")
    oa = s.setup().obstacles
    assert (oa.x[0], oa.y[0]) == (15.0, -20.0)  # the packed solid stands at the first point
    mo = oa.motions[0]
    assert mo.window == (3.0, 9.0)
    np.testing.assert_allclose(oa.offsets_at(6.0), [[0.0, 20.0]])  # halfway: (15, 0)
    np.testing.assert_allclose(oa.offsets_at(2.0), [[FAR, FAR]])  # not there yet
    np.testing.assert_allclose(oa.at(6.0).x, [15.0])
    np.testing.assert_allclose(oa.at(6.0).y, [0.0])


def test_a_prism_moves_with_its_vertices():
    p = Prism(((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)), 5.0)
    oa = ObstacleArrays.of([p], (Motion(np.array([0.0, 10.0]), np.array([[0, 0], [10, 0]])),))
    snap = oa.at(5.0)
    np.testing.assert_allclose(snap.poly[:, :2], [[5, 0], [7, 0], [7, 2], [5, 2]])
    from skyform.geometry.obstacles import clearance

    # a point 1 m east of the moved square, at half its height
    assert clearance(np.array([[8.0, 1.0, 2.0]]), snap)[0, 0] == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("obs", "field", "reason"),
    [
        (
            {**MAST, "motion": {"path": [[0, 15, -20], [0, 15, 20]]}},
            "obstacles[0].motion.path",
            "times must increase: point 1 has t = 0 s after t = 0 s",
        ),
        (
            {**MAST, "x": 15, "y": 9, "active": [5, 5]},
            "obstacles[0].active",
            "the window ends (t1 = 5 s) as it starts (t0 = 5 s)",
        ),
        (
            {**MAST, "x": 15, "y": 9, "active": [5, 2]},
            "obstacles[0].active",
            "ends (t1 = 2 s) before it starts",
        ),
        (
            {**MAST, "x": 3, "y": 0, "motion": {"path": [[0, 15, -20], [5, 15, 20]]}},
            "obstacles[0]",
            "differ from its motion.path[0]",
        ),
        ({**MAST, "motion": {"path": []}}, "obstacles[0].motion.path", "at least 1 item"),
        (
            {**MAST, "motion": {"path": [[-1, 15, 0]]}},
            "obstacles[0].motion.path[0][0]",
            "greater than or equal to 0",
        ),
        # passes 1.1 m from drones[0]'s start: 0.1 m from the solid, below min_clearance 0.2
        (
            {**MAST, "motion": {"path": [[0, 1.1, -20], [10, 1.1, 20]]}},
            "obstacles[0].motion",
            "drones[0].start = (0, 0, 5): at t = 5 s the start is closer than 0.2 m",
        ),
        # a window alone: the solid stands on drones[1]'s home (below its start) at some time
        (
            {**MAST, "x": 0.5, "y": 5, "active": [30, 40]},
            "obstacles[0].active",
            "moves onto drones[1].start = (0, 5, 5)",
        ),
    ],
)
def test_bad_motions_are_one_line_naming_the_field(obs, field, reason):
    e = bad({**TWO, "obstacles": [obs]})
    assert e.field == field, e.line()
    assert reason in e.reason, e.line()


def test_a_home_is_checked_against_the_whole_motion():
    # the mast (2 m high) passes 3 m below the start (0, 0, 5), and over the home below it: its
    # edge reaches the home at t = 4.75 s (the home, on the ground, is on its bottom face)
    obs = {
        "type": "cylinder",
        "radius": 1,
        "height": 2,
        "motion": {"path": [[0, 0, -20], [10, 0, 20]]},
    }
    e = bad({**TWO, "obstacles": [obs]})
    assert e.field == "obstacles[0].motion"
    assert "drones[0].start = (0, 0, 0): at t = 4.75 s the home is inside" in e.reason


def test_a_solid_passing_at_a_safe_distance_is_accepted():
    obs = {**MAST, "motion": {"path": [[0, 1.3, -20], [10, 1.3, 20]]}}  # 0.3 m from the start
    s = scenario_from_data({**TWO, "obstacles": [obs]}, "f.yaml")
    assert s.setup().obstacles.moving.tolist() == [True]


def test_static_solids_have_no_motions():
    oa = ObstacleArrays.of([Cylinder(0, 0, 1, 1)])
    assert oa.motions == () and not oa.moving.any() and oa.at(3.0) is oa
    assert math.isinf(Motion(np.zeros(0), np.zeros((0, 2))).window[1])


# --- the check: drone and solid at the same instant -----------------------------------------


def _show(t, pos) -> TimedShow:
    n = pos.shape[1]
    return TimedShow(t, pos, tuple(f"d{i}" for i in range(n)), ("#ffffff",) * n, float(t[-1]))


def _passing_mast(x: float = 3.0) -> ObstacleArrays:
    """A cylinder (r 1 m, 20 m high) on the line x = ``x``, from y = -20 to 20 in 40 s."""
    mo = Motion(np.array([0.0, 40.0]), np.array([[0.0, 0.0], [0.0, 40.0]]))
    return ObstacleArrays.of([Cylinder(x, -20.0, 1.0, 20.0)], (mo,))


def test_a_hovering_drone_and_a_passing_mast_by_hand():
    # the drone hovers at (0, 0, 5); the mast's axis passes 3 m away at t = 20 s: 2 m clearance
    t = np.arange(0.0, 40.01, 0.5)
    pos = np.tile([0.0, 0.0, 5.0], (t.size, 1, 1))
    obs = _passing_mast()
    fail = check_show(_show(t, pos), obs, Limits(min_clearance=2.5))
    c = next(c for c in fail.checks if c.name == "clearance")
    assert not fail.safe and not c.ok and c.obstacle == 0
    assert 2.0 - 1e-3 <= c.worst <= 2.0 and c.time == pytest.approx(20.0, abs=0.1)
    v = [v for v in fail.violations if v.check == "clearance"]
    # too close while |y_mast| < sqrt(3.5^2 - 3^2) = 1.803 m: t in (18.2, 21.8) s
    assert len(v) == 1 and v[0].start <= 18.2 and v[0].end >= 21.8 and v[0].end - v[0].start < 5
    ok = check_show(_show(t, pos), obs, Limits(min_clearance=1.5))
    c = next(c for c in ok.checks if c.name == "clearance")
    assert ok.safe and 2.0 - 0.05 <= c.worst <= 2.0


def test_the_check_sees_the_solid_where_it_is_then():
    # the mast's axis sweeps over the hover point (x = 0): inside while |y| < 1, t in (19, 21)
    t = np.arange(0.0, 40.01, 0.5)
    pos = np.tile([0.0, 0.0, 5.0], (t.size, 1, 1))
    rep = check_show(_show(t, pos), _passing_mast(0.0), Limits())
    assert not rep.safe
    (v,) = [v for v in rep.violations if v.check == "clearance"]
    assert v.worst < 0 and v.start <= 19.0 and v.end >= 21.0 and v.end - v.start <= 3.0
    # a drone that waits 50 m west and flies to the point from t = 22 to 25 s, after the mast's
    # far edge passed it (y = 1 at t = 21 s): safe, the same place at another time
    x = np.where(t < 22, -50.0, np.where(t > 25, 0.0, -50.0 + 50.0 * (t - 22) / 3))
    late = np.stack([x, np.zeros_like(t), np.full_like(t, 5.0)], axis=1)[:, None, :]
    rep = check_show(
        _show(t, late), _passing_mast(0.0), Limits(max_speed_xy=100, max_acceleration=1e3)
    )
    c = next(c for c in rep.checks if c.name == "clearance")
    assert c.ok and c.worst > 0.2, c
    # the mast standing where it starts (y = -20) is never near: a static check sees nothing
    still = check_show(_show(t, pos), [Cylinder(0.0, -20.0, 1.0, 20.0)], Limits())
    assert still.safe


def test_the_bound_agrees_with_a_dense_evaluation():
    """Curved flights past a moving cone (three legs, a window) and a static prism: the check's
    bound is below the clearance at every millisecond (sound) and within 0.05 m of its minimum."""
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 30.0, 61)
    n = 4
    base = np.array([[-15.0, -6.0, 4.0], [-15.0, -2.0, 6.0], [-15.0, 2.0, 3.0], [-15.0, 6.0, 8.0]])
    x = base[None] + np.stack([t, 0.0 * t, 0.0 * t], axis=1)[:, None, :]
    x[..., 1] += 2.0 * np.sin(0.3 * t)[:, None] + rng.normal(0, 0.05, (t.size, n))
    x[..., 2] += np.cos(0.2 * t)[:, None]
    cone = Cone(0.0, -12.0, 3.0, 12.0)
    mo = Motion(np.array([3.0, 12.0, 20.0, 26.0]), np.array([[0, 0], [1, 12], [-2, 16], [0, 24]]),
                (5.0, 24.0))  # fmt: skip
    prism = Prism(((4.0, 9.0), (8.0, 9.0), (8.0, 12.0)), 6.0)
    obs = ObstacleArrays.of([prism, cone], (None, mo))
    show = _show(t, x)
    lim = Limits(min_clearance=0.2, max_speed_xy=100, max_speed_z=100, max_acceleration=1e3)
    rep = check_show(show, obs, lim)
    # the independent evaluation: every millisecond, drone and solid at the same time
    tt = np.arange(0.0, 30.0 + 1e-9, 1e-3)
    seg = np.clip(np.searchsorted(t, tt, side="right") - 1, 0, t.size - 2)
    h = (t[seg + 1] - t[seg])[:, None, None]
    u = ((tt - t[seg]) / (t[seg + 1] - t[seg]))[:, None, None]
    v = show.curve_velocities()
    p = curve.hermite(x[seg], x[seg + 1], v[seg], v[seg + 1], h, u)  # (T, n, 3)
    rel = p.copy()
    rel[..., :2] -= mo.offset(tt)[:, None, :]
    present = mo.active(tt)
    c_cone = clearance_to(rel.reshape(-1, 3), obs, np.ones(rel.shape[0] * n, np.int64))
    c_cone = np.where(present[:, None], c_cone.reshape(-1, n), np.inf)
    c_prism = clearance_to(p.reshape(-1, 3), obs, np.zeros(p.shape[0] * n, np.int64))
    dense = min(float(c_cone.min()), float(c_prism.reshape(-1, n).min()))
    c = next(c for c in rep.checks if c.name == "clearance")
    assert c.worst <= dense + 1e-9
    assert dense - c.worst <= 0.05, (dense, c.worst)
    # per moving-solid violation interval: the dense evaluation is too close inside it
    for viol in rep.violations:
        if viol.check == "clearance" and viol.obstacle == 1:
            i = int(viol.drones[0][1:])
            w = (tt >= viol.start) & (tt <= viol.end)
            assert viol.worst <= c_cone[w, i].min() + 1e-9
    # and it was a close call: the cone comes within a few metres of some drone
    assert float(c_cone.min()) < 3.0


# --- the planner and the mast example --------------------------------------------------------

MAST_FILE = Path(__file__).parent.parent / "examples" / "moving-mast.yaml"


def test_the_nominal_clock_by_hand():
    s = scenario_from_data({**TWO, "obstacles": [{**MAST, "x": 15, "y": 30}]}, "f.yaml")
    tau = nominal_clock(s, 2000)
    # t0 = 2 x 1 s + 5 m / 1.5 m/s + 1.5 / 4 s + 3 s; then 0.5 x 4 m/s^2 up to 0.97 x 3 m/s
    t0 = 2.0 + 5.0 / 1.5 + 1.5 / 4.0 + 3.0
    assert tau[0] == pytest.approx(t0)
    v, a = 0.97 * 3.0, 2.0
    assert tau[10] - t0 == pytest.approx(math.sqrt(2 * 1.0 / a))  # 1 m, still accelerating
    ramp = v * v / (2 * a)
    assert tau[1000] - t0 == pytest.approx(v / a + (100.0 - ramp) / v)


def test_the_planner_sees_the_solid_where_it_will_be():
    s = load_scenario(MAST_FILE)
    pl = Planner(s)
    assert pl.clock is not None
    pl.iteration = 400
    pl.place_obstacles()
    t = pl.clock[401]
    want_y = -18.0 + 1.0 * t  # the mast sails north at 1 m/s from y = -18 at t = 0
    assert pl._geo[1][0, 1] == pytest.approx(want_y)
    np.testing.assert_allclose(pl.obstacles_now().y, [want_y])


def test_the_mast_example_passes_and_a_plan_that_ignores_the_motion_fails():
    s = load_scenario(MAST_FILE)
    result = plan(s)
    assert result.reached.all()
    flight = pipeline.fly(result)
    assert flight.report.safe, flight.report.summary_lines()
    # the same scenario with the mast standing where it starts (y = -18, beside the drones)
    data = s.to_dict()
    (mast,) = data["obstacles"]
    x0, y0 = mast["motion"]["path"][0][1:]
    still = {k: v for k, v in mast.items() if k != "motion"} | {"x": x0, "y": y0}
    ignorant = plan(Scenario.model_validate({**data, "obstacles": [still]}))
    show = pipeline.time_plan(ignorant)
    assert check_show(show, ignorant.setup.obstacles, s.limits).safe  # against what it assumed
    real = check_show(show, result.setup.obstacles, s.limits)  # against the moving mast
    assert not real.safe
    assert any(v.check == "clearance" and v.worst < 0 for v in real.violations)


@pytest.mark.slow
def test_moving_10_every_case_passes_check_with_every_drone_arriving():
    for scn in suite("moving-10", 10, 0):
        m = scn.setup().obstacles.moving.sum()
        assert 1 <= m <= 3
        result = plan(scn)
        assert result.reached.all(), scn.name
        flight = pipeline.fly(result)
        assert flight.report.safe, (scn.name, flight.report.summary_lines())
        assert flight.show.info["method"] == "clocked"


@pytest.mark.slow
def test_the_viewer_draws_the_mast_where_it_is_at_each_frame():
    pytest.importorskip("plotly")
    from skyform.viz.viewer import build_figure, viewer_times

    s = load_scenario(MAST_FILE)
    result = plan(s)
    show = pipeline.time_plan(result)
    fig, _ = build_figure(result, show=show, max_frames=20)
    t = viewer_times(show.duration, show.n_samples, 20)
    (mesh,) = [d for d in fig.data if type(d).__name__ == "Mesh3d"]
    for k in (0, 7, 19):
        solid = fig.frames[k].data[-1]
        y_axis = -18.0 + min(max(t[k], 0.0), 40.0)  # the mast's axis at the frame's time
        # the mesh's ring is symmetric about the axis: its mean y is the axis's y
        assert float(np.mean(solid.y)) == pytest.approx(y_axis, abs=1e-3)
        assert float(np.mean(solid.x)) == pytest.approx(0.0, abs=1e-3)
    assert float(np.mean(mesh.y)) == pytest.approx(-18.0 + min(t[0], 40.0), abs=1e-3)


def test_the_plans_own_verdict_sees_the_solid_on_the_plans_clock():
    # frames of a drone hovering at (0, 0, 5), one per 0.1 s; the mast's axis 3 m away at 20 s
    from skyform.safety.moving import plan_clearance

    clock = np.arange(0.0, 40.0001, 0.1)
    traj = np.tile([0.0, 0.0, 5.0], (clock.size, 1, 1))
    c, drone, obstacle, frame = plan_clearance(traj, clock, _passing_mast())
    assert (drone, obstacle) == (0, 0) and clock[frame] == pytest.approx(20.0, abs=0.11)
    assert 2.0 - 0.05 <= c <= 2.0  # the chord bound of a 0.1 m relative step: within L / 2
    # a breakpoint inside the segments: the bound loses at most the solid's step
    mo = Motion(np.array([0.05, 40.05]), np.array([[0.0, 0.0], [0.0, 40.0]]))
    obs = ObstacleArrays.of([Cylinder(3.0, -20.0, 1.0, 20.0)], (mo,))
    c2, *_ = plan_clearance(traj, clock, obs)
    assert 2.0 - 0.2 <= c2 <= 2.0
    # and the mast plan's metrics judge it so: safe, and the worst clearance is the mast's
    result = plan(load_scenario(MAST_FILE))
    m = result.metrics
    assert m["safe"] and m["worst_clearance"][1] == 0
    assert m["min_clearance_continuous_m"] <= m["min_obstacle_clearance_m"] + 1e-9


def test_a_show_file_refuses_a_solid_that_moves_onto_a_home(tmp_path):
    import yaml

    from cli_helpers import in_process

    data = yaml.safe_load((MAST_FILE.parent / "show-hello.yaml").read_text())
    # the homes are a 10 x 10 grid 3 m apart around (40, -45): the mast sails over home 0
    data["obstacles"] = [{**MAST, "motion": {"path": [[0, 26.5, -80], [60, 26.5, 0]]}}]
    f = tmp_path / "show.yaml"
    f.write_text(yaml.safe_dump(data))
    r = in_process("run", str(f), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and r.stdout == ""
    (line,) = r.stderr.splitlines()
    assert line.startswith(f"skyform: error: {f}: obstacles[0].motion: this cylinder moves onto ")
    assert "the home is inside its solid" in line
    assert not (tmp_path / "out").exists()
