"""Local minima: detection, counting, the Type 1 escape, the Type 2 weighting, their safety."""

import itertools

import numpy as np
import pytest

from skyform import Planner, load_scenario, plan
from skyform.apf.metrics import separation_series
from skyform.apf.minima import TYPE_DRONES, keep_clear_drones, keep_clear_obstacles, weighted_add
from skyform.geometry.obstacles import clearance
from skyform.scenario.load import scenario_from_data


def with_params(scn, **kw):
    return scn.model_copy(update={"params": scn.params.model_copy(update=kw)})


@pytest.mark.parametrize("name", ["trap-type1", "trap-type2"])
def test_traditional_stalls_improved_arrives(name):
    scn = load_scenario(name)
    t = plan(scn, "traditional")
    i = plan(scn, "improved")
    assert t.metrics["local_minima"] >= 1 and t.metrics["reachability"] < 1
    assert i.metrics["reachability"] == 1.0
    # the traditional drone never escapes: counted once, not once per stuck iteration
    assert t.metrics["local_minima"] == 1
    assert t.iterations == scn.stop.max_iterations


@pytest.mark.parametrize("name", ["trap-type1", "trap-type2"])
@pytest.mark.parametrize("method", ["traditional", "improved"])
def test_escape_never_drives_into_an_obstacle(name, method):
    r = plan(load_scenario(name), method)
    c = clearance(r.trajectory.reshape(-1, 3), r.setup.obstacles)
    assert c.min() > 0.3  # true 3D clearance along the whole path


def test_event_classification_and_contents():
    r1 = plan(load_scenario("trap-type1"), "improved")
    (e,) = r1.events
    assert e.type == 1 and e.obstacles == (0,) and e.escape == "tangent-left"
    # it stalled on the line in front of the cylinder, within rho_obs of its surface
    x, y, z = e.position
    assert y == 0.0 and z == 5.0 and 15 - 2 - 3 <= x < 15 - 2
    # Type 2: the weighting alone is tried first; stuck again at the same gap, the tangent is
    # added; both detections are one episode (the drone never left the gap's neighbourhood)
    pl = Planner(load_scenario("trap-type2"), "improved")
    while not pl.events and pl.iteration < 1000:
        pl.step()
    (first,) = pl.events
    assert first.type == 2 and first.obstacles == (0, 1) and first.escape == "weighted"
    r2 = plan(load_scenario("trap-type2"), "improved")
    (e2,) = r2.events
    assert e2.type == 2 and e2.obstacles == (0, 1) and e2.detections == 2
    assert e2.escape.startswith("weighted+tangent")
    assert r2.metrics["local_minima_by_type"] == {"0": 0, "1": 0, "2": 1, "3": 0}


def test_type1_escape_force_by_hand():
    """During the escape the force gains |F_obs| along the horizontal line of sight to the axis
    turned by theta = arcsin(r / distance-to-axis) to the left (the goal was dead ahead: a tie)."""
    import reference as ref

    pl = Planner(load_scenario("trap-type1"), "improved")
    while not pl.events and pl.iteration < 1000:
        pl.step()
    assert pl.events, "no stall"
    esc = pl.force_parts().escape
    p, g = pl.p[0].tolist(), [30.0, 0.0, 5.0]
    cx, cy = 15.0 - p[0], 0.0 - p[1]
    d_axis = np.hypot(cx, cy)
    theta = np.arcsin(2.0 / d_axis)
    rho = ref.rho_cylinder(p, 15, 0, 2, 20)
    f_obs = ref.f_obs_improved(
        rho,
        ref.grad_rho(p, 15, 0, 2, 20, False),
        ref.rho_goal(p, g),
        ref.grad_rho_goal(p, g),
        10,
        3,
        0.7,
    )
    mag = np.linalg.norm(f_obs)
    ux, uy = cx / d_axis, cy / d_axis
    e = [np.cos(theta) * ux - np.sin(theta) * uy, np.sin(theta) * ux + np.cos(theta) * uy, 0]
    np.testing.assert_allclose(esc[0], mag * np.array(e), rtol=1e-9, atol=1e-9)


