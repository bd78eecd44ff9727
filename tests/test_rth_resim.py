"""The independent re-simulation of exported RTH plans (benchmarks/rth_resim.py): its exact
closest approach against dense evaluation, its pieces against the execution model's formulas,
hand cases, its clearance against the geometry's, and its verdict against ``check_rth``'s."""

from __future__ import annotations

import importlib.util
import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

from flight_helpers import constant_velocity_show
from skyform.contingency.rth import plan_rth
from skyform.core.timed import TimedShow
from skyform.geometry.obstacles import Cone, Cylinder, clearance
from skyform.io.export import write_skyc
from skyform.safety.rth import check_rth
from skyform.scenario.model import Limits

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("rth_resim", ROOT / "benchmarks" / "rth_resim.py")
assert _spec is not None and _spec.loader is not None
R = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(R)

LIM = Limits()
AMAX = float(LIM.max_acceleration)


def _continuous_motions(rng, m: int, start, pieces: int = 6, horizon: float = 10.0):
    """(m, P + 1) breakpoints from 0 to ``horizon`` and (m, P, 3, 4) cubic pieces from
    ``start`` (m, 3) that join continuously (each piece starts where the one before ends)."""
    inner = np.sort(rng.uniform(0.0, horizon, (m, pieces - 1)), axis=1)
    inner[rng.random((m, pieces - 1)) < 0.15] = 0.0  # some empty pieces, as a zero delay
    inner = np.sort(inner, axis=1)
    brk = np.concatenate([np.zeros((m, 1)), inner, np.full((m, 1), horizon)], axis=1)
    c = rng.normal(0.0, 1.0, (m, pieces, 3, 4)) * np.array([0.0, 2.0, 0.6, 0.15])
    for k in range(pieces):  # a loop over the pieces, all pairs at once
        c[:, k, :, 0] = start
        h = (brk[:, k + 1] - brk[:, k])[:, None]
        start = sum(c[:, k, :, q] * h**q for q in range(4))
    return brk, c


def _dense(brk, c, tau):
    """Positions (Q, m, 3) of the motions at ``tau`` with numpy's polyval, piece by piece."""
    out = np.empty((tau.size, brk.shape[0], 3))
    for r in range(brk.shape[0]):
        k = np.clip(np.searchsorted(brk[r], tau, side="right") - 1, 0, c.shape[1] - 1)
        for piece in np.unique(k).tolist():
            sel = k == piece
            x = tau[sel] - brk[r, piece]
            out[sel, r] = np.polynomial.polynomial.polyval(x, c[r, piece].T).T
    return out


@pytest.mark.parametrize("zscale", [1.0, 0.5])
def test_closest_approach_is_the_minimum_of_a_dense_evaluation(zscale):
    """Random continuous piecewise cubic motions (breakpoints of both drones interleaved,
    empty pieces included): the exact closest approach is never above the smallest of 40,001
    samples, nor below it by more than the sampling can hide (relative speed x half a step),
    and the distance at the returned time is the returned distance."""
    rng = np.random.default_rng(11)
    m = 40
    start = rng.uniform(-3.0, 3.0, (m, 3))
    bi, ci = _continuous_motions(rng, m, start)
    bj, cj = _continuous_motions(rng, m, start + rng.uniform(-1.0, 1.0, (m, 3)))
    d, tau = R.closest_approach(bi, ci, bj, cj, zscale)
    grid = np.linspace(0.0, 10.0, 40_001)
    rel = _dense(bi, ci, grid) - _dense(bj, cj, grid)
    rel[..., 2] *= zscale
    dense = np.sqrt((rel**2).sum(axis=-1))  # (Q, m)
    speed = np.abs(np.diff(dense, axis=0)).max(axis=0) / (grid[1] - grid[0])
    lo = dense.min(axis=0)
    assert np.all(d <= lo + 1e-9)
    assert np.all(lo - d <= speed * (grid[1] - grid[0]) / 2 + 1e-9)
    at = np.array([_dense(bi[r : r + 1], ci[r : r + 1], tau[r : r + 1])[0, 0]
                   - _dense(bj[r : r + 1], cj[r : r + 1], tau[r : r + 1])[0, 0]
                   for r in range(m)])  # fmt: skip
    at[:, 2] *= zscale
    assert np.allclose(np.linalg.norm(at, axis=1), d, atol=1e-9)
    assert (d < 0.5).sum() >= 3  # close approaches are among the cases
    # passing over the intervals whose control-point box stays ``reach`` away: the same
    # distances below it, and nothing reported below it that is not
    reach = float(np.median(d))
    d_far, tau_far = R.closest_approach(bi, ci, bj, cj, zscale, reach=reach)
    near = d < reach
    assert 0 < near.sum() < m
    assert np.allclose(d_far[near], d[near], atol=1e-12)
    assert np.allclose(tau_far[near], tau[near], atol=1e-12)
    assert np.all(d_far[~near] >= reach)


