"""An independent re-simulation of the return-to-home plans carried by ``.skyc`` files. Prints
one JSON object.

    python benchmarks/rth_resim.py SKYC [SKYC ...] [--result DIR ...] [--min-distance M]
        [--step 0.25] [--search M] [--window T0 T1] [--check-json FILE ...]

It reads each file with ``zipfile`` and ``json`` only (the trajectory's Bézier segments, every
drone's ``settings.rthPlan``, ``settings.validation``) and shares no code with skyform's RTH
builder or check, nor with its curve helpers: the Bézier evaluation, the execution model and the
closest approach are written here.

For every command time t = 0, step, 2 step, ... up to the end of the flight (default step
0.25 s), every drone's position and velocity at t come from its Bézier segment at t (the
velocity is the segment's exact derivative); the entry with the largest ``time`` <= t applies.
The execution model (docs/method.md, "Return to home"): brake straight along v at the
acceleration limit until at rest, hold ``preDelay``, fly level to (target, stop altitude) over
``duration`` with constant speed or smoothstep progress, hold ``postDelay``, descend vertically
at 1 or 3 m/s, then stay on the ground; ``land`` descends from the stop point. Each drone's
motion after t is then piecewise polynomial in time: braking quadratic, holds constant, the
level flight linear or cubic (smoothstep 3 s^2 - 2 s^3), the descent linear.

Pairs: the drones whose boxes of their whole motion after t (the hull of p, the stop point,
(target, stop altitude) and (target, 0)) come within the search distance of each other
(``--search``, default 1.5 ``min_distance``; a sweep over the boxes sorted along x, never
n x n). For each such pair, each profile and each descent speed, the **exact** closest
approach: on every interval between the two drones' breakpoints their relative position is a
polynomial of degree <= 3 in time, its squared norm one of degree <= 6, whose minimum on the
interval is at an end or at a real root of its derivative (companion-matrix eigenvalues,
batched); an interval whose Bézier control points' box keeps the relative position the search
distance from the origin is passed over. So the worst distance is exact when below the search
distance, and reported as null when no pair comes that near. With ``min_vertical_distance``
in the scenario the pair distance is the downwash ellipsoid's, sqrt(dx^2 + dy^2 + (s dz)^2).

Solids (``--result DIR``: its ``scenario.yaml``; the ``.skyc`` does not carry them): vertical
cylinders and cones, standing or moving. A standing one: true 3D clearance of the points of
every drone's path after t (the braking segment, the level flight, the column), sampled every <=
1 cm of path where it matters (every 25 cm first, every 1 cm where those samples cannot exclude
a lower value; the clearance is 1-Lipschitz, so the sampled minimum less 5 mm is a lower bound,
which decides the verdict). The path does not depend on the progress profile nor on the descent
speed. Also: z >= 0 and <= ``maxAltitude`` (the path's lowest and highest points), the level
flights' speeds (L / D constant, 1.5 L / D smoothstep) and accelerations (6 L / D^2 smoothstep)
against the limits, braking at the acceleration limit, the descent speed against
``maxVelocityZ``.
A moving one (``motion: {path: [[t, x, y], ...]}``, ``active: [t0, t1]``): its position at every
instant from its own path (linear between the points, held at the ends; absent outside its
window), and every drone's position at the same instant from its pieces, for each profile and
descent speed, every 10 ms from the command until everyone is down and every solid has stopped;
the sampled minimum less (the fastest drone + the fastest solid) x 5 ms is the bound reported.

``--check-json FILE`` (one per SKYC, in order): the output of ``skyform check R --rth --json``
for the same show; its worst distance is reported beside the re-simulation's (the check is a
sufficient condition, so its worst should not exceed the re-simulation's, up to the file's
rounding to 1 mm and 1 ms).

Bad input (a file that is not a show, no RTH plan, a solid of another kind, counts that do not
match): one line on stderr, exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

PIECES = ("braking", "hold", "level flight", "post hold", "descent", "on the ground")
PROFILES = ("constant", "smoothstep")
DESCENT_SPEEDS = (1.0, 3.0)  # [m/s]
CLEARANCE_STEP = 0.01  # [m] path sampling for the clearance
AGREE_TOL = 0.02  # [m] the check's worst may exceed ours by the file's rounding, no more
DEFAULT_MIN_DISTANCE = 2.0
SEARCH_FACTOR = 1.5  # pairs judged out to this times min_distance unless --search
ROOT_IMAG = 1e-6  # near-real roots of the derivative (on [0, 1]) are evaluated too
DEG_TOL = 1e-12  # relative size below which a leading coefficient is taken as zero
CHUNK = 20000  # pair intervals per batch


class BadInput(Exception):
    """A file that cannot be judged: one line for stderr."""


# --- reading a .skyc -------------------------------------------------------------------------


def _resolve(zf: zipfile.ZipFile, node, depth: int = 0):
    """``node`` with JSON references ``{"$ref": "./member.json#"}`` replaced by the member."""
    if depth > 8:
        raise BadInput("JSON references nested too deeply")
    if isinstance(node, dict):
        if set(node) == {"$ref"}:
            name = str(node["$ref"]).split("#", 1)[0].removeprefix("./")
            try:
                return _resolve(zf, json.loads(zf.read(name)), depth + 1)
            except KeyError as exc:
                raise BadInput(f"missing member {name}") from exc
        return {k: _resolve(zf, v, depth) for k, v in node.items()}
    if isinstance(node, list):
        return [_resolve(zf, v, depth) for v in node]
    return node


def read_skyc(path: str | Path) -> dict:
    """The show in a ``.skyc``: names, per drone its trajectory (times (k,), cubic Bézier
    control points (k - 1, 4, 3)), its RTH entries, and ``settings.validation``."""
    try:
        with zipfile.ZipFile(path) as zf:
            doc = _resolve(zf, json.loads(zf.read("show.json")))
    except (OSError, zipfile.BadZipFile, KeyError, ValueError) as exc:
        raise BadInput(f"{path}: not a .skyc show ({exc.__class__.__name__})") from exc
    if not isinstance(doc, dict) or doc.get("version") != 1:
        raise BadInput(f"{path}: not a version 1 show")
    try:
        drones = doc["swarm"]["drones"]
        names, trajs, plans = [], [], []
        for d in drones:
            s = d["settings"]
            names.append(str(s.get("name", f"drone {len(names)}")))
            trajs.append(trajectory_segments(s["trajectory"]["points"]))
            if "rthPlan" not in s:
                raise BadInput(f"{path}: drone {names[-1]} has no rthPlan")
            plans.append(list(s["rthPlan"]["entries"]))
    except (KeyError, TypeError, IndexError) as exc:
        raise BadInput(f"{path}: malformed show ({exc.__class__.__name__}: {exc})") from exc
    if not names:
        raise BadInput(f"{path}: no drones")
    validation = (doc.get("settings") or {}).get("validation") or {}
    return {"names": names, "trajectories": trajs, "plans": plans, "validation": validation}


def trajectory_segments(points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``points`` of a trajectory -> times (k,), every segment as the four control points of
    a cubic Bézier (k - 1, 4, 3) (a straight segment and a quadratic one degree-elevated:
    exactly the same curve) and the first point (3,)."""
    t = np.array([float(q[0]) for q in points])
    p = np.array([[float(x) for x in q[1]] for q in points]).reshape(-1, 3)
    if t.size == 0:
        raise BadInput("a trajectory without points")
    if np.any(np.diff(t) <= 0):
        raise BadInput("trajectory times must increase strictly")
    seg = np.empty((t.size - 1, 4, 3))
    for k in range(1, t.size):  # a loop over one drone's points while reading the text
        a, b = p[k - 1], p[k]
        c = np.array(points[k][2], dtype=np.float64).reshape(-1, 3)
        if c.shape[0] == 0:
            c1, c2 = a + (b - a) / 3, a + 2 * (b - a) / 3
        elif c.shape[0] == 1:
            c1, c2 = a + 2 * (c[0] - a) / 3, b + 2 * (c[0] - b) / 3
        elif c.shape[0] == 2:
            c1, c2 = c[0], c[1]
        else:
            raise BadInput("a trajectory segment with more than two control points")
        seg[k - 1] = (a, c1, c2, b)
    return t, seg, p[0]


