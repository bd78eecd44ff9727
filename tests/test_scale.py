"""The fast paths of timing, takeoff and loading at scale give what the slow paths give.

Small synthetic shows (a few hundred drones); every comparison is exact (the same frames, the
same spots, the same verdict), never timed."""

from __future__ import annotations

import numpy as np

from skyform.flight import profile, smooth
from skyform.geometry.obstacles import Cone, Cylinder, ObstacleArrays, clearance, clearance_bound


def _zigzag_block(n_side=12, frames=240, spacing=2.6, seed=0):
    """A block of n_side^2 drones flying 60 m along x with a zig-zag of a few cm per iteration
    and a slow lateral wobble, so that smoothing moves drones toward each other and the
    obstacles."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(n_side), np.arange(n_side)), -1).reshape(-1, 2) * spacing
    n = g.shape[0]
    u = np.linspace(0.0, 1.0, frames)[:, None]
    x = g[None, :, 0] + 60.0 * u
    y = g[None, :, 1] + 1.5 * np.sin(2 * np.pi * (3 * u + rng.random(n)[None]))
    z = np.full((frames, n), 10.0) + 0.5 * np.sin(2 * np.pi * (2 * u + rng.random(n)[None]))
    raw = np.stack([x, y, z], axis=2)
    raw[1:-1:2] += rng.normal(0.0, 0.08, size=raw[1:-1:2].shape)
    return raw


OBSTACLES = ObstacleArrays.of(
    [Cylinder(30.0, 10.0, 1.5, 30.0), Cone(45.0, 20.0, 3.0, 12.0), Cylinder(20.0, 28.0, 1.0, 9.0)]
)


def test_clearance_bound_is_below_the_clearance_wherever_positive():
    rng = np.random.default_rng(3)
    pts = rng.uniform([0, 0, -1], [60, 40, 35], size=(5000, 3))
    lb = clearance_bound(pts, OBSTACLES)
    c = clearance(pts, OBSTACLES)
    pos = lb > 0
    assert pos.mean() > 0.5 and np.all(c[pos] >= lb[pos] - 1e-12)
    # the cone's apex region: above its top the bound is the height difference, exact on the axis
    assert clearance_bound(np.array([[45.0, 20.0, 15.0]]), OBSTACLES)[0, 1] == 3.0


def test_incremental_recheck_gives_the_reference_frames():
    raw = _zigzag_block(spacing=2.2)
    rounds = []
    for guard_sep in (3.0, 0.5):  # pairs and obstacles; obstacles alone
        q_fast, st_fast = smooth.smooth_frames(raw, 10.0, OBSTACLES, 0.005, guard_sep, 3.0)
        q_ref, st_ref = smooth.smooth_frames(
            raw, 10.0, OBSTACLES, 0.005, guard_sep, 3.0, incremental=False
        )
        assert 0 < st_ref["raw_fraction"] < 0.5  # the re-check bites
        assert st_fast["rounds"] == st_ref["rounds"]
        assert np.array_equal(q_fast, q_ref)
        rounds.append(st_ref["rounds"])
    assert rounds[0] >= 5  # past the windowed rounds, into the drone-by-drone ones


def _ground_spots_reference(points, min_distance, spacing=None, obstacles=None, need=0.0):
    """ground_spots as it was (every moved drone against every spot so far): the reference."""
    from scipy.spatial import KDTree

    from skyform.flight.takeoff import GRID_FACTOR, _column_clearance, clear_columns

    xy = clear_columns(np.asarray(points, dtype=np.float64)[:, :2], obstacles, need)
    n = xy.shape[0]
    moved = np.zeros(n, dtype=bool)
    pairs = KDTree(xy).query_pairs(min_distance * (1 - 1e-9), output_type="ndarray")
    if pairs.size == 0:
        return xy, moved
    sp = max(float(spacing) if spacing is not None else GRID_FACTOR * min_distance, min_distance)
    clash = np.unique(pairs[:, 1])
    moved[clash] = True
    taken = KDTree(np.array([xy[i] for i in range(n) if not moved[i]]))
    extra = []
    for i in clash.tolist():
        c = np.round(xy[i] / sp)
        for ring in range(0, 10_000):
            rng = np.arange(-ring, ring + 1)
            gx, gy = np.meshgrid(rng, rng)
            edge = (np.abs(gx) == ring) | (np.abs(gy) == ring)
            cand = (c + np.stack([gx[edge], gy[edge]], axis=1)) * sp
            cand = cand[np.argsort(np.linalg.norm(cand - xy[i], axis=1))]
            d, _ = taken.query(cand)
            ok = (d >= min_distance) & (_column_clearance(obstacles, cand) >= need)
            if extra:
                ok &= np.linalg.norm(cand[:, None] - np.array(extra)[None], axis=2).min(1) >= (
                    min_distance
                )
            if ok.any():
                extra.append(cand[np.argmax(ok)])
                xy[i] = extra[-1]
                break
    return xy, moved


def test_ground_spots_give_the_reference_spots():
    from skyform.flight.takeoff import ground_spots

    rng = np.random.default_rng(5)
    # 5 layers of a 7 x 7 block (columns of stacked drones clash) and a few loose drones
    g = np.stack(np.meshgrid(np.arange(7), np.arange(7), np.arange(5)), -1).reshape(-1, 3) * 3.0
    loose = rng.uniform([0, 0, 10], [30, 30, 20], (40, 3))
    pts = np.vstack([g + np.array([0.0, 0.0, 10.0]), loose])
    obs = ObstacleArrays.of([Cylinder(9.0, 9.0, 2.0, 40.0)])
    for spacing in (None, 2.0):  # 1.25 x min_distance; exactly min_distance
        xy, moved = ground_spots(pts, 2.0, spacing, obs, 0.5)
        ref_xy, ref_moved = _ground_spots_reference(pts, 2.0, spacing, obs, 0.5)
        assert moved.sum() > 150
        assert np.array_equal(moved, ref_moved) and np.array_equal(xy, ref_xy)


def _formation_show(n_side=10, seed=1, crossers=True):
    """A block of n_side^2 drones 2.2 m apart cruising 80 m together in long pieces (one every
    4 s) while every drone wobbles by its own small motion; two drones cross the block."""
    from skyform.core.timed import TimedShow

    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(n_side), np.arange(n_side)), -1).reshape(-1, 2) * 2.2
    n = g.shape[0]
    t = np.arange(0.0, 41.0, 4.0)
    u = (t / t[-1])[:, None]
    s = u * u * (3 - 2 * u)
    x = g[None, :, 0] + 80.0 * s + 0.4 * np.sin(2 * np.pi * (u + rng.random(n)))
    y = g[None, :, 1] + 0.4 * np.cos(2 * np.pi * (2 * u + rng.random(n)))
    z = np.full((t.size, n), 20.0) + 0.3 * rng.standard_normal((t.size, n))
    z[0], z[-1] = 20.0, 20.0
    pos = np.stack([x, y, z], axis=2)
    # two crossers through the block's middle, level with it, from opposite sides
    c = g.mean(axis=0)
    cross = np.stack(
        [np.stack([40 + c[0] + 60 * (0.5 - u[:, 0]), np.full(t.size, c[1] + 1.1),
                   np.full(t.size, 20.0 + 0.5 * k)], axis=1) for k in (0, 1)],
        axis=1,
    )  # fmt: skip
    if crossers:
        pos = np.concatenate([pos, cross], axis=1)
    n = pos.shape[1]
    return TimedShow(t, pos, tuple(f"d{i}" for i in range(n)), ("#ffffff",) * n, float(t[-1]))


def test_common_motion_pair_search_gives_the_reference_report():
    from skyform.safety.check import check_show
    from skyform.scenario.model import Limits

    lim = Limits(max_speed_xy=50, max_speed_z=50, max_acceleration=50)
    plain, crossed = _formation_show(crossers=False), _formation_show()
    verdicts = []
    for show, obs, min_distance in (
        (plain, None, 1.0),
        (plain, None, 2.0),
        (crossed, OBSTACLES, 2.0),
    ):
        lim_d = lim.with_overrides(min_distance=min_distance)
        fast = check_show(show, obs, lim_d).to_dict()
        ref = check_show(show, obs, lim_d, common_motion=False).to_dict()
        fast.pop("check_time_s"), ref.pop("check_time_s")
        assert fast == ref
        verdicts.append((ref["safe"], ref["total_violations"]))
    assert verdicts[0] == (True, 0) and not verdicts[1][0] and verdicts[2][1] > 10


def test_compiled_curve_maxima_equal_the_numpy_bounds():
    show = _formation_show()
    v = show.curve_velocities()
    fast = profile.curve_maxima(show.times, show.positions, v)
    ref = profile._curve_maxima_numpy(show.times, show.positions, v)
    assert fast == ref and min(fast) > 0


def test_compiled_sampling_equals_the_numpy_hermite():
    from skyform.core import curve

    raw = _zigzag_block(n_side=4, frames=60)
    m = profile.tangents(raw)
    prof = profile.path_profile(raw, 8.0, 3.0, 4.0)
    times = np.linspace(0.0, prof.duration, 97)
    s = prof.s_at(times)
    k = np.clip(np.floor(s).astype(np.intp), 0, raw.shape[0] - 2)
    lam = (s - k)[:, None, None]
    ref = curve.hermite(raw[k], raw[k + 1], m[k], m[k + 1], 1.0, lam)
    assert np.array_equal(profile._sample_path(raw, m, prof, times), ref)


def test_loading_without_the_plan_verdict_drops_it_rather_than_trusting_the_file(tmp_path):
    import json

    from flight_helpers import hand_result
    from skyform import load_result, save_result

    # two drones flying through each other: the plan is not safe
    a = np.linspace([0.0, 0.0, 10.0], [20.0, 0.0, 10.0], 41)
    res = hand_result(np.stack([a, a[::-1]], axis=1))
    assert res.metrics["safe"] is False
    save_result(res, tmp_path / "R")
    m = json.loads((tmp_path / "R" / "metrics.json").read_text())
    m.update(safe=True, min_separation_continuous_m=9.0)  # a hand-edited verdict
    (tmp_path / "R" / "metrics.json").write_text(json.dumps(m))
    full = load_result(tmp_path / "R")
    assert full.metrics["safe"] is False and full.metrics["min_separation_continuous_m"] == 0.0
    quick = load_result(tmp_path / "R", plan_safety=False)
    assert "safe" not in quick.metrics and "min_separation_continuous_m" not in quick.metrics
    assert quick.metrics["reached"] == full.metrics["reached"] == 2
    assert np.array_equal(quick.trajectory, full.trajectory)


def test_own_path_time_in_chunks_is_the_whole_fleets():
    from skyform.flight.metrics import own_path_times
    from skyform.scenario.model import Limits

    raw = _zigzag_block(n_side=5, frames=80)
    lim = Limits()
    whole = float(own_path_times(raw, lim, fill=0.97).max())
    from skyform.flight.retime import own_path_max

    assert own_path_max(raw, lim, 0.97, per=7) == whole > 0


def test_compiled_fit_keeps_the_reference_knots(monkeypatch):
    from skyform.flight import fit
    from skyform.flight.profile import time_frames
    from skyform.scenario.model import Limits

    raw = _zigzag_block(n_side=6, frames=200)
    show = time_frames(raw[::4], Limits())
    lim = Limits()
    got = [fit.fit_knots(show, tol, lim) for tol in (0.01, 0.05, 0.3)]
    monkeypatch.setattr(fit, "_interval_ok", fit._interval_ok_numpy)
    ref = [fit.fit_knots(show, tol, lim) for tol in (0.01, 0.05, 0.3)]
    assert all(np.array_equal(g, r) for g, r in zip(got, ref, strict=True))
    assert len(ref[0]) > len(ref[2]) > 2  # the tolerance decides


def test_compiled_profile_velocity_equals_the_numpy_hermite():
    from skyform.core import curve

    raw = _zigzag_block(n_side=4, frames=60)
    m = profile.tangents(raw)
    prof = profile.path_profile(raw, 8.0, 3.0, 4.0)
    times = np.linspace(0.0, prof.duration * 0.98, 89)
    stretch = 1.01
    ts = times * stretch
    s = prof.s_at(ts)
    k = np.clip(np.floor(s).astype(np.intp), 0, raw.shape[0] - 2)
    dp = curve.hermite_velocity(raw[k], raw[k + 1], m[k], m[k + 1], 1.0, (s - k)[:, None, None])
    ref = dp * (prof.sdot_at(ts) * stretch)[:, None, None]
    assert np.array_equal(profile._sample_velocity(raw, m, prof, times, stretch), ref)


def test_a_big_fleet_takes_off_by_the_layered_return_backwards(monkeypatch):
    from flight_helpers import hand_result
    from skyform.flight import retime
    from skyform.flight.profile import time_frames
    from skyform.flight.takeoff import with_takeoff_and_landing
    from skyform.safety.check import check_show

    # a 4 x 4 x 3 block (stacked drones: their homes go on the grid) flying 30 m along x
    g = np.stack(np.meshgrid(np.arange(4), np.arange(4), np.arange(3)), -1).reshape(-1, 3) * 3.2
    start = g + np.array([0.0, 0.0, 15.0])
    traj = start[None] + np.linspace(0.0, 30.0, 61)[:, None, None] * np.array([1.0, 0.0, 0.0])
    res = hand_result(traj)
    lim = res.scenario.limits
    show = time_frames(traj, lim)
    monkeypatch.setattr(retime, "MAX_DRONES", 10)  # 48 drones count as a big fleet here
    big = with_takeoff_and_landing(show, res, lim)
    monkeypatch.setattr(retime, "MAX_DRONES", 500)
    small = with_takeoff_and_landing(show, res, lim)
    assert big.info["ground"]["takeoff"]["by"] == "the layered return, backwards"
    assert big.info["ground"]["homes_on_grid"] > 20
    t0, t1 = big.segment("takeoff")
    assert t0 == 0.0 and np.allclose(big.at(t1)[0], traj[0], atol=1e-9)
    homes = np.array(big.info["ground"]["homes"])
    assert np.allclose(big.positions[0], homes)
    assert check_show(big, None, lim).safe
    # the climb-then-level takeoff of a small fleet fails here: a grid drone's level leg at
    # its altitude meets a drone of the stack still climbing
    rep = check_show(small, None, lim)
    assert [c.name for c in rep.failed()] == ["separation"]
    assert rep.violations[0].end <= small.segment("takeoff")[1]


def test_csv_zip_in_drone_chunks_is_the_same_file_content(monkeypatch, tmp_path):
    import zipfile

    from skyform.io import export

    show = _formation_show(n_side=4)
    export.write_csv_zip(show, tmp_path / "a.zip", None, 5.0)
    monkeypatch.setattr(export, "CSV_CHUNK_POINTS", 3 * 201)  # 3 drones at a time
    export.write_csv_zip(show, tmp_path / "b.zip", None, 5.0)
    with zipfile.ZipFile(tmp_path / "a.zip") as a, zipfile.ZipFile(tmp_path / "b.zip") as b:
        assert a.namelist() == b.namelist() and len(a.namelist()) == show.n_drones
        assert all(a.read(m) == b.read(m) for m in a.namelist())
        assert len(a.read(a.namelist()[0]).splitlines()) == 1 + 201  # 40 s at 5 Hz


def test_common_leg_conflicts_are_the_brute_force_ones():
    from skyform.core.curve import closest_approach
    from skyform.geometry.legs import common_leg_conflicts

    rng = np.random.default_rng(2)
    a = rng.uniform(0, 40, (300, 2))
    b = rng.uniform(0, 40, (300, 2))
    got = common_leg_conflicts(a, b, 2.1)
    i, j = np.triu_indices(300, 1)
    want = np.stack([i, j], axis=1)[closest_approach(a[i] - a[j], b[i] - b[j]) < 2.1]
    assert got.shape[0] > 100 and np.array_equal(got, want)
