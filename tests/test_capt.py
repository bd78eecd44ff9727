"""Takeoff and landing by synchronised straight lines (CAPT): the pair lemma, the candidate
search against brute force, the swap repair, the segment clearance and the big-fleet path."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from flight_helpers import hand_result, line
from skyform.core.curve import closest_approach
from skyform.flight.straight import (
    conflicts_involving,
    grid_nodes,
    pair_conflicts,
    repair,
    segment_clearance,
    sweep_assignment,
)
from skyform.geometry.obstacles import clearance


def _brute_conflicts(a, b, thr):
    out = []
    for i, j in itertools.combinations(range(a.shape[0]), 2):
        if closest_approach(a[i] - a[j], b[i] - b[j]) < thr:
            out.append([i, j])
    return out


def test_the_bound_is_tight_for_perpendicular_offsets():
    # u = (a, 0, 0), w = (0, a, 0): u . w = 0, the pair is closest half-way, at a / sqrt(2)
    a = 3.0
    got = closest_approach(np.array([a, 0.0, 0.0]), np.array([0.0, a, 0.0]))
    assert got == pytest.approx(a / math.sqrt(2.0), abs=1e-12)


def test_swap_stable_pairs_keep_the_bound_and_a_crossing_pair_does_not():
    rng = np.random.default_rng(5)
    u = rng.normal(size=(5000, 3))
    w = rng.normal(size=(5000, 3))
    u *= (math.sqrt(2.0) * 2.0 + rng.random((5000, 1)) * 5) / np.linalg.norm(u, axis=1)[:, None]
    w *= (math.sqrt(2.0) * 2.0 + rng.random((5000, 1)) * 5) / np.linalg.norm(w, axis=1)[:, None]
    stable = (u * w).sum(axis=1) >= 0
    assert 1000 < stable.sum() < 4000
    ca = closest_approach(u, w)
    bound = np.minimum(np.linalg.norm(u, axis=1), np.linalg.norm(w, axis=1)) / math.sqrt(2.0)
    assert (ca[stable] >= bound[stable] - 1e-12).all()
    assert (ca[stable] >= 2.0 - 1e-12).all()
    # head-on (u = -w) the pair meets at the middle
    assert closest_approach(np.array([3.0, 0, 0]), np.array([-3.0, 0, 0])) == 0.0


def test_the_candidate_search_finds_exactly_the_brute_force_conflicts():
    rng = np.random.default_rng(11)
    for n, spread, length in ((40, 20.0, 30.0), (80, 30.0, 5.0), (60, 10.0, 60.0)):
        a = rng.random((n, 3)) * spread
        b = a + rng.normal(size=(n, 3)) * length
        got = pair_conflicts(a, b, 2.1).tolist()
        assert got == _brute_conflicts(a, b, 2.1)
        assert len(got) > 0


def test_the_search_around_some_drones_finds_exactly_their_brute_force_conflicts():
    rng = np.random.default_rng(12)
    a = rng.random((70, 3)) * 20.0
    b = a + rng.normal(size=(70, 3)) * 25.0
    sub = np.array([3, 7, 8, 40, 69])
    want = [p for p in _brute_conflicts(a, b, 2.1) if p[0] in sub or p[1] in sub]
    assert conflicts_involving(a, b, 2.1, sub).tolist() == want and len(want) > 0


def test_a_crossing_pair_is_swapped_and_the_sum_of_squares_falls():
    starts = np.array([[0.0, 0, 2.5], [3.0, 0, 2.5]])
    goals = np.array([[3.0, 0, 10], [0.0, 0, 10]])  # crossing: they meet half-way
    assert pair_conflicts(starts, goals, 2.1).tolist() == [[0, 1]]
    node, how = repair(starts, goals, np.array([0, 1]), 2.1)
    assert node.tolist() == [1, 0] and how["ok"] and how["swaps"] == 1
    assert pair_conflicts(starts[node], goals, 2.1).size == 0


def test_the_repair_ends_without_conflicts_on_random_assignments():
    from scipy.optimize import linear_sum_assignment

    rng = np.random.default_rng(3)
    thr = 2.1
    for trial in range(4):
        n = 64
        xy, rows = grid_nodes(n, math.sqrt(2.0) * thr + 0.05, (0.0, 0.0), aspect=1.0)
        starts = np.concatenate([xy, np.full((n, 1), 2.5)], axis=1)
        # goals: a jittered 4 x 4 x 4 block 3.2 m apart, 20-40 m up and to the side
        g = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3) * 3.2
        goals = g + np.array([10.0 * trial, 5.0, 20.0]) + rng.uniform(-0.05, 0.05, g.shape)
        node0 = rng.permutation(n)
        cost0 = ((starts[node0] - goals) ** 2).sum()
        assert len(_brute_conflicts(starts[node0], goals, thr)) > 0
        node, how = repair(starts, goals, node0, thr)
        assert how["ok"] and sorted(node.tolist()) == list(range(n))
        assert _brute_conflicts(starts[node], goals, thr) == []
        cost = ((starts[node] - goals) ** 2).sum()
        # every swap lowers the sum of squares; the optimum is no higher than what is reached
        r, c = linear_sum_assignment(((goals[:, None] - starts[None]) ** 2).sum(axis=2))
        assert ((starts[c] - goals[r]) ** 2).sum() <= cost + 1e-6 < cost0
        # the sweep assignment is a permutation of the nodes
        assert sorted(sweep_assignment(goals, rows).tolist()) == list(range(n))


def test_segment_clearance_is_a_lower_bound_and_exact_beside_a_cylinder():
    obs = [{"type": "cylinder", "x": 0.0, "y": 0.0, "radius": 2.0, "height": 10.0}]
    from skyform.scenario.model import Scenario

    solids = (
        Scenario.model_validate(
            {"name": "c", "drones": [{"start": [50, 50, 5], "goal": [60, 50, 5]}], "obstacles": obs}
        )
        .setup()
        .obstacles
    )
    a = np.array([[-10.0, 5.0, 1.0], [-10.0, 0.0, 15.0], [-10.0, 1.0, 5.0]])
    b = np.array([[10.0, 5.0, 1.0], [10.0, 0.0, 15.0], [10.0, 1.0, 5.0]])
    got = segment_clearance(a, b, solids)
    assert got[0] == pytest.approx(3.0) and got[1] == pytest.approx(5.0) and got[2] < 0
    u = np.linspace(0, 1, 2001)[:, None, None]
    pts = (a[None] + u * (b - a)[None]).reshape(-1, 3)
    true = clearance(pts, solids).min(axis=1).reshape(2001, 3).min(axis=0)
    assert (true >= got - 1e-9).all()
    assert true[0] == pytest.approx(3.0, abs=1e-6)


def _block(nx, ny, nz, origin, sp=3.2):
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    return g.reshape(-1, 3) * sp + np.asarray(origin, dtype=float)


def test_a_big_fleet_without_room_for_layers_takes_off_and_lands_by_straight_lines(monkeypatch):
    import skyform.flight.retime
    from skyform.pipeline import fly

    # a 3 x 3 x 3 block under a ceiling just above it: the layered return does not fit. With
    # the big-fleet threshold lowered to 8 drones the fleet takes off and lands by CAPT; a
    # cylinder beside the block pushes the takeoff grid away from it (a grid centred under
    # the block would put a home inside it), and the whole flight passes the check
    monkeypatch.setattr(skyform.flight.retime, "MAX_DRONES", 8)
    start = _block(3, 3, 3, (0, 0, 10))
    goal = start + np.array([30.0, 0, 0])
    traj = np.stack([line(s, g, 301) for s, g in zip(start, goal, strict=True)], axis=1)
    obstacles = [{"type": "cylinder", "x": -5.0, "y": 3.2, "radius": 1.5, "height": 30.0}]
    res = hand_result(traj, obstacles=obstacles, limits={"max_altitude": 17.0})
    f = fly(res)
    g = f.show.info["ground"]
    assert g["takeoff"]["by"] == "synchronised straight lines (CAPT)", g["takeoff"]
    assert g["takeoff"]["shift_m"] > 0 and g["takeoff"]["min_leg_clearance_m"] >= 0.3
    assert g["landing"]["to"] == "the takeoff grid (CAPT)", g["landing"]
    assert sorted(map(tuple, g["landing_spots"])) == sorted(map(tuple, g["homes"]))
    assert f.report.safe, f.report.summary_lines()
    p = f.show.positions
    assert (p[0, :, 2] == 0).all() and (p[-1, :, 2] == 0).all()
    np.testing.assert_allclose(p[0], g["homes"], atol=1e-3)
    # the first 2.5 m are a vertical climb, all together
    t_up = f.show.times <= f.show.segment("takeoff")[1]
    z = p[t_up, :, 2]
    lo = z <= 2.5 - 1e-6
    np.testing.assert_allclose(p[t_up][lo][:, :2], np.broadcast_to(p[0], p[t_up].shape)[lo][:, :2],
                               atol=1e-6)  # fmt: skip


def test_positions_closer_than_the_bound_fall_back_and_say_why():
    from skyform.flight.straight import plan_end

    pts = np.array([[0.0, 0, 10], [2.5, 0, 10]])  # 2.5 m < sqrt(2) x 2.1 m
    spots, why = plan_end(pts, None, 2.1, 0.3, 3.02, 0.0, 2.5, 150.0)
    assert spots is None and "sqrt(2)" in why


def _big_fleet_flight(monkeypatch, obstacles, sp=3.2):
    import skyform.flight.retime
    from skyform.pipeline import fly

    monkeypatch.setattr(skyform.flight.retime, "MAX_DRONES", 8)
    start = _block(3, 3, 3, (0, 0, 10), sp)
    goal = start + np.array([30.0, 0, 0])
    traj = np.stack([line(s, g, 301) for s, g in zip(start, goal, strict=True)], axis=1)
    res = hand_result(
        traj,
        obstacles=obstacles,
        limits={"max_altitude": 10 + 2 * sp + 0.6},
        params={"rho_rep": min(3.0, sp)},
    )
    return fly(res)


def test_a_low_solid_under_the_way_back_sends_the_landing_to_a_second_grid(monkeypatch):
    # an 8 m cylinder under the show's path (flown at 10 m and up): the straight lines from the
    # end block down to the takeoff grid would pass through it, so the drones land on a second
    # grid near the end, beyond the solid
    obstacles = [{"type": "cylinder", "x": 20.0, "y": 3.2, "radius": 1.5, "height": 8.0}]
    f = _big_fleet_flight(monkeypatch, obstacles)
    g = f.show.info["ground"]
    assert g["landing"]["to"] == "a second grid near the last positions (CAPT)", g["landing"]
    assert "solid" in g["landing"]["why_not_home"]
    assert np.array(g["landing_spots"])[:, 0].min() > 21.5
    assert f.report.safe, f.report.summary_lines()
    assert (f.show.positions[-1, :, 2] == 0).all()


def test_a_block_too_dense_for_the_bound_keeps_the_old_takeoff_and_says_why(monkeypatch):
    # slots 2.5 m apart: at least min_distance, but under sqrt(2) x 2.1 m = 2.97 m
    f = _big_fleet_flight(monkeypatch, [], sp=2.5)
    g = f.show.info["ground"]
    assert g["takeoff"]["by"] == "climb, then level to the first position"
    assert "sqrt(2)" in g["takeoff"]["why_not_capt"]
    assert "sqrt(2)" in g["landing"]["why_not_capt"]


def test_the_timed_straight_lines_keep_one_common_progress_between_samples(monkeypatch):
    # the lemma needs every drone at s + lam(t) (g - s) with one lam(t) in [0, 1]: on the timed
    # (unfitted) takeoff, evaluate each cubic piece at 9 inner points and recover lam per drone
    import skyform.flight.retime
    from skyform.core.curve import hermite, spline_velocities
    from skyform.pipeline import TimingOptions, time_plan

    monkeypatch.setattr(skyform.flight.retime, "MAX_DRONES", 8)
    start = _block(3, 3, 3, (0, 0, 10))
    traj = np.stack([line(s, s + np.array([30.0, 0, 0]), 301) for s in start], axis=1)
    res = hand_result(traj, limits={"max_altitude": 17.0})
    show = time_plan(res, timing=TimingOptions(fit_tolerance_m=None))
    g = show.info["ground"]
    assert g["takeoff"]["by"] == "synchronised straight lines (CAPT)"
    t = show.times
    v = show.velocities if show.velocities is not None else spline_velocities(t, show.positions)
    home = show.positions[0]  # (info["homes"] is rounded to the mm)
    s, e = home + np.array([0, 0, 2.5]), start
    k = np.nonzero((t >= 0) & (t <= show.segment("takeoff")[1] + 1e-9))[0]
    u = np.linspace(0.1, 0.9, 9)[:, None, None]
    lams = []
    for a, b in itertools.pairwise(k):
        p = hermite(show.positions[a][None], show.positions[b][None], v[a][None], v[b][None],
                    t[b] - t[a], u)  # fmt: skip
        if (p[..., 2] < 2.5 - 1e-9).any():
            # the vertical climb: straight up above the home
            np.testing.assert_allclose(p[..., :2], np.broadcast_to(home[:, :2], p[..., :2].shape),
                                       atol=1e-9)  # fmt: skip
            continue
        lam = ((p - s) * (e - s)).sum(axis=2) / ((e - s) ** 2).sum(axis=1)
        np.testing.assert_allclose(p, s + lam[..., None] * (e - s), atol=1e-9)  # on the line
        np.testing.assert_allclose(lam, np.broadcast_to(lam[:, :1], lam.shape), atol=1e-9)
        lams.append(lam[:, 0])
    lams = np.concatenate(lams)
    assert lams.min() >= -1e-9 and lams.max() <= 1 + 1e-9 and len(lams) > 20
