"""Timed straight-line transitions, spares that stay, the bottleneck pass (docs/method.md,
"Transitions at scale")."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from skyform.core import curve
from skyform.scenario.errors import ScenarioError
from skyform.scenario.model import Limits, ObstacleArrays
from skyform.show import straight as st
from skyform.show.bottleneck import bottleneck_assign
from skyform.show.spares import spare_targets, stay_targets

LIM = Limits()
NONE = ObstacleArrays.of([])


def test_interval_bound_agrees_with_dense_sampling_of_the_exact_motions():
    # two drones on crossing lines: the schedule delays one; the per-interval bound it uses
    # against the exact profile formulas evaluated densely (an independent evaluation)
    a = np.array([[0.0, 0, 10], [10, 0, 10]])
    b = np.array([[10.0, 10, 10], [0, 10.5, 11]])
    tr = st.schedule(a, b, LIM, NONE, tau=0.1)
    assert tr.ok and tr.motions.start.max() > 0
    p = tr.samples
    dt = tr.dt
    bounds = []
    for j in range(p.shape[0] - 1):
        acc = st.block_acc(p, j, dt)
        bounds.append(
            st.interval_bound(p[j, :1], p[j + 1, :1], p[j, 1:], p[j + 1, 1:], acc[:1], acc[1:], dt)
        )
    bounds = np.concatenate(bounds)
    times = np.linspace(0.0, (p.shape[0] - 1) * dt, 20001)
    exact = st.sample_exact(tr.motions, np.arange(2), times)
    dense = curve.norm(exact[:, 0] - exact[:, 1])
    # per interval: the bound is below the true minimum, and within twice the relative motion's
    # largest deviation from its chord (|acc_i - acc_k| <= 2 x 0.99 x 4 m/s^2) of it
    j = np.minimum((times / dt + 1e-9).astype(int), p.shape[0] - 2)
    true_min = np.full(p.shape[0] - 1, np.inf)
    np.minimum.at(true_min, j, dense)
    assert (bounds <= true_min + 1e-9).all()
    slack = 2 * (2 * st.FILL * LIM.max_acceleration) * dt * dt / 8
    assert (true_min - bounds <= slack + 1e-6).all()
    assert bounds.min() == pytest.approx(dense.min(), abs=slack + 1e-6)
    # the samples are the exact motion, and the Hermite curve between them with the block
    # velocities reproduces it (the flown curve is the verified motion)
    v = st.block_velocities(p, dt)
    k = np.minimum((times / dt).astype(int), p.shape[0] - 2)
    u = ((times - k * dt) / dt)[:, None, None]
    h = curve.hermite(p[k], p[k + 1], v[k], v[k + 1], np.full((times.size, 1, 1), dt), u)
    np.testing.assert_allclose(h, exact, atol=1e-9)


# four drones whose sum-of-squares assignment still crosses: synchronised lines come 1.81 m
# close, closer than min_distance (2 m)
CROSS_A = np.array([[2.5, 1.9, 20], [3.9, 5.6, 20], [5.9, 2.3, 20], [0.3, 3.8, 20]])
CROSS_B = np.array([[4.1, 2.2, 20], [5.7, 5.7, 20], [3.9, 4.3, 20], [0.5, 2.8, 20]])


def test_crossing_fails_synchronised_flies_delayed_and_the_show_passes_the_check():
    from skyform.safety.check import check_show
    from skyform.show import plan_show, show_from_data, time_show
    from skyform.show.assign import assign
    from skyform.show.transitions import straight_verdict

    x = assign(CROSS_A, CROSS_B)
    b = CROSS_B[x]
    verdict = straight_verdict(CROSS_A, b, NONE, LIM.min_distance, LIM.min_clearance)
    assert not verdict["safe"] and verdict["min_pair_distance_m"] < LIM.min_distance
    tr = st.schedule(CROSS_A, b, LIM, NONE)
    assert tr.ok and tr.method == "delayed" and tr.info["drones_by_method"]["delayed"] >= 1
    # the same transition in a show: homes under the starts, the starts as a formation first
    data = {
        "fleet": 4,
        "transition": "timed",
        "homes": {"points": CROSS_A[:, :2].tolist()},
        "scenes": [
            {"name": "start", "formation": {"shape": "points", "points": CROSS_A.tolist()}},
            {"name": "cross", "formation": {"shape": "points", "points": CROSS_B.tolist()}},
        ],
    }
    res = plan_show(show_from_data(data))
    rec = res.scenes[2]
    assert rec["method"] == "delayed" and rec["timed_dt"] > 0
    assert rec["duration_s"] >= rec["bound_s"] > 0
    timed = time_show(res)
    report = check_show(timed, res.setup.obstacles, LIM)
    assert report.safe, [c.name for c in report.failed()]
    # what is checked is what was verified: the timed samples of the transition are the plan's
    seg = timed.segment("scene:cross")
    assert seg is not None and seg[1] - seg[0] == pytest.approx(rec["duration_s"], abs=1e-3)


def test_a_schedule_within_a_flight_time_keeps_it_or_fails_deterministically():
    # the crossing above: its schedule flies T s (a delayed drone). Within T (or more) the
    # same motions come out, block for block; within less no drone may end past it, so the
    # schedule fails (as it does at once within less than the synchronised lines' own time)
    from skyform.show.assign import assign

    b = CROSS_B[assign(CROSS_A, CROSS_B)]
    free = st.schedule(CROSS_A, b, LIM, NONE)
    assert free.ok and free.motions.start.max() > 0
    T = free.duration
    for within in (T, T + 5.0):
        tr = st.schedule(CROSS_A, b, LIM, NONE, within=within)
        assert tr.ok and tr.duration <= within + 1e-9
        np.testing.assert_array_equal(tr.motions.start, free.motions.start)
        np.testing.assert_array_equal(tr.motions.way, free.motions.way)
    sync = free.info["synchronised_s"]
    short = st.schedule(CROSS_A, b, LIM, NONE, within=0.5 * (sync + T))
    assert sync < 0.5 * (sync + T) < T
    assert not short.ok
    again = st.schedule(CROSS_A, b, LIM, NONE, within=0.5 * (sync + T))
    assert again.info == short.info
    assert "alone" in st.schedule(CROSS_A, b, LIM, NONE, within=0.5 * sync).info["failed"]


def test_a_spare_stays_put_when_the_formation_is_elsewhere():
    pos = np.array([[0.0, 0, 20], [3, 0, 20], [50, 50, 30]])  # two lit, one spare far away
    active = np.array([True, True, False])
    goals = np.array([[0.0, 10, 20], [3, 10, 20], [0, 0, 0]])
    target, moved = spare_targets("stay", pos, active, goals, pos, pos, 2.0)
    np.testing.assert_array_equal(target[2], pos[2])
    assert not moved.any()


def test_a_spare_moves_only_the_minimum_when_a_line_passes_by():
    # a line from (0, 0, 20) to (20, 0, 20) passes 0.5 m from the spare at (10, 0.5, 20): the
    # least move to keep min_distance + margin = 2.05 m is 1.55 m, straight away from the line
    pos = np.array([[0.0, 0, 20], [10, 0.5, 20]])
    active = np.array([True, False])
    goals = np.array([[20.0, 0, 20], [0, 0, 0]])
    target, moved = spare_targets("stay", pos, active, goals, pos, pos, 2.0)
    assert moved[1]
    np.testing.assert_allclose(target[1], [10, 2.05, 20], atol=1e-5)
    assert curve.norm(target[1] - pos[1]) == pytest.approx(1.55, abs=1e-5)
    # and a spare on a formation point is pushed out to exactly 2.05 m from it
    c = np.array([[0.0, 0, 20]])
    out = stay_targets(np.array([[1.0, 0, 20]]), c, c, 2.05)
    np.testing.assert_allclose(out, [[2.05, 0, 20]], atol=1e-5)


def test_bottleneck_assignment_shortens_the_longest_move_hand_computed():
    # drone A on point P = (0, 0); drone B = (2, -1.5) and point Q = (2, 1.5), both 2.5 m from A
    # (all at z = 20, level moves: 2 sqrt(d / 4) s rest to rest below 16 m):
    #   sum of squares {A->P 0, B->Q 3 m}: 0 + 9 = 9, longest 3 m = 2 sqrt(3 / 4) = 1.732 s
    #   the other      {A->Q 2.5 m, B->P 2.5 m}: 6.25 + 6.25 = 12.5, longest 1.581 s
    from skyform.show.assign import assign

    a = np.array([[0.0, 0, 20], [2, -1.5, 20]])
    p = np.array([[0.0, 0, 20], [2, 1.5, 20]])
    x0 = assign(a, p)
    np.testing.assert_array_equal(x0, [0, 1])
    xb = bottleneck_assign(a, p, LIM, x0, info := {})
    np.testing.assert_array_equal(xb, [1, 0])
    assert info["longest_s_sum_sq"] == pytest.approx(2 * np.sqrt(3 / 4), abs=1e-4)
    assert info["longest_s"] == pytest.approx(2 * np.sqrt(2.5 / 4), rel=0.011)
    # where the squares already have the least longest move, the pass changes nothing
    a = np.array([[0.0, 0, 20], [0, 2.2, 20], [0, 4.4, 20]])
    assert bottleneck_assign(a, a + np.array([2.0, 0, 0]), LIM, np.arange(3)) is None


def _move_times(a, b):
    return st.rest_to_rest_time(
        b[:, None] - a[None], LIM.max_speed_xy, LIM.max_speed_z, LIM.max_acceleration
    )


def test_bottleneck_candidate_moves_are_those_of_a_brute_force_search():
    # the cell grid's moves of time <= theta against every (point, drone) pair's own time
    from skyform.show.bottleneck import candidate_moves

    rng = np.random.default_rng(7)
    for _ in range(20):
        a = rng.uniform(0, 60, (rng.integers(1, 80), 3))
        b = rng.uniform(0, 60, (rng.integers(1, 40), 3))
        T = _move_times(a, b)
        theta = float(rng.uniform(T.min(), T.max()))
        row, col, t = candidate_moves(a, b, theta, LIM)
        rr, cc = np.nonzero(T <= theta)
        assert sorted(zip(row.tolist(), col.tolist(), strict=True)) == sorted(
            zip(rr.tolist(), cc.tolist(), strict=True)
        )
        np.testing.assert_allclose(t, T[row, col])
        # sorted by point, then by time
        assert (np.diff(row) >= 0).all() and (np.diff(t)[np.diff(row) == 0] >= 0).all()
    assert candidate_moves(a, b, float(T.max()), LIM, cap=5) is None  # counted, not stored


def test_bottleneck_matching_is_as_large_as_scipys_from_any_start():
    # the compiled Hopcroft-Karp against scipy's maximum_bipartite_matching on random graphs,
    # from nothing and from a partial matching (a random subset of a maximum one)
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    from skyform.show.bottleneck import candidate_moves, max_matching

    rng = np.random.default_rng(11)
    for _ in range(40):
        k = int(rng.integers(1, 30))
        n = k + int(rng.integers(0, 10))
        a, b = rng.uniform(0, 40, (n, 3)), rng.uniform(0, 40, (k, 3))
        T = _move_times(a, b)
        theta = float(rng.uniform(T.min(), T.max()))
        moves = candidate_moves(a, b, theta, LIM)
        ref = maximum_bipartite_matching(csr_matrix((T <= theta).astype(np.int8)), "column")
        size = int((ref >= 0).sum())
        part = np.where(rng.random(k) < 0.5, ref, -1)
        for start in (None, part):
            mr = max_matching(*moves, theta, k, n, start)
            got = np.nonzero(mr >= 0)[0]
            assert got.size == size
            assert np.unique(mr[got]).size == got.size  # one point per drone
            assert (T[got, mr[got]] <= theta).all()


def test_bottleneck_longest_move_is_the_brute_force_optimum_to_one_percent():
    # the smallest threshold of the move times with a matching covering every point, found
    # by trying every threshold in turn; the pass's longest move lies within 1 % above it
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    from skyform.show import bottleneck as bn
    from skyform.show.assign import assign

    rng = np.random.default_rng(3)
    improved = 0
    for _ in range(60):
        k = int(rng.integers(2, 12))
        n = k + int(rng.integers(0, 4))
        a, b = rng.uniform(0, 30, (n, 3)), rng.uniform(0, 30, (k, 3))
        T = _move_times(a, b)
        best = next(
            th
            for th in np.unique(T)
            if (maximum_bipartite_matching(csr_matrix((T <= th).astype(np.int8)), "column")
                >= 0).all()
        )  # fmt: skip
        x0 = assign(a, b)
        xb = bn.bottleneck_assign(a, b, LIM, x0, info := {})
        hi = info["longest_s_sum_sq"]
        if xb is None:  # nothing worth it: the optimum is within the pass's threshold
            assert best >= bn.GAIN * hi - 1e-3 or hi - best <= bn.REL_TOL * hi + 1e-3
            continue
        improved += 1
        got = np.nonzero(xb >= 0)[0]
        assert np.array_equal(np.sort(xb[got]), np.arange(k))
        longest = T[xb[got], got].max()
        assert best - 1e-9 <= longest <= best * (1 + bn.REL_TOL) + 1e-9
    assert improved >= 10


@pytest.mark.parametrize("value", ["park", "standby ", 3])
def test_bad_spares_value_is_a_one_line_error(value):
    from skyform.show import show_from_data

    data = {
        "fleet": 2,
        "spares": value,
        "scenes": [{"name": "a", "formation": {"shape": "ring", "center": [0, 0, 20],
                                               "radius": 5}}],
    }  # fmt: skip
    with pytest.raises(ScenarioError) as e:
        show_from_data(data, "my-show.yaml")
    line = str(e.value)
    assert "\n" not in line
    assert line.startswith("my-show.yaml: spares: ")
    assert "'stay'" in line and "'standby'" in line and "'home'" in line


def test_bad_landing_value_is_a_one_line_error():
    from skyform.show import show_from_data

    data = {"fleet": 2, "landing": "nearest",
            "scenes": [{"name": "a", "formation": {"shape": "ring", "center": [0, 0, 20],
                                                   "radius": 5}}]}  # fmt: skip
    with pytest.raises(ScenarioError) as e:
        show_from_data(data, "my-show.yaml")
    assert str(e.value) == "my-show.yaml: landing: must be 'home' or 'any', got 'nearest'"


def _brute_conflicts(p, lo, hi, dt, a, b):
    """Every pair and every sample interval (the vectorised bound, no pruning)."""
    n = p.shape[1]
    i, k = np.triu_indices(n, 1)
    worst = np.full(i.size, np.inf)
    for j in range(p.shape[0] - 1):
        acc = st.block_acc(p, j, dt)
        d = st.interval_bound(p[j, i], p[j + 1, i], p[j, k], p[j + 1, k], acc[i], acc[k], dt)
        worst = np.minimum(worst, d)
    thr = st.pair_threshold(lo, hi, a[i], b[i], a[k], b[k])
    bad = worst < thr
    return {(int(x), int(y)) for x, y in zip(i[bad], k[bad], strict=True)}, worst


def _random_motions(rng, n, tau=0.1):
    a = rng.uniform([0, 0, 10], [25, 25, 14], (n, 3))
    b = rng.uniform([0, 0, 10], [25, 25, 14], (n, 3))
    way = np.stack([a, b], axis=1)
    na, nc = st._profile(way, 7.9, 2.9, 3.9, tau)
    start = rng.integers(0, 30, n)
    return st.Motions(way, na, nc, start, tau), a, b


def _seventy_motions():
    """70 random timed motions (seed 7), their sample spacing, positions over the whole
    horizon and the pair thresholds: (motions, a, b, dt, positions, lo, hi)."""
    m, a, b = _random_motions(np.random.default_rng(7), 70)
    h = 2 * int(m.end().max()) + 1
    p = m.positions(np.arange(m.n), 0, h)
    return m, a, b, 0.5 * m.tau, p, LIM.min_distance, LIM.min_distance + st.MARGIN


def test_compiled_pair_checks_agree_with_every_pair_on_every_interval():
    # the windowed k-d tree search and the compiled bound find exactly the pairs (and the
    # bounds) of the brute-force evaluation of every pair on every interval
    m, a, b, dt, p, lo, hi = _seventy_motions()
    pairs, dist = st.conflicts(p, None, lo, hi, dt, (a, b))
    want, worst = _brute_conflicts(p, lo, hi, dt, a, b)
    assert len(want) > 10  # the random motions do conflict
    got = {(int(x), int(y)) for x, y in pairs}
    assert got == want
    i, k = np.triu_indices(m.n, 1)
    lookup = dict(zip(zip(i.tolist(), k.tolist(), strict=True), worst, strict=True))
    np.testing.assert_allclose(dist, [lookup[q] for q in sorted(got)], atol=1e-9)


def test_candidate_delays_agree_with_the_delayed_motions_checked_pair_by_pair():
    rng = np.random.default_rng(11)
    m, a, b = _random_motions(rng, 40)
    dt = 0.5 * m.tau
    lo, hi = LIM.min_distance, LIM.min_distance + st.MARGIN
    P, F = np.arange(8), np.arange(8, 40)
    q = st.Motions(m.way[P], m.na[P], m.nc[P], np.zeros(P.size, np.int64), m.tau)
    base = q.positions(np.arange(P.size), 0, 2 * int(q.end().max()) + 1)
    placed = m.positions(F, 0, 2 * int(m.end()[F].max()) + 1)
    first = rng.integers(0, 5, P.size)
    bad = st.candidate_conflicts(base, first, 6, placed, lo, hi, dt, (a[P], b[P]), (a[F], b[F]))
    for r in range(P.size):
        for c in range(6):
            q.start[:] = 0
            q.start[r] = first[r] + c
            h = max(2 * int(q.end()[r]) + 1, placed.shape[0])
            mine = q.positions(np.array([r]), 0, h)
            ref = m.positions(F, 0, h)
            both = np.concatenate([mine, ref], axis=1)
            ends = (np.vstack([a[P][r : r + 1], a[F]]), np.vstack([b[P][r : r + 1], b[F]]))
            want, _ = _brute_conflicts(both, lo, hi, dt, *ends)
            assert bad[r, c] == any(x == 0 for x, _ in want), (r, c)
    assert bad.any() and not bad.all()


def test_a_drone_with_no_option_flies_in_a_later_wave_and_every_pair_keeps_its_distance(
    monkeypatch,
):
    # a column of ten drones streams across the crossing drone's line for seconds; with a delay
    # budget of nothing (no going first, no detour shapes) it finds no option, stays at its
    # start, and flies once the column is at rest
    monkeypatch.setattr(st, "CAP_FACTOR", 0)
    monkeypatch.setattr(st, "GO_FIRST", 0)
    monkeypatch.setattr(st, "WINDOW", 4)
    monkeypatch.setattr(st, "LADDER", ())
    col = np.array([[10.0, 5 - 2.5 * k, 20] for k in range(10)])
    a = np.vstack([[[0.0, 0, 20]], col])
    b = np.vstack([[[20.0, 0, 20]], col + np.array([0, 45, 0])])
    assert not st.schedule(a, b, LIM, NONE, first=np.arange(11) > 0).ok
    tr = st.waves(a, b, LIM, NONE, first=np.arange(11) > 0)
    assert tr.ok and tr.waves == 2 and tr.method.endswith("2 waves")
    m = tr.motions
    # the crossing drone starts once every drone of the first wave is at rest
    assert m.start[0] >= m.end()[1:].max()
    times = np.linspace(0.0, tr.duration, 8001)
    exact = st.sample_exact(m, np.arange(11), times)
    np.testing.assert_allclose(exact[-1], b, atol=1e-9)
    np.testing.assert_allclose(exact[times <= m.end()[1:].max() * m.tau, 0], a[[0]].repeat(
        (times <= m.end()[1:].max() * m.tau).sum(), 0), atol=1e-12)  # fmt: skip
    # the samples are the exact motions (Claim 1), and every pair keeps min_distance
    k = np.arange(tr.samples.shape[0])
    np.testing.assert_allclose(st.sample_exact(m, np.arange(11), k * tr.dt), tr.samples, atol=1e-9)
    i, j = np.triu_indices(11, 1)
    assert curve.norm(exact[:, i] - exact[:, j]).min() >= LIM.min_distance


def test_compiled_positions_equal_the_numpy_profile_formulas():
    rng = np.random.default_rng(3)
    m, _, _ = _random_motions(rng, 30)
    ways = st.layered_ways(m.way[:, 0], m.way[:, 1], NONE, 2.0, 100.0)  # three legs each
    na, nc = st._profile(ways, 7.9, 2.9, 3.9, m.tau)
    m3 = st.Motions(ways, na, nc, m.start, m.tau)
    idx = np.arange(3, 30, 2)
    shift = rng.integers(0, 4, idx.size)
    h = 2 * int(m3.end().max()) + 9
    np.testing.assert_allclose(
        m3.positions(idx, 2, h, shift), m3.positions_reference(idx, 2, h, shift), atol=1e-9
    )


def _wall(plane: str, cols: int = 6, rows: int = 5, spacing: float = 3.0) -> np.ndarray:
    """A grid of cols x rows points 3 m apart in the plane xz (a vertical wall at y = 0) or xy
    (a carpet at z = 30)."""
    u, v = np.meshgrid(np.arange(cols) * spacing, np.arange(rows) * spacing, indexing="ij")
    u, v = u.ravel(), v.ravel()
    if plane == "xz":
        return np.column_stack([u, np.zeros(u.size), 20.0 + v])
    return np.column_stack([u, v, np.full(u.size, 30.0)])


@pytest.mark.parametrize(("plane", "normal"), [("xz", [0, 1, 0]), ("xy", [0, 0, 1])])
def test_layers_along_the_normal_pass_drones_at_rest_in_their_plane(plane, normal):
    # a wall (or a carpet) of 30 drones 3 m apart: the four corners swap diagonally across the
    # grid, every other drone rests; in the plane each corner's straight line passes within
    # 2 m of drones at rest (0 m: it runs through them), so the corners must leave the plane
    from skyform.show import layers
    from skyform.show.transitions import closest_approach

    a = _wall(plane)
    corners = np.array([0, 4, 25, 29])
    b = a.copy()
    b[corners] = a[corners[::-1]]
    pairs, dist, _ = closest_approach(a, b, LIM.min_distance)
    assert pairs.shape[0] and dist.min() < 1e-9
    tr = layers.normal_layers(a, b, LIM, NONE)
    assert tr.ok and tr.method == "layered"
    np.testing.assert_allclose(tr.info["normal"], normal, atol=1e-12)
    m = tr.motions
    # the corners leave the plane along its normal and come back; the others never move
    off = (m.way[corners, 1] - a[corners]) @ np.asarray(normal, float)
    assert (np.abs(off) >= LIM.min_distance + 2 * st.MARGIN - 1e-9).all()
    rest = np.setdiff1d(np.arange(30), corners)
    assert (m.blocks()[rest] == m.blocks()[0]).all()
    np.testing.assert_allclose(m.way[rest], np.repeat(a[rest, None], 4, axis=1))
    # continuous time, an independent evaluation: the profile formulas densely, every pair
    times = np.linspace(0.0, tr.duration, 6001)
    exact = st.sample_exact(m, np.arange(30), times)
    np.testing.assert_allclose(exact[-1], b, atol=1e-9)
    i, j = np.triu_indices(30, 1)
    assert curve.norm(exact[:, i] - exact[:, j]).min() >= LIM.min_distance
    # and the samples the show flies are that motion
    k = np.arange(tr.samples.shape[0])
    np.testing.assert_allclose(st.sample_exact(m, np.arange(30), k * tr.dt), tr.samples, atol=1e-9)


def test_greedy_levels_keep_conflicting_drones_apart_and_stacked_drones_in_order():
    # four drones: 0-1 and 1-2 conflict in phase 2 (no shared level), 3 is stacked above 0
    # (its level above 0's by two steps with gap 2); all prefer level 0; hand-worked: 0 takes
    # 0, 1 takes 2 (1 is within the gap of 0), 2 takes 0, 3 takes 2
    nb_r = np.array([0, 1, 1, 2])
    nb_c = np.array([1, 0, 2, 1])
    order = np.argsort(nb_r, kind="stable")
    nb_ptr = np.searchsorted(nb_r[order], np.arange(5)).astype(np.int64)
    nb_idx = nb_c[order].astype(np.int64)
    below_ptr = np.array([0, 0, 0, 0, 1], np.int64)  # drone 3 is above drone 0
    below_idx = np.array([0], np.int64)
    above_ptr = np.array([0, 1, 1, 1, 1], np.int64)
    above_idx = np.array([3], np.int64)
    level = np.full(4, st.NO_LEVEL, np.int64)
    got = st.greedy_levels(np.arange(4, dtype=np.int64), np.zeros(4, np.int64), level, nb_ptr,
                           nb_idx, below_ptr, below_idx, above_ptr, above_idx,
                           np.full(4, -5, np.int64), np.full(4, 5, np.int64), -5, 5, 2)  # fmt: skip
    np.testing.assert_array_equal(got, [0, 2, 0, 2])


def test_a_spare_near_a_lit_point_steps_out_of_the_plane_by_one_level():
    # a wall at y = 0: the spare 1 m from a lit point moves 2.1 m along y; the spare 4 m away
    # stays; with the downwash ellipsoid's scale 2/3 the step is 2.1 / (2/3) = 3.15 m
    from skyform.show.spares import normal_targets

    pos = np.array([[0.0, 0, 20], [5, 0, 20], [1, 0, 20], [9, 0, 20]])
    active = np.array([True, True, False, False])
    goals = np.array([[0.0, 0, 21.5], [5, 0, 20], [0, 0, 0], [0, 0, 0]])
    t = normal_targets(pos, active, goals, np.array([0.0, 1, 0]), 2.0)
    np.testing.assert_allclose(t, [[0, 0, 21.5], [5, 0, 20], [1, 2.1, 20], [9, 0, 20]])
    t = normal_targets(pos, active, goals, np.array([0.0, 1, 0]), 2.0, 2.0 / 3.0)
    np.testing.assert_allclose(t[2], [1, 3.15, 20])


def test_the_layers_keep_the_check_rounding_beside_a_drone_arriving_just_past_the_margin():
    # a drone flies along a wall (y = 0) to a point 2.0502 m from a spare: just past
    # min_distance + margin (2.05 m), which the exact check cannot certify for a drone arriving
    # (it loses |acc| dt^2 / 8 on the last interval). The spare is closer than 2.1 m to the
    # point: it steps out along y by 2.1 m (brute force below). With the levels' rules at
    # 2.05 m both keep their own level and the check finds the pair at 2.0486 m; at 2.05 m plus
    # the check's rounding the spare takes the next level, the check passes, and densely
    # sampled the pair keeps 2.05 m
    from skyform.show import layers
    from skyform.show.spares import normal_targets

    y = np.array([0.0, 1, 0])
    a = np.array([[-10.0, 0, 20], [2.0502, 0, 20]])
    active = np.array([True, False])
    goals = np.array([[0.0, 0, 20], [0, 0, 0]])
    b = normal_targets(a, active, goals, y, LIM.min_distance)
    np.testing.assert_allclose(b, [[0, 0, 20], [2.0502, 2.1, 20]])
    lo, hi, h, _, _, vxy, vz, acc, _ = layers._scales(LIM)
    moving = np.array([True, True])
    found = []
    for reach in (hi, hi + st.check_rounding(acc)):
        lv, _ = layers.levels_along(a, b, y, h, reach)
        m = layers._legs(layers.layer_ways(a, b, y, lv), moving, vxy, vz, acc)
        t = layers._sampled(m, moving)
        found.append((lv, st.conflicts(t.samples, None, lo, hi, t.dt, (a, b))[1]))
    np.testing.assert_allclose(found[0][0], [0.0, 0.0])
    assert found[0][1].size == 1 and found[0][1][0] < hi
    np.testing.assert_allclose(found[1][0], [0.0, 2.1])
    assert found[1][1].size == 0
    tr = layers.normal_layers(a, b, LIM, NONE, [y])
    assert tr.ok
    exact = st.sample_exact(tr.motions, np.arange(2), np.linspace(0.0, tr.duration, 20001))
    assert curve.norm(exact[:, 0] - exact[:, 1]).min() >= hi - 1e-9


def test_spares_left_in_the_plane_keep_two_margins_from_every_lit_point_brute_force():
    # random spares around random lit points in the plane y = 0: a spare moves (by exactly
    # 2.1 m along y) if and only if some lit point is closer than 2.1 m (every pair measured)
    from skyform.show.spares import normal_targets

    rng = np.random.default_rng(5)
    pos = np.column_stack([rng.uniform(0, 20, 300), np.zeros(300), rng.uniform(0, 20, 300)])
    active = rng.random(300) < 0.3
    goals = np.where(active[:, None], pos + rng.normal(0, 3, (300, 3)) * [1, 0, 1], 0.0)
    t = normal_targets(pos, active, goals, np.array([0.0, 1, 0]), 2.0)
    d = curve.norm(pos[~active, None] - goals[active][None]).min(axis=1)
    step = t[~active] - pos[~active]
    moved = curve.norm(step) > 0
    np.testing.assert_array_equal(moved, d < 2.1)
    np.testing.assert_allclose(step[moved], np.tile([0, 2.1, 0], (int(moved.sum()), 1)))
    assert moved.any() and (~moved).any()
    np.testing.assert_array_equal(t[active], goals[active])


def test_spares_that_stay_keep_the_downwash_ellipsoid_hand_computed():
    # a lit drone resting at (0, 0, 20), a spare 3 m below it: clear of a 2 m sphere, but with
    # min_vertical_distance 4 (scale s = 1/2) it is 1.5 m away in the ellipsoid's metric. In
    # squashed z the point is at 10, the spare at 8.5; pushed straight down to 2.05 m: squashed
    # z 7.95, so z = 15.9, and then sqrt((s * 4.1)^2) = 2.05 m as an ellipsoid
    from skyform.core.downwash import ellipsoid_distance
    from skyform.show.spares import normal_targets

    pos = np.array([[0.0, 0, 20], [0, 0, 17]])
    active = np.array([True, False])
    goals = np.array([[0.0, 0, 20], [0, 0, 0]])
    target, moved = spare_targets("stay", pos, active, goals, pos, pos, 2.0)
    assert not moved.any()
    np.testing.assert_array_equal(target, pos)
    target, moved = spare_targets("stay", pos, active, goals, pos, pos, 2.0, vertical_scale=0.5)
    assert moved[1] and not moved[0]
    np.testing.assert_allclose(target[1], [0, 0, 15.9], atol=1e-5)
    assert ellipsoid_distance(target[1] - target[0], 0.5) == pytest.approx(2.05, abs=1e-5)
    # the layers' spares: the same spare in a wall at y = 0 steps out along y by 2.1 / s = 4.2 m
    t = normal_targets(pos, active, goals, np.array([0.0, 1, 0]), 2.0)
    np.testing.assert_array_equal(t[1], pos[1])
    t = normal_targets(pos, active, goals, np.array([0.0, 1, 0]), 2.0, 0.5)
    np.testing.assert_allclose(t[1], [0, 4.2, 17])


def test_a_schedule_keeps_the_downwash_ellipsoid_when_it_is_taller_than_min_distance():
    # a drone flies level 2.5 m below a drone at rest: as a sphere (2 m) the straight line is
    # safe; with min_vertical_distance 3 m it is not (the ellipsoid's distance 2.5 x 2/3 =
    # 1.67 m), and the schedule must keep the ellipsoid in continuous time
    from skyform.core.downwash import ellipsoid_distance

    a = np.array([[0.0, 0, 10], [5, 0, 12.5]])
    b = np.array([[10.0, 0, 10], [5, 0, 12.5]])
    sphere = st.schedule(a, b, LIM, NONE)
    assert sphere.ok and sphere.method == "synchronised"
    lim = Limits(min_vertical_distance=3.0)
    s = lim.vertical_scale
    times = np.linspace(0.0, sphere.duration, 4001)
    ex = st.sample_exact(sphere.motions, np.arange(2), times)
    assert ellipsoid_distance(ex[:, 0] - ex[:, 1], s).min() < lim.min_distance  # it can fail
    tr = st.schedule(a, b, lim, NONE)
    assert tr.ok and tr.method != "synchronised"
    times = np.linspace(0.0, tr.duration, 8001)
    ex = st.sample_exact(tr.motions, np.arange(2), times)
    np.testing.assert_allclose(ex[-1], b, atol=1e-9)
    assert ellipsoid_distance(ex[:, 0] - ex[:, 1], s).min() >= lim.min_distance
    # the layers keep it too
    from skyform.show import layers

    lay = layers.normal_layers(a, b, lim, NONE)
    assert lay.ok
    times = np.linspace(0.0, lay.duration, 8001)
    ex = st.sample_exact(lay.motions, np.arange(2), times)
    np.testing.assert_allclose(ex[-1], b, atol=1e-9)
    assert ellipsoid_distance(ex[:, 0] - ex[:, 1], s).min() >= lim.min_distance


def test_layers_avoid_a_level_that_a_solid_blocks():
    # the wall's corners swap as above; a post stands where level +1 (y = 2.1 m) would cross
    # the wall's middle: that level is forbidden to the drones whose lines pass it, and the
    # flight keeps min_clearance from the post and min_distance between every pair, densely
    from skyform.geometry.obstacles import Cylinder, clearance
    from skyform.show import layers

    a = _wall("xz")
    corners = np.array([0, 4, 25, 29])
    b = a.copy()
    b[corners] = a[corners[::-1]]
    post = ObstacleArrays.of([Cylinder(7.5, 2.1, 0.3, 60.0)])
    free = layers.normal_layers(a, b, LIM, NONE, [np.array([0.0, 1, 0])])
    assert free.ok and np.isclose(free.motions.way[corners, 1, 1], 2.1).any()  # it can fail
    tr = layers.normal_layers(a, b, LIM, post, [np.array([0.0, 1, 0])])
    assert tr.ok and tr.method == "layered"
    assert not np.isclose(tr.motions.way[corners, 1, 1], 2.1).any()
    times = np.linspace(0.0, tr.duration, 6001)
    exact = st.sample_exact(tr.motions, np.arange(30), times)
    np.testing.assert_allclose(exact[-1], b, atol=1e-9)
    assert clearance(exact.reshape(-1, 3), post).min() >= LIM.min_clearance
    i, j = np.triu_indices(30, 1)
    assert curve.norm(exact[:, i] - exact[:, j]).min() >= LIM.min_distance


def test_a_landing_in_layers_descends_in_phase_two_and_keeps_every_pair_apart(monkeypatch):
    # three columns of five drones, 3 m apart one above the other, land on a 5 x 3 carpet of
    # standby points 3 m apart, each column spread across the carpet's rows (straight lines
    # cross); no drone rests, so phase 2 may descend by a common shift: the relative motions
    # are the level flight's
    from skyform.show import layers

    a = np.array([[x, 0.0, 20 + 3 * k] for x in (0.0, 3, 6) for k in range(5)])
    b = np.array([[3.0 * k, 3.0 * (x / 3) - 3, 5] for x in (0.0, 3, 6) for k in range(5)])
    b = b[np.r_[4, 3, 2, 1, 0, 9, 8, 7, 6, 5, 14, 13, 12, 11, 10]]
    monkeypatch.setattr(layers, "VARIANTS", layers.VARIANTS[:1])  # the three phases only
    monkeypatch.setattr(layers, "SHIFTS", (0.0,))
    monkeypatch.setattr(layers, "REACHES", ())  # not each drone toward its point
    level = layers.normal_layers(a, b, LIM, NONE, [np.array([0.0, 0, 1])])
    assert level.ok
    monkeypatch.setattr(layers, "SHIFTS", (0.0, 1.0))
    tr = layers.normal_layers(a, b, LIM, NONE, [np.array([0.0, 0, 1])])
    assert tr.ok and "shifted" in tr.info["phases"] and tr.duration < level.duration
    assert tr.ok and tr.method == "layered"
    times = np.linspace(0.0, tr.duration, 6001)
    exact = st.sample_exact(tr.motions, np.arange(15), times)
    np.testing.assert_allclose(exact[-1], b, atol=1e-9)
    i, j = np.triu_indices(15, 1)
    assert curve.norm(exact[:, i] - exact[:, j]).min() >= LIM.min_distance
    # phase 2 descends by one common amount for every drone
    drop = tr.motions.way[:, 2, 2] - tr.motions.way[:, 1, 2]
    assert drop.max() - drop.min() < 1e-9 and drop.max() < 0


def test_an_undecided_segment_is_probed_again_and_stays_a_lower_bound():
    # a landing line that ends 0.30 m beside a mast (1.8 m from its axis, radius 1.5): the
    # probes 0.5 m apart leave it undecided against 0.25 m (the bound loses half a spacing);
    # probed again it clears 0.25 m, and stays below the true clearance (dense sampling)
    from skyform.geometry.obstacles import Cylinder, clearance
    from skyform.show.transitions import segment_clearance

    mast = ObstacleArrays.of([Cylinder(24.0, 8.0, 1.5, 60.0)])
    a = np.array([[10.91, 0.0, 37.82], [10.0, 8.0, 30.0]])
    b = np.array([[22.5, 9.0, 5.0], [30.0, 8.0, 30.0]])  # the second goes through the mast
    u = np.linspace(0.0, 1.0, 200001)[:, None, None]
    true = clearance((a[None] + u * (b - a)[None]).reshape(-1, 3), mast).reshape(-1, 2).min(0)
    assert true[0] == pytest.approx(np.hypot(1.5, 1.0) - 1.5, abs=1e-6) and true[1] < 0
    coarse, _ = segment_clearance(a, b, mast)
    fine, which = segment_clearance(a, b, mast, need=0.25)
    assert coarse[0] < 0.25 <= fine[0] <= true[0] + 1e-9
    assert fine[1] == coarse[1] < 0  # decided by its probes: not probed again
    assert (which == 0).all()


def test_a_drone_enters_a_wall_square_to_it_when_nothing_else_passes():
    # a wall (plane y = 0) of drones at rest 2.5 m apart with a gap at the origin, and one
    # drone coming in at 45 degrees: its straight line passes 1.80 m from a neighbour at rest,
    # and so do the level, vertical, side and altitude-layer shapes (the gap has neighbours on
    # all four sides); across the wall's normal first, then along it, it keeps 2.5 m
    wall = np.array([[-2.5, 0, 30], [2.5, 0, 30], [0, 0, 32.5], [0, 0, 27.5]])
    a = np.vstack([wall, [[10.0, 10.0, 30.0]]])
    b = np.vstack([wall, [[0.0, 0.0, 30.0]]])
    assert not st.schedule(a, b, LIM, NONE).ok
    tr = st.schedule(a, b, LIM, NONE, normal=np.array([0.0, 1.0, 0.0]))
    assert tr.ok and tr.method == "layered"
    way = tr.motions.way[4]
    np.testing.assert_allclose(way[1], [0.0, 10.0, 30.0])  # across first, then along y
    times = np.linspace(0.0, tr.duration, 4001)
    exact = st.sample_exact(tr.motions, np.arange(5), times)
    gaps = curve.norm(exact[:, 4, None] - exact[:, :4]).min()
    assert gaps >= LIM.min_distance and gaps == pytest.approx(2.5, abs=1e-6)
    np.testing.assert_allclose(exact[-1, 4], [0.0, 0.0, 30.0], atol=1e-9)
    # a vertical normal adds nothing (level and vertical first are its shapes)
    assert not st.schedule(a, b, LIM, NONE, normal=np.array([0.0, 0.0, 1.0])).ok


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_assignment_floor_is_the_brute_force_bottleneck(seed):
    # every one-to-one map of 6 drones to 4 points enumerated: the least longest rest-to-rest
    # time over them, against the bisection's floor; the per-point bound is below it (two
    # points share their nearest drone, so strictly below)
    import itertools

    from skyform.show.bottleneck import assignment_floor

    rng = np.random.default_rng(seed)
    a = rng.uniform([-20, -20, 5], [20, 20, 40], (6, 3))
    b = rng.uniform([-20, -20, 5], [20, 20, 40], (4, 3))
    b[:2] = a[0] + np.array([[3.0, 0, 0], [-3.0, 0, 0]])  # their nearest drone is the same
    b[2:] = a[2:4] + np.array([[1.0, 0, 0], [0, 1.0, 0]])
    t = st.rest_to_rest_time(
        b[None] - a[:, None], LIM.max_speed_xy, LIM.max_speed_z, LIM.max_acceleration
    )
    brute = min(max(t[i, j] for j, i in enumerate(p)) for p in itertools.permutations(range(6), 4))
    got = assignment_floor(a, b, LIM, rel_tol=1e-6)
    assert got == pytest.approx(brute, rel=2e-6)
    assert st.lower_bound(a, b, LIM) < got - 0.1


def test_segment_clearance_with_a_floor_is_a_lower_bound_and_probes_every_near_segment():
    # random segments around a cylinder, a cone and a prism: against dense sampling of the
    # true clearance, the floored values are lower bounds; below the floor they are within
    # half a probe spacing (<= 0.25 m) of the truth, and the unprobed ones are clear of it
    from skyform.geometry.obstacles import Cone, Cylinder, Prism, clearance
    from skyform.show.transitions import cylinder_gap, segment_clearance

    obs = ObstacleArrays.of([Cylinder(0.0, 0.0, 3.0, 12.0), Cone(20.0, 5.0, 4.0, 10.0),
                             Prism(((-20.0, -5.0), (-14.0, -5.0), (-14.0, 2.0)), 8.0)])  # fmt: skip
    rng = np.random.default_rng(5)
    a = rng.uniform([-40, -25, 0], [40, 25, 20], (300, 3))
    b = a + rng.normal(0.0, 12.0, (300, 3))
    b[:, 2] = np.abs(b[:, 2])
    floor = 2.5
    got, which = segment_clearance(a, b, obs, floor=floor)
    u = np.linspace(0.0, 1.0, 1201)[:, None, None]
    c = clearance((a[None] + u * (b - a)[None]).reshape(-1, 3), obs).reshape(1201, 300, 3)
    true = c.min(axis=(0, 2))
    assert (got <= true + 1e-9).all()
    near = got < floor
    assert 20 < near.sum() < 280  # both kinds are exercised
    assert (true[near] - got[near] <= 0.25 + 1e-6).all()
    # the obstacle named is the one nearest at the segment's closest probe (ties aside)
    per = c.min(axis=0)
    assert (per[near.nonzero()[0], which[near]] <= true[near] + 0.25 + 1e-6).all()
    # far segments: the gap to the bounding cylinders, below the truth wherever it is > 0
    gap = cylinder_gap(a, b, obs)
    assert (gap[gap > 0] <= per[gap > 0] + 1e-9).all()
    far = gap.min(axis=1) >= floor  # not probed: their gap is their value
    assert far.sum() > 20
    np.testing.assert_allclose(got[far], gap[far].min(axis=1))
    # the threshold test agrees with the unfloored function wherever the truth is not within
    # one probe spacing of the floor
    plain, _ = segment_clearance(a, b, obs)
    firm = np.abs(true - floor) > 0.5
    np.testing.assert_array_equal((got < floor)[firm], (plain < floor)[firm])


def test_spares_too_close_are_those_of_a_brute_force_search():
    # every spare against every corridor (exact point-segment distance) and every other spare
    from skyform.show.spares import too_close

    rng = np.random.default_rng(9)
    p = rng.uniform(0, 40, (400, 3))
    sa = rng.uniform(0, 40, (60, 3))
    sb = sa + rng.normal(0, 8, (60, 3))
    sb[:5] = sa[:5]  # points (a formation's own) as well as lines
    r, md = 2.05, 2.0
    d = sb - sa
    u = np.clip(((p[:, None] - sa[None]) * d[None]).sum(-1)
                / np.maximum((d * d).sum(-1), 1e-300)[None], 0, 1)  # fmt: skip
    seg = curve.norm(p[:, None] - (sa[None] + u[..., None] * d[None])).min(axis=1)
    pp = curve.norm(p[:, None] - p[None])
    np.fill_diagonal(pp, np.inf)
    want = (seg < r - 1e-6) | (pp.min(axis=1) < md)
    assert 10 < want.sum() < 390
    np.testing.assert_array_equal(too_close(p, sa, sb, r, md), want)


def test_cross_pairs_of_the_cell_grid_are_those_of_a_brute_force_search():
    from skyform.geometry.neighbours import cross_pairs

    rng = np.random.default_rng(2)
    P = rng.uniform(-30, 30, (500, 3))
    Q = rng.uniform(-30, 30, (300, 3))
    for radius in (0.5, 3.0, 11.0):
        qi, pi = cross_pairs(P, Q, radius)
        d = curve.norm(Q[:, None] - P[None])
        want = set(zip(*np.nonzero(d <= radius), strict=True))
        assert set(zip(qi.tolist(), pi.tolist(), strict=True)) == want
        assert qi.size == len(want)  # each pair once
    assert cross_pairs(P, Q, 11.0, cap=10) is None


def test_nearest_neighbour_series_equals_a_k_d_tree_per_frame():
    # the cell grid's closest pair per frame, dense and sparse frames (the latter through the
    # k-d tree), against a k-d tree's nearest neighbours frame by frame, to the last digit
    from scipy.spatial import KDTree

    from skyform.apf.metrics import nearest_neighbour_series

    rng = np.random.default_rng(4)
    for n, spread in ((2, 3.0), (40, 10.0), (300, 30.0), (300, 900.0)):
        tr = rng.uniform(-spread, spread, (12, n, 3))
        want = [KDTree(f).query(f, k=2)[0][:, 1].min() for f in tr]
        np.testing.assert_array_equal(nearest_neighbour_series(tr), want)
    # the pair named is one at that distance
    from skyform.geometry.neighbours import closest_pair_series

    tr = rng.uniform(-20.0, 20.0, (12, 200, 3))
    d, i, k = closest_pair_series(tr, 5.0)
    ok = np.isfinite(d)
    assert ok.all() and (i < k).all()
    np.testing.assert_array_equal(d[ok], curve.norm(tr[ok, i[ok]] - tr[ok, k[ok]]))


def test_a_few_motions_against_many_find_the_pairs_of_every_pair_on_every_interval():
    # conflicts of a few query motions against the others (the references pre-filtered by
    # their boxes over the whole horizon) are the cross pairs of the brute-force evaluation
    m, a, b, dt, p, lo, hi = _seventy_motions()
    want, worst = _brute_conflicts(p, lo, hi, dt, a, b)
    i, k = np.triu_indices(m.n, 1)
    lookup = dict(zip(zip(i.tolist(), k.tolist(), strict=True), worst, strict=True))
    found = 0
    for q in (np.array([3]), np.arange(0, 12), np.array([5, 40, 41])):
        f = np.setdiff1d(np.arange(m.n), q)
        pairs, dist = st.conflicts(p[:, q], p[:, f], lo, hi, dt, (a[q], b[q]), (a[f], b[f]))
        got = {(int(q[x]), int(f[y])) for x, y in pairs}
        cross = {(x, y) for x, y in ((u, v) for u, v in want) if x in q and y in f}
        cross |= {(y, x) for x, y in want if y in q and x in f}
        assert got == cross
        np.testing.assert_allclose(
            dist, [lookup[tuple(sorted((int(q[x]), int(f[y]))))] for x, y in pairs], atol=1e-9
        )
        found += len(got)
    assert found > 3


# two formations of six drones whose composed assignments leave the drones over other homes
# than their own (found by a seeded search; asserted below)
ANY_A = [[0.9, 4.3, 19.1], [-2.5, 2.5, 21.4], [3.0, -2.1, 21.1], [5.2, 5.7, 13.1],
         [-3.3, 4.6, 14.7], [-6.8, 2.9, 20.0]]  # fmt: skip
ANY_B = [[2.3, -2.5, 17.6], [-7.7, 1.0, 20.6], [-6.8, -1.9, 13.6], [-1.9, -7.8, 20.3],
         [-0.1, -1.0, 18.0], [5.6, -3.3, 14.7]]  # fmt: skip


def _any_show(landing: str, transition: str):
    from skyform.show import show_from_data

    return show_from_data({
        "fleet": 6, "homes": {"grid": {"spacing": 3, "columns": 3}}, "landing": landing,
        "transition": transition,
        "scenes": [{"name": "a", "formation": {"shape": "points", "points": ANY_A}},
                   {"name": "b", "formation": {"shape": "points", "points": ANY_B}}],
    })  # fmt: skip


def _landing_spots(show, res) -> np.ndarray:
    """The home each drone ends on (its index), from the plan's last frame."""
    fin = res.trajectory[-1]
    d = curve.norm(fin[:, None] - show.homes[None])
    assert d.min(axis=1).max() < 1e-6  # every drone on a home
    return d.argmin(axis=1)