def test_type1_uses_the_cone_radius_at_height():
    scn = scenario_from_data(
        {
            "drones": [{"start": [0, 0, 2], "goal": [30, 0, 2]}],
            "obstacles": [{"type": "cone", "x": 15, "y": 0, "radius": 4, "height": 40}],
        }
    )
    pl = Planner(scn, "improved")
    while not pl.events and pl.iteration < 1000:
        pl.step()
    assert pl.events, "no stall"
    add = pl.force_parts().escape[0]
    x, y, z = pl.p[0]
    r_here = 4 * (40 - z) / 40  # the cone's radius at the drone's height
    theta = np.arcsin(r_here / np.hypot(15 - x, y))
    assert np.arctan2(add[1], add[0]) - np.arctan2(-y, 15 - x) == pytest.approx(theta)
    assert add[2] == 0.0  # the escape is horizontal
    assert plan(scn, "improved").reached.all()
    assert not plan(scn, "traditional").reached.any()


def test_type2_weights_by_hand():
    """Weights 1/rho normalised: obstacles at rho = 1 and 3 get 3/4 and 1/4."""
    rho = np.array([1.0, 3.0])
    f_obs = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    out = np.array([5.0, 5.0, 0.0])  # plain force: includes the plain sum (1, 2, 0)
    weighted_add(rho, f_obs, 3.0, out)
    np.testing.assert_allclose(out, [5 - 1 + 0.75, 5 - 2 + 0.5, 0])


def test_paper_detection_threshold():
    """|U(t+1) - U(t)| < U_min flags a drone held still by the balance of forces; a drone
    flying freely changes U by about d * rho_g, far above the default U_min."""
    t = plan(load_scenario("goal-near-obstacle"), "traditional")
    (e,) = t.events
    assert e.type == 1 and e.escape == "none"
    # a free flight of 10 m has no event at all
    free = scenario_from_data({"drones": [{"start": [0, 0, 5], "goal": [10, 0, 5]}]})
    assert plan(free, "traditional").events == []


def test_oscillation_is_detected_without_the_u_test():
    # With U_min tiny, the paper's test never fires; the oscillation test still catches the stall.
    scn = with_params(load_scenario("trap-type1"), u_min=1e-300)
    r = plan(scn, "traditional")
    assert len(r.events) == 1


def test_switches_tell_which_part_earns_what():
    t1 = load_scenario("trap-type1")
    assert not plan(with_params(t1, escape=False), "improved").reached.any()
    t2 = load_scenario("trap-type2")
    assert not plan(with_params(t2, weighted=False), "improved").reached.any()
    # on the traditional repulsion the weighting alone gets the drone through the gap
    r = plan(with_params(t2, goal_scaled=False, escape=False), "improved")
    assert r.reached.all() and [e.escape for e in r.events] == ["weighted"]


def test_head_on_drones_keep_right():
    scn = scenario_from_data(
        {
            "drones": [
                {"start": [0, 0, 5], "goal": [20, 0, 5]},
                {"start": [20, 0, 5], "goal": [0, 0, 5]},
            ],
            "stop": {"max_iterations": 2000},
            "params": {"safety": False},  # the minima code alone (the layer keeps right itself)
        }
    )
    t = plan(scn, "traditional")
    i = plan(scn, "improved")
    assert not t.reached.any() and {e.type for e in t.events} == {TYPE_DRONES}
    assert i.reached.all()
    assert {e.escape for e in i.events} == {"keep-right"}
    # they pass to each other's right: drone 0 (flying +x) goes to -y
    assert i.trajectory[:, 0, 1].min() < -0.5
    assert separation_series(i).min() > 0.5


def test_followers_keeping_pace_are_not_stuck():
    r = plan(load_scenario("seed-triangle"), "improved")
    assert r.metrics["local_minima"] == 0


def test_events_are_written(tmp_path):
    from skyform import load_result, save_result

    r = plan(load_scenario("trap-type2"), "improved")
    save_result(r, tmp_path / "R")
    lines = (tmp_path / "R" / "events.csv").read_text().splitlines()
    assert lines[0] == "iteration,drone,name,x,y,z,type,obstacles,escape,duration,detections"
    assert len(lines) == 1 + len(r.events)
    assert load_result(tmp_path / "R").events == r.events


LID = {
    "drones": [{"start": [0, 0, 12], "goal": [20, 0, 8]}],
    "obstacles": [{"type": "cylinder", "x": 10, "y": 0, "radius": 3, "height": 10.5}],
}


