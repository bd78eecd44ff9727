"""The complete escape (ours, skyform.apf.subgoal): the global path by itself against hand-built
layouts, and end to end on the pocket traps, where the local escapes re-enter one minimum."""

import functools
import itertools
import math

import numpy as np
import pytest

from skyform import Cone, Cylinder, load_scenario, plan
from skyform.apf.planner import Planner
from skyform.apf.subgoal import footprints, global_path, segment_clear, subgoal
from skyform.geometry.obstacles import ObstacleArrays, clearance

Z = 5.0


def polyline(start, corners, z=Z, ds=0.02):
    """Dense points along start -> corners (k, 2) at height z, (m, 3)."""
    pts = np.vstack([np.asarray(start, dtype=float)[:2], corners])
    out = []
    for a, b in itertools.pairwise(pts):
        n = max(2, math.ceil(np.linalg.norm(b - a) / ds) + 1)
        t = np.linspace(0, 1, n)[:, None]
        out.append(a + t * (b - a))
    xy = np.vstack(out)
    return np.column_stack([xy, np.full(len(xy), z)])


def length(start, corners):
    pts = np.vstack([np.asarray(start, dtype=float)[:2], corners])
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


def test_free_plane_is_one_straight_leg():
    path = global_path([0, 0, Z], [10, 3, Z], [], z=Z, margin=1.5)
    np.testing.assert_array_equal(path, [[10.0, 3.0]])


def test_a_cylinder_in_the_way_is_passed_clear_and_not_far_round():
    obs = [Cylinder(5, 0, 1, 20)]
    path = global_path([0, 0, Z], [10, 0, Z], obs, z=Z, margin=1.0, clear=0.2)
    np.testing.assert_array_equal(path[-1], [10, 0])
    c = clearance(polyline([0, 0], path), obs)
    assert c.min() > 0.2  # the drone's minimum clearance, by the true geometry
    # no shorter than straight; no longer than around the circle of radius r + margin + a cell
    # (a half circle of radius 2.4 between two straight legs of 2.6 m: 2 * 2.6 + pi * 2.4)
    assert 10.0 < length([0, 0], path) < 2 * 2.6 + math.pi * 2.4


def test_a_gap_narrower_than_two_clearances_is_closed_a_wide_one_open():
    # two cylinders across the path, the gap between them on the line y = 0
    def pair(gap):
        return [Cylinder(5, 1 + gap / 2, 1, 20), Cylinder(5, -1 - gap / 2, 1, 20)]

    narrow = global_path([0, 0, Z], [10, 0, Z], pair(0.3), z=Z, margin=1.0, clear=0.2)
    pts = polyline([0, 0], narrow)
    at = np.abs(pts[:, 0] - 5) < 0.05  # where the path crosses the cylinders' line
    assert (np.abs(pts[at, 1]) > 2.15 + 0.2).all()  # round the outside, not through the gap
    wide = global_path([0, 0, Z], [10, 0, Z], pair(3.0), z=Z, margin=1.0, clear=0.2)
    assert length([0, 0], wide) < 10.5  # through the gap, nearly straight
    assert clearance(polyline([0, 0], wide), pair(3.0)).min() > 0.2


def test_an_enclosed_goal_has_no_path():
    ring = [
        Cylinder(5 + 3 * math.cos(a), 3 * math.sin(a), 1.2, 20) for a in np.arange(8) * np.pi / 4
    ]
    assert global_path([-5, 0, Z], [5, 0, Z], ring, z=Z, margin=1.0) is None
    # above the ring's top the same goal is in plain view
    assert global_path([-5, 0, 25], [5, 0, 25], ring, z=25.0, margin=1.0).tolist() == [[5, 0]]


