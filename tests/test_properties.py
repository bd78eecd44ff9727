"""Property-based tests: the planner over random *valid* scenarios (see tests/strategies.py).

What must hold for every valid scenario and both methods (docs/method.md, "Robustness"):

* ``plan`` returns (never raises), every position is finite;
* each drone moves at most ``step`` per iteration, and its path length is the sum of its moves,
  so it stays within ``iterations * step`` of its start;
* a drone with no obstacle within rho_obs and no drone within rho_rep flies straight at a static
  goal, exactly ``step`` per iteration (or lands on it), unless that step would end inside a
  solid or below the ground: then it does what the guard's rule says (tests/guard_ref.py; e.g.
  a drone 6 cm above a lid heading down is slid sideways, since the paper's distance is blind
  above a top); with the complete escape on, up to the drone's first event (after it, the drone
  may fly toward a sub-goal; tests/test_subgoal.py);
* the guard's promises: no position after the start inside a solid or below the ground, no step
  longer than d, and ``guard_stops`` exactly the number of steps that ended inside a solid
  (against a plain transcription of the loop, escapes off);
* ``reached`` is exactly "final distance to the final goal <= goal_tolerance"; the run stops
  early only when every drone has arrived, and never runs past ``max_iterations``;
* the metrics agree with the trajectory (separation, clearance, counts);
* the same input gives bit-identical output.

``test_course_properties`` runs the same checks on small scenarios built to hit obstacles for a
few hundred iterations, so escapes, re-counting and the guard are exercised. The example count
comes from the hypothesis profile (tests/conftest.py): modest by default,
``HYPOTHESIS_PROFILE=long`` for a long run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from guard_ref import guarded, plain_step
from skyform import Planner, plan
from skyform.geometry.obstacles import clearance, paper_distance
from skyform.scenario.errors import ScenarioError
from skyform.scenario.load import scenario_from_data
from skyform.scenario.model import MAX_COORD, Scenario
from strategies import obstacle_course, scenario_data

EXAMPLES = settings().max_examples  # from the loaded profile
TIMING_KEYS = {"planning_time_s", "step_time_ms"}


def _scenario(data: dict) -> Scenario:
    try:
        return scenario_from_data(data, "<generated>")
    except ScenarioError:
        assume(False)  # the generator avoids this; the filter rate is checked by hypothesis
        raise


def check_plan(s: Scenario, method: str):
    r = plan(s, method)
    setup = s.setup()
    n = s.n_drones
    T = r.iterations
    traj = r.trajectory
    tol = s.stop.goal_tolerance
    step = s.params.step
    # shape, finiteness, start
    assert traj.shape == (T + 1, n, 3) and traj.dtype == np.float64
    assert 0 <= T <= s.stop.max_iterations
    assert np.isfinite(traj).all(), "NaN or infinity in the trajectory"
    np.testing.assert_array_equal(traj[0], setup.starts)
    # each drone moves at most `step` per iteration, a follower at most catch_up steps (ours,
    # off under paper_only) (rounding: a few ulps of the coordinates)
    k = 1.0 if s.params.paper_only else s.params.catch_up
    most = np.where(setup.leader_of < 0, step, k * step)  # (n,)
    moves = np.linalg.norm(np.diff(traj, axis=0), axis=-1)  # (T, n)
    ulps = 4 * np.spacing(np.abs(traj).max() + 1.0)
    assert (moves <= most * (1 + 1e-12) + ulps).all(), f"moved {moves.max()!r} > {most.max()!r}"
    np.testing.assert_allclose(r.path_length, moves.sum(axis=0), rtol=1e-9, atol=T * ulps)
    span = np.linalg.norm(traj - traj[0], axis=-1).max(axis=0)
    assert (span <= T * most * (1 + 1e-9) + (T + 1) * ulps).all()
    # the documented absolute bound: |coordinate| <= MAX_COORD + iterations * catch_up * step
    assert np.abs(traj).max() <= MAX_COORD + T * k * step * (1 + 1e-9) + ulps
    # reached is exactly "within goal_tolerance of the final goal at the end"
    final = np.linalg.norm(traj[-1] - setup.goals, axis=1)
    np.testing.assert_array_equal(r.reached, final <= tol)
    # stop rule: early only when everyone has arrived, never before
    if T < s.stop.max_iterations:
        assert r.reached.all()
    if T:
        before = np.linalg.norm(traj[:-1] - setup.goals, axis=-1) <= tol  # (T, n)
        assert not before.all(axis=1).any(), "ran on after every drone had arrived"
    check_metrics(r, s, final)
    return r


def check_metrics(r, s: Scenario, final: np.ndarray) -> None:
    m = r.metrics
    n, T = s.n_drones, r.iterations
    assert m["drones"] == n and m["iterations"] == T
    assert m["reached"] == int(r.reached.sum())
    assert m["max_iterations"] == s.stop.max_iterations
    assert m["local_minima"] == len(r.events)
    for e in r.events:
        assert 0 <= e.iteration <= T and 0 <= e.drone < n
        assert all(math.isfinite(v) for v in e.position)
    for k, v in m.items():
        assert not (isinstance(v, float) and not math.isfinite(v)), (k, v)
    # separation: per-iteration values are exact where a pair is within rho_rep, inf otherwise
    rho_rep = s.params.rho_rep
    if n >= 2:
        exact = np.array([pdist(f).min() for f in r.trajectory])
        sep = r.min_separation
        near = np.isfinite(sep)
        np.testing.assert_allclose(sep[near], exact[near], rtol=1e-9, atol=1e-9)
        assert (exact[~near] >= rho_rep * (1 - 1e-9)).all()
        assert math.isclose(m["min_separation_m"], round(exact.min(), 6), abs_tol=2e-6)
    else:
        assert m["min_separation_m"] is None
    obs = r.setup.obstacles
    if obs.m:
        c = min(clearance(f, obs).min() for f in r.trajectory)
        assert math.isclose(m["min_obstacle_clearance_m"], round(c, 6), abs_tol=2e-6)
    else:
        assert m["min_obstacle_clearance_m"] is None
    assert math.isclose(m["max_final_goal_distance_m"], round(final.max(), 6), abs_tol=2e-6)


def _near_surface(q: np.ndarray, obs, tol: float) -> bool:
    """True where the guard's inside test at ``q`` could go either way by rounding: q is within
    ``tol`` of a solid's surface (or of the ground)."""
    if abs(q[2]) <= tol:
        return True
    if not obs.m:
        return False
    d = np.hypot(q[0] - obs.x, q[1] - obs.y)
    r_at = np.where(obs.cone, obs.r * (obs.h - q[2]) / obs.h, obs.r)
    edge = np.maximum(q[2] - obs.h, d - r_at)  # <= 0 exactly where the inside test holds
    return bool((np.abs(edge) <= tol).any())