def test_landing_on_any_home_is_the_brute_force_sum_of_squares_assignment():
    import itertools

    from skyform.show import plan_show

    show = _any_show("any", "straight")
    res = plan_show(show)
    rec = res.scenes[-1]
    spot = _landing_spots(show, res)
    assert sorted(spot.tolist()) == list(range(6))  # one drone per home
    own_home = spot == np.arange(6)
    assert (~own_home).sum() >= 2 and rec["own_home"] == int(own_home.sum())
    f0 = rec["legs"][0][0]
    a, above = res.trajectory[f0], show.standby
    cost = {p: float(((above[list(p)] - a) ** 2).sum()) for p in itertools.permutations(range(6))}
    best = min(cost.values())
    assert cost[tuple(spot.tolist())] == pytest.approx(best, rel=1e-9)
    # the drones reached where they landed (not their own homes)
    assert res.reached.all()
    own = plan_show(_any_show("home", "straight"))
    np.testing.assert_allclose(own.trajectory[-1], show.homes, atol=1e-9)


def test_landing_on_any_home_flies_synchronised_where_the_own_homes_cross():
    from skyform.safety.check import check_show
    from skyform.show import plan_show, time_show
    from skyform.show.transitions import straight_verdict

    show = _any_show("any", "timed")
    res = plan_show(show)
    rec = res.scenes[-1]
    assert rec["method"] == "synchronised"
    # the lines back to the own homes cross: not safe as synchronised lines
    start = res.trajectory[rec["legs"][0][0]]
    v = straight_verdict(start, show.standby, NONE, LIM.min_distance, LIM.min_clearance)
    assert not v["safe"] and v["pairs_too_close"] >= 1
    # the bound, recomputed on every pair: every home's standby point reached by some drone,
    # every drone at one (a move and its reverse take the same time)
    f0, f1 = rec["legs"][0]
    a, above = res.trajectory[f0], show.standby
    T = st.rest_to_rest_time(above[None] - a[:, None], LIM.max_speed_xy, LIM.max_speed_z,
                             LIM.max_acceleration)  # fmt: skip
    assert rec["bound_s"] == pytest.approx(max(T.min(0).max(), T.min(1).max()), abs=1e-3)
    assert rec["bound_s"] <= rec["duration_s"]
    spot = _landing_spots(show, res)
    np.testing.assert_allclose(res.trajectory[f1], above[spot], atol=1e-9)
    # continuous time: the timed show sampled densely keeps every pair apart, and the check
    timed = time_show(res)
    report = check_show(timed, res.setup.obstacles, LIM)
    assert report.safe, [c.name for c in report.failed()]
    seg = timed.segment("landing")
    assert seg is not None
    p = timed.at(np.linspace(seg[0], seg[1], 4001))
    i, j = np.triu_indices(6, 1)
    assert curve.norm(p[:, i] - p[:, j]).min() >= LIM.min_distance
    assert p[-1, :, 2].max() < 1e-6 and res.reached.all()