def test_a_cone_counts_by_its_section_at_the_drone_height():
    cone = [Cone(5, 0, 2, 10)]  # radius 1 at z = 5, 0.2 at z = 9
    fp = footprints(cone, 5.0)
    assert fp.r.tolist() == [1.0]
    assert footprints(cone, 11.0).k == 0
    assert not segment_clear([0, 0], [10, 0], fp, 0.5)
    # 0.5 m beside the axis: 0.3 m from the section at z = 9 (r = 0.2), inside it at z = 5
    assert segment_clear([0, 0.5], [10, 0.5], footprints(cone, 9.0), 0.3 - 1e-9)
    assert not segment_clear([0, 0.5], [10, 0.5], footprints(cone, 9.0), 0.3 + 1e-9)
    assert not segment_clear([0, 0.5], [10, 0.5], fp, 0.0)
    path = global_path([0, 0, 5], [10, 0, 5], cone, z=5.0, margin=0.5, clear=0.2)
    assert clearance(polyline([0, 0], path, z=5.0), cone).min() > 0.2


def test_convex_polygons_are_footprints_too():
    # a prism's footprint (core adds the shape): a 2 x 6 m box across the path, up to 20 m
    box = np.array([[4.0, -3.0], [6.0, -3.0], [6.0, 3.0], [4.0, 3.0]])
    path = global_path([0, 0, Z], [10, 0, Z], [], z=Z, margin=1.0, polygons=[(box, 20.0)])
    pts = polyline([0, 0], path)
    inside = (np.abs(pts[:, 0] - 5) <= 1.2) & (np.abs(pts[:, 1]) <= 3.2)
    assert not inside.any()
    assert global_path([0, 0, 25], [10, 0, 25], [], z=25.0, margin=1.0, polygons=[(box, 20.0)])[
        0
    ].tolist() == [10, 0]


def test_visited_minima_are_avoided_where_there_is_another_way():
    # two equal gaps, 4 m wide, centred at y = +3 and y = -3; a visited minimum in one of them
    wall = [Cylinder(5, y, 1.0, 20) for y in (-6.0, 0.0, 6.0)]

    def crossing(avoid):
        path = global_path(
            [0, 0, Z], [10, 0, Z], wall, z=Z, margin=1.0, avoid=avoid, avoid_radius=2.0
        )
        pts = polyline([0, 0], path)
        assert clearance(pts, wall).min() > 0.2
        return pts[np.abs(pts[:, 0] - 5) < 0.05, 1]  # y where it crosses the wall's line

    y = crossing(None)
    assert ((np.abs(y) > 1.2) & (np.abs(y) < 4.8)).all()  # through a gap
    assert (crossing([[5.0, -3.0]]) > 1.2).all()  # the upper one
    assert (crossing([[5.0, 3.0]]) < -1.2).all()  # the lower one


def test_subgoal_is_none_in_plain_view_and_a_corner_at_the_drone_height_otherwise():
    obs = [Cylinder(5, 0, 1, 20)]
    assert subgoal([0, 5, 3], [10, 5, 3], obs, margin=1.0) is None
    sg = subgoal([0, 0, 3], [10, 0, 3], obs, margin=1.0)
    assert sg.shape == (3,) and sg[2] == 3.0
    assert segment_clear([0, 0], sg, footprints(obs, 3.0), 0.2)
    assert abs(sg[1]) > 1.0  # beside the cylinder, not in front of it


POCKETS = ["pocket-arc3", "pocket-arc5", "pocket-cones"]


def without_subgoal(name):
    s = load_scenario(name)
    return s.model_copy(update={"params": s.params.model_copy(update={"subgoal": False})})


@functools.cache
def trapped_run(name):
    return plan(without_subgoal(name), "improved")


def _trapped(name):
    r = trapped_run(name)
    goal = np.array([30.0, 0.0, 5.0])  # from the file
    assert np.linalg.norm(r.trajectory[-1, 0] - goal) > 10
    assert r.iterations == r.scenario.stop.max_iterations and not r.reached.any()
    # the same minimum over and over: one episode that never ends (the drone never leaves the
    # ball of rho_obs around where it began), detected stuck again at least 20 times
    assert len(r.events) == 1
    (e,) = r.events
    assert e.detections >= 20
    assert e.duration == r.iterations - e.iteration
    pos = np.array([e.position])
    assert np.linalg.norm(r.trajectory[-1, 0] - pos[0]) <= r.params.rho_obs
    # and the straight line to the goal is blocked there (why the local escapes cannot help)
    fp = footprints(r.setup.obstacles, 5.0)
    assert not segment_clear(pos[-1], goal, fp, 0.0)