T_NEVER = 1 << 62


def _subgoal_on(r) -> bool:
    """The complete escape is on for this run (improved, escape, subgoal, not paper_only)."""
    prm = r.params
    return (
        r.method == "improved"
        and prm.escape
        and getattr(prm, "subgoal", False)
        and not getattr(prm, "paper_only", False)
    )


def check_free_flight(r, s: Scenario) -> int:
    """Where nothing repels a drone whose goal is static, it flies straight at the goal, except
    where that step would end inside a solid or below the ground: then the guard's documented
    slide (tests/guard_ref.py) is what it does. Returns how many such steps were guarded."""
    setup, prm = r.setup, s.params
    lead = np.nonzero(setup.leader_of < 0)[0]  # static goals; leaders move first, from traj[t]
    traj = r.trajectory
    escaped = {(e.iteration, e.drone) for e in r.events}
    # the complete escape (ours) may point a drone at a sub-goal once it has been stuck (twice):
    # its straight flight at the final goal is checked up to its first event only
    sub = _subgoal_on(r)
    first = {}
    for e in r.events:
        first.setdefault(e.drone, e.iteration)
    g = setup.goals[lead]
    obs = setup.obstacles
    guarded_steps = 0
    for t in range(r.iterations):
        p = traj[t]
        free = np.ones(lead.size, dtype=bool)
        if s.n_drones > 1:
            d = np.linalg.norm(p[lead][:, None, :] - p[None, :, :], axis=-1)
            d[np.arange(lead.size), lead] = np.inf
            free &= d.min(axis=1) > prm.rho_rep * (1 + 1e-9)
        if obs.m:
            rho, _ = paper_distance(p[lead], obs)
            free &= (rho > prm.rho_obs * (1 + 1e-9)).all(axis=1)
        to_goal = g - p[lead]
        dist = np.linalg.norm(to_goal, axis=1)
        for k in np.nonzero(free)[0]:
            i = lead[k]
            if (t, i) in escaped or dist[k] == 0 or (sub and t >= first.get(i, T_NEVER)):
                continue
            scale = 8 * np.spacing(np.abs(p[i]).max() + np.abs(g[k]).max() + 1.0)
            if dist[k] <= prm.step:
                # lands on its goal, which lies outside every solid and above the ground
                np.testing.assert_allclose(traj[t + 1, i], g[k], rtol=0, atol=scale)
                continue
            want = p[i] + to_goal[k] * (prm.step / dist[k])
            if prm.guard:
                if _near_surface(want, obs, 1e-9 * (1 + np.abs(want).max())):
                    continue  # the guard's inside test may go either way by rounding
                q, stopped = guarded(p[i], want, obs)
                if (q[0] != want).any():
                    guarded_steps += 1
                    if stopped[0]:
                        assert r.guard_stops > 0
                want = q[0]
            np.testing.assert_allclose(
                traj[t + 1, i], want, rtol=1e-6, atol=scale + 1e-9 * prm.step
            )
    return guarded_steps