class Flight:
    """Every drone's Bézier trajectory, padded into (n, K) arrays for evaluation at many
    times at once (no loop over drones)."""

    def __init__(self, trajectories: list[tuple[np.ndarray, np.ndarray, np.ndarray]]):
        n = len(trajectories)
        k = max(t.size for t, _, _ in trajectories)
        self.n = n
        self.t = np.full((n, k), np.inf)
        self.seg = np.zeros((n, max(k - 1, 1), 4, 3))
        self.first = np.array([p0 for _, _, p0 in trajectories]).reshape(n, 3)
        self.count = np.array([t.size for t, _, _ in trajectories], dtype=np.int64)
        for i, (t, seg, _) in enumerate(trajectories):  # padding what was read
            self.t[i, : t.size] = t
            self.seg[i, : seg.shape[0]] = seg
        self.last = np.array([seg[-1, 3] if seg.shape[0] else p0
                              for _, seg, p0 in trajectories]).reshape(n, 3)  # fmt: skip
        self.end = np.array([t[-1] for t, _, _ in trajectories])

    @property
    def duration(self) -> float:
        return float(self.end.max())

    def state(self, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (Q, n, 3) at the times ``tq`` (Q,): on the segment that
        starts at or before t (right-continuous), at rest before the first point and from the
        last one on. Every drone's times are laid into one sorted array (row i shifted by
        i times a width larger than every row's span), so one searchsorted serves them all."""
        tq = np.asarray(tq, dtype=np.float64)
        n, k = self.t.shape
        fin = np.isfinite(self.t)
        base = float(self.t[fin].min())
        width = float(self.t[fin].max()) - base + 2.0
        off = np.arange(n)[:, None] * width
        flat = np.where(fin, self.t - base, width - 0.5) + off
        x = np.clip(tq - base, -0.25, width - 1.0)
        q = np.searchsorted(flat.ravel(), x[:, None] + off[:, 0][None, :], side="right")
        q = q - 1 - (np.arange(n) * k)[None, :]  # (Q, n): the last point at or before t
        segs = self.count - 1  # (n,)
        inside = (q >= 0) & (q < segs[None, :])
        qi = np.clip(q, 0, np.maximum(segs - 1, 0)[None, :])
        rows = np.broadcast_to(np.arange(n)[None, :], qi.shape)
        t0 = self.t[rows, qi]
        t1 = self.t[rows, np.minimum(qi + 1, k - 1)]
        h = np.where(inside, t1 - t0, 1.0)
        u = np.where(inside, (tq[:, None] - t0) / h, 0.0)[..., None]
        c = self.seg[rows, qi]  # (Q, n, 4, 3)
        w = 1.0 - u
        c0, c1, c2, c3 = c[..., 0, :], c[..., 1, :], c[..., 2, :], c[..., 3, :]
        pos = w**3 * c0 + 3 * w * w * u * c1 + 3 * w * u * u * c2 + u**3 * c3
        dpos = 3 * (w * w * (c1 - c0) + 2 * w * u * (c2 - c1) + u * u * (c3 - c2))
        vel = dpos / h[..., None]
        before = (q < 0)[..., None]
        after = (q >= segs[None, :])[..., None]
        pos = np.where(before, self.first[None], np.where(after, self.last[None], pos))
        vel = np.where(before | after, 0.0, vel)
        return pos, vel


# --- the plan --------------------------------------------------------------------------------


class Plan:
    """Every drone's RTH entries as padded arrays (n, E)."""

    def __init__(self, plans: list[list[dict]]):
        n = len(plans)
        e = max(max(len(p) for p in plans), 1)
        self.time = np.full((n, e), np.inf)
        self.goto = np.zeros((n, e), dtype=bool)
        self.target = np.zeros((n, e, 2))
        self.dur = np.zeros((n, e))
        self.pre = np.zeros((n, e))
        self.post = np.zeros((n, e))
        for i, es in enumerate(plans):  # reading the text
            for k, x in enumerate(es):
                self.time[i, k] = float(x["time"])
                act = x["action"]
                if act == "goTo":
                    self.goto[i, k] = True
                    self.target[i, k] = [float(x["target"][0]), float(x["target"][1])]
                    self.dur[i, k] = float(x["duration"])
                    self.pre[i, k] = float(x.get("preDelay", 0) or 0)
                    self.post[i, k] = float(x.get("postDelay", 0) or 0)
                elif act != "land":
                    raise BadInput(f"unknown RTH action {act!r}")
            if len(es) > 1 and np.any(np.diff(self.time[i, : len(es)]) <= 0):
                raise BadInput("RTH entry times must increase strictly")

    def at(self, t: float):
        """The entry that applies at ``t`` per drone: index (n,) (-1: none) and its goto,
        target (n, 2), duration, preDelay, postDelay."""
        k = (self.time <= t).sum(axis=1) - 1
        kk = np.maximum(k, 0)
        r = np.arange(self.time.shape[0])
        return (k, self.goto[r, kk] & (k >= 0), self.target[r, kk], self.dur[r, kk],
                self.pre[r, kk], self.post[r, kk])  # fmt: skip


# --- the execution model as polynomial pieces ------------------------------------------------


def rth_motion(p, v, goto, target, dur, pre, post, amax, profile, w_down):
    """Every drone's motion after a command (positions ``p``, velocities ``v`` (n, 3)), as six
    polynomial pieces (:data:`PIECES`) in the time tau after the command: breakpoints (n, 7)
    (the last a common horizon after everyone is down) and coefficients (n, 6, 3, 4) of each
    piece in powers of (tau - its start). Also the stop points and the level flights' lengths."""
    n = p.shape[0]
    speed = np.sqrt((v * v).sum(axis=1))
    tb = speed / amax
    unit = np.where(speed[:, None] > 0, v / np.where(speed > 0, speed, 1.0)[:, None], 0.0)
    s = p + v * (speed / (2 * amax))[:, None]
    gxy = np.where(goto[:, None], target, s[:, :2])
    d = np.where(goto, dur, 0.0)
    a = np.where(goto, pre, 0.0)
    b = np.where(goto, post, 0.0)
    top = np.column_stack([gxy, s[:, 2]])
    zs = np.maximum(s[:, 2], 0.0)
    brk = np.zeros((n, 7))
    brk[:, 1] = tb
    brk[:, 2] = tb + a
    brk[:, 3] = brk[:, 2] + d
    brk[:, 4] = brk[:, 3] + b
    brk[:, 5] = brk[:, 4] + zs / w_down
    brk[:, 6] = brk[:, 5].max() + 1.0
    c = np.zeros((n, 6, 3, 4))
    c[:, 0, :, 0] = p
    c[:, 0, :, 1] = v
    c[:, 0, :, 2] = -0.5 * amax * unit
    c[:, 1, :, 0] = s
    delta = top - s
    dd = np.where(d > 0, d, 1.0)[:, None]
    c[:, 2, :, 0] = np.where((d > 0)[:, None], s, top)
    if profile == "constant":
        c[:, 2, :, 1] = np.where((d > 0)[:, None], delta / dd, 0.0)
    elif profile == "smoothstep":
        c[:, 2, :, 2] = np.where((d > 0)[:, None], 3 * delta / dd**2, 0.0)
        c[:, 2, :, 3] = np.where((d > 0)[:, None], -2 * delta / dd**3, 0.0)
    else:
        raise ValueError(f"unknown profile {profile!r}")
    c[:, 3, :, 0] = top
    c[:, 4, :, 0] = np.column_stack([gxy, zs])
    c[:, 4, 2, 1] = -w_down
    c[:, 5, :, 0] = np.column_stack([gxy, np.zeros(n)])
    length = np.hypot(*(top[:, :2] - s[:, :2]).T)
    return brk, c, s, length


def motion_at(brk, c, tau):
    """Positions (Q, n, 3) of piecewise motions (``brk`` (n, P + 1), ``c`` (n, P, 3, D)) at
    the times ``tau`` (Q,) after the command (the last piece held beyond the horizon)."""
    tau = np.asarray(tau, dtype=np.float64)
    npieces = c.shape[1]
    k = (brk[None, :, 1:npieces] <= tau[:, None, None]).sum(axis=-1)  # (Q, n)
    r = np.broadcast_to(np.arange(brk.shape[0])[None, :], k.shape)
    x = (tau[:, None] - brk[r, k])[..., None]
    cc = c[r, k]  # (Q, n, 3, D)
    out = np.zeros(cc.shape[:-1])
    for m in range(cc.shape[-1] - 1, -1, -1):
        out = out * x + cc[..., m]
    return out


# --- the exact closest approach of two piecewise-polynomial motions --------------------------


def _rebase(c, off, h):
    """Coefficients (..., 3, D) in powers of x re-expressed in powers of s on [0, 1], with
    x = off + s h (``off``, ``h`` (...))."""
    deg = c.shape[-1]
    out = np.zeros_like(c)
    o = off[..., None]
    for q in range(deg):
        acc = np.zeros(c.shape[:-1])
        for m in range(q, deg):
            acc = acc + math.comb(m, q) * c[..., m] * o ** (m - q)
        out[..., q] = acc * (h[..., None] ** q)
    return out


def roots_in_unit(a: np.ndarray) -> np.ndarray:
    """The real roots in [0, 1] of the polynomials with coefficients ``a`` (N, D + 1), lowest
    power first, (N, D) with NaN where there is none: companion-matrix eigenvalues, batched by
    degree (a leading coefficient below :data:`DEG_TOL` of the largest is taken as zero).
    Near-real roots (imaginary part <= :data:`ROOT_IMAG`) are kept by their real part."""
    N, D1 = a.shape
    out = np.full((N, max(D1 - 1, 1)), np.nan)
    scale = np.abs(a).max(axis=1) if D1 else np.zeros(N)
    big = np.abs(a) > DEG_TOL * scale[:, None]
    deg = np.where(big.any(axis=1), D1 - 1 - np.argmax(big[:, ::-1], axis=1), 0)
    for dg in range(1, D1):
        rows = np.nonzero(deg == dg)[0]
        if rows.size == 0:
            continue
        mon = a[rows, :dg] / a[rows, dg : dg + 1]  # c_0 .. c_{dg-1} of the monic polynomial
        comp = np.zeros((rows.size, dg, dg))
        comp[:, 0, :] = -mon[:, ::-1]
        if dg > 1:
            comp[:, np.arange(1, dg), np.arange(dg - 1)] = 1.0
        r = np.linalg.eigvals(comp)
        ok = (np.abs(r.imag) <= ROOT_IMAG) & (r.real >= 0.0) & (r.real <= 1.0)
        out[rows, :dg] = np.where(ok, r.real, np.nan)
    return out


def closest_approach(brk_i, c_i, brk_j, c_j, zscale: float = 1.0, reach: float = np.inf):
    """The exact smallest distance of pairs of piecewise-polynomial motions and when.

    ``brk_*`` (m, P + 1) breakpoints (the same first and last for both drones of a pair),
    ``c_*`` (m, P, 3, D) coefficients of each piece in powers of (tau - its start). On every
    interval between the union of both drones' breakpoints the relative position is one
    polynomial; its squared norm (z times ``zscale``) is minimal at an end of the interval or
    at a real root of its derivative. An interval whose relative motion stays ``reach`` or
    more from the origin (the box of its Bézier control points, which holds the curve) is
    passed over. Returns the distance (m,) (exact where below ``reach``; inf where every
    interval was passed over) and its time tau (m,)."""
    m = brk_i.shape[0]
    dist = np.full(m, np.inf)
    when = np.zeros(m)
    size = max(CHUNK // (2 * brk_i.shape[1]), 1)
    for lo in range(0, m, size):
        hi = min(lo + size, m)
        d, t = _closest_chunk(brk_i[lo:hi], c_i[lo:hi], brk_j[lo:hi], c_j[lo:hi], zscale, reach)
        dist[lo:hi], when[lo:hi] = d, t
    return dist, when


def _bernstein_gap(r):
    """(...) a lower bound of |r(s)| over s in [0, 1] for polynomials ``r`` (..., 3, D) in
    powers of s: the distance from the origin to the box of their Bézier control points
    (b_k = sum over q <= k of C(k, q) / C(D - 1, q) a_q)."""
    D = r.shape[-1]
    conv = np.array([[math.comb(k, q) / math.comb(D - 1, q) if q <= k else 0.0
                      for q in range(D)] for k in range(D)])  # fmt: skip
    b = r @ conv.T  # (..., 3, D) control points per axis
    lo, hi = b.min(axis=-1), b.max(axis=-1)
    gap = np.where(lo > 0, lo, np.where(hi < 0, -hi, 0.0))
    return np.sqrt((gap * gap).sum(axis=-1))


def _closest_chunk(brk_i, c_i, brk_j, c_j, zscale, reach):
    m, P = c_i.shape[0], c_i.shape[1]
    edges = np.sort(np.concatenate([brk_i, brk_j], axis=1), axis=1)  # (m, 2 P + 2)
    a, b = edges[:, :-1], edges[:, 1:]
    h = b - a
    mid = 0.5 * (a + b)
    rows = np.broadcast_to(np.arange(m)[:, None], a.shape)
    polys = []
    for brk, c in ((brk_i, c_i), (brk_j, c_j)):
        k = (brk[:, None, 1:P] <= mid[..., None]).sum(axis=-1)  # (m, I) the piece of each
        start = brk[rows, k]
        polys.append(_rebase(c[rows, k], a - start, h))  # (m, I, 3, D) on s in [0, 1]
    r = polys[0] - polys[1]
    r[..., 2, :] *= zscale
    # empty intervals (their ends are their neighbours') and far ones are passed over
    live = (h > 0) & (_bernstein_gap(r) < reach)
    w_row, w_int = np.nonzero(live)
    rl = r[w_row, w_int]  # (L, 3, D)
    D = r.shape[-1]
    sq = np.zeros((rl.shape[0], 2 * D - 1))
    for x in range(D):
        for y in range(D):
            sq[:, x + y] += (rl[..., x] * rl[..., y]).sum(axis=-1)
    der = sq[:, 1:] * np.arange(1, 2 * D - 1)
    cand = np.concatenate([np.zeros((rl.shape[0], 1)), np.ones((rl.shape[0], 1)),
                           roots_in_unit(der)], axis=1)  # fmt: skip
    cand = np.where(np.isnan(cand), 0.0, cand)
    val = np.zeros(cand.shape)
    for q in range(sq.shape[-1] - 1, -1, -1):
        val = val * cand + sq[:, q : q + 1]
    val = np.maximum(val, 0.0)
    kk = np.argmin(val, axis=1)
    best_val = val[np.arange(val.shape[0]), kk]
    full = np.full(a.shape, np.inf)
    full[w_row, w_int] = best_val
    s_at = np.zeros(a.shape)
    s_at[w_row, w_int] = cand[np.arange(cand.shape[0]), kk]
    ii = np.argmin(full, axis=1)
    r_ = np.arange(m)
    tau = a[r_, ii] + s_at[r_, ii] * h[r_, ii]
    return np.sqrt(full[r_, ii]), tau


def piece_name(brk, tau) -> str:
    """The piece of a motion (breakpoints ``brk`` (P + 1,)) at ``tau``."""
    k = int(np.clip(np.searchsorted(brk, tau, side="right") - 1, 0, len(PIECES) - 1))
    return PIECES[k]


# --- candidates ------------------------------------------------------------------------------


def sweep_pairs(lo: np.ndarray, hi: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (i, j), i < j in the sweep's order, whose boxes (n, 3) come within ``reach``
    of each other along every axis: boxes sorted by their lower x, each paired with those
    whose lower x lies before its upper x + ``reach`` (searchsorted), then y and z tested."""
    n = lo.shape[0]
    order = np.argsort(lo[:, 0], kind="stable")
    los = lo[order, 0]
    end = np.searchsorted(los, hi[order, 0] + reach, side="right")
    cnt = np.maximum(end - np.arange(1, n + 1), 0)
    first = np.repeat(np.arange(n), cnt)
    base = np.repeat(np.cumsum(cnt) - cnt, cnt)
    second = np.arange(cnt.sum()) - base + first + 1
    i, j = order[first], order[second]
    near = np.all((lo[j] <= hi[i] + reach) & (lo[i] <= hi[j] + reach), axis=1)
    return i[near], j[near]


# --- solids ----------------------------------------------------------------------------------


def read_solids(result: str | Path) -> tuple[list[dict], dict]:
    """The solids (``type``, ``x``, ``y``, ``radius``, ``height``) and the limits of a result
    folder's ``scenario.yaml``."""
    import yaml

    path = Path(result) / "scenario.yaml"
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise BadInput(f"{path}: cannot read the scenario ({exc.__class__.__name__})") from exc
    if not isinstance(doc, dict):
        raise BadInput(f"{path}: not a scenario")
    solids = []
    for o in doc.get("obstacles") or []:
        kind = o.get("type")
        if kind not in ("cylinder", "cone"):
            raise BadInput(f"{path}: a solid of type {kind!r} (only cylinders and cones)")
        motion, active = o.get("motion"), o.get("active")
        if motion is None and active is None:
            solids.append({k: (o[k] if k == "type" else float(o[k]))
                           for k in ("type", "x", "y", "radius", "height")})  # fmt: skip
            continue
        # a moving solid: its path [[t, x, y], ...] (held at the ends), its window
        path = np.array(motion["path"] if motion else [[0.0, o["x"], o["y"]]], dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 3 or np.any(np.diff(path[:, 0]) <= 0):
            raise BadInput(f"{path}: a motion path that is not [[t, x, y], ...] in time order")
        win = (-math.inf, math.inf) if active is None else (float(active[0]), float(active[1]))
        legs = np.hypot(*np.diff(path[:, 1:], axis=0).T) / np.diff(path[:, 0])
        solids.append({"type": kind, "radius": float(o["radius"]), "height": float(o["height"]),
                       "path": path, "active": win,
                       "speed": float(legs.max(initial=0.0))})  # fmt: skip
    return solids, dict(doc.get("limits") or {})


MOVING_DT = 0.01  # [s] time step of the dense evaluation against moving solids


def solid_at(o: dict, t: np.ndarray) -> dict:
    """A moving solid at the times ``t`` (k,): the same dict with ``x``, ``y`` arrays (its path
    interpolated linearly, held at the ends), far away where it is not active."""
    path = o["path"]
    x = np.interp(t, path[:, 0], path[:, 1])
    y = np.interp(t, path[:, 0], path[:, 2])
    off = (t < o["active"][0]) | (t > o["active"][1])
    return {**o, "x": np.where(off, 1e9, x), "y": np.where(off, 1e9, y)}


def moving_clearance(brk_c: dict, t: float, solids: list[dict], dt: float = MOVING_DT):
    """(n,) the smallest sampled clearance of every drone from the moving solids at the same
    instant after a command at ``t``, over every motion in ``brk_c`` ((profile, descent) ->
    (breakpoints, coefficients)): the drone's position from its pieces and the solid's from its
    path, every ``dt`` s from the command until every drone is down and every solid has stopped
    (then nothing changes). A sampled value, at most the true minimum plus nothing missed
    between samples: the caller subtracts (fastest drone + fastest solid) ``dt`` / 2."""
    moving = [o for o in solids if "path" in o]
    n = next(iter(brk_c.values()))[0].shape[0]
    best = np.full(n, np.inf)
    if not moving:
        return best
    # the last time any solid moves, appears or goes
    ends = [float(o["path"][-1, 0]) for o in moving]
    ends += [x for o in moving for x in o["active"] if math.isfinite(x)]
    stop = max(*ends, t)
    for brk, c in brk_c.values():
        end = max(float(brk[:, 5].max()), stop - t) + dt
        tau = np.arange(0.0, end + dt, dt)
        for q0 in range(0, tau.size, 2000):  # a chunk of times at once
            tq = tau[q0 : q0 + 2000]
            pos = motion_at(brk, c, tq)  # (Q, n, 3)
            for o in moving:
                at = solid_at(o, t + tq)
                rep = {**at, "x": np.repeat(at["x"], n), "y": np.repeat(at["y"], n)}
                d = solid_clearance(pos.reshape(-1, 3), [rep]).reshape(tq.size, n)
                best = np.minimum(best, d.min(axis=0))
    return best


def solid_clearance(pts: np.ndarray, solids: list[dict]) -> np.ndarray:
    """(k,) true signed 3D distance of the points (k, 3) to the nearest solid (inf: none). A
    solid of revolution is judged in the half-plane through its axis and the point: the
    cylinder's section is the rectangle [0, r] x [0, h], the cone's the triangle (0, 0),
    (r, 0), (0, h); outside, the distance to the section (the axis side is never the nearest
    for rho >= 0), inside minus the distance to its boundary (base, side, top)."""
    out = np.full(pts.shape[0], np.inf)
    for o in solids:
        rho = np.hypot(pts[:, 0] - o["x"], pts[:, 1] - o["y"])
        z = pts[:, 2]
        r, h = o["radius"], o["height"]
        if o["type"] == "cylinder":
            dr, dz = rho - r, np.maximum(z - h, -z)
            outside = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0))
            inside = np.maximum(dr, dz)  # <= 0 inside: minus the nearest face
            d = np.where((dr > 0) | (dz > 0), outside, inside)
        else:
            # the side from (r, 0) to (0, h): the point's distance to that segment
            ex, ez = -r, h
            u = np.clip(((rho - r) * ex + z * ez) / (ex * ex + ez * ez), 0.0, 1.0)
            side = np.hypot(rho - (r + u * ex), z - u * ez)
            base = np.hypot(np.maximum(rho - r, 0.0), z)
            into = (z >= 0) & (rho * h + z * r <= r * h)  # above the ground, below the side
            line = (r * h - rho * h - z * r) / math.hypot(r, h)  # to the side's line, inside
            d = np.where(into, -np.minimum(z, line), np.minimum(side, base))
        out = np.minimum(out, d)
    return out


def path_clearance(p, s, top, ground, solids, need: float, step: float = CLEARANCE_STEP):
    """The smallest sampled clearance of every drone's path (n,): the braking segment
    p -> s, the level flight s -> top, the column top -> ground, points <= ``step`` apart
    (the true clearance is at least this less half a step). A drone whose path's box is
    farther than ``need`` + 1 m from every solid's vertical bounding cylinder gets inf."""
    n = p.shape[0]
    ends = np.stack([p, s, top, ground], axis=1)  # (n, 4, 3)
    lo, hi = ends.min(axis=1), ends.max(axis=1)
    ox = np.array([o["x"] for o in solids])
    oy = np.array([o["y"] for o in solids])
    orad = np.array([o["radius"] for o in solids])
    oh = np.array([o["height"] for o in solids])
    dx = np.maximum(np.maximum(lo[:, :1] - ox, ox - hi[:, :1]), 0.0)
    dy = np.maximum(np.maximum(lo[:, 1:2] - oy, oy - hi[:, 1:2]), 0.0)
    lower = np.maximum(np.hypot(dx, dy) - orad, lo[:, 2:3] - oh).min(axis=1)
    out = np.full(n, np.inf)
    near = np.nonzero(lower <= need + 1.0)[0]
    if near.size == 0:
        return out
    out[near] = _sampled_min(ends[near], solids, step)
    return out


def _samples(a, b, step):
    """Points <= ``step`` apart on the segments ``a -> b`` (m, 3), both ends included: the
    points (k, 3) and the segment of each (k,)."""
    length = np.sqrt(((b - a) ** 2).sum(axis=1))
    parts = np.maximum(np.ceil(length / step).astype(np.int64), 1)
    seg = np.repeat(np.arange(a.shape[0]), parts + 1)
    first = np.repeat(np.cumsum(parts + 1) - (parts + 1), parts + 1)
    u = (np.arange(seg.size) - first) / parts[seg]
    return a[seg] + u[:, None] * (b[seg] - a[seg]), seg


COARSE_STEP = 0.25  # [m] first sampling of a path; only what could be lower is sampled finer


def _sampled_min(ends, solids, step):
    """(n,) the smallest clearance of points <= ``step`` apart on the polylines ``ends``
    (n, 4, 3), at least where it matters: the paths are sampled every
    :data:`COARSE_STEP` first; a piece between two samples c_a, c_b a length l apart keeps
    at least (c_a + c_b - l) / 2 (the clearance is 1-Lipschitz), so only the pieces whose
    bound is below the drone's smallest sample are sampled every ``step``. The result is
    then at most the true minimum plus nothing and at least it less ``step`` / 2."""
    n = ends.shape[0]
    a = ends[:, :-1].reshape(-1, 3)
    b = ends[:, 1:].reshape(-1, 3)
    pts, seg = _samples(a, b, COARSE_STEP)
    c = solid_clearance(pts, solids)
    drone = seg // 3
    best = np.full(n, np.inf)
    np.minimum.at(best, drone, c)
    same = seg[1:] == seg[:-1]
    gap = np.sqrt(((pts[1:] - pts[:-1]) ** 2).sum(axis=1))
    bound = 0.5 * (c[1:] + c[:-1] - gap)
    fine = np.nonzero(same & (bound < best[drone[:-1]]))[0]
    if fine.size:
        fp, fseg = _samples(pts[fine], pts[fine + 1], step)
        np.minimum.at(best, drone[fine][fseg], solid_clearance(fp, solids))
    return best


# --- one file --------------------------------------------------------------------------------


def resimulate(show: dict, solids: list[dict], limits: dict, *, step: float = 0.25,
               search: float | None = None, profiles=PROFILES, speeds=DESCENT_SPEEDS,
               window: tuple[float, float] | None = None) -> dict:  # fmt: skip
    """The re-simulation of one show (:func:`read_skyc`) against ``limits`` (``min_distance``,
    ``min_clearance``, ``max_acceleration``, ``max_speed_xy``, ``max_speed_z``,
    ``max_altitude``, ``vertical_scale``): a JSON-ready dict (module docstring). Triggers
    every ``step`` from 0 to the end of the flight, those within ``window`` only if given."""
    t_start = time.perf_counter()
    flight = Flight(show["trajectories"])
    plan = Plan(show["plans"])
    names = show["names"]
    n = flight.n
    dmin = float(limits["min_distance"])
    amax = float(limits["max_acceleration"])
    sz = float(limits.get("vertical_scale", 1.0))
    reach = max(float(search) if search is not None else SEARCH_FACTOR * dmin, dmin)
    triggers = np.arange(0.0, flight.duration + 1e-9, step)
    if window is not None:
        triggers = triggers[(triggers >= window[0] - 1e-9) & (triggers <= window[1] + 1e-9)]
    P, V = flight.state(triggers)
    worst = {"d": np.inf}
    worst_c = {"c": np.inf}
    fails: list[str] = []
    short_rows = 0
    pairs_judged = 0
    zmin, zmax = np.inf, -np.inf
    v_const = v_smooth = a_smooth = 0.0
    no_entry = 0
    for q, t in enumerate(triggers.tolist()):
        k, goto, tgt, dur, pre, post = plan.at(t)
        no_entry += int((k < 0).sum())
        p, v = P[q], V[q]
        motions = {}
        for prof in profiles:
            for w in speeds:
                motions[prof, w] = rth_motion(p, v, goto, tgt, dur, pre, post, amax, prof, w)
        brk, c, s, length = motions[profiles[0], speeds[0]]
        top = np.column_stack([c[:, 3, :2, 0], s[:, 2]])
        ground = np.column_stack([top[:, :2], np.zeros(n)])
        zmin = min(zmin, float(np.minimum(p[:, 2], s[:, 2]).min()))
        zmax = max(zmax, float(np.maximum(p[:, 2], s[:, 2]).max()))
        fly = goto & (dur > 0)
        if fly.any():
            ratio = length[fly] / dur[fly]
            v_const = max(v_const, float(ratio.max()))
            v_smooth = max(v_smooth, float(1.5 * ratio.max()))
            a_smooth = max(a_smooth, float((6 * length[fly] / dur[fly] ** 2).max()))
        if (goto & (dur <= 0) & (length > 1e-6)).any():
            v_const = v_smooth = a_smooth = math.inf
        # candidates: the boxes of every drone's whole motion (z squashed for the ellipsoid)
        hull = np.stack([p, s, top, ground], axis=1) * np.array([1.0, 1.0, sz])
        i, j = sweep_pairs(hull.min(axis=1), hull.max(axis=1), reach)
        pairs_judged += i.size
        if i.size:
            for (prof, w), (brk, c, _, _) in motions.items():
                d, tau = closest_approach(brk[i], c[i], brk[j], c[j], sz, reach)
                short_rows += int((d < dmin).sum())
                x = int(np.argmin(d))
                if d[x] < worst["d"]:
                    worst = {"d": float(d[x]), "pair": (names[i[x]], names[j[x]]),
                             "trigger": round(t, 4), "moment": t + float(tau[x]), "profile": prof,
                             "descent": w, "phases": (piece_name(brk[i[x]], tau[x]),
                                                      piece_name(brk[j[x]], tau[x]))}  # fmt: skip
        standing = [o for o in solids if "path" not in o]
        if standing:
            cl = path_clearance(p, s, top, ground, standing, float(limits["min_clearance"]))
            x = int(np.argmin(cl))
            if cl[x] < worst_c["c"]:
                worst_c = {"c": float(cl[x]), "drone": names[x], "trigger": round(t, 4)}
        if len(standing) < len(solids):
            cm = moving_clearance({key: m[:2] for key, m in motions.items()}, t, solids)
            fast = max(float(np.sqrt((v * v).sum(axis=1)).max(initial=0.0)), v_smooth,
                       max(speeds)) + max(o.get("speed", 0.0) for o in solids)  # fmt: skip
            cm = cm - fast * MOVING_DT / 2  # a lower bound between the samples
            x = int(np.argmin(cm))
            if cm[x] < worst_c["c"]:
                worst_c = {"c": float(cm[x]), "drone": names[x], "trigger": round(t, 4),
                           "moving": True}  # fmt: skip
    need_c = float(limits["min_clearance"])
    if no_entry:
        fails.append(f"{no_entry} drone-triggers without an applicable entry")
    if worst["d"] < dmin:
        fails.append(
            f"separation {worst['d']:.3f} m < {dmin} m: {' and '.join(worst['pair'])} "
            f"(command at t = {worst['trigger']:.2f} s, at t = {worst['moment']:.2f} s)"
        )
    lower_c = worst_c["c"] - CLEARANCE_STEP / 2
    if lower_c < need_c:
        fails.append(f"clearance {lower_c:.3f} m < {need_c} m: {worst_c['drone']} "
                     f"(command at t = {worst_c['trigger']:.2f} s)")  # fmt: skip
    if zmin < -1e-9:
        fails.append(f"altitude {zmin:.3f} m below the ground")
    if zmax > float(limits["max_altitude"]):
        fails.append(f"altitude {zmax:.3f} m above {limits['max_altitude']} m")
    if v_smooth > float(limits["max_speed_xy"]) + 1e-9:
        fails.append(f"level flight at {v_smooth:.3f} m/s > {limits['max_speed_xy']} m/s")
    if a_smooth > amax + 1e-9:
        fails.append(f"level flight accelerates {a_smooth:.3f} m/s^2 > {amax} m/s^2")
    if max(speeds) > float(limits["max_speed_z"]) + 1e-9:
        fails.append(f"descent at {max(speeds)} m/s > {limits['max_speed_z']} m/s")

    def num(x, nd=4):
        return None if not math.isfinite(x) else round(float(x), nd)

    return {
        "drones": n,
        "flight_s": round(flight.duration, 3),
        "triggers": int(triggers.size),
        "trigger_step_s": step,
        "profiles": list(profiles),
        "descent_speeds_mps": list(speeds),
        "min_distance_m": dmin,
        "vertical_scale": sz,
        "search_m": reach,
        "pairs_judged": pairs_judged * len(profiles) * len(speeds),
        "pair_motions_short": short_rows,
        "worst_distance_m": num(worst["d"]) if worst["d"] < reach else None,
        "worst_pair": list(worst.get("pair", ())),
        "worst_trigger_s": worst.get("trigger"),
        "worst_moment_s": num(worst["moment"], 3) if "moment" in worst else None,
        "worst_profile": worst.get("profile"),
        "worst_descent_mps": worst.get("descent"),
        "worst_phases": list(worst.get("phases", ())),
        "solids": len(solids),
        "min_clearance_m": need_c,
        "worst_clearance_m": num(worst_c["c"]),
        "worst_clearance_lower_m": num(lower_c),
        "clearance_drone": worst_c.get("drone"),
        "clearance_trigger_s": worst_c.get("trigger"),
        "clearance_sampling_m": CLEARANCE_STEP,
        "min_z_m": num(zmin),
        "max_z_m": num(zmax),
        "braking_acceleration_mps2": amax,
        "level_speed_constant_mps": num(v_const),
        "level_speed_smoothstep_mps": num(v_smooth),
        "level_acceleration_smoothstep_mps2": num(a_smooth),
        "safe": not fails,
        "failures": fails,
        "run_s": round(time.perf_counter() - t_start, 2),
    }


def file_limits(show: dict, scenario_limits: dict, min_distance: float | None) -> dict:
    """The limits to judge against: ``--min-distance``, else the scenario's, else the file's
    ``settings.validation``, else the defaults (min_distance 2 m, a_max 4 m/s^2, ...)."""
    val = show["validation"]

    def pick(key, vkey, default):
        if key in scenario_limits and scenario_limits[key] is not None:
            return float(scenario_limits[key])
        if vkey in val and val[vkey] is not None:
            return float(val[vkey])
        return default

    lim = {
        "min_distance": pick("min_distance", "minDistance", DEFAULT_MIN_DISTANCE),
        "min_clearance": pick("min_clearance", "minClearance", 0.2),
        "max_acceleration": pick("max_acceleration", "maxAccelerationXY", 4.0),
        "max_speed_xy": pick("max_speed_xy", "maxVelocityXY", 8.0),
        "max_speed_z": pick("max_speed_z", "maxVelocityZ", 3.0),
        "max_altitude": pick("max_altitude", "maxAltitude", 150.0),
    }
    if min_distance is not None:
        lim["min_distance"] = float(min_distance)
    mv = scenario_limits.get("min_vertical_distance")
    wide = mv is not None and float(mv) > lim["min_distance"]
    lim["vertical_scale"] = lim["min_distance"] / float(mv) if wide else 1.0
    return lim


def check_worst(path: str | Path) -> dict:
    """The RTH section of the output of ``skyform check R --rth --json``."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise BadInput(f"{path}: not the JSON of a check ({exc.__class__.__name__})") from exc
    rth = doc.get("rth") if isinstance(doc, dict) else None
    if not isinstance(rth, dict):
        raise BadInput(f"{path}: no rth section (was it run with --rth?)")
    return rth


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("skyc", nargs="+")
    ap.add_argument(
        "--result", action="append", default=[], help="each SKYC's result folder, in order"
    )
    ap.add_argument("--min-distance", type=float, default=None)
    ap.add_argument("--step", type=float, default=0.25, help="trigger spacing [s]")
    ap.add_argument("--search", type=float, default=None,
                    help="pairs judged out to this distance [m]")  # fmt: skip
    ap.add_argument("--window", type=float, nargs=2, default=None, metavar=("T0", "T1"),
                    help="only the triggers from T0 to T1 [s]")  # fmt: skip
    ap.add_argument("--check-json", action="append", default=[],
                    help="skyform check R --rth --json output of each SKYC, in order")  # fmt: skip
    args = ap.parse_intermixed_args(argv)
    try:
        if args.result and len(args.result) != len(args.skyc):
            raise BadInput("give one --result per SKYC, or none")
        if args.check_json and len(args.check_json) != len(args.skyc):
            raise BadInput("give one --check-json per SKYC, or none")
        if not args.step > 0 or (args.min_distance is not None and not args.min_distance > 0):
            raise BadInput("--step and --min-distance must be > 0")
        jobs = []
        for k, f in enumerate(args.skyc):  # read every input before judging any
            show = read_skyc(f)
            solids, lim = read_solids(args.result[k]) if args.result else ([], {})
            chk = check_worst(args.check_json[k]) if args.check_json else None
            jobs.append((f, show, solids, lim, chk))
    except BadInput as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = []
    for f, show, solids, lim, chk in jobs:
        rec = {"file": str(f)}
        rec.update(resimulate(show, solids, file_limits(show, lim, args.min_distance),
                              step=args.step, search=args.search, window=args.window))  # fmt: skip
        if chk is not None:
            cw = chk.get("worst_distance")
            rec["check_worst_distance_m"] = cw
            rec["check_worst_trigger_s"] = chk.get("worst_trigger")
            rec["check_worst_clearance_m"] = chk.get("worst_clearance")
            rec["check_safe"] = chk.get("safe")
            ours = rec["worst_distance_m"]  # None: no pair nearer than the search distance
            bound = rec["search_m"] if ours is None else ours
            rec["check_below_resim"] = None if cw is None else bool(cw <= bound + AGREE_TOL)
            rec["resim_minus_check_m"] = (None if cw is None or ours is None
                                          else round(ours - cw, 4))  # fmt: skip
            cc, oc = chk.get("worst_clearance"), rec["worst_clearance_m"]
            rec["check_clearance_below_resim"] = (None if cc is None or oc is None
                                                  else bool(cc <= oc + AGREE_TOL))  # fmt: skip
        out.append(rec)
    print(json.dumps({"results": out}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