def test_each_drone_toward_its_point_keeps_the_layers_rules_and_every_pair_apart(monkeypatch):
    # three columns of five drones, 3 m apart one above the other, land on a 5 x 3 carpet of
    # standby points (their lines cross); phase 2 ends on each drone's own level toward its
    # point: the pairs of rules (A) and (B) keep their order and h, no drone passes its point
    from skyform.show import layers

    a = np.array([[x, 0.0, 20 + 3 * k] for x in (0.0, 3, 6) for k in range(5)])
    b = np.array([[3.0 * k, 3.0 * (x / 3) - 3, 5] for x in (0.0, 3, 6) for k in range(5)])
    b = b[np.r_[4, 3, 2, 1, 0, 9, 8, 7, 6, 5, 14, 13, 12, 11, 10]]
    hi, h = LIM.min_distance + st.MARGIN, LIM.min_distance + 2 * st.MARGIN
    z = np.array([0.0, 0, 1])
    lv, _ = layers.levels_along(a, b, z, h, hi, (1.0, LIM.max_altitude - 0.5))
    pr = layers.end_pairs(a, b, z, hi)
    assert pr.shape[0] > 0
    for reach in (4.0, math.inf):
        m = layers.end_levels(b, z, lv, pr, h, reach)
        assert m is not None
        assert (m >= b[:, 2] - 1e-9).all() and (m <= lv + 1e-9).all()
        assert (m >= lv - reach - 1e-9).all()
        dl, dm = lv[pr[:, 0]] - lv[pr[:, 1]], m[pr[:, 0]] - m[pr[:, 1]]
        assert (np.sign(dl) == np.sign(dm)).all() and (np.abs(dm) >= h - 1e-9).all()
        # the least such levels: every drone is at its floor or h above a pair's lower drone
        floor = np.maximum(b[:, 2], lv - reach)
        low = np.where(dl < 0, pr[:, 0], pr[:, 1])
        up = np.where(dl < 0, pr[:, 1], pr[:, 0])
        tight = np.isclose(m, floor)
        tight[up[np.isclose(m[up], m[low] + h)]] = True
        assert tight.all()
    # flown: the variant toward the points alone against the common shift alone
    monkeypatch.setattr(layers, "VARIANTS", layers.VARIANTS[:1])
    monkeypatch.setattr(layers, "SHIFTS", (0.0, 1.0))
    monkeypatch.setattr(layers, "REACHES", ())
    shifted = layers.normal_layers(a, b, LIM, NONE, [z])
    monkeypatch.setattr(layers, "SHIFTS", ())
    monkeypatch.setattr(layers, "REACHES", (math.inf,))
    tr = layers.normal_layers(a, b, LIM, NONE, [z])
    assert shifted.ok and tr.ok and tr.info["phases"] == layers.TOWARD
    assert tr.duration < shifted.duration
    times = np.linspace(0.0, tr.duration, 6001)
    exact = st.sample_exact(tr.motions, np.arange(15), times)
    np.testing.assert_allclose(exact[-1], b, atol=1e-9)
    i, j = np.triu_indices(15, 1)
    assert curve.norm(exact[:, i] - exact[:, j]).min() >= LIM.min_distance