def _model(p, v, goto, g, dur, pre, post, smooth, w, tau):
    """The execution model written out (docs/method.md, "Return to home") for one drone."""
    sp = float(np.linalg.norm(v))
    tb = sp / AMAX
    unit = v / sp if sp > 0 else np.zeros(3)
    s = p + v * sp / (2 * AMAX)
    if not goto:
        g, dur, pre, post = s[:2], 0.0, 0.0, 0.0
    top = np.array([g[0], g[1], s[2]])
    out = []
    for x in tau:
        if x <= tb:
            out.append(p + unit * (sp * x - 0.5 * AMAX * x * x))
        elif x <= tb + pre:
            out.append(s)
        elif x <= tb + pre + dur:
            sig = (x - tb - pre) / dur
            out.append(s + (3 * sig**2 - 2 * sig**3 if smooth else sig) * (top - s))
        elif x <= tb + pre + dur + post:
            out.append(top)
        else:
            z = max(s[2] - w * (x - tb - pre - dur - post), 0.0)
            out.append(np.array([g[0], g[1], z]))
    return np.array(out)


def test_the_pieces_are_the_execution_model():
    """Every piece of the re-simulated motion (braking, hold, level flight constant or
    smoothstep, post hold, descent at 1 or 3 m/s, ground) against the model's formulas at
    random moments, for goTo and land entries."""
    rng = np.random.default_rng(3)
    n = 12
    p = rng.uniform(0.0, 30.0, (n, 3))
    v = rng.normal(0.0, 4.0, (n, 3))
    v[0] = 0.0  # at rest: no braking
    goto = rng.random(n) < 0.75
    tgt = rng.uniform(0.0, 30.0, (n, 2))
    dur = rng.integers(1, 8, n).astype(float)
    pre = rng.integers(0, 3, n).astype(float)
    post = rng.integers(0, 2, n).astype(float)
    tau = np.sort(rng.uniform(0.0, 40.0, 400))
    for prof in ("constant", "smoothstep"):
        for w in (1.0, 3.0):
            brk, c, _, _ = R.rth_motion(p, v, goto, tgt, dur, pre, post, AMAX, prof, w)
            got = R.motion_at(brk, c, tau)
            for i in range(n):
                want = _model(p[i], v[i], goto[i], tgt[i], dur[i], pre[i], post[i],
                              prof == "smoothstep", w, tau)  # fmt: skip
                assert np.allclose(got[:, i], want, atol=1e-9)


def test_two_drones_braking_head_on_stop_4_m_apart():
    """Hand case: 20 m apart head-on at 8 m/s, 4 m/s^2: each brakes 8^2 / (2 x 4) = 8 m in
    2 s, so they stop at x = 8 and x = 12, 4 m apart, at tau = 2 s; holding 1 s, flying away
    sideways and descending only widens the gap."""
    p = np.array([[0.0, 0.0, 10.0], [20.0, 0.0, 10.0]])
    v = np.array([[8.0, 0.0, 0.0], [-8.0, 0.0, 0.0]])
    for goto in (np.array([True, True]), np.array([False, False])):
        tgt = np.array([[8.0, -10.0], [12.0, 10.0]])
        args = (p, v, goto, tgt, np.array([4.0, 4.0]), np.array([1.0, 1.0]), np.zeros(2))
        for prof in ("constant", "smoothstep"):
            brk, c, s, _ = R.rth_motion(*args, AMAX, prof, 3.0)
            assert np.allclose(s, [[8.0, 0.0, 10.0], [12.0, 0.0, 10.0]])
            d, tau = R.closest_approach(brk[:1], c[:1], brk[1:], c[1:])
            assert d[0] == pytest.approx(4.0, abs=1e-9)
            assert tau[0] >= 2.0 - 1e-6  # not before both stopped
            x = R.motion_at(brk, c, tau)[0]
            assert np.linalg.norm(x[0] - x[1]) == pytest.approx(4.0, abs=1e-9)