@pytest.mark.parametrize("method", ["traditional", "improved"])
def test_guard_keeps_drones_out_of_the_blind_spot_above_a_lid(method):
    """The paper's distance is infinite above a top, so a drone descending across a lid meets no
    repulsion and cuts into it; the guard (ours) makes it slide across instead."""
    blind = plan(scenario_from_data({**LID, "params": {"guard": False, "safety": False}}), method)
    assert blind.metrics["min_obstacle_clearance_m"] < 0  # the paper's model alone goes in
    r = plan(scenario_from_data({**LID, "params": {"safety": False}}), method)  # the guard alone
    c = clearance(r.trajectory.reshape(-1, 3), r.setup.obstacles)
    assert c.min() > 0
    assert r.metrics["guard_stops"] > 0 and r.reached.all()


def test_guard_keeps_drones_above_the_ground():
    d = {
        "drones": [
            {"start": [0, 0, 0.2], "goal": [10, 0, 0.0]},
            {"start": [0, 0, 2.0], "goal": [10, 0, 3.2]},
        ],
        "limits": {"min_distance": 1.5},  # the starts are 1.8 m apart
    }
    free = plan(scenario_from_data({**d, "params": {"guard": False, "safety": False}}), "improved")
    assert free.metrics["min_altitude_m"] < 0  # the repulsion from above pushes it underground
    r = plan(scenario_from_data({**d, "params": {"safety": False}}), "improved")  # the guard alone
    assert r.trajectory[..., 2].min() == 0.0 and r.reached.all()


def test_escape_does_not_push_toward_another_obstacle_or_drone():
    """keep_clear_* remove the parts of an escape force that point at another obstacle within
    rho_obs or at a drone within rho_rep, and leaves the rest."""
    rho = np.array([1.0, 2.0])
    grad = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # obstacle 1 lies toward -y
    add = np.array([3.0, -4.0, 0.0])
    keep_clear_obstacles(add, rho, grad, 0, 3.0)
    np.testing.assert_allclose(add, [3.0, 0.0, 0.0])  # the -y part (into obstacle 1) is gone
    # the obstacle escaped around is exempt (the tangent leans toward it); obstacle 0, toward
    # +x, is now the other one
    add = np.array([3.0, -4.0, 0.0])
    keep_clear_obstacles(add, rho, grad, 1, 3.0)
    np.testing.assert_allclose(add, [0.0, -4.0, 0.0])
    # and a drone within rho_rep: the part toward it goes, the rest stays
    P = np.array([[10.0, 0.0, 5.0], [12.0, 0.0, 5.0]])
    add = np.array([3.0, -4.0, 0.0])
    keep_clear_drones(add, 0, P, np.array([1]), np.array([2.0]), 1)
    np.testing.assert_allclose(add, [0.0, -4.0, 0.0])


FOLLOWER_TRAP = {
    # the second drone's slot (6 m to the left of the formation leader) runs into a cylinder
    "leader": {"start": [0, 0, 5], "goal": [40, 0, 5]},
    "followers": [{"l": 6, "alpha_deg": -90}, {"l": 4}],
    "obstacles": [{"type": "cylinder", "x": 30, "y": 6, "radius": 2, "height": 20}],
    "stop": {"max_iterations": 3000},
}


def test_a_follower_stuck_for_good_is_one_episode():
    """Traditional: the follower is detected stuck again and again behind the cylinder (its
    goal moves, then rests beyond it) and never gets out: one event, open to the end of the plan,
    however many detections; the improved method escapes it with one tangent episode."""
    t = plan(scenario_from_data(FOLLOWER_TRAP), "traditional")
    assert not t.reached[1] and t.reached[[0, 2]].all()
    (e,) = t.events
    assert e.drone == 1 and e.type == 1 and e.escape == "none"
    assert e.detections > 1  # re-detected, still one episode
    assert e.duration == t.iterations - e.iteration
    # it never left the ball of rho_obs around where the episode began
    d = np.linalg.norm(t.trajectory[e.iteration :, 1] - np.array(e.position), axis=1)
    assert d.max() <= t.params.rho_obs
    i = plan(scenario_from_data(FOLLOWER_TRAP), "improved")
    assert i.reached.all()
    (e,) = i.events
    assert e.drone == 1 and e.escape == "tangent-left" and 0 < e.duration < i.iterations