def check_guard_promises(r, s: Scenario) -> None:
    """The guard's own promises (Params.guard): no position after the start is inside a solid
    (true 3D clearance) or below the ground. (Each step <= d is checked by check_plan.)"""
    if not s.params.guard:
        return
    traj = r.trajectory[1:]
    assert (traj[..., 2] >= 0).all(), "a guarded step ended below the ground"
    obs = r.setup.obstacles
    if obs.m and traj.size:
        c = clearance(traj.reshape(-1, 3), obs)
        tol = 1e-9 * (1 + np.abs(traj).max())
        assert c.min() > -tol, f"a guarded step ended inside a solid (clearance {c.min()!r})"


@pytest.mark.slow
@settings(max_examples=EXAMPLES)
@given(scenario_data(), st.sampled_from(["traditional", "improved"]))
def test_plan_properties(data, method):
    s = _scenario(data)
    r = check_plan(s, method)
    # free flight is the paper's loop: with the safety layer on (ours; it turns and holds drones
    # back, with a memory), check it on the same scenario planned without the layer
    if s.params.safety:
        s = s.model_copy(update={"params": s.params.model_copy(update={"safety": False})})
        r = plan(s, method)
    check_free_flight(r, s)
    check_guard_promises(r, s)


def _course(data, method):
    s = _scenario(data)
    r = check_plan(s, method)
    guarded_steps = check_free_flight(r, s)
    check_guard_promises(r, s)
    event(f"events > 0: {len(r.events) > 0}")
    event(f"escapes: {any(e.escape != 'none' for e in r.events)}")
    event(f"guard stops > 0: {r.guard_stops > 0}")
    event(f"free steps guarded: {guarded_steps > 0}")