def test_pocket_traps_todays_improved_method():
    _trapped("pocket-arc3")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pocket-arc5", "pocket-cones"])
def test_pocket_traps_todays_improved_method_slow(name):
    _trapped(name)


@pytest.mark.parametrize("name", POCKETS)
def test_the_subgoal_escape_gets_out_of_the_pocket(name):
    r = plan(load_scenario(name), "improved")
    goal = np.array([30.0, 0.0, 5.0])
    assert np.linalg.norm(r.trajectory[-1, 0] - goal) <= 0.1
    assert r.iterations < 1000
    assert len(r.events) <= 3  # stuck twice in the pocket, then out
    c = clearance(r.trajectory.reshape(-1, 3), r.setup.obstacles)
    assert c.min() > 0.2


def test_the_global_path_from_the_trap_leaves_the_pocket():
    r = trapped_run("pocket-arc3")
    stuck = np.array(r.events[-1].position)
    obs = r.setup.obstacles
    path = global_path(stuck, [30, 0, 5], obs, z=5.0, margin=1.5, clear=0.2)
    pts = polyline(stuck, path)
    assert clearance(pts, obs).min() > 0.2
    # out through the opening (x below the arms' front, 16.75 - 1.6 m) and round an arm's end
    assert pts[:, 0].min() < 15.15
    assert np.abs(pts[:, 1]).max() > 3.0311 + 1.6


def test_the_complete_escape_is_off_for_traditional_and_without_escape():
    s = load_scenario("pocket-arc3")
    assert Planner(s, "traditional").subgoal is None
    no = s.model_copy(update={"params": s.params.model_copy(update={"escape": False})})
    assert Planner(no, "improved").subgoal is None
    assert Planner(s, "improved").subgoal is not None


def test_memory_and_plans_are_bounded():
    pl = Planner(load_scenario("pocket-arc5"), "improved")
    r = pl.run()
    sg = pl.subgoal
    assert r.reached.all()
    assert len(sg.memory[0]) == sum(e.detections for e in r.events)  # every detection remembered
    assert 1 <= sg.plans[0] <= sg.MAX_PLANS
    assert not sg.path  # the phase ended
    np.testing.assert_array_equal(pl.goals[0], r.goals[0])  # the goal is the final goal again


def test_footprints_of_obstacle_arrays_and_lists_agree():
    obs = [Cylinder(1, 2, 1.5, 4), Cone(-3, 0, 2, 8)]
    a, b = footprints(obs, 2.0), footprints(ObstacleArrays.of(obs), 2.0)
    np.testing.assert_array_equal(a.r, b.r)
    np.testing.assert_allclose(a.r, [1.5, 1.5])


# --- compare's seed suites: goals beside an obstacle, followers stuck after their leader arrived

# seed-50 case 4 (seed 0): follower f049's slot lies 0.44 m from a cone (its section at the
# slot's height has radius 3.41 m); the goal-scaled repulsion still holds a drone off it
NEAR_CONE = {"type": "cone", "x": 57.32, "y": 17.35, "radius": 6.188, "height": 23.471}
NEAR_GOAL = [61.16, 17.65, 10.54]


def _near_cone(angle_deg: float, **params):
    from skyform.scenario.load import scenario_from_data

    a = math.radians(angle_deg)
    start = [NEAR_GOAL[0] + 8 * math.cos(a), NEAR_GOAL[1] + 8 * math.sin(a), NEAR_GOAL[2]]
    d = {"name": "near-cone", "drones": [{"start": start, "goal": NEAR_GOAL}],
         "obstacles": [NEAR_CONE], "stop": {"goal_tolerance": 0.1, "max_iterations": 3000},
         "params": params}  # fmt: skip
    return scenario_from_data(d, "near-cone")