def test_an_episode_ends_on_progress_and_records_its_duration():
    r = plan(load_scenario("trap-type1"), "improved")
    (e,) = r.events
    # it ended when the drone left the ball of rho_obs around where it got stuck
    d = np.linalg.norm(r.trajectory[:, 0] - np.array(e.position), axis=1)
    left = e.iteration + int(np.argmax(d[e.iteration :] > r.params.rho_obs))
    assert e.duration == left - e.iteration > 0


def test_a_follower_creeping_at_its_slot_is_one_episode():
    """The compare suite's seed-10x5 case 0 (seed 0), traditional: follower f007 is stuck from
    iteration 435 to the end, creeping about 0.15 m, touching its slot's tolerance and stuck
    again every few iterations. It never leaves the ball around where it got stuck: one
    episode, open to the end of the plan."""
    from skyform.analysis.suites import generate

    r = plan(generate("seed-10x5", 0, 0), "traditional")
    i = r.names.index("f007")
    mine = [e for e in r.events if e.drone == i]
    assert len(mine) == 1
    (e,) = mine
    assert e.iteration == 435 and e.detections > 100
    assert e.duration == r.iterations - e.iteration
    d = np.linalg.norm(r.trajectory[e.iteration :, i] - np.array(e.position), axis=1)
    assert d.max() <= r.params.rho_obs
    # every drone's episodes: each later one begins after the drone left the ball of the
    # previous one (or that one ended on arrival and the drone left the ball before the next)
    for k in range(r.setup.starts.shape[0]):
        es = [e for e in r.events if e.drone == k]
        for a, b in itertools.pairwise(es):
            d = np.linalg.norm(
                r.trajectory[a.iteration : b.iteration + 1, k] - np.array(a.position), axis=1
            )
            assert d.max() > r.params.rho_obs


def test_episode_merge_rule_by_hand():
    """Two detections of drone 0 at iterations 2 and 6, the first ended (arrival) at 3: the
    drone stays within the ball (radius 1) around where it began, so one episode from 2 to the
    end with both detections; drone 1 leaves its ball between its two: two episodes."""
    from skyform.apf.minima import E_DET, E_DRONE, E_DUR, E_ESC, E_IT, E_TYPE, MinimaState

    ms = MinimaState(2, 1)
    rows = [(2, 0, 1, 0, 1, 1), (6, 0, 1, 4, -1, 2), (1, 1, 2, 0, 2, 1), (7, 1, 2, 0, 1, 1)]
    for r, (it, d, typ, esc, dur, det) in enumerate(rows):
        ms.ev_int[r, [E_IT, E_DRONE, E_TYPE, E_ESC, E_DUR, E_DET]] = it, d, typ, esc, dur, det
    ms.ev_pos[2] = (10.0, 0.0, 0.0)
    ms.count[0] = 4
    traj = np.zeros((11, 2, 3))
    traj[:, 0, 0] = np.linspace(0.0, 0.9, 11)  # drone 0 creeps 0.9 m: inside the ball
    traj[:, 1, 0] = 10.0
    traj[4, 1, 0] = 11.5  # drone 1 leaves its ball at iteration 4
    merged = ms.events(10, traj, 1.0)
    assert [(e.drone, e.iteration, e.duration, e.detections) for e in merged] == [
        (0, 2, 8, 3),
        (1, 1, 2, 1),
        (1, 7, 1, 1),
    ]
    assert merged[0].escape == ms.events(10)[1].escape  # escapes joined
    assert len(ms.events(10)) == 4  # without the trajectory: the raw table


def test_paper_only_is_the_papers_loop():
    """paper_only: the improved method with the paper's two escapes and none of ours. On the
    Type 2 trap the weighting alone never gets the drone through (the tangent escalation is
    ours); head-on drones have no keep-right; the guard does not act."""
    po = with_params(load_scenario("trap-type2"), paper_only=True)
    r = plan(po, "improved")
    assert not r.reached.any()
    (e,) = r.events
    assert e.escape == "weighted" and e.detections > 1
    assert plan(load_scenario("trap-type2"), "improved").reached.all()
    # the Type 1 escape is the paper's: unchanged
    t1 = plan(with_params(load_scenario("trap-type1"), paper_only=True), "improved")
    assert t1.reached.all() and [ev.escape for ev in t1.events] == ["tangent-left"]
    heads = {
        "drones": [
            {"start": [0, 0, 5], "goal": [20, 0, 5]},
            {"start": [20, 0, 5], "goal": [0, 0, 5]},
        ],
        "stop": {"max_iterations": 2000},
        "params": {"paper_only": True},
    }
    h = plan(scenario_from_data(heads), "improved")
    assert not h.reached.any() and {ev.escape for ev in h.events} == {"none"}
    lid = plan(scenario_from_data({**LID, "params": {"paper_only": True}}), "improved")
    assert lid.metrics["guard_stops"] == 0 and lid.metrics["min_obstacle_clearance_m"] < 0