@settings(max_examples=max(10, EXAMPLES // 5))
@given(obstacle_course(), st.sampled_from(["traditional", "improved"]))
def test_course_properties(data, method):
    """Small scenarios built to hit obstacles, run a few hundred iterations: the same facts as
    test_plan_properties where escapes, re-counting and the guard actually happen."""
    _course(data, method)


@pytest.mark.slow
@settings(max_examples=600)
@given(obstacle_course(max_drones=6), st.sampled_from(["traditional", "improved"]))
def test_course_properties_long(data, method):
    _course(data, method)


def _guard_count(data, method):
    """Every iteration against a plain transcription of the loop with the documented guard
    (tests/guard_ref.py; the escapes are off, they change the force): the same positions, and
    guard_stops is exactly the number of steps that ended inside a solid. The transcription
    steps d: the follower catch-up (ours, tests/test_formation.py) is off here."""
    s = _scenario({**data, "params": {**data.get("params", {}), "catch_up": 1.0}})
    pl = Planner(s, method)
    want_stops = unsure_steps = 0
    for _ in range(s.stop.max_iterations):
        if pl.arrived().all():
            break  # where the planner's run stops
        want, stops, unsure = plain_step(pl)
        before = pl.guard_stops
        pl.step()
        sure = ~unsure
        np.testing.assert_allclose(pl.p[sure], want[sure], rtol=0, atol=1e-9)
        # a drone on a decision boundary may or may not have been stopped by the guard
        assert stops <= pl.guard_stops - before <= stops + int(unsure.sum())
        want_stops += stops
        unsure_steps += int(unsure.sum())
        want[unsure] = pl.p[unsure]  # compare one iteration at a time, from the same state
        pl.p[:] = want
        fol = pl.followers  # their goals from their leaders where they now are, as the step does
        pl.goals[fol] = pl.p[s.setup().leader_of[fol]] + s.setup().offsets[fol]
        pl.reset_neighbours()  # drones were moved by hand
    assert want_stops <= pl.guard_stops <= want_stops + unsure_steps
    event(f"guard stops > 0: {want_stops > 0}")
    event(f"boundary steps: {unsure_steps > 0}")


@settings(max_examples=max(10, EXAMPLES // 10))
@given(obstacle_course(escapes_off=True), st.sampled_from(["traditional", "improved"]))
def test_guard_stops_count_the_changed_steps(data, method):
    _guard_count(data, method)


@pytest.mark.slow
@settings(max_examples=300)
@given(
    obstacle_course(max_drones=6, escapes_off=True), st.sampled_from(["traditional", "improved"])
)
def test_guard_stops_count_the_changed_steps_long(data, method):
    _guard_count(data, method)


@settings(max_examples=max(10, EXAMPLES // 3))
@given(scenario_data(max_drones=20, max_iterations=20))
def test_same_input_bit_identical_output(data):
    s = _scenario(data)
    for method in ("traditional", "improved"):
        a, b = plan(s, method), plan(scenario_from_data(data), method)
        assert a.trajectory.tobytes() == b.trajectory.tobytes()
        assert a.reached.tobytes() == b.reached.tobytes()
        assert a.min_separation.tobytes() == b.min_separation.tobytes()
        assert a.path_length.tobytes() == b.path_length.tobytes()
        assert a.events == b.events
        strip = lambda m: {k: v for k, v in m.items() if k not in TIMING_KEYS}  # noqa: E731
        assert strip(a.metrics) == strip(b.metrics)


@settings(max_examples=max(10, EXAMPLES // 2))
@given(scenario_data(max_iterations=1))
def test_scenario_round_trips_through_yaml(data):
    """The scenario.yaml of a result folder loads back to the very same scenario."""
    s = _scenario(data)
    text = yaml.safe_dump(s.to_dict(), sort_keys=False)
    back = scenario_from_data(yaml.safe_load(text), "scenario.yaml")
    assert back == s
    np.testing.assert_array_equal(back.setup().goals, s.setup().goals)
