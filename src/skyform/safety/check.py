"""The safety check of a timed show: what would fly, judged over every instant, not only samples.

What flies between two samples is the cubic piece of :mod:`skyform.core.curve` (the C2 spline
through
the samples, also what the ``.skyc`` export writes). Every check holds for the whole piece:

- **separation**: for two drones on a piece, their relative position is a cubic; its distance
  from the straight chord between its end values is at most ``h^2/8 (|a_i| + |a_j|)`` (largest
  accelerations on the piece), so the closest approach of the chord, minus that, is a lower bound
  and, plus that, an upper bound. Pieces where the bounds straddle the limit are cut in 8 and
  bounded again (up to 3 times). Candidate pairs come from a k-d tree of the pieces' midpoints
  (``query_pairs`` at ``min_distance + 2 max radius``), never from an n x n matrix. With
  ``limits.min_vertical_distance`` the distance is the downwash ellipsoid's: the same test on
  the pieces with z squashed (:mod:`skyform.core.downwash`; the squash is linear and shrinks
  accelerations, so every bound above holds). A violation the plain sphere would pass over its
  whole interval (its lower bound there >= ``min_distance``) is called *vertical*.
- **clearance** from every obstacle: the true 3D distance to the solid (:func:`obstacles.clearance`)
  is 1-Lipschitz, so on a chord of length ``L`` between clearances ``c_a, c_b`` it is at least
  ``(c_a + c_b - L) / 2``; minus the curve's deviation from the chord; refined like separation.
- **speed** (horizontal and vertical): upper bounds from the Bézier control points of the
  velocity (convex hull); **acceleration**: exact (linear on a piece); **altitude** and
  **ground**: bounds from the position's Bézier control points.

So *safe* means every check's bound is within its limit over the whole flown curve. A reported
worst value is that bound (a lower bound of a distance, an upper bound of a speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import KDTree

from skyform.core import curve
from skyform.core.downwash import squash
from skyform.core.timed import TimedShow, scaled_progress
from skyform.core.types import Progress
from skyform.geometry.obstacles import ObstacleArrays, clearance, clearance_to
from skyform.safety.moving import moving_clearance
from skyform.scenario.model import Limits

_CHUNK_POINTS = 1_000_000
WINDOW_POINTS = 2_000_000  # samples x drones read together by the streaming check
MAX_LISTED = 100_000  # violation intervals kept in a report (the count is always exact)
REFINE_DEPTH = 3  # times an undecided piece is cut in 8
REFINE_PARTS = 8
# Pairs are searched out to REPORT_FACTOR x min_distance, so the smallest separation is known
# exactly (as a bound) whenever it is below that; otherwise the report says "none closer".
REPORT_FACTOR = 1.5


@dataclass(frozen=True)
class Check:
    """One line of the report: ``worst`` against ``limit`` (``kind`` "min": worst >= limit is ok;
    "max": worst <= limit). ``worst`` is None when nothing came near the limit (see ``note``)."""

    name: str
    ok: bool
    worst: float | None
    limit: float
    unit: str
    kind: str
    drones: tuple[str, ...] = ()
    time: float | None = None
    obstacle: int | None = None
    violations: int = 0
    note: str = ""

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "ok": self.ok,
            "worst": _num(self.worst),
            "limit": self.limit,
            "unit": self.unit,
            "kind": self.kind,
            "drones": list(self.drones),
            "time_s": _num(self.time),
            "obstacle": self.obstacle,
            "violations": self.violations,
            "note": self.note,
        }


@dataclass(frozen=True)
class Violation:
    """A check failed for ``drones`` (one, or a pair for separation) from ``start`` to ``end``
    [s] (consecutive samples merged into one interval), worst ``worst`` at ``time``."""

    check: str
    drones: tuple[str, ...]
    start: float
    end: float
    worst: float
    time: float
    obstacle: int | None = None
    # separation with an ellipsoid (min_vertical_distance > min_distance): True when the pair
    # is proven min_distance apart as a sphere over the whole interval, so only the vertical
    # (downwash) limit is broken; None for a sphere and for the other checks
    vertical: bool | None = None

    def to_dict(self) -> dict:
        out = {
            "check": self.check,
            "drones": list(self.drones),
            "start_s": round(self.start, 3),
            "end_s": round(self.end, 3),
            "worst": _num(self.worst),
            "time_s": round(self.time, 3),
            "obstacle": self.obstacle,
        }
        if self.vertical is not None:
            out["vertical"] = self.vertical
        return out

    def line(self, unit: str = "") -> str:
        who = " and ".join(self.drones)
        obs = f" from obstacles[{self.obstacle}]" if self.obstacle is not None else ""
        span = (
            f"at t = {self.time:.2f} s"
            if self.end - self.start < 1e-9
            else f"from t = {self.start:.2f} to {self.end:.2f} s"
        )
        worst = f"worst {self.worst:.3f} {unit} at t = {self.time:.2f} s"
        tail = " (vertical: min_distance apart, too close above or below)" if self.vertical else ""
        return f"{self.check}: {who}{obs} {span}, {worst}{tail}"


@dataclass
class SafetyReport:
    """The verdict. ``safe`` is True only if every check passed."""

    safe: bool
    checks: list[Check]
    violations: list[Violation]
    limits: Limits
    drones: int
    samples: int
    duration: float
    total_violations: int = 0
    elapsed_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def pairs(self) -> list[Violation]:
        """The separation violations: every pair and the interval it is too close."""
        return [v for v in self.violations if v.check == "separation"]

    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]

    def to_dict(self) -> dict:
        return {
            "safe": self.safe,
            "drones": self.drones,
            "samples": self.samples,
            "duration_s": round(self.duration, 6),
            "limits": self.limits.model_dump(),
            "checks": [c.to_dict() for c in self.checks],
            "violations": [v.to_dict() for v in self.violations],
            "total_violations": self.total_violations,
            "violations_truncated": self.total_violations > len(self.violations),
            "check_time_s": round(self.elapsed_s, 3),
            **self.extra,
        }

    def summary_lines(self, max_violations: int = 20) -> list[str]:
        """Plain-text summary: the verdict, one line per check, then the first violations."""
        failed = self.failed()
        if self.safe:
            head = f"SAFE: {self.drones} drones, {self.duration:.1f} s, all checks passed"
        else:
            head = f"UNSAFE: failed {', '.join(c.name for c in failed)}"
        lines = [head]
        for c in self.checks:
            lines.append(
                f"  {'ok  ' if c.ok else 'FAIL'} {c.name:<13} worst {_fmt(c.worst)} "
                f"{'>=' if c.kind == 'min' else '<='} {c.limit:g} {c.unit}"
                + (f"  ({_where(c)})" if _where(c) else "")
                + (f"  [{c.violations} intervals]" if c.violations else "")
            )
        units = {c.name: c.unit for c in self.checks}
        for v in self.violations[:max_violations]:
            lines.append("  " + v.line(units.get(v.check, "")))
        more = self.total_violations - min(max_violations, len(self.violations))
        if more > 0:
            lines.append(f"  ... and {more} more (see --json)")
        for sc in self.extra.get("scenes", []):  # a show: the tightest moment of each scene
            sep, cl = sc["min_separation_m"], sc["min_clearance_m"]
            line = f"  {sc['segment']:16} {sc['start_s']:7.1f}-{sc['end_s']:7.1f} s  closest pair "
            if sep is not None:
                who = " and ".join(sc["separation_drones"])
                line += f"{sep:.2f} m ({who}, t = {sc['separation_time_s']:.1f} s)"
            else:
                line += "-"
            if cl is not None:
                line += (
                    f", obstacle clearance {cl:.2f} m "
                    f"({sc['clearance_drone']}, t = {sc['clearance_time_s']:.1f} s)"
                )
            lines.append(line)
        mv = self.extra.get("moving_solids")
        if mv:  # a show's waits for its moving solids, and the phases no wait cleared
            waits = [f"{r['record']} {r['wait_s']:g} s (from t = {r['start_s']:g} s)"
                     for r in mv["phases"] if r["wait_s"] > 0]  # fmt: skip
            lines.append("  waited for moving solids: " + (", ".join(waits) or "never"))
            for r in mv["phases"]:
                if not r["clear"]:
                    rest = ", and a solid meets the drones waiting before it" if r.get(
                        "rest_hit") else ""  # fmt: skip
                    lines.append(
                        f"  NOT clear of moving solids at any wait: {r['record']} (phase "
                        f"{r['phase']}, clearance bound {_fmt(r['min_clearance_m'])} m{rest})"
                    )
        return lines


def _num(x):
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), 6)


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def _where(c: Check) -> str:
    parts = []
    if c.drones:
        parts.append(" and ".join(c.drones))
    if c.obstacle is not None:
        parts.append(f"obstacles[{c.obstacle}]")
    if c.time is not None:
        parts.append(f"t = {c.time:.2f} s")
    if c.note:
        parts.append(c.note)
    return ", ".join(parts)


# --- the pieces ---------------------------------------------------------------------------


class _Pieces:
    """The sample pieces of a show, read one window of consecutive pieces at a time.

    The show's ``positions`` and ``velocities`` are only ever sliced, a window at a time (a
    memory-mapped show is read window by window, never converted whole). A show without
    velocities gets its spline velocities first (the clamped C2 spline couples every sample),
    so only that one is held twice."""

    def __init__(self, show: TimedShow):
        t = np.asarray(show.times, dtype=np.float64)
        p = show.positions
        v = show.velocities if show.velocities is not None else show.curve_velocities()
        if t.size == 1:  # a show of one instant: a piece of 1 s at rest
            t = np.array([0.0, 1.0])
            p = np.repeat(np.asarray(p, dtype=np.float64), 2, axis=0)
            v = np.zeros_like(p)
        self.t, self.p, self.v = t, p, v
        self.h = np.diff(t)
        self.segs = t.size - 1
        self.n = int(p.shape[1])
        self.duration = float(show.times[-1])

    def window(self, s0: int, s1: int) -> _Window:
        """Pieces s0..s1 - 1: their samples s0..s1 (the join sample s1 is also the first of
        the next window, each piece belongs to exactly one window)."""
        return _Window(
            s0,
            np.asarray(self.p[s0 : s1 + 1], dtype=np.float64),
            np.asarray(self.v[s0 : s1 + 1], dtype=np.float64),
            self.h[s0:s1],
        )

    def time(self, seg, u):
        return np.minimum(self.t[seg] + u * self.h[seg], self.duration)


@dataclass(frozen=True)
class _Window:
    """Consecutive pieces s0.. of a show: samples ``p``, ``v`` (w + 1, n, 3), lengths ``h``
    (w,) [s]. Indices into a window are local; ``s0 + local`` is the piece of the show."""

    s0: int
    p: np.ndarray
    v: np.ndarray
    h: np.ndarray

    @property
    def w(self) -> int:
        return int(self.h.size)

    def chunk(self, c0: int, c1: int):
        h = self.h[c0:c1, None, None]
        return self.p[c0:c1], self.p[c0 + 1 : c1 + 1], self.v[c0:c1], self.v[c0 + 1 : c1 + 1], h


def _chord_closest(ra: np.ndarray, rb: np.ndarray):
    """Closest approach to 0 of the segment ra -> rb (rows): (distance, u)."""
    d = rb - ra
    dd = np.einsum("ij,ij->i", d, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dd > 0, -np.einsum("ij,ij->i", ra, d) / np.where(dd > 0, dd, 1.0), 0.0)
    u = np.clip(u, 0.0, 1.0)
    return curve.norm(ra + u[:, None] * d), u


# --- separation ---------------------------------------------------------------------------


SMALL_SHARE = 0.9  # drones searched together at the radius of this quantile (the rest alone)


def _candidate_pairs(mid, rad, thr, common_motion: bool) -> np.ndarray:
    """(p, 2) pairs i < j of one piece with ``|mid_i - mid_j| <= thr + rad_i + rad_j`` (and
    possibly some more): every pair whose chord bound can be at most ``thr``.

    ``common_motion`` False: one k-d tree query at ``thr + 2 max(rad)``. True: the drones with
    ``rad`` up to its SMALL_SHARE quantile ``r0`` are paired at ``thr + 2 r0``, and each of the
    others searches the tree alone at ``thr + rad_i + max(rad)``; never an n x n matrix."""
    tree = KDTree(mid, balanced_tree=False, compact_nodes=False)
    rmax = float(rad.max())
    r0 = float(np.quantile(rad, SMALL_SHARE)) if common_motion else rmax
    pairs = tree.query_pairs(thr + 2.0 * r0, output_type="ndarray").reshape(-1, 2)
    big = np.nonzero(rad > r0)[0]
    if big.size:
        hits = tree.query_ball_point(mid[big], thr + rad[big] + rmax, return_sorted=False)
        cnt = np.fromiter((len(x) for x in hits), np.intp, big.size)
        if cnt.sum():
            other = np.concatenate([np.asarray(x, dtype=np.intp) for x in hits if len(x)])
            me = np.repeat(big, cnt)
            a, b = np.minimum(me, other), np.maximum(me, other)
            extra = np.stack([a, b], axis=1)[a != b]
            pairs = np.unique(np.concatenate([pairs, extra]), axis=0)
    if pairs.shape[0] and common_motion:
        i, j = pairs[:, 0], pairs[:, 1]
        pairs = pairs[curve.norm(mid[i] - mid[j]) <= thr + rad[i] + rad[j]]
    return pairs


def _separation(pc: _Pieces, win: _Window, acc_max: np.ndarray, limit: float, best, rows,
                common_motion: bool = True, vscale: float = 1.0, progress=None):  # fmt: skip
    """Per piece of the window ``win`` and candidate pair, a lower bound of the distance
    (refined where undecided).

    Appends to ``rows`` arrays (i, j, seg, lower_bound, time_of_min, vertical) of every
    pair-piece whose bound is below ``limit`` (violations; ``seg`` the piece of the show), and
    returns the smallest bound found so far with its pair and time, ``best`` (as passed in from
    the windows before) updated. ``acc_max`` (w, n): the largest acceleration of each drone on
    each piece of the window.

    ``vscale`` < 1 (:mod:`skyform.core.downwash`): the distance is the ellipsoid's, the sphere
    distance of the pieces with z times ``vscale`` (the same cubic pieces, squashed; the
    accelerations ``acc_max`` of the unsquashed curve bound theirs). A violating pair-piece is
    ``vertical`` when the plain sphere distance's lower bound there is at least ``limit``.

    Candidates: a pair's chord bound is at least ``|mid_i - mid_j| - |d_i - d_j| / 2 - e_i - e_j``
    (``mid`` the chord's midpoint, ``d`` its displacement, ``e`` the curve's deviation from it),
    and ``|d_i - d_j| <= |d_i - c| + |d_j - c|`` for any common ``c``. With ``common_motion``
    (default) ``c`` is the piece's median displacement, so a formation flying together is
    searched at short radii however long the piece; False: ``c = 0`` (the reference). Both find
    every pair whose bound can be at most the search threshold, so the verdict and the reported
    minimum are the same (docs/method.md, "Safety check").
    """
    if pc.n < 2:
        return best
    c0 = 0
    while c0 < win.w:
        # a group of consecutive pieces searched with one k-d tree: each drone's motion
        # relative to the group's common motion stays in a small ball over all its pieces
        c1, centre, rad = _group_balls(win, c0, acc_max, vscale, common_motion)
        # pairs that could be too close, or closer than the closest so far (for the report)
        thr = max(limit, min(REPORT_FACTOR * limit, best[0]))
        pairs = _candidate_pairs(centre, rad, thr, common_motion)
        i, j = pairs[:, 0], pairs[:, 1]
        for c in range(c0, c1):
            s = win.s0 + c  # the piece of the show
            if i.size:
                best = _pair_piece(pc, win, c, acc_max[c], vscale, i, j, limit, best, rows)
            if progress is not None and s % 20 == 0:
                progress(s, pc.segs)
        c0 = c1
    return best


GROUP_PIECES = 64  # pieces searched with one k-d tree at most
GROUP_RADIUS = 0.1  # [m] a group grows while its drones' relative balls stay this small


def _group_balls(win: _Window, c0: int, acc_max: np.ndarray, vscale: float,
                 common_motion: bool):  # fmt: skip
    """Pieces c0..c1 - 1 of the window searched together, and for each drone a ball (centre,
    radius) that holds its chords on every one of them relative to a motion ``m`` common to
    all drones, widened by its curve's largest deviation from a chord.

    Why it is enough: ``m`` (the median displacement since the group's first sample, per
    sample) is subtracted from every drone alike, so a pair's relative chord on a piece,
    ``(1 - u)(q_ia - q_ja) + u (q_ib - q_jb)`` with ``q = p - m``, is the difference of two
    points of the segments ``q_ia q_ib`` and ``q_ja q_jb``, each inside its drone's bounding
    box of ``q`` over the group. So the pair's chord bound on any piece of the group is at
    least ``|centre_i - centre_j| - rad_i - rad_j``. One piece alone: the ball of
    :func:`_separation`'s candidate test. Without ``common_motion`` every group is one piece
    (the reference)."""
    q0 = squash(win.p[c0], vscale)
    lo, hi = q0.copy(), q0.copy()
    emax = np.zeros(q0.shape[0])
    limit_r = None
    c = c0
    while c < win.w and c - c0 < GROUP_PIECES:
        qb = squash(win.p[c + 1], vscale)
        if common_motion:
            qb = qb - np.median(qb - q0, axis=0)
        lo2, hi2 = np.minimum(lo, qb), np.maximum(hi, qb)
        e2 = np.maximum(emax, win.h[c] * win.h[c] / 8.0 * acc_max[c])
        rad2 = 0.5 * curve.norm(hi2 - lo2) + e2
        r0 = float(np.quantile(rad2, SMALL_SHARE))
        if limit_r is None:  # the first piece: always taken
            limit_r = max(r0, GROUP_RADIUS)
        elif not common_motion or r0 > limit_r:
            break
        lo, hi, emax, rad = lo2, hi2, e2, rad2
        c += 1
    return c, 0.5 * (lo + hi), rad


def _pair_piece(pc: _Pieces, win: _Window, c: int, acc, vscale, i, j, limit, best, rows):
    """The candidate pairs (i, j) on piece ``c`` of the window: bounds, refined below the
    limit; violations appended to ``rows``; ``best`` updated and returned."""
    s = win.s0 + c
    pa, pb, va, vb, h = win.chunk(c, c + 1)
    pa, pb, va, vb, hh = pa[0], pb[0], va[0], vb[0], float(h.ravel()[0])
    true = (pa, pb, va, vb)
    pa, pb, va, vb = (squash(x, vscale) for x in true)
    e = hh * hh / 8.0 * acc  # (n,) deviation of each drone from its chord
    ra, rb = pa[i] - pa[j], pb[i] - pb[j]
    dmin, u = _chord_closest(ra, rb)
    lb = dmin - (e[i] + e[j])
    # refine every piece below the limit: undecided ones, and violations (a tight worst)
    undecided = lb < limit
    if undecided.any():
        k = np.nonzero(undecided)[0]
        lb_k, u_k = _refine_pairs(pa, pb, va, vb, hh, acc, i[k], j[k], limit)
        lb[k], u[k] = lb_k, u_k
    if vscale != 1.0 and (lb < limit).any():  # exact across the relative deviation
        k = np.nonzero(lb < limit)[0]
        ik, jk = i[k], j[k]
        lb[k] = np.maximum(lb[k], curve.hermite_across_bound(
            pa[ik] - pa[jk], pb[ik] - pb[jk], va[ik] - va[jk], vb[ik] - vb[jk], hh))  # fmt: skip
    m = int(np.argmin(lb))
    if lb[m] < best[0]:
        best = (float(lb[m]), int(i[m]), int(j[m]), float(pc.time(s, u[m])))
    bad = lb < limit
    if bad.any():
        ib, jb = i[bad], j[bad]
        if vscale == 1.0:
            vert = np.zeros(ib.size, dtype=bool)
        else:  # the sphere's bound of the same pair-pieces (unsquashed)
            vert = _refine_pairs(*true, hh, acc, ib, jb, limit)[0] >= limit
        rows.append((ib, jb, np.full(ib.size, s), lb[bad], pc.time(s, u[bad]), vert))
    return best


def _refine_pairs(pa, pb, va, vb, h, acc, i, j, limit):
    """Cut undecided pair pieces in REFINE_PARTS, REFINE_DEPTH times; lower bound and its u."""
    # items: (pair index into i/j, u0, du)
    item = np.arange(i.size)
    u0 = np.zeros(i.size)
    du = np.ones(i.size)
    lb_out = np.full(i.size, np.inf)
    u_out = np.zeros(i.size)
    for depth in range(1, REFINE_DEPTH + 1):
        parts = REFINE_PARTS
        uu = u0[:, None] + du[:, None] * (np.arange(parts + 1) / parts)  # (c, parts+1)
        ii, jj = i[item], j[item]
        pos_i = curve.hermite(
            pa[ii, None], pb[ii, None], va[ii, None], vb[ii, None], h, uu[..., None]
        )
        pos_j = curve.hermite(
            pa[jj, None], pb[jj, None], va[jj, None], vb[jj, None], h, uu[..., None]
        )
        rel = pos_i - pos_j  # (c, parts+1, 3)
        ra = rel[:, :-1].reshape(-1, 3)
        rb = rel[:, 1:].reshape(-1, 3)
        dmin, uc = _chord_closest(ra, rb)
        dsub = du / parts
        e = (np.repeat(dsub, parts) * h) ** 2 / 8.0 * np.repeat(acc[ii] + acc[jj], parts)
        lb = dmin - e
        usub = uu[:, :-1].reshape(-1) + uc * np.repeat(dsub, parts)
        owner = np.repeat(item, parts)
        undecided = (lb < limit) & (dmin + e >= limit)
        last = depth == REFINE_DEPTH
        final = ~undecided | last
        # decided sub-pieces contribute their bound
        np.minimum.at(lb_out, owner[final], lb[final])
        # remember u of the smallest bound per owner
        for_u = final
        if for_u.any():
            o, b, uval = owner[for_u], lb[for_u], usub[for_u]
            order = np.lexsort((b, o))
            o, b, uval = o[order], b[order], uval[order]
            first = np.ones(o.size, dtype=bool)
            first[1:] = o[1:] != o[:-1]
            better = b[first] <= lb_out[o[first]]
            u_out[o[first][better]] = uval[first][better]
        if last or not undecided.any():
            break
        item = owner[undecided]
        u0 = uu[:, :-1].reshape(-1)[undecided]
        du = np.repeat(dsub, parts)[undecided]
    return lb_out, u_out


# --- clearance ----------------------------------------------------------------------------


def _refine_clearance(win: _Window, seg, drone, obs_idx, acc, obstacles: ObstacleArrays, limit):
    """Lower bound of the clearance of (piece, drone) from obstacle ``obs_idx``, cut in parts
    (``seg`` the pieces in the window ``win``)."""
    c = seg.size
    pa, pb = win.p[seg, drone], win.p[seg + 1, drone]
    va, vb = win.v[seg, drone], win.v[seg + 1, drone]
    h = win.h[seg]
    item = np.arange(c)
    u0 = np.zeros(c)
    du = np.ones(c)
    lb_out = np.full(c, np.inf)
    u_out = np.zeros(c)
    for depth in range(1, REFINE_DEPTH + 1):
        parts = REFINE_PARTS
        uu = u0[:, None] + du[:, None] * (np.arange(parts + 1) / parts)
        pos = curve.hermite(
            pa[item, None], pb[item, None], va[item, None], vb[item, None],
            h[item, None, None], uu[..., None],
        )  # fmt: skip
        flat = pos.reshape(-1, 3)
        oi = np.repeat(obs_idx[item], parts + 1)
        cl = _clearance_diag(flat, oi, obstacles).reshape(-1, parts + 1)
        seg_len = curve.norm(pos[:, 1:] - pos[:, :-1])
        dsub = du / parts
        e = (dsub[:, None] * h[item, None]) ** 2 / 8.0 * acc[item, None]
        lb = np.minimum(
            0.5 * (cl[:, :-1] + cl[:, 1:] - seg_len) - e, np.minimum(cl[:, :-1], cl[:, 1:])
        )
        ends = np.minimum(cl[:, :-1], cl[:, 1:])
        undecided = (lb < limit) & (ends >= limit)
        last = depth == REFINE_DEPTH
        final = ~undecided | last
        owner = np.repeat(item, parts).reshape(-1, parts)
        np.minimum.at(lb_out, owner[final], lb[final])
        usub = uu[:, :-1]
        cand = np.where(final, lb, np.inf)
        k = np.argmin(cand, axis=1)
        rowmin = cand[np.arange(cand.shape[0]), k]
        upd = rowmin <= lb_out[item]
        u_out[item[upd]] = (usub[np.arange(cand.shape[0]), k] + 0.5 * dsub)[upd]
        if last or not undecided.any():
            break
        rr, cc = np.nonzero(undecided)
        item = item[rr]
        u0 = usub[rr, cc]
        du = dsub[rr]
    return lb_out, u_out


def _clearance_diag(points: np.ndarray, obstacle: np.ndarray, obs: ObstacleArrays) -> np.ndarray:
    """Clearance of point k from obstacle ``obstacle[k]``, (k,) [m]."""
    return clearance_to(points, obs, obstacle)


def _sample_clearance(points: np.ndarray, obs: ObstacleArrays, near: float) -> np.ndarray:
    """(k, n, m) lower bounds of the clearance at sample points [m]: exact where the cheap bound
    (horizontal distance to the obstacle's footprint, the solid lies inside the vertical
    cylinder over it) is below ``near``, the cheap bound elsewhere."""
    k, n, _ = points.shape
    flat = points.reshape(-1, 3)
    cheap = np.hypot(flat[:, 0:1] - obs.x, flat[:, 1:2] - obs.y) - obs.r
    rows = np.nonzero((cheap < near).any(axis=1))[0]
    if rows.size:
        cheap[rows] = clearance(flat[rows], obs)
    return cheap.reshape(k, n, obs.m)


# --- grouping into intervals --------------------------------------------------------------


def _group(check, keys, seg, worst, when, pc: _Pieces, names, kind, obstacle_col=None,
           flag=None):  # fmt: skip
    """Merge rows (keys..., piece) of consecutive pieces into intervals; one Violation each,
    sorted by start time. ``keys`` is (N, q) ints (drone indices, then maybe an obstacle).
    ``flag`` (N,) bool, optional: an interval is ``vertical`` when every row of it is."""
    if seg.size == 0:
        return []
    order = np.lexsort((seg, *keys.T[::-1]))
    keys, seg, worst, when = keys[order], seg[order], worst[order], when[order]
    if flag is not None:
        flag = flag[order]
    new = np.ones(seg.size, dtype=bool)
    new[1:] = (keys[1:] != keys[:-1]).any(axis=1) | (seg[1:] != seg[:-1] + 1)
    gid = np.cumsum(new) - 1
    starts = np.nonzero(new)[0]
    ends = np.append(starts[1:], seg.size) - 1
    sign = 1.0 if kind == "min" else -1.0
    best = np.lexsort((sign * worst, gid))
    first = np.ones(best.size, dtype=bool)
    first[1:] = gid[best][1:] != gid[best][:-1]
    pick = best[first]  # row of the worst value per group, in group order
    out = []
    drone_cols = keys.shape[1] - (1 if obstacle_col is not None else 0)
    for g, (s0, s1) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
        r = int(pick[g])
        out.append(
            Violation(
                check=check,
                drones=tuple(names[int(keys[s0, c])] for c in range(drone_cols)),
                start=float(pc.t[seg[s0]]),
                end=float(min(pc.t[seg[s1] + 1], pc.duration)),
                worst=float(worst[r]),
                time=float(when[r]),
                obstacle=int(keys[s0, -1]) if obstacle_col is not None else None,
                vertical=None if flag is None else bool(flag[s0 : s1 + 1].all()),
            )
        )
    return out


# --- the check ----------------------------------------------------------------------------


def check_show(
    show: TimedShow,
    obstacles=None,
    limits: Limits | None = None,
    progress: Progress | None = None,
    common_motion: bool = True,
    window: int | None = None,
) -> SafetyReport:
    """Check a timed show against the limits over the whole flown curve.

    Parameters
    ----------
    show : TimedShow
        From :func:`skyform.flight.smooth.time_synchronous` (or made by hand).
    obstacles : list of Cylinder/Cone, ObstacleArrays, or None
    limits : Limits, optional
        Default ``Limits()``.
    progress : callable, optional
        ``progress(done, 100)`` while the windows are checked (done from 0 to 100).
    common_motion : bool
        Search candidate pairs relative to each piece's median motion (default; see
        :func:`_separation`); False: by absolute motion (the reference, same verdict).
    window : int, optional
        Pieces checked together (default: about :data:`WINDOW_POINTS` samples x drones). The
        check streams over windows of consecutive pieces: only one window's samples are read
        at a time, every piece belongs to exactly one window, and what is carried from window
        to window (the worst values so far, the violating rows) does not depend on the
        window, so the report is the same for every ``window``.

    Returns
    -------
    SafetyReport
        ``safe`` is True only if every check passed; ``violations`` lists every drone (or pair)
        and the time interval of every failure, consecutive samples merged.
    """
    import time as _time

    t_start = _time.perf_counter()
    lim = limits if limits is not None else Limits()
    obs_all = ObstacleArrays.of(obstacles if obstacles is not None else [])
    # the solids that stand still here; the moving ones by safety.moving after the pieces
    fixed = np.nonzero(~obs_all.moving)[0]
    obs = obs_all.subset(fixed) if fixed.size < obs_all.m else obs_all
    pc = _Pieces(show)
    names = show.names
    n, segs = pc.n, pc.segs
    prog = scaled_progress(progress, 0, 100)  # (pieces done, pieces) as (0..100, 100)
    # the windows: consecutive pieces read together (memory: one window's samples, not the
    # show's); inside a window the clearance is taken in chunks of about _CHUNK_POINTS
    per_window = window if window is not None else max(1, WINDOW_POINTS // max(1, n))
    if per_window < 1:
        raise ValueError(f"window must be at least 1 piece, got {per_window}")
    per = max(1, _CHUNK_POINTS // max(1, n * max(1, obs.m)))
    # per-drone maxima: (name, limit, kind, unit)
    spec = {
        "altitude": (lim.max_altitude, "max", "m"),
        "ground": (lim.min_altitude, "min", "m"),
        "speed_xy": (lim.max_speed_xy, "max", "m/s"),
        "speed_z": (lim.max_speed_z, "max", "m/s"),
        "acceleration": (lim.max_acceleration, "max", "m/s^2"),
    }
    worst = {k: (-math.inf if v[1] == "max" else math.inf, -1, 0.0) for k, v in spec.items()}
    rows: dict[str, list[tuple[np.ndarray, ...]]] = {k: [] for k in spec}
    cl_rows = []
    cl_best = (math.inf, -1, -1, 0.0)
    vs = lim.vertical_scale
    pair_rows: list[tuple[np.ndarray, ...]] = []
    pair_best = (math.inf, -1, -1, 0.0)
    for w0 in range(0, segs, per_window):
        w1 = min(segs, w0 + per_window)
        win = pc.window(w0, w1)
        acc_win = np.empty((w1 - w0, n))
        for c0 in range(0, w1 - w0, per):
            c1 = min(w1 - w0, c0 + per)
            s0 = w0 + c0  # the first piece of the chunk in the show
            pa, pb, va, vb, h = win.chunk(c0, c1)
            sxy, sz, acc, zmax, zmin = curve.segment_bounds(pa, pb, va, vb, h)
            acc_win[c0:c1] = acc
            mid_t = pc.t[s0 : s0 + c1 - c0, None] + 0.5 * h[:, :, 0] + np.zeros((1, n))
            for name, val in (
                ("altitude", zmax),
                ("ground", zmin),
                ("speed_xy", sxy),
                ("speed_z", sz),
                ("acceleration", acc),
            ):
                limit, kind, _ = spec[name]
                flat = int(np.argmax(val) if kind == "max" else np.argmin(val))
                r, c = divmod(flat, n)
                extreme = float(val[r, c])
                if (kind == "max" and extreme > worst[name][0]) or (
                    kind == "min" and extreme < worst[name][0]
                ):
                    worst[name] = (extreme, c, float(mid_t[r, c]))
                bad = val > limit if kind == "max" else val < limit
                if bad.any():
                    rr, cc = np.nonzero(bad)
                    rows[name].append((cc, rr + s0, val[rr, cc], mid_t[rr, cc]))
            if obs.m:
                length = curve.norm(pb - pa)[..., None]
                e = (h * h / 8.0) * acc[..., None]
                near = REPORT_FACTOR * lim.min_clearance + float(length.max() + e.max()) + 1.0
                c_all = _sample_clearance(win.p[c0 : c1 + 1], obs, near)
                ca, cb = c_all[:-1], c_all[1:]
                lb = np.minimum(0.5 * (ca + cb - length) - e, np.minimum(ca, cb))
                u = np.where(ca <= cb, 0.0, 1.0)
                undecided = (lb < lim.min_clearance) & (np.minimum(ca, cb) >= lim.min_clearance)
                if undecided.any():
                    rr, cc, oo = np.nonzero(undecided)
                    lb_r, u_r = _refine_clearance(
                        win, rr + c0, cc, oo, acc[rr, cc], obs, lim.min_clearance
                    )
                    lb[rr, cc, oo] = lb_r
                    u[rr, cc, oo] = u_r
                flat = int(np.argmin(lb))
                r, c, o = (int(x) for x in np.unravel_index(flat, lb.shape))
                if lb[r, c, o] < cl_best[0]:
                    cl_best = (float(lb[r, c, o]), int(c), int(fixed[o]),
                               float(pc.time(r + s0, u[r, c, o])))  # fmt: skip
                bad = lb < lim.min_clearance
                if bad.any():
                    rr, cc, oo = np.nonzero(bad)
                    cl_rows.append(
                        (cc, fixed[oo], rr + s0, lb[rr, cc, oo], pc.time(rr + s0, u[rr, cc, oo]))
                    )
        if obs_all.motions:  # drone and moving solid at the same instant
            mv_rows, mv_best = moving_clearance(
                pc.t[w0 : w1 + 1], win.p, win.v, acc_win, obs_all, lim.min_clearance,
                REPORT_FACTOR * lim.min_clearance,
            )  # fmt: skip
            cl_rows += [(d, o, sg + w0, val, tm) for d, o, sg, val, tm in mv_rows]
            cl_best = min(cl_best, mv_best, key=lambda b: b[0])
        pair_best = _separation(
            pc, win, acc_win, lim.min_distance, pair_best, pair_rows, common_motion, vs, prog
        )
        if prog is not None:
            prog(w1, segs)

    checks: list[Check] = []
    violations: list[Violation] = []
    # separation (with min_vertical_distance: the ellipsoid's distance, docs/method.md)
    ell = "" if vs == 1.0 else f"ellipsoid, {lim.min_vertical_distance:g} m above or below"
    if pair_rows:
        i, j, sg, val, tm, vt = (np.concatenate(c) for c in zip(*pair_rows, strict=True))
        v = _group("separation", np.stack([i, j], axis=1), sg, val, tm, pc, names, "min",
                   flag=None if vs == 1.0 else vt)  # fmt: skip
    else:
        v = []
    violations += v
    if pair_best[1] >= 0 and pair_best[0] <= REPORT_FACTOR * lim.min_distance:
        note = ell
        if v:
            worst_v = min(v, key=lambda x: x.worst)
            if worst_v.vertical:
                note = "vertical; " + ell
        checks.append(
            Check("separation", not v, pair_best[0], lim.min_distance, "m", "min",
                  (names[pair_best[1]], names[pair_best[2]]), pair_best[3], None, len(v),
                  note)
        )  # fmt: skip
    else:
        far = REPORT_FACTOR * lim.min_distance
        note = "one drone" if n < 2 else f"no pair ever closer than {far:g} m"
        note += f" ({ell})" if ell else ""
        checks.append(Check("separation", True, None, lim.min_distance, "m", "min", note=note))
    # clearance
    if cl_rows:
        d, ob, sg, val, tm = (np.concatenate(c) for c in zip(*cl_rows, strict=True))
        v = _group("clearance", np.stack([d, ob], axis=1), sg, val, tm, pc, names, "min", 1)
    else:
        v = []
    violations += v
    if obs_all.m:
        checks.append(
            Check("clearance", not v, cl_best[0], lim.min_clearance, "m", "min",
                  (names[cl_best[1]],), cl_best[3], cl_best[2], len(v))
        )  # fmt: skip
    else:
        checks.append(
            Check("clearance", True, None, lim.min_clearance, "m", "min", note="no obstacles")
        )
    for name, (limit, kind, unit) in spec.items():
        if rows[name]:
            d, sg, val, tm = (np.concatenate(c) for c in zip(*rows[name], strict=True))
            v = _group(name, d[:, None], sg, val, tm, pc, names, kind)
        else:
            v = []
        violations += v
        wv, wd, wt = worst[name]
        checks.append(
            Check(name, not v, wv, limit, unit, kind, (names[wd],) if wd >= 0 else (), wt,
                  None, len(v))
        )  # fmt: skip
    violations.sort(key=lambda x: (x.start, x.check, x.drones))
    total = len(violations)
    return SafetyReport(
        safe=all(c.ok for c in checks),
        checks=checks,
        violations=violations[:MAX_LISTED],
        limits=lim,
        drones=n,
        samples=int(show.times.size),
        duration=float(show.duration),
        total_violations=total,
        elapsed_s=_time.perf_counter() - t_start,
    )