def test_the_goal_beside_a_cone_is_really_that_close():
    obs = ObstacleArrays.of([Cone(57.32, 17.35, 6.188, 23.471)])
    c = float(clearance(np.array([NEAR_GOAL]), obs).min())
    assert 0.3 < c < 0.45  # valid (>= 0.2 m), outside the layer's 0.3 m, inside rho_obs


@pytest.mark.parametrize("angle", [0, 90, 180, 270])
def test_a_goal_beside_a_cone_is_reached_by_the_approach(angle):
    r = plan(_near_cone(angle), "improved")
    assert np.linalg.norm(r.trajectory[-1, 0] - np.array(NEAR_GOAL)) <= 0.1
    assert r.iterations < 400
    assert [e.escape for e in r.events] == ["approach"]
    assert clearance(r.trajectory.reshape(-1, 3), r.setup.obstacles).min() >= 0.3 - 1e-6


def test_without_the_complete_escape_the_goal_beside_a_cone_is_never_reached():
    r = plan(_near_cone(0, subgoal=False), "improved")
    assert r.iterations == 3000
    assert np.linalg.norm(r.trajectory[-1, 0] - np.array(NEAR_GOAL)) > 1.0


def _follower_pocket(**params):
    """The pocket-arc3 cylinders in a follower's way, its leader 10 m to the side in the open."""
    from skyform.scenario.load import scenario_from_data

    d = {"name": "follower-pocket", "leader": {"start": [0, 10, 5], "goal": [30, 10, 5]},
         "followers": [{"l": 10, "alpha_deg": 90, "beta_deg": 0}],
         "obstacles": [{"type": "cylinder", "x": 16.75, "y": -3.0311, "radius": 1.6, "height": 20},
                       {"type": "cylinder", "x": 18.5, "y": 0.0, "radius": 1.6, "height": 20},
                       {"type": "cylinder", "x": 16.75, "y": 3.0311, "radius": 1.6, "height": 20}],
         "stop": {"goal_tolerance": 0.1, "max_iterations": 4000}, "params": params}  # fmt: skip
    return scenario_from_data(d, "follower-pocket")


def test_a_follower_left_in_a_pocket_takes_sub_goals_once_its_leader_arrived():
    pl = Planner(_follower_pocket(), "improved")
    had_path = False
    slot = pl._offsets[1].copy()
    while pl.iteration < 1500 and not pl.arrived().all():
        pl.step()
        if 1 in pl.subgoal.path:
            had_path = True
            # the sub-goal reaches the follower through its slot while its leader waits
            np.testing.assert_allclose(pl.goals[1], pl.subgoal.path[1][0])
    assert had_path and pl.subgoal.plans[1] >= 1
    assert pl.arrived().all()
    np.testing.assert_array_equal(pl._offsets[1], slot)  # the slot is restored
    assert pl.subgoal.plans[0] == 0  # the formation leader never needed one


def test_without_the_complete_escape_the_follower_stays_in_the_pocket():
    r = plan(_follower_pocket(subgoal=False), "improved")
    assert r.iterations == 4000 and not r.reached[1]
    assert abs(r.trajectory[-1, 1, 0] - 16.3) < 2.0  # still in the pocket's mouth


def test_no_global_path_for_a_drone_stuck_in_plain_view_of_its_goal():
    """Stuck twice in the same place with the goal in plain view (a crowd holds it, not a solid):
    no plan and none of its plans used; with a cylinder in the way, a path."""
    from skyform.apf.subgoal import SubgoalEscape
    from skyform.core.params import Params

    p = np.array([[0.0, 0.0, Z]])
    final = np.array([[20.0, 0.0, Z]])
    for obstacles, plans in (([], 0), ([Cylinder(10.0, 0.0, 1.0, 10.0)], 1)):
        sg = SubgoalEscape(Params(), final.copy(), np.array([True]), obstacles)
        G = final.copy()
        for _ in range(2):
            sg.update(p, G, [0], [0])
        assert len(sg.memory[0]) == 2
        assert sg.plans[0] == plans
        assert (0 in sg.path) == (plans == 1)
        if plans:
            assert not np.array_equal(G[0], final[0])  # the first corner