def test_no_underflow_step_next_to_the_goal():
    """With m = 4 a drone 2e-82 m from its goal feels F_att ~ 1e-246: the dot product of force
    and direction to the goal underflows to 0. It must land on its goal and stay, not step d
    away and back."""
    d = {
        "drones": [
            {"start": [2e-82, 0, 5], "goal": [0, 0, 5]},
            {"start": [0, 10, 5], "goal": [20, 10, 5]},  # keeps the plan running
        ],
        "params": {"m": 4},
    }
    pl = Planner(scenario_from_data(d), "improved")
    for _ in range(5):
        pl.step()
        assert np.linalg.norm(pl.p[0] - [0, 0, 5]) <= 2e-82
    assert pl.path_length[0] <= 2e-82


def test_catch_up_lets_a_follower_that_fell_behind_close_in():
    """Ours: a follower far behind its moving slot may step up to catch_up d (its extra length
    rising by at most catch_up_rate d per iteration, tests/test_formation.py); with catch_up 1
    (off) or under paper_only it steps d and trails its slot for most of the flight."""
    d = {
        "leader": {"start": [0, 0, 5], "goal": [60, 0, 5]},
        "followers": [{"l": 4, "start": [-30, 0, 5]}],
        "stop": {"max_iterations": 4000},
    }
    runs = {}
    # "off" without the safety layer too: it is compared iteration for iteration with the bare
    # loop of paper_only (the layer, on by default, nudges the follower's steps)
    for name, prm in (("off", {"safety": False, "catch_up": 1.0}), ("on", {"catch_up": 3.0}),
                      ("paper", {"catch_up": 3.0, "paper_only": True})):  # fmt: skip
        r = plan(scenario_from_data({**d, "params": prm}))
        assert r.reached.all()
        steps = np.linalg.norm(np.diff(r.trajectory[:, 1], axis=0), axis=1)
        runs[name] = (int(np.argmax(r.distance_to_goal()[:, 1] < 3.5)), steps.max())
    assert runs["off"][1] <= 0.1 + 1e-12 and runs["paper"][1] <= 0.1 + 1e-12
    assert 0.1 < runs["on"][1] <= 0.3 + 1e-12
    assert runs["on"][0] < runs["off"][0] / 1.5  # in its slot's neighbourhood far sooner
    assert runs["paper"][0] == runs["off"][0]


def test_goal_in_sight_by_hand():
    """A segment passing a cylinder (r = 1 m, axis at the origin) at 1.5 m from its axis keeps
    0.5 m from it: in sight for a clearance of 0.3 m or 0.44 m, not for 0.51 m (the samples,
    0.1 m apart, must clear it by half their spacing more); through it, never; over its lid
    (h = 4 m) at z = 4.4 m, 0.4 m."""
    from skyform.apf.minima import goal_in_sight
    from skyform.geometry.obstacles import Cylinder, ObstacleArrays

    oi, of, poly = ObstacleArrays.of([Cylinder(0.0, 0.0, 1.0, 4.0)]).table

    def sight(a, b, clear):
        return goal_in_sight(oi, of, poly, *a, *b, clear, 0.1)

    assert sight((-3, 1.5, 2), (3, 1.5, 2), 0.3) and sight((-3, 1.5, 2), (3, 1.5, 2), 0.44)
    assert not sight((-3, 1.5, 2), (3, 1.5, 2), 0.51)
    assert not sight((-3, 0, 2), (3, 0, 2), 0.0)
    assert sight((-3, 0, 4.4), (3, 0, 4.4), 0.34) and not sight((-3, 0, 4.4), (3, 0, 4.4), 0.41)
    assert sight((2, 2, 2), (2, 2, 2), 0.3)  # a point: its own clearance
