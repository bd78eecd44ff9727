from importlib import resources

import numpy as np
import pytest
import yaml

from skyform import Planner, load_scenario, plan
from skyform.core.formation import slot_offsets, slots_of
from skyform.scenario.load import scenario_from_data


def test_slot_offsets_by_hand():
    off = slot_offsets([2.0, 4.0], [0.0, 90.0], [0.0, 30.0])
    np.testing.assert_allclose(off[0], [-2, 0, 0], atol=1e-12)
    np.testing.assert_allclose(off[1], [0, -4 * np.cos(np.radians(30)), -2.0], atol=1e-12)
    np.testing.assert_allclose(slots_of([0, 0, 0], off), [[2, 0, 0], [4, 90, 30]], atol=1e-9)


def test_seed_triangle_arrives_in_formation():
    r = plan(load_scenario("seed-triangle"), "improved")
    assert r.reached.all()
    assert r.metrics["reachability"] == 1.0
    assert r.metrics["min_separation_m"] > 1.0
    assert r.metrics["min_obstacle_clearance_m"] > 0
    s = r.setup
    final = r.trajectory[-1]
    # followers sit in their slots behind the formation leader's final position, within tolerance
    np.testing.assert_allclose(final[1:], final[0] + s.offsets[1:], atol=0.2)
    assert r.trajectory.shape == (r.iterations + 1, 6, 3)
    np.testing.assert_array_equal(r.trajectory[0], s.starts)


@pytest.mark.parametrize("method", ["traditional", "improved"])
def test_goal_near_obstacle(method):
    r = plan(load_scenario("goal-near-obstacle"), method)
    final_gap = np.linalg.norm(r.trajectory[-1] - r.goals, axis=1)
    if method == "traditional":
        # the repulsion at the goal outweighs the attraction: it stalls short of the goal
        assert not r.reached[0]
        assert final_gap[0] > 0.5
        assert r.iterations == r.scenario.stop.max_iterations
    else:
        assert r.reached[0]
        assert final_gap[0] < 1e-9
        assert r.iterations < 200


def test_seed_triangle_arrives_at_goals_computed_from_the_file():
    """Independent of the planner's own bookkeeping: the goals come from the YAML text and the
    slot formula (E8) written out here, the arrival from the trajectory."""
    text = (resources.files("skyform.scenario") / "builtin" / "seed-triangle.yaml").read_text(
        "utf-8"
    )
    data = yaml.safe_load(text)
    lead = np.array(data["leader"]["goal"], dtype=float)
    goals = [lead]
    for f in data["followers"]:
        a, b = np.radians(f.get("alpha_deg", 0.0)), np.radians(f.get("beta_deg", 0.0))
        back = np.array([-np.cos(b) * np.cos(a), -np.cos(b) * np.sin(a), -np.sin(b)])
        goals.append(lead + f["l"] * back)
    goals = np.array(goals)
    tol = data["stop"]["goal_tolerance"]
    r = plan(load_scenario("seed-triangle"), "improved")
    final = np.linalg.norm(r.trajectory[-1] - goals, axis=1)
    assert (final <= tol).all(), final
    # it stopped at the first frame where every drone was within tolerance, not later
    each = np.linalg.norm(r.trajectory - goals, axis=-1).max(axis=1)
    assert np.argmax(each <= tol) == r.iterations
    assert r.iterations < r.scenario.stop.max_iterations


def test_every_step_is_at_most_d():
    r = plan(load_scenario("seed-triangle"), "improved")
    steps = np.linalg.norm(np.diff(r.trajectory, axis=0), axis=-1)
    lead = r.setup.leader_of < 0
    assert steps[:, lead].max() <= r.params.step + 1e-12
    # followers: at most catch_up d (ours, tests/test_formation.py; exactly d under paper_only)
    assert steps.max() <= r.params.catch_up * r.params.step + 1e-12
    assert r.metrics["mean_path_length_m"] == pytest.approx(steps.sum(axis=0).mean(), abs=1e-6)


def test_deterministic():
    a = plan(load_scenario("seed-triangle"))
    b = plan(load_scenario("seed-triangle"))
    np.testing.assert_array_equal(a.trajectory, b.trajectory)


def test_leader_moves_first_then_followers_aim_at_its_new_position():
    scn = scenario_from_data(
        {"leader": {"start": [0, 0, 5], "goal": [30, 0, 5]}, "followers": [{"l": 4}]}
    )
    pl = Planner(scn, "improved")
    pl.step()
    # the formation leader went one step toward +x; the follower's goal is 4 m behind its new
    # position
    np.testing.assert_allclose(pl.p[0], [0.1, 0, 5])
    np.testing.assert_allclose(pl.goals[1], [-3.9, 0, 5])


@pytest.mark.parametrize("method", ["traditional", "improved"])
def test_head_on_drones_pass_with_keep_right_and_stall_without(method):
    """Two drones head on along one line: the symmetric repulsion stalls the traditional method
    for good; the improved method's keep-right (ours, Type 3) takes both past each other. Planned
    without the safety layer (its right-hand deflection would act first and take both methods
    past: tests/test_separation.py)."""
    goals = np.array([[10.0, 0, 5], [0.0, 0, 5]])
    scn = scenario_from_data(
        {
            "drones": [
                {"start": [0, 0, 5], "goal": goals[0].tolist()},
                {"start": [10, 0, 5], "goal": goals[1].tolist()},
            ],
            "stop": {"max_iterations": 3000},
            "params": {"safety": False},
        }
    )
    r = plan(scn, method)
    final = np.linalg.norm(r.trajectory[-1] - goals, axis=1)
    sep = np.linalg.norm(r.trajectory[:, 0] - r.trajectory[:, 1], axis=1)
    assert sep.min() > 0.5
    if method == "improved":
        assert (final <= 0.1).all(), final
        assert r.iterations < 300  # 10 m at 0.1 m per step, plus the sidestep
        assert {e.escape for e in r.events} == {"keep-right"}
    else:
        # stuck face to face: each still more than 5 m from its goal after 3000 iterations
        assert (final > 5.0).all(), final
        assert r.iterations == 3000 and not r.reached.any()


def test_progress_is_called_and_ends_at_final_iteration():
    calls = []
    r = plan(load_scenario("goal-near-obstacle"), "improved", progress=lambda *a: calls.append(a))
    assert calls[-1] == (r.iterations, r.scenario.stop.max_iterations, 1)


def test_last_step_lands_on_the_goal_instead_of_overshooting():
    scn = scenario_from_data(
        {"drones": [{"start": [0, 0, 5], "goal": [0.25, 0, 5]}], "stop": {"goal_tolerance": 0.001}}
    )
    r = plan(scn, "traditional")
    np.testing.assert_allclose(r.trajectory[:, 0, 0], [0, 0.1, 0.2, 0.25])
    assert r.trajectory[-1, 0, 0] == 0.25
    assert r.reached[0]