def _skyc(tmp_path, points, entries, name="hand.skyc"):
    """A .skyc written by hand: drones' trajectory points and RTH entries."""
    drones = [{"type": "generic", "settings": {
        "name": f"d{i}", "home": pts[0][1],
        "trajectory": {"version": 1, "points": pts, "takeoffTime": 0, "landingTime": pts[-1][0]},
        "rthPlan": {"version": 1, "entries": es}}}
        for i, (pts, es) in enumerate(zip(points, entries, strict=True))]  # fmt: skip
    path = tmp_path / name
    doc = {"version": 1, "swarm": {"drones": drones},
           "settings": {"validation": {"minDistance": 2.0}}}  # fmt: skip
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("show.json", json.dumps(doc))
    return path


def test_bezier_segments_by_hand(tmp_path):
    """A straight, a quadratic and a cubic segment: positions and exact velocities by hand,
    at rest before the first point and after the last."""
    pts = [[0.0, [0.0, 0.0, 0.0], []],
           [2.0, [2.0, 0.0, 0.0], [[1.0, 2.0, 0.0]]],
           [3.0, [2.0, 0.0, 3.0], []],
           [4.0, [5.0, 0.0, 3.0], [[3.0, 0.0, 3.0], [4.0, 3.0, 3.0]]]]  # fmt: skip
    show = R.read_skyc(_skyc(tmp_path, [pts], [[{"time": 0, "action": "land"}]]))
    fl = R.Flight(show["trajectories"])
    pos, vel = fl.state(np.array([-1.0, 1.0, 2.5, 3.5, 9.0]))
    # quadratic at u = 1/2: (P0 + 2 Q + P1) / 4 = (1, 1, 0); velocity (P1 - P0) / h = (1, 0, 0)
    assert np.allclose(pos[1, 0], [1.0, 1.0, 0.0]) and np.allclose(vel[1, 0], [1.0, 0.0, 0.0])
    assert np.allclose(pos[2, 0], [2.0, 0.0, 1.5]) and np.allclose(vel[2, 0], [0.0, 0.0, 3.0])
    # cubic at u = 1/2: (P0 + 3 C1 + 3 C2 + P1) / 8; velocity 3 (P1 + C2 - C1 - P0) / 4 / h
    assert np.allclose(pos[3, 0], [3.5, 1.125, 3.0])
    assert np.allclose(vel[3, 0], [3.0, 2.25, 0.0])
    assert np.allclose(pos[0, 0], 0.0) and np.allclose(vel[0, 0], 0.0)
    assert np.allclose(pos[4, 0], [5.0, 0.0, 3.0]) and np.allclose(vel[4, 0], 0.0)


def test_solid_clearance_is_the_geometry_s():
    """The re-simulation's own cylinder and cone distance against skyform's true clearance on
    random points around them, outside and inside."""
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.uniform(-8, 8, 4000), rng.uniform(-8, 8, 4000),
                           rng.uniform(0, 14, 4000)])  # fmt: skip
    for solid in (Cylinder(0.5, -0.3, 3.0, 9.0), Cone(0.5, -0.3, 4.0, 10.0)):
        spec = {"type": solid.kind, "x": 0.5, "y": -0.3, "radius": solid.radius,
                "height": solid.height}  # fmt: skip
        mine = R.solid_clearance(pts, [spec])
        ref = clearance(pts, [solid])[:, 0]
        assert (ref < 0).sum() > 100 and (ref > 0).sum() > 100
        assert np.allclose(mine, ref, atol=1e-9)


def test_path_clearance_coarse_then_fine_is_the_fine_sampling():
    """Paths past a cylinder and a cone: sampled every 25 cm and then every 1 cm only where
    the coarse samples cannot exclude a lower value, the smallest clearance is within 5 mm of
    every path sampled every 1 cm throughout and of a 1 mm sampling, and never below the
    latter by more than its own sampling can hide (0.5 mm)."""
    rng = np.random.default_rng(8)
    solids = [{"type": "cylinder", "x": 0.0, "y": 0.0, "radius": 3.0, "height": 9.0},
              {"type": "cone", "x": 12.0, "y": 0.0, "radius": 4.0, "height": 10.0}]  # fmt: skip
    n = 30
    ends = np.cumsum(rng.normal(0.0, 4.0, (n, 4, 3)), axis=1) + np.array([6.0, 0.0, 6.0])
    got = R.path_clearance(*(ends[:, k] for k in range(4)), solids, need=50.0)
    for i in range(n):
        cm, mm = (R.solid_clearance(R._samples(ends[i, :-1], ends[i, 1:], step)[0], solids).min()
                  for step in (0.01, 0.001))  # fmt: skip
        assert abs(got[i] - cm) <= 0.005
        assert mm - 0.0005 <= got[i] <= mm + 0.005


