"""The safety layer (skyform.safety.layer): geometry by hand, the layer's guarantees in continuous
time (hypothesis), the continuous-time metrics against hand-computed cases, and plans."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skyform import plan
from skyform.geometry.obstacles import Cone, Cylinder, ObstacleArrays, clearance, clearance_normal
from skyform.safety import layer
from skyform.safety.layer import LayerState, constrain
from skyform.safety.verdict import min_clearance_continuous, min_separation_continuous
from skyform.scenario.load import scenario_from_data

CYL = ObstacleArrays.of([Cylinder(0.0, 0.0, 1.0, 10.0)])
CONE = ObstacleArrays.of([Cone(0.0, 0.0, 3.0, 4.0)])  # slant side of length 5
NONE = ObstacleArrays.of([])


def cn(points, obs):
    return clearance_normal(np.asarray(points, float), obs)


# --- clearance and normal ----------------------------------------------------------------------
def test_clearance_normal_cylinder_by_hand():
    c, n = cn([[3, 0, 5], [0, 0, 12], [2, 0, 11], [0, 0.5, 5]], CYL)
    np.testing.assert_allclose(c[:, 0], [2, 2, math.sqrt(2), -0.5], atol=1e-12)
    np.testing.assert_allclose(n[0, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(n[1, 0], [0, 0, 1], atol=1e-12)  # above the lid, on the axis
    np.testing.assert_allclose(n[2, 0], [1 / math.sqrt(2), 0, 1 / math.sqrt(2)], atol=1e-12)
    np.testing.assert_allclose(n[3, 0], [0, 1, 0], atol=1e-12)  # inside: the nearest face


def test_clearance_normal_cone_by_hand():
    # 1 m out from the middle of the slant side (1.5, 2) along its normal (4/5, 3/5)
    c, n = cn([[2.3, 0, 2.6], [0, 0, 6], [0, -5, 0]], CONE)
    np.testing.assert_allclose(c[:, 0], [1, 2, 2], atol=1e-12)
    np.testing.assert_allclose(n[0, 0], [0.8, 0, 0.6], atol=1e-12)
    np.testing.assert_allclose(n[1, 0], [0, 0, 1], atol=1e-12)  # above the apex
    np.testing.assert_allclose(n[2, 0], [0, -1, 0], atol=1e-12)  # beside the base rim


def test_clearance_agrees_with_obstacles_and_normal_is_its_gradient():
    rng = np.random.default_rng(3)
    obs = ObstacleArrays.of([Cylinder(1.0, -2.0, 2.0, 6.0), Cone(-3.0, 4.0, 3.0, 5.0)])
    p = rng.uniform([-8, -8, 0], [8, 8, 10], (400, 3))
    c, n = cn(p, obs)
    np.testing.assert_allclose(c, clearance(p, obs), atol=1e-9)
    out = c > 0.05  # the distance is smooth outside the solid: compare with finite differences
    h = 1e-6
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = h
        fd = (clearance(p + e, obs) - clearance(p - e, obs)) / (2 * h)
        np.testing.assert_allclose(n[..., axis][out], fd[out], atol=1e-5)


# --- the layer by hand ---------------------------------------------------------------------------
def test_head_on_pair_stops_at_the_buffered_bisector():
    p = np.array([[0.0, 0, 10], [2.05, 0, 10]])
    q = p + np.array([[0.1, 0, 0], [-0.1, 0, 0]])
    out, changed = constrain(p, q, NONE, 2.0, 0.2, anticipate=False)
    assert changed == 2
    # each may go to 1 m from the midpoint 1.025: x = 0.025 and 2.025
    np.testing.assert_allclose(out[:, 0], [0.025, 2.025], atol=1e-6)
    assert np.linalg.norm(out[0] - out[1]) >= 2.0


def test_blocked_step_slides_along_the_plane():
    # b is fixed; a moves diagonally toward it: the component into the plane is removed
    p = np.array([[0.0, 0, 10], [2.0, 0, 10]])
    s = 0.1 / math.sqrt(2)
    q = p + np.array([[s, s, 0], [0, 0, 0]])
    out, _ = constrain(p, q, NONE, 2.0, 0.2, anticipate=False)
    np.testing.assert_allclose(out[0], [0, s, 10], atol=1e-6)
    np.testing.assert_array_equal(out[1], p[1])


def test_wall_and_ground():
    p = np.array([[1.25, 0, 5], [5, 5, 0.05], [9, 9, 0.3]])
    q = np.array([[1.15, 0, 5], [5, 5, -0.05], [9, 9, 0.0]])
    out, changed = constrain(p, q, CYL, 2.0, 0.2, anticipate=False)
    assert changed == 3
    np.testing.assert_allclose(out[0], [1.2, 0, 5], atol=1e-6)  # 0.2 m from the wall
    # the ground's margin (0.1 m): a drone below it does not descend, one above stops at it
    np.testing.assert_allclose(out[1], [5, 5, 0.05], atol=1e-12)
    np.testing.assert_allclose(out[2], [9, 9, 0.1], atol=1e-12)


def test_a_goal_on_the_ground_is_reachable_through_the_margin():
    # a drone 0.3 m up whose goal is on the ground goes down to it; without a goal it stops at
    # the margin (0.1 m)
    p = np.array([[9.0, 9, 0.3]])
    q = np.array([[9.0, 9, 0.0]])
    out, _ = constrain(p, q, CYL, 2.0, 0.2, anticipate=False, goals=np.array([[9.0, 9, 0.0]]))
    np.testing.assert_allclose(out[0], [9, 9, 0.0], atol=1e-12)
    out, _ = constrain(p, q, CYL, 2.0, 0.2, anticipate=False)
    np.testing.assert_allclose(out[0], [9, 9, 0.1], atol=1e-12)


def test_free_steps_untouched_and_counted():
    p = np.array([[5.0, 0, 10], [15.0, 0, 10]])
    q = p + np.array([[0, 0.1, 0], [0, -0.1, 0]])
    st_ = LayerState()
    out, changed = constrain(p, q, CYL, 2.0, 0.2, st_, anticipate=False)
    assert changed == 0 and st_.interventions == 0
    np.testing.assert_array_equal(out, q)


def test_anticipation_turns_oncoming_drones_right():
    # heading +x and -x on one line, 8 m apart: both turn right (a to -y, b to +y)
    p = np.array([[0.0, 0, 10], [8.0, 0, 10]])
    q = p + np.array([[0.1, 0, 0], [-0.1, 0, 0]])
    st_ = LayerState()
    out, _ = constrain(p, q, NONE, 2.0, 0.2, st_)
    assert st_.deflections == 2
    d = out - p
    assert d[0, 1] < 0 < d[1, 1]
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 0.1, atol=1e-12)  # same step length


# --- continuous-time measurements by hand ------------------------------------------------------
def test_min_separation_continuous_by_hand():
    # a passes b: frames 1.414 m apart, the closest approach 1.0 m at the middle of the segment
    traj = np.array([[[-1.0, 0, 5], [0, 1, 5]], [[1.0, 0, 5], [0, 1, 5]]])
    d, i, k, t = min_separation_continuous(traj)
    assert d == pytest.approx(1.0, abs=1e-12) and (i, k, t) == (0, 1, 0)
    # crossing through the same point
    traj = np.array([[[0.0, 0, 5], [1, -1, 5]], [[2.0, 0, 5], [1, 1, 5]]])
    assert min_separation_continuous(traj)[0] == pytest.approx(0.0, abs=1e-12)


def test_min_separation_continuous_matches_dense_sampling():
    rng = np.random.default_rng(5)
    traj = np.cumsum(rng.normal(0, 0.3, (40, 30, 3)), axis=0) + rng.uniform(0, 15, (1, 30, 3))
    d = min_separation_continuous(traj, window=7)[0]
    u = np.linspace(0, 1, 201)[:, None, None, None]
    fine = (traj[:-1][None] * (1 - u) + traj[1:][None] * u).reshape(-1, 30, 3)
    diff = fine[:, :, None] - fine[:, None, :]
    dist = np.linalg.norm(diff, axis=-1)
    dist[:, np.arange(30), np.arange(30)] = np.inf
    sampled = dist.min()
    assert d <= sampled + 1e-12
    assert d >= sampled - 0.3 * 2 * 4 / 200  # within the sampling resolution


def test_min_clearance_continuous_over_a_lid():
    # endpoints sqrt(2) m from the lid's rim, the middle exactly 1 m above the lid
    traj = np.array([[[-2.0, 0, 11]], [[2.0, 0, 11]]])
    c, i, j, t = min_clearance_continuous(traj, CYL, floor=5.0)
    assert 1.0 - 1e-6 <= c <= 1.0
    assert (i, j, t) == (0, 0, 0)


# --- property: the layer's guarantee on random inputs ------------------------------------------
D, C, S = 2.0, 0.2, 0.3
OBS = ObstacleArrays.of(
    [Cylinder(0.0, 0.0, 1.5, 6.0), Cone(6.0, 2.0, 2.5, 5.0), Cylinder(-4.0, 5.0, 1.0, 12.0)]
)


def _feasible(p: np.ndarray) -> np.ndarray:
    """Drop points (in order) that break the limits with the ones kept before."""
    keep = []
    c = clearance(p, OBS).min(axis=1)
    for i in range(p.shape[0]):
        if c[i] < C or p[i, 2] < 0:
            continue
        if all(np.linalg.norm(p[i] - p[k]) >= D for k in keep):
            keep.append(i)
    return p[keep]


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 40),
    anticipate=st.booleans(),
)
def test_layer_guarantee_continuous(seed, n, anticipate):
    rng = np.random.default_rng(seed)
    # crowded: points in a small box around the obstacles, many near their limits
    p = _feasible(rng.uniform([-6, -4, 0], [9, 8, 8], (n * 3, 3)))
    v = rng.normal(size=p.shape)
    v *= (rng.uniform(0, S, p.shape[0]) / np.linalg.norm(v, axis=1))[:, None]
    out, _ = constrain(p, p + v, OBS, D, C, anticipate=anticipate)
    traj = np.stack([p, out])
    assert np.all(np.linalg.norm(out - p, axis=1) <= S + 1e-12)
    if p.shape[0] >= 2:
        assert min_separation_continuous(traj)[0] >= D - 1e-9
    assert min_clearance_continuous(traj, OBS, floor=C)[0] >= C - 1e-9
    assert out[:, 2].min() >= 0.0


# --- plans ----------------------------------------------------------------------------------------
def _swap(n: int, radius: float, safety: bool, z: float = 20.0):
    a = 2 * np.pi * np.arange(n) / n
    s = np.stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)], axis=1)
    g = s * [-1, -1, 1]
    return scenario_from_data(
        {
            "name": "swap",
            "drones": [
                {"start": x.tolist(), "goal": y.tolist()} for x, y in zip(s, g, strict=True)
            ],
            "params": {"safety": safety},
            "stop": {"max_iterations": 3000},
        }
    )


def test_swap_unsafe_bare_safe_with_layer():
    bare = plan(_swap(16, 15.0, safety=False))
    assert bare.metrics["safe"] is False
    assert bare.metrics["min_separation_continuous_m"] < 2.0
    r = plan(_swap(16, 15.0, safety=True))
    m = r.metrics
    assert m["safe"] is True and m["reached"] == 16
    assert m["min_separation_continuous_m"] >= 2.0
    assert min_separation_continuous(r.trajectory)[0] >= 2.0
    assert m["safety_interventions"] + m["safety_deflections"] > 0
    assert bare.metrics["safety_interventions"] == 0


def test_paper_only_switches_the_layer_off():
    from skyform.core.params import Params

    if "paper_only" not in Params.model_fields:
        pytest.skip("Params.paper_only is not available")
    s = _swap(16, 15.0, safety=True)
    s = s.model_copy(update={"params": s.params.model_copy(update={"paper_only": True})})
    assert plan(s).metrics["safety_interventions"] == 0


# --- property: whole plans keep the limits in continuous time ----------------------------------
def _random_scenario(rng: np.random.Generator, iterations: int) -> dict:
    """Drones or a formation among a few solids, starts and goals valid for the limits."""
    k = int(rng.integers(0, 4))
    obstacles = []
    for _ in range(k):
        obstacles.append(
            {
                "type": str(rng.choice(["cylinder", "cone"])),
                "x": float(rng.uniform(8, 32)),
                "y": float(rng.uniform(-8, 8)),
                "radius": float(rng.uniform(0.5, 3)),
                "height": float(rng.uniform(3, 25)),
            }
        )
    obs = ObstacleArrays.of(
        [
            (Cylinder if o["type"] == "cylinder" else Cone)(
                o["x"], o["y"], o["radius"], o["height"]
            )
            for o in obstacles
        ]
    )

    def ok(p):
        return obs.m == 0 or clearance(np.atleast_2d(p), obs).min() >= 0.5

    data: dict = {"name": "prop-layer", "obstacles": obstacles}
    data["stop"] = {"max_iterations": iterations}
    data["method"] = str(rng.choice(["traditional", "improved"]))
    if rng.random() < 0.5:
        n = int(rng.integers(2, 12))
        fl = []
        for i in range(n - 1):
            fl.append(
                {
                    "l": float(3.5 * (1 + i // 4)),
                    "alpha_deg": float(-90 + 60 * (i % 4)),
                    "beta_deg": float(rng.uniform(-5, 5)),
                }
            )
        lead_s = [0.0, rng.uniform(-4, 4), rng.uniform(8, 15)]
        lead_g = [40.0, rng.uniform(-4, 4), rng.uniform(8, 15)]
        data |= {"leader": {"start": lead_s, "goal": lead_g}, "followers": fl}
    else:
        n = int(rng.integers(2, 30))
        # two groups heading at each other through the obstacle field
        drones = []
        for i in range(n):
            side = i % 2
            y, z = (i // 2) % 5 * 3.5 - 7, 5 + (i // 10) * 3.5
            a = [0.0 if side == 0 else 40.0, y, z]
            b = [(40.0 if side == 0 else 0.0) + rng.uniform(-1, 1), y, z]
            drones.append({"start": a, "goal": b})
        data["drones"] = drones
    return data


def _assert_plan_safe(r):
    lim = r.scenario.limits
    traj = r.trajectory
    if traj.shape[1] >= 2:
        assert min_separation_continuous(traj)[0] >= lim.min_distance - 1e-9
    c = min_clearance_continuous(traj, r.setup.obstacles, floor=lim.min_clearance)[0]
    assert c >= lim.min_clearance - 1e-9
    assert traj[..., 2].min() >= 0.0
    assert r.metrics["safe"] is True


def _plans(seeds, iterations):
    done = layered = 0
    for seed in seeds:
        rng = np.random.default_rng(seed)
        data = _random_scenario(rng, iterations)
        try:
            s = scenario_from_data(data)
        except Exception:  # a start or slot drawn in a solid: skip, the others are enough
            continue
        r = plan(s)
        _assert_plan_safe(r)
        layered += r.safety_interventions > 0
        done += 1
    assert layered, "no plan where the layer acted: the test would not test it"
    return done


def test_random_plans_keep_the_limits():
    assert _plans(range(6), 300) >= 4


@pytest.mark.slow
def test_random_plans_keep_the_limits_long():
    assert _plans(range(100, 160), 1500) >= 40


def test_oncoming_filter_loses_no_deflection():
    """The candidate pairs of the anticipation (odd drones, drones at rest) turn exactly the
    drones that all pairs within the radius would."""
    from scipy.spatial import KDTree

    rng = np.random.default_rng(11)
    turned = 0
    for case in range(20):
        n = 200
        p = rng.uniform(0, 40, (n, 3))
        v = np.tile([0.1, 0.0, 0.0], (n, 1)) + rng.normal(0, 0.02 * (case % 4), (n, 3))
        v[rng.random(n) < 0.1] = 0.0  # some at rest
        flip = rng.random(n) < 0.05 * (case % 3)
        v[flip] *= -1  # some oncoming
        q = p + v
        vlen = np.linalg.norm(v, axis=1)
        goals = p + rng.uniform(-30, 30, (n, 3))  # some reached within the horizon
        near = rng.random(n) < 0.5 * (case % 2)  # and slots a few steps ahead (formations)
        goals[near] = p[near] + v[near] * rng.uniform(0, 6, (near.sum(), 1))
        hz = layer._horizons(p, goals, vlen, vlen.max(), case % 2 == 1)
        ai, ak = layer._candidates(
            p, v, vlen, hz, layer.CLOSING, layer.ANTICIPATION_RADIUS, layer.MISS, 0.0,
            *layer.verlet_cache(n, 100 * n),
        )  # fmt: skip
        full = KDTree(p).query_pairs(layer.ANTICIPATION_RADIUS, output_type="ndarray")
        assert case % 4 == 0 or ai.shape[0] < full.shape[0]  # it does prune
        args = (layer.ANTICIPATION_RADIUS, layer.MAX_DEFLECTION, layer.CLOSING, hz, layer.MISS,
                np.zeros(n), 2.0)  # fmt: skip
        a, b = np.empty_like(q), np.empty_like(q)
        na = layer._deflect(p, q, v, ai, ak, *args, a)
        fi, fk = full[:, 0].astype(np.int64), full[:, 1].astype(np.int64)
        nb = layer._deflect(p, q, v, fi, fk, *args, b)
        assert na == nb
        turned += na
        np.testing.assert_array_equal(a, b)
    assert turned > 100  # the cases do turn drones


def test_head_on_pair_bare_traditional_stalls_layer_passes():
    """Head on, the paper's traditional loop stalls for good; with the layer both methods
    arrive, keeping right (drone 0, flying +x, passes at -y) and 2 m apart at every instant."""
    data = {
        "drones": [
            {"start": [0, 0, 5], "goal": [20, 0, 5]},
            {"start": [20, 0, 5], "goal": [0, 0, 5]},
        ],
        "stop": {"max_iterations": 2000},
    }
    bare = plan(scenario_from_data(data | {"params": {"safety": False}}), "traditional")
    assert not bare.reached.any()
    for method in ("traditional", "improved"):
        r = plan(scenario_from_data(data), method)
        assert r.reached.all()
        assert r.trajectory[:, 0, 1].min() < -0.5
        assert min_separation_continuous(r.trajectory)[0] >= 2.0


def test_compiled_hook_runs_the_same_layer_as_python(monkeypatch):
    """The layer inside the compiled step (stepper.motion_filter) plans exactly what the layer
    called from Python between the compiled propose and commit plans (Planner.PYTHON_HOOK)."""
    from skyform.apf.planner import Planner

    data = {
        "drones": [
            {"start": [0, 0, 5], "goal": [20, 0, 5]},
            {"start": [20, 0, 5], "goal": [0, 0, 5]},
            {"start": [10, -10, 5], "goal": [10, 10, 5]},
            {"start": [10, 12, 5], "goal": [10, -12, 5]},
        ],
        "obstacles": [{"type": "prism", "vertices": [[4, 4], [6, 4], [5, 6]], "height": 8}],
        "stop": {"max_iterations": 1500},
    }
    runs = []
    for python in (False, True):
        monkeypatch.setattr(Planner, "PYTHON_HOOK", python)
        r = plan(scenario_from_data(data))
        runs.append(r)
    a, b = runs
    assert a.reached.all() and a.safety_interventions + a.safety_deflections > 0
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    np.testing.assert_array_equal(a.path_length, b.path_length)
    assert (a.safety_interventions, a.safety_deflections, a.safety_held) == (
        b.safety_interventions, b.safety_deflections, b.safety_held,
    )  # fmt: skip
    assert min_separation_continuous(a.trajectory)[0] >= 2.0
    assert min_clearance_continuous(a.trajectory, a.setup.obstacles, floor=0.2)[0] >= 0.2
