"""Obstacles that move during the show: the schema, its checks, the check's bound, the planner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyform import ScenarioError
from skyform.geometry.motion import FAR, Motion
from skyform.geometry.obstacles import Cylinder, ObstacleArrays, Prism
from skyform.scenario.load import scenario_from_data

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