def _three_in_motion():
    p0 = np.array([[0.0, 0.0, 10.0], [30.0, 2.5, 10.0], [0.0, 10.0, 11.0]])
    vel = np.array([[6.0, 0.0, 0.0], [-6.0, 0.0, 0.0], [0.0, -3.0, 0.0]])
    return constant_velocity_show(p0, vel, [0.0, 5.0])


def _hover(points, seconds: float = 6.0) -> TimedShow:
    p = np.asarray(points, dtype=np.float64)
    n = p.shape[0]
    return TimedShow(times=np.array([0.0, seconds]), positions=np.stack([p, p]),
                     names=tuple(f"d{i}" for i in range(n)), colors=("#ffffff",) * n,
                     duration=seconds, velocities=np.zeros((2, n, 3)))  # fmt: skip


def test_the_exported_plan_agrees_with_the_check(tmp_path):
    """A built plan of three drones in motion, exported: the check passes it, so does the
    re-simulation, and the check's worst distance (a sufficient condition) is not above the
    re-simulation's. A hand plan in which two hovering drones swap over the same second fails
    both (they meet at the crossing)."""
    show = _three_in_motion()
    plan = plan_rth(show, None, LIM, np.array([[20.0, -6.0], [5.0, 6.0], [12.0, -3.0]]),
                    max_delay_s=None)  # fmt: skip
    rep = check_rth(show, plan, None, LIM, search_m=40.0)
    path = tmp_path / "three.skyc"
    write_skyc(show, path, LIM, rth_plan=plan)
    sk = R.read_skyc(path)
    res = R.resimulate(sk, [], R.file_limits(sk, {}, None), search=40.0)
    assert rep.safe and res["safe"], (rep.failures, res["failures"])
    assert rep.worst_distance <= res["worst_distance_m"] + R.AGREE_TOL
    assert res["triggers"] == 21 and res["worst_distance_m"] < 40.0
    part = R.resimulate(sk, [], R.file_limits(sk, {}, None), search=40.0, window=(1.0, 2.0))
    assert part["triggers"] == 5 and part["worst_distance_m"] >= res["worst_distance_m"]

    swap = _hover([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0]])
    bad = [{"version": 1, "entries": [{"time": 0, "action": "goTo", "target": t, "duration": 4}]}
           for t in ([10.0, 0.0], [0.0, 0.0])]  # fmt: skip
    rep = check_rth(swap, bad, None, LIM)
    write_skyc(swap, tmp_path / "swap.skyc", LIM, rth_plan=bad)
    sk = R.read_skyc(tmp_path / "swap.skyc")
    res = R.resimulate(sk, [], R.file_limits(sk, {}, None))
    assert not rep.safe and not res["safe"]
    assert res["worst_distance_m"] == pytest.approx(0.0, abs=1e-6)
    assert res["worst_moment_s"] - res["worst_trigger_s"] == pytest.approx(2.0, abs=1e-6)


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "not.skyc"
    bad.write_text("hello")
    assert R.main([str(bad)]) == 2
    err = capsys.readouterr()
    assert err.out == "" and len(err.err.strip().splitlines()) == 1
    none = _skyc(tmp_path, [[[0.0, [0.0, 0.0, 0.0], []]]], [[]])
    doc = json.loads(zipfile.ZipFile(none).read("show.json"))
    del doc["swarm"]["drones"][0]["settings"]["rthPlan"]
    with zipfile.ZipFile(tmp_path / "north.skyc", "w") as zf:
        zf.writestr("show.json", json.dumps(doc))
    assert R.main([str(tmp_path / "north.skyc")]) == 2
    assert "no rthPlan" in capsys.readouterr().err


@pytest.mark.slow
def test_seed_triangle_exported_agrees_with_check_rth(tmp_path, cli):
    """seed-triangle planned, exported with its RTH plan and checked by the CLI: the
    re-simulation of the file gives the check's verdict, and the check's worst distance and
    clearance are not above the re-simulation's."""
    out = tmp_path / "r"
    assert cli("run", "seed-triangle", "--out", str(out)).returncode == 0
    r = cli("export", str(out), "--rth", "-o", str(out / "show.skyc"))
    assert r.returncode == 0, r.stderr
    chk = cli("check", str(out), "--rth", "--json")
    rth = json.loads(chk.stdout)["rth"]
    sk = R.read_skyc(out / "show.skyc")
    solids, lim = R.read_solids(out)
    res = R.resimulate(sk, solids, R.file_limits(sk, lim, None))
    assert res["safe"] == rth["safe"]
    assert rth["worst_distance"] <= res["worst_distance_m"] + R.AGREE_TOL
    assert math.isfinite(res["worst_clearance_m"])
    assert rth["worst_clearance"] <= res["worst_clearance_m"] + R.AGREE_TOL