def test_each_line_at_its_own_pace_is_shorter_than_the_common_shape_and_keeps_apart():
    # a long level line and a short climb 5 m beside it: the common trapezoid is held back by
    # the climb's speed and the level line's acceleration (hand computed: 1 / v + v / a with
    # v = min(7.92 / 16, 2.97 / 10), a = 3.96 / 16: 4.57 s); each on its own fastest profile,
    # the climb's 10 / 2.97 + 2.97 / 3.96 = 4.12 s is the longest
    from skyform.safety.check import check_show
    from skyform.show import plan_show, show_from_data, time_show

    a = np.array([[0.0, 0, 10], [10.0, 5, 10]])
    b = np.array([[16.0, 0, 10], [10.0, 5, 20]])
    common = st.schedule(a, b, LIM, NONE)
    own = st.schedule(a, b, LIM, NONE, pace="own")
    assert common.ok and own.ok and common.method == "synchronised"
    v, acc = min(0.99 * 8 / 16, 0.99 * 3 / 10), 0.99 * 4 / 16
    assert common.duration >= 1 / v + v / acc - 1e-9
    assert own.duration < 10 / 2.97 + 2.97 / 3.96 + 3 * own.motions.tau < common.duration
    times = np.linspace(0.0, own.duration, 4001)
    exact = st.sample_exact(own.motions, np.arange(2), times)
    np.testing.assert_allclose(exact[-1], b, atol=1e-9)
    assert curve.norm(exact[:, 0] - exact[:, 1]).min() >= LIM.min_distance
    k = np.arange(own.samples.shape[0])
    np.testing.assert_allclose(st.sample_exact(own.motions, np.arange(2), k * own.dt),
                               own.samples, atol=1e-9)  # fmt: skip
    # in a show the shorter is flown, and the timed show passes the check
    scenes = [{"name": "start", "formation": {"shape": "points", "points": a.tolist()}},
              {"name": "go", "formation": {"shape": "points", "points": b.tolist()}}]  # fmt: skip
    data = {"fleet": 2, "transition": "timed", "homes": {"points": a[:, :2].tolist()},
            "scenes": scenes}  # fmt: skip
    res = plan_show(show_from_data(data))
    rec = res.scenes[2]
    assert rec["duration_s"] == pytest.approx(own.duration, abs=1e-9)
    assert rec["schedule"]["pace"]["common"] == pytest.approx(common.duration, abs=1e-3)
    report = check_show(time_show(res), res.setup.obstacles, LIM)
    assert report.safe, [c.name for c in report.failed()]


def test_a_small_fleet_tries_the_schedule_even_when_the_layers_pass_and_many_lines_conflict():
    # designer-240's landing on any home: the straight lines conflict in many pairs, the layers
    # along z pass (three phases, 27.8 s), and the schedule's detours fly shorter (18.0 s): a
    # fleet of at most COMPARE_MAX drones tries both and keeps the shorter
    import importlib.util

    from skyform.safety.check import check_show
    from skyform.show import plan_show, show_from_data, time_show

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location(
        "storyboards", root / "benchmarks" / "storyboards.py"
    )
    assert spec is not None and spec.loader is not None
    sb = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sb)
    data = yaml.safe_load(sb.STORYBOARDS["designer-240"])
    show = show_from_data({**data, "transition": "timed", "spares": "stay", "landing": "any"})
    res = plan_show(show)
    rec = res.scenes[-1]
    layered = rec["schedule"]["normal_layers"] if "normal_layers" in rec["schedule"] else None
    assert rec["method"] != "layered" and layered is not None and layered.get("phases_s")
    assert rec["duration_s"] < sum(layered["phases_s"])
    report = check_show(time_show(res), res.setup.obstacles, show.spec.limits)
    assert report.safe and res.reached.all()
