"""Smart return to home (RTH): a per-drone plan for every whole second of the flight, safe by
construction (docs/method.md, "Return to home").

For each whole second ``T`` of the flight and each drone the plan holds one RTH entry: a ground
target (the drone's home, or a free spot of an RTH grid where the way home is blocked by a
solid), a ``duration`` and a ``preDelay`` (``postDelay`` is 0). The entry for ``T`` applies to
every RTH command at a moment ``t`` in ``[T, T + 1)``.

Execution model (docs/method.md, "Return to home"): at ``t`` the drone brakes along its velocity at
``max_acceleration`` until it is at rest, waits ``preDelay``, flies level to above the target over
``duration`` (any monotone progress: constant speed or smoothstep), waits ``postDelay``, then
descends vertically at 1..3 m/s and stays on the ground.

Construction, per second ``T``:

1. The flown curve at the triggers ``t_k = T + (k + 1/2) / K`` (k < K, the check's triggers):
   positions, velocities, the braking stop points; per drone a Lipschitz bound over the second
   of the stop point in ``t`` (``|v| (1 + |a| / a_max)``) inflates every set by half a step.
2. Per drone its phases, each a segment in space and a time window relative to ``t`` (the
   braking, the hold at the stop point, the level flight, the vertical descent, the spot on
   the ground), windows that hold for any progress law and any descent speed in [1, 3] m/s.
3. Pairs of phases closer than ``min_distance`` (sweep and prune of their boxes, exact segment
   distances at the triggers, those the Lipschitz bound proves clear skipped) must not overlap
   in time. The drones are ordered (the lower
   first, a drone whose hold point another's flight passes before that one) and each gets the
   smallest whole ``preDelay`` that separates all its conflicting phases in time from those of
   the drones before it.
4. Drones on a cycle of those precedences (strongly connected components), or whose delay is
   too long, are sent to spots whose level flight and column meet no other drone's hold, from
   ever more candidates, and the second is scheduled again.
5. Where conflicts are left (dense seconds), the ranked construction: the drones in an order
   (the lower first, in a layer the one ahead along the fleet's flight first), each a spot near
   its stop point whose way meets no stop point of a drone after it (a drone with none chooses
   again after the others), so that every precedence points forward along the order and none
   makes a cycle; the schedule in that order, pairs judged on 4 x finer triggers (the check's
   refinement).

The verifier is :mod:`skyform.safety.rth` (independent of this module).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import KDTree

from skyform.core import curve
from skyform.core.downwash import squash
from skyform.core.jit import njit
from skyform.core.timed import TimedShow
from skyform.geometry.obstacles import ObstacleArrays, Prism, clearance, clearance_normal_one
from skyform.geometry.swept import footprint, swept
from skyform.safety.rth import moving_second, slice_bounds
from skyform.scenario.model import Limits

GRID_STEPS = 40  # triggers per second at which the geometry is evaluated (K)
MARGIN = 0.05  # [m] added to min_distance and min_clearance in every test of the builder
PAIR_MARGIN = 0.001  # [m] added to min_distance in the tests of two drones' phases (the check's
# triggers and inflations: only rounding to cover)
TIME_GAP = 0.01  # [s] two windows closer than this in time count as overlapping
GROUND_Z = 0.05  # [m] a drone at most this high and at rest all second is on the ground
REST_SPEED = 0.01  # [m/s]
DESCENT_SLOWEST = 1.0  # [m/s] the slowest descent the windows allow for
DESCENT_FASTEST = 3.0  # [m/s]
CLEAR_STEP = 1.0  # [m] sample spacing along a segment in the obstacle test
FINE_STEP = 0.02  # [m] the same for a spot's level flight (the check's finest)
CHECK_EPS = 0.001  # [m] over the check's own need for a spot's level flight
DESCENT_BANDS = 6  # the descent's column in this many bands, each with its own time window
REASSIGN_ROUNDS = 8
SPAN_PAD = 1.0  # [s] a second's sweep of the moving solids starts this early, ends this late
SPAN_ROUNDS = 4  # a second's span of return flights is grown this often at most
SPAN_GROWTH = 1.5  # the span grows at least by this factor when a plan flies past it
MOVING_EPS = 0.01  # [m] over min_clearance in the builder's judgement of the moving solids (the
# check's own bound; the entries' targets rounded to 1 mm)
LAND, GOTO = 0, 1
# phases: braking, hold, level flight, the descent's bands (top first), on the ground
H, S, G, C = 0, 1, 2, 3
L = C + DESCENT_BANDS
N_PHASES = L + 1


@dataclass(frozen=True)
class RthPlan:
    """An RTH plan: one entry per drone for every whole second of the flight.

    Attributes
    ----------
    times : (S,) int, the whole seconds ``T`` = 0, 1, ..., S - 1 [s].
    action : (S, n) int8, :data:`LAND` or :data:`GOTO`.
    target : (S, n, 2) float, the ground target [m] (a ``land`` entry: where the drone is).
    duration : (S, n) int, the level flight's duration [s].
    pre_delay : (S, n) int [s].
    post_delay : (S, n) int [s].
    info : how the plan was built; JSON-able.
    """

    times: np.ndarray
    action: np.ndarray
    target: np.ndarray
    duration: np.ndarray
    pre_delay: np.ndarray
    post_delay: np.ndarray
    info: dict = field(default_factory=dict, compare=False)

    @property
    def n_drones(self) -> int:
        return int(self.action.shape[1])

    def entries(self, i: int) -> list[dict]:
        """Drone ``i``'s entries in the ``.skyc`` schema, adjacent identical ones merged (the
        first kept), delays of 0 left out."""
        out: list[dict] = []
        last = None
        for s in range(self.times.shape[0]):
            e = entry_dict(
                int(self.times[s]), int(self.action[s, i]), self.target[s, i],
                int(self.duration[s, i]), int(self.pre_delay[s, i]), int(self.post_delay[s, i]),
            )  # fmt: skip
            key = {k: v for k, v in e.items() if k != "time"}
            if key != last:
                out.append(e)
                last = key
        return out

    def to_json(self) -> list[dict]:
        """(n,) ``settings.rthPlan`` of every drone: ``{"version": 1, "entries": [...]}``."""
        return [{"version": 1, "entries": self.entries(i)} for i in range(self.n_drones)]


def entry_dict(time: int, action: int, target, duration: int, pre: int, post: int) -> dict:
    """One entry in the ``.skyc`` schema (whole seconds; ``preDelay``/``postDelay`` left out
    when 0; the target rounded to 1 mm)."""
    if action == LAND:
        return {"time": time, "action": "land"}
    e: dict = {
        "time": time,
        "action": "goTo",
        "target": [round(float(target[0]), 3), round(float(target[1]), 3)],
        "duration": duration,
    }
    if pre:
        e["preDelay"] = pre
    if post:
        e["postDelay"] = post
    return e


def merge_entries(entries: list[dict]) -> list[dict]:
    """Adjacent entries that differ only in ``time`` merged into the first of them."""
    out: list[dict] = []
    for e in entries:
        if out and {k: v for k, v in out[-1].items() if k != "time"} == {
            k: v for k, v in e.items() if k != "time"
        }:
            continue
        out.append(e)
    return out


# --- the flown curve ---------------------------------------------------------------------


def curve_state(show: TimedShow, t: np.ndarray, v_samples: np.ndarray | None = None):
    """Positions and velocities of the flown curve at times ``t`` (clipped to the flight).

    Parameters
    ----------
    show : TimedShow
    t : (k,) [s]
    v_samples : (K, n, 3) the curve's velocities at the samples (computed if None) [m/s]

    Returns
    -------
    p : (k, n, 3) [m]; v : (k, n, 3) [m/s] (zero outside the flight).
    """
    t = np.asarray(t, dtype=np.float64)
    v_s = show.curve_velocities() if v_samples is None else v_samples
    times = show.times
    tc = np.clip(t, 0.0, times[-1])
    if show.n_samples == 1:
        p = np.repeat(show.positions[:1], t.size, axis=0)
        return p, np.zeros_like(p)
    i = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, show.n_samples - 2)
    h = (times[i + 1] - times[i])[:, None, None]
    u = ((tc - times[i])[:, None, None]) / h
    pos = show.positions
    p = curve.hermite(pos[i], pos[i + 1], v_s[i], v_s[i + 1], h, u)
    v = curve.hermite_velocity(pos[i], pos[i + 1], v_s[i], v_s[i + 1], h, u)
    v[(t < 0) | (t > times[-1])] = 0.0
    return p, v


def piece_bounds(show: TimedShow, v_samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per piece of the flown curve and drone: an upper bound of the speed (convex hull of the
    velocity's control points) and the largest acceleration (exact), both (K - 1, n)."""
    p = np.asarray(show.positions, dtype=np.float64)
    if p.shape[0] < 2:
        z = np.zeros((1, p.shape[1]))
        return z, z
    h = np.diff(show.times)[:, None, None]
    c0, c1, c2 = curve.velocity_controls(p[:-1], p[1:], v_samples[:-1], v_samples[1:], h)
    speed = np.maximum(np.maximum(curve.norm(c0), curve.norm(c1)), curve.norm(c2))
    a0, a1 = curve.end_accelerations(p[:-1], p[1:], v_samples[:-1], v_samples[1:], h)
    return speed, np.maximum(curve.norm(a0), curve.norm(a1))


def second_bounds(show: TimedShow, speed, acc, t0: float, t1: float):
    """(n,) largest speed bound and acceleration of the pieces that overlap [t0, t1]."""
    times = show.times
    if speed.shape[0] == 0 or t0 >= times[-1]:
        z = np.zeros(show.n_drones)
        return z, z
    a = max(int(np.searchsorted(times, t0, side="right")) - 1, 0)
    b = min(int(np.searchsorted(times, t1, side="left")), times.size - 1)
    b = max(b, a + 1)
    return speed[a:b].max(axis=0), acc[a:b].max(axis=0)


# --- geometry (compiled) -------------------------------------------------------------------


@njit(inline=True)
def seg_seg(p0, p1, q0, q1) -> float:
    """Distance between the segments p0-p1 and q0-q1 (3D, degenerate ones allowed) [m]."""
    d1x, d1y, d1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    d2x, d2y, d2z = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    rx, ry, rz = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-12
    if a <= eps and e <= eps:
        s = 0.0
        t = 0.0
    elif a <= eps:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            den = a * e - b * b
            s = min(max((b * f - c * e) / den, 0.0), 1.0) if den > eps * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    dx = rx + d1x * s - d2x * t
    dy = ry + d1y * s - d2y * t
    dz = rz + d1z * s - d2z * t
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit
def phase_conflicts(lo, hi, seg_a, seg_b, present, infl, skip, need, step):
    """Pairs of phases of two drones that come closer than ``need`` at some trigger.

    From one trigger to the next every segment end of drone i moves by at most ``step[i]``
    (the stop point's Lipschitz bound times the slice), so a distance ``d`` at trigger k
    bounds every trigger up to ``(d - need) / (step[i] + step[j])`` later from below: those
    are skipped (a pair is found at its first trigger short of ``need``).

    Parameters
    ----------
    lo, hi : (n * F, 3) box corners of each phase over the second (inflated by ``need / 2``)
        [m], F phases per drone
    seg_a, seg_b : (k, n, F, 3) the phases' segment ends at the triggers [m]
    present : (n, F) bool, the drone has that phase
    infl : (n,) [m] each drone's inflation
    step : (n,) [m] how far each drone's segment ends move from one trigger to the next
    skip : (F, F) bool, phase pairs not to test
    need : float [m]

    Returns
    -------
    (c, 5) float: drone i, phase X, drone j, phase Y, the distance less the inflations at the
    first trigger short of ``need``.
    """
    P = lo.shape[0]
    F = present.shape[1]
    order = np.argsort(lo[:, 0])
    out = []
    nk = seg_a.shape[0]
    for oi in range(P):
        u = order[oi]
        if not present[u // F, u % F]:
            continue
        for oj in range(oi + 1, P):
            w = order[oj]
            if lo[w, 0] > hi[u, 0]:
                break
            i, x = u // F, u % F
            j, y = w // F, w % F
            if i == j or not present[j, y] or skip[x, y]:
                continue
            if lo[w, 1] > hi[u, 1] or lo[u, 1] > hi[w, 1]:
                continue
            if lo[w, 2] > hi[u, 2] or lo[u, 2] > hi[w, 2]:
                continue
            pad = infl[i] + infl[j]
            rate = step[i] + step[j]
            k = 0
            while k < nk:
                dd = seg_seg(seg_a[k, i, x], seg_b[k, i, x], seg_a[k, j, y], seg_b[k, j, y])
                spare = dd - pad - need
                if spare < 0.0:
                    out.append((float(i), float(x), float(j), float(y), dd - pad))
                    break
                k = curve.next_index(k, spare, rate, nk)
    res = np.empty((len(out), 5))
    for r in range(len(out)):
        for c in range(5):
            res[r, c] = out[r][c]
    return res


@njit
def precedence_order(n, rank, src, dst):
    """A topological order of the drones under the edges ``src -> dst`` (src first), the lower
    ``rank`` first among the ready ones; a cycle is broken at its lowest-ranked drone."""
    indeg = np.zeros(n, np.int64)
    for e in range(src.size):
        indeg[dst[e]] += 1
    # CSR of the edges by source
    start = np.zeros(n + 1, np.int64)
    for e in range(src.size):
        start[src[e] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    adj = np.empty(src.size, np.int64)
    for e in range(src.size):
        adj[fill[src[e]]] = dst[e]
        fill[src[e]] += 1
    by_rank = np.argsort(rank)
    pos = np.empty(n, np.int64)
    pos[by_rank] = np.arange(n)
    done = np.zeros(n, np.bool_)
    out = np.empty(n, np.int64)
    ptr = 0  # every ready, undone drone has a position >= ptr
    for c in range(n):
        pick = -1
        q = ptr
        while q < n:
            d = by_rank[q]
            if not done[d] and indeg[d] == 0:
                pick = d
                break
            q += 1
        if pick < 0:  # a cycle: the lowest-ranked drone not done
            for q in range(n):
                if not done[by_rank[q]]:
                    pick = by_rank[q]
                    break
        else:
            ptr = q
        done[pick] = True
        out[c] = pick
        for e in range(start[pick], start[pick + 1]):
            d = adj[e]
            indeg[d] -= 1
            if indeg[d] == 0 and not done[d] and pos[d] < ptr:
                ptr = pos[d]
        while ptr < n and done[by_rank[ptr]]:
            ptr += 1
    return out


@njit
def assign_delays(order, rec_i, rec_x, rec_j, rec_y, lo0, hi0, alpha, beta, gap, fixed):
    """Each drone in ``order`` the smallest whole preDelay ``a >= 0`` such that none of its
    conflicting phases overlaps in time with the conflicting phase of a drone already given one,
    or with a phase whose window does not depend on the delay (the braking; a landed drone).

    A phase's window is ``[lo0 + alpha a, hi0 + beta a]`` (relative to the trigger).
    ``rec_*`` list every conflict in both orientations, sorted by ``rec_i``. ``fixed`` (n,) bool:
    drones whose delay is 0 and who are not scheduled (on the ground). Returns the delays (n,)
    and (n,) the number of conflicts each drone's delay could not separate.
    """
    n = order.size
    start = np.searchsorted(rec_i, np.arange(n + 1))
    a = np.zeros(n, np.int64)
    placed = fixed.copy()
    unresolved = np.zeros(n, np.int64)
    for c in range(n):
        i = order[c]
        if fixed[i]:
            continue
        m = start[i + 1] - start[i]
        lows = np.empty(m)
        ups = np.empty(m)
        hard = np.zeros(m, np.bool_)
        k = 0
        for r in range(start[i], start[i + 1]):
            j = rec_j[r]
            x, y = rec_x[r], rec_y[r]
            fixed_x = alpha[i, x] == 0.0 and beta[i, x] == 0.0
            fixed_y = alpha[j, y] == 0.0 and beta[j, y] == 0.0
            # a window that does not move with the delay is known before its drone is placed;
            # a fixed one of i's is the other drone's to miss (unless both are fixed)
            if not (placed[j] or fixed_y) or (fixed_x and not fixed_y):
                continue
            y_lo = lo0[j, y] + alpha[j, y] * a[j]
            y_hi = hi0[j, y] + beta[j, y] * a[j]
            # overlap iff lo0x + ax a < y_hi + gap and y_lo < hi0x + bx a + gap
            if alpha[i, x] > 0:
                upper = y_hi + gap - lo0[i, x]
            elif lo0[i, x] < y_hi + gap:
                upper = np.inf
            else:
                continue
            if beta[i, x] > 0:
                lower = y_lo - gap - hi0[i, x]
            elif hi0[i, x] + gap > y_lo:
                lower = -np.inf
            else:
                continue
            if upper <= lower:
                continue
            lows[k] = lower
            ups[k] = upper
            hard[k] = upper == np.inf
            k += 1
        best = _smallest_free(lows[:k], ups[:k], hard[:k], False)
        if best < 0:
            best = _smallest_free(lows[:k], ups[:k], hard[:k], True)
            cnt = 0
            for q in range(k):
                if lows[q] < best < ups[q]:
                    cnt += 1
            unresolved[i] = cnt
        a[i] = best
        placed[i] = True
    return a, unresolved


@njit
def _smallest_free(lows, ups, hard, drop_hard):
    """The smallest integer >= 0 in no open interval (lows, ups), or -1 if every one is in some
    (an interval open upwards); with ``drop_hard`` those intervals are ignored."""
    idx = np.argsort(lows)
    a = 0.0
    for q in idx:
        if drop_hard and hard[q]:
            continue
        if lows[q] < a < ups[q]:
            if ups[q] == np.inf:
                return -1
            a = math.ceil(ups[q])
    return int(a)


# --- targets -------------------------------------------------------------------------------


def rth_grid(
    points_xy: np.ndarray,
    homes_xy: np.ndarray,
    spacing: float,
    min_distance: float,
    obstacles: ObstacleArrays,
    need: float,
    max_nodes: int = 200_000,
) -> np.ndarray:
    """(q, 2) free spots of a square grid over the flight's footprint (10 m around it): at
    least ``min_distance`` from every home and ``need`` from every solid (at the ground, where
    the solids are widest)."""
    lo = points_xy.min(axis=0) - 10.0
    hi = points_xy.max(axis=0) + 10.0
    area = float(np.prod(hi - lo))
    sp = max(spacing, math.sqrt(area / max_nodes))
    xs = np.arange(lo[0], hi[0] + 1e-9, sp)
    ys = np.arange(lo[1], hi[1] + 1e-9, sp)
    g = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    if homes_xy.shape[0]:
        d, _ = KDTree(homes_xy).query(g)
        g = g[d >= min_distance + MARGIN]
    if obstacles.m and g.shape[0]:
        c = clearance(np.column_stack([g, np.zeros(g.shape[0])]), obstacles).min(axis=1)
        g = g[c >= need]
    return g


# --- the builder -----------------------------------------------------------------------------


def plan_rth(
    show: TimedShow,
    obstacles: ObstacleArrays | None,
    limits: Limits,
    homes: np.ndarray | None = None,
    *,
    grid_steps: int = GRID_STEPS,
    grid_spacing: float | None = None,
    max_delay_s: int | None = 10,
    ranked: bool = True,
) -> RthPlan:
    """The RTH plan of a flight (module docstring; docs/method.md, "Return to home").

    Parameters
    ----------
    show : TimedShow
        The whole flight, ground to ground (t = 0 the start on the ground, the ``.skyc`` clock).
    obstacles : ObstacleArrays or None
        The solids.
    limits : Limits
        ``min_distance``, ``min_clearance`` [m], ``max_speed_xy`` [m/s], ``max_acceleration``
        [m/s^2] are kept.
    homes : (n, 2) or (n, 3), optional
        Every drone's home [m] (default: the first positions' x, y).
    grid_steps : int
        Triggers per second at which the geometry is evaluated (K).
    grid_spacing : float, optional
        Spacing of the RTH grid of spots for drones whose way home is blocked [m] (default
        1.25 x ``min_distance``).
    max_delay_s : int, optional
        A drone whose preDelay towards its home would be longer is sent to a spot of the RTH
        grid instead; None: no drone is moved for its delay alone (a drone in a cycle of holds,
        or whose way home passes a solid, still is).
    ranked : bool
        A second that home targets leave unresolved is built by the ranked construction
        (docs/method.md, "Construction"); False: by the spot rounds alone (the construction
        before it, for comparison).

    Returns
    -------
    RthPlan
        Entries for T = 0 .. floor(duration) + 1 (the last one after the landing).
    """
    obs = obstacles if obstacles is not None else ObstacleArrays.of([])
    n = show.n_drones
    amax = float(limits.max_acceleration)
    dmin = float(limits.min_distance)
    v_s = show.curve_velocities()
    speed, acc = piece_bounds(show, v_s)
    home = np.asarray(show.positions[0, :, :2] if homes is None else np.asarray(homes)[:, :2],
                      dtype=np.float64)  # fmt: skip
    n_sec = math.floor(show.duration) + 2
    K = int(grid_steps)
    need_c = float(limits.min_clearance) + MARGIN
    home_ok = np.ones(n, dtype=bool)
    if obs.m:  # a moving solid: every place it passes (the drone stays there for ever)
        c_home = clearance(np.column_stack([home, np.zeros(n)]), swept(obs))
        home_ok = c_home.min(axis=1) >= need_c
    sp = grid_spacing if grid_spacing is not None else 1.25 * dmin
    ctx = _Context(show, obs, limits, home, home_ok, sp, max_delay_s)

    times = np.arange(n_sec, dtype=np.int64)
    action = np.full((n_sec, n), GOTO, dtype=np.int8)
    target = np.zeros((n_sec, n, 2))
    duration = np.zeros((n_sec, n), dtype=np.int64)
    pre = np.zeros((n_sec, n), dtype=np.int64)
    post = np.zeros((n_sec, n), dtype=np.int64)
    stats: dict[str, Any] = {
        "unresolved": 0,
        "unresolved_seconds": 0,
        "unresolved_at": [],
        "blocked_unresolved": 0,
        "spots_off_home": 0,
        "max_pre_delay_s": 0,
        "max_return_s": 0.0,
        "conflicts": 0,
        "max_duration_s": 0,
        "max_rounds": 0,
        "ranked_seconds": 0,
        "ranked_first": 0,
    }
    moving = bool(obs.moving.any())
    if moving:
        stats["max_moving_span_s"] = 0.0
        stats["moving_span_short"] = 0
        stats["moving_free_seconds"] = 0
    long_s = LONG_DELAYS * (ctx.max_delay_s or 10)
    after_ranked = False  # the previous second took the ranked construction (read by solve)

    def solve(T: int, st: dict):
        """One second's plan against the solids of ``ctx.obs``, and whether it is ranked."""
        ground = st["ground"]
        by_rank = None
        if ranked and after_ranked:
            # the second after a ranked one: the ranked construction first, taken when it
            # resolves every conflict without delays far beyond max_delay_s (home targets
            # could not do better than that); else both, as below
            stf = second_state(show, T, FINE * K, v_s, speed, acc, amax)
            by_rank = _ranked_second(st, stf, ctx)
            if not _left(by_rank, None, ground) and int(by_rank[3].max(initial=0)) <= long_s:
                stats["ranked_first"] += 1
                return by_rank, True
        got = _plan_second(st, ctx, max_rounds=0)  # home, one schedule
        if _left(got, ctx.max_delay_s, ground) and (not ranked or not _left(got, None, ground)):
            got = _plan_second(st, ctx)  # only delays too long: the spot rounds
        # conflicts left, or delays far beyond max_delay_s: the ranked construction, kept
        # where it leaves fewer conflicts, or as few with shorter delays
        if ranked and (_left(got, None, ground) or int(got[3].max(initial=0)) > long_s):
            if by_rank is None:
                stf = second_state(show, T, FINE * K, v_s, speed, acc, amax)
                by_rank = _ranked_second(st, stf, ctx)
            left, left_r = _left(got, None, ground), _left(by_rank, None, ground)
            if left_r < left or (
                left_r == left and by_rank[3].max(initial=0) < got[3].max(initial=0)
            ):
                return by_rank, True
        return got, False

    for T in range(n_sec):
        st = second_state(show, T, K, v_s, speed, acc, amax)
        ground = st["ground"]
        if moving:  # the moving solids swept over the second's return flights (docs/method.md)
            span = float(np.max(st["tbh"] + durations(st, home, limits)[0], initial=0.0))
            for _ in range(SPAN_ROUNDS):
                ctx.obs = solids_during(obs, T - SPAN_PAD, T + 1 + span + SPAN_PAD)
                got, by_rank = solve(T, st)
                back = return_times(st, got[2], got[3], descent=False)
                if back <= span:
                    break
                span = max(back, SPAN_GROWTH * span)
            else:
                stats["moving_span_short"] += 1
            stats["max_moving_span_s"] = max(stats["max_moving_span_s"], round(span, 3))
            # the same second with the moving solids left out of the flights (their spots
            # still clear of them for ever); each judged as the check judges it, at the same
            # instant, and the one that leaves fewer drones short kept (docs/method.md)
            got, by_rank = _exact_moving(show, v_s, T, st, got, by_rank, obs, limits)
            ctx.obs = solids_during(obs, T - SPAN_PAD, T - SPAN_PAD, flying=False)
            got_f, by_rank_f = solve(T, st)
            got_f, by_rank_f = _exact_moving(show, v_s, T, st, got_f, by_rank_f, obs, limits)
            if _left(got_f, None, ground) < _left(got, None, ground):
                got, by_rank = got_f, by_rank_f
                stats["moving_free_seconds"] += 1
        else:
            got, by_rank = solve(T, st)
        after_ranked = bool(by_rank)
        stats["ranked_seconds"] += int(by_rank)
        _record(T, st, got, ground, action, target, duration, pre, stats)
    info = {
        "grid_steps": K,
        "margin_m": MARGIN,
        "seconds": int(n_sec),
        "grid_spots": 0 if ctx.grid is None else int(ctx.grid.shape[0]),
        **stats,
    }
    return RthPlan(times, action, target, duration, pre, post, info)


def return_times(st: dict, D: np.ndarray, a: np.ndarray, descent: bool = True) -> float:
    """[s] the latest end, after the second's start, of any return flight of a drone in the
    air (the braking, the delay, the level flight, with ``descent`` the descent at the
    slowest)."""
    down = st["ztop"] / DESCENT_SLOWEST if descent else 0.0
    ret = np.where(st["ground"], 0.0, st["tbh"] + a + D + down)
    return float(ret.max(initial=0.0))


def _exact_moving(show, v_s, T, st, got, by_rank, obs, limits):
    """``got`` with its drones short of the solids (``bad``) judged again against the moving
    solids as the check judges them (:func:`skyform.safety.rth.moving_second`: every phase at
    the same instant, the entries as they will be written) and the standing ones as the
    builder did: a drone is short where the moving solids' bound is below ``min_clearance``
    plus :data:`MOVING_EPS`, or where the standing solids left it without a clear way."""
    g_xy, near, D, a, unres, bad, n_conf, rounds = got
    ground = st["ground"]
    entry = (~ground, np.round(g_xy, 3), np.where(ground, 0, D).astype(np.float64),
             np.where(ground, 0, a).astype(np.float64), np.zeros(g_xy.shape[0]))  # fmt: skip
    c, _ = moving_second(show, v_s, T, entry, obs, limits)
    short = (c < float(limits.min_clearance) + MOVING_EPS) & ~ground
    standing = ObstacleArrays.of([obs.shapes[j] for j in range(obs.m) if not obs.moving[j]])
    if standing.m:  # the standing solids as the builder judges them
        short |= _blocked(st["s"], g_xy, st["ztop"], st["infl"], standing, float(
            limits.min_clearance) + MARGIN) & ~ground & bad  # fmt: skip
    return (g_xy, near, D, a, unres, short, n_conf, rounds), by_rank


def solids_during(obs: ObstacleArrays, t0: float, t1: float, flying: bool = True) -> ObstacleArrays:
    """The solids a second's return flights keep clear of (docs/method.md, "Return to home",
    "Moving solids"): the standing ones, every moving one as the standing prisms it sweeps
    from ``t0`` to ``t1`` [s] (:func:`skyform.geometry.swept.swept`), and, for the spots on
    the ground where a drone stays for ever, each moving solid's sweep from ``t0`` on as a
    flat prism :data:`GROUND_Z` high (it touches only what stands on the ground). With
    ``flying=False`` the moving solids are left out of the flights (the flat prisms stay)."""
    if not obs.moving.any():
        return obs
    if flying:
        air = list(swept(obs, t0, t1).shapes)
    else:  # the moving solids left out of the flights
        air = [obs.shapes[j] for j in range(obs.m) if not obs.moving[j]]
    moving = ObstacleArrays.of([obs.shapes[j] for j in range(obs.m) if obs.moving[j]],
                               tuple(mo for mo in obs.motions if mo is not None))  # fmt: skip
    ever = swept(moving, t0, math.inf)
    flat = [Prism(tuple(map(tuple, footprint(sh))), GROUND_Z) for sh in ever.shapes]
    return ObstacleArrays.of([*air, *flat])


def _record(T, st, got, ground, action, target, duration, pre, stats) -> None:
    """Second ``T``'s entries from its plan ``got`` into the arrays, and its figures into
    ``stats``."""
    g_xy, near, D, a, unres, bad, n_conf, rounds = got
    stats["spots_off_home"] = max(stats["spots_off_home"], int(near.sum()))
    action[T] = np.where(ground, LAND, GOTO)
    target[T] = g_xy
    duration[T] = np.where(ground, 0, D)
    pre[T] = np.where(ground, 0, a)
    stats["unresolved"] += int(unres.sum())
    stats["blocked_unresolved"] += int(bad.sum())
    if unres.any() or bad.any():
        stats["unresolved_seconds"] += 1
        stats["unresolved_at"].append(T)
    stats["conflicts"] += n_conf
    stats["max_rounds"] = max(stats["max_rounds"], rounds)
    stats["max_pre_delay_s"] = max(stats["max_pre_delay_s"], int(pre[T].max()))
    stats["max_duration_s"] = max(stats["max_duration_s"], int(duration[T].max()))
    stats["max_return_s"] = max(stats["max_return_s"], round(return_times(st, D, a), 3))


def _left(got, max_delay_s, ground) -> int:
    """What a second's plan leaves undone: its unresolved conflicts plus its drones that no
    spot clears of the solids, plus (with ``max_delay_s``) its drones delayed longer."""
    _, _, _, a, unres, bad, _, _ = got
    late = 0 if max_delay_s is None else int(((a > max_delay_s) & ~ground).sum())
    return int(unres.sum()) + int(bad.sum()) + late


class _Context:
    """What every second of :func:`plan_rth` shares: the limits, the homes, the solids and the
    RTH grid of spots (built on first use)."""

    def __init__(self, show, obs, limits, home, home_ok, spacing, max_delay_s):
        self.show, self.obs, self.limits = show, obs, limits
        self.home, self.home_ok = home, home_ok
        self.spacing, self.max_delay_s = spacing, max_delay_s
        self.need_d = float(limits.min_distance) + MARGIN
        self.need_c = float(limits.min_clearance) + MARGIN
        self.skip = np.zeros((N_PHASES, N_PHASES), dtype=bool)
        self.skip[H:G, H:G] = True  # both braking or holding: fixed by the flight (the check
        # judges the exact motions)
        self.skip[C:, C:] = True  # spots >= min_distance apart: columns never meet
        self.grid: np.ndarray | None = None
        self.tree: KDTree | None = None

    def spots(self):
        if self.grid is None:
            allxy = np.asarray(self.show.positions[..., :2]).reshape(-1, 2)
            dmin = float(self.limits.min_distance)
            self.grid = rth_grid(allxy, self.home, self.spacing, dmin, self.obs, self.need_c)
            self.tree = KDTree(self.grid) if self.grid.shape[0] else None
        return self.grid, self.tree


def second_state(show: TimedShow, T: int, K: int, v_s, speed, acc, amax: float) -> dict:
    """The flown curve over the second ``[T, T + 1]`` at the triggers ``T + (k + 1/2) / K``
    (k < K, the midpoints of its K slices, the check's triggers): positions ``p`` and stop
    points ``s`` (K, n, 3), each drone's inflation ``infl`` (every moment of a slice is half a
    slice from its trigger), the longest braking time ``tbh`` and how far a braking time moves
    in half a slice ``slack``, the stop altitudes' range ``ztop``/``zlow`` (n,) and which
    drones stand on the ground all second."""
    dt = 1.0 / K
    tk = T + dt * (np.arange(K) + 0.5)
    p, v = curve_state(show, tk, v_s)  # (k, n, 3)
    vb, ab = second_bounds(show, speed, acc, float(T), float(T + 1))
    sv = curve.norm(v)
    vb = np.maximum(vb, sv.max(axis=0))
    infl = vb * (1.0 + ab / amax) * dt / 2.0
    s = p + v * (sv / (2.0 * amax))[..., None]  # stop points (k, n, 3)
    vq, aq = slice_bounds(show, v_s, float(T), float(T + 1), K)
    return {
        "p": p,
        "s": s,
        "infl": infl,
        "infl_k": np.ascontiguousarray(vq * (1.0 + aq / amax) * dt / 2.0),  # each slice's own
        "tbh": vb / amax,
        "slack": ab / amax * dt / 2.0,
        "ztop": np.maximum(s[..., 2].max(axis=0) + infl, 0.0),
        "zlow": np.maximum(s[..., 2].min(axis=0) - infl, 0.0),
        "ground": (p[..., 2].max(axis=0) <= GROUND_Z) & (vb <= REST_SPEED),
    }


SPOT_TRIES = (16, 32, 64, 128, 256)  # candidate spots per drone in a cycle, round by round
LONG_DELAYS = 6  # a second whose longest delay is this many times max_delay_s tries the ranked
# construction too
FINE = 4  # the ranked construction judges pairs on FINE x K triggers (the check's refinement)
RANK_TILT = 0.95  # [m/m] the rank's key: stop altitude less this times the way along the flow
DEFERRALS = 3  # a drone with no spot that meets no later stop point chooses again this often
SPOT_RADIUS = 20.0  # [m] candidate spots of the ranked construction: grid points within this
# of the stop point at the end of the second


def spot_offsets(cells: int) -> np.ndarray:
    """(c, 2) int: the steps of a square grid within ``cells`` of the origin, nearest first."""
    r = np.arange(-cells, cells + 1)
    o = np.stack(np.meshgrid(r, r, indexing="ij"), -1).reshape(-1, 2)
    d = np.hypot(o[:, 0], o[:, 1])
    o, d = o[d <= cells], d[d <= cells]
    return np.ascontiguousarray(o[np.argsort(d, kind="stable")].astype(np.int64))


def _ranked_second(st: dict, stf: dict, ctx: _Context):
    """One second by the ranked construction (docs/method.md, "Construction"): the drones
    ranked by their stop altitude less :data:`RANK_TILT` times their way along the fleet's
    flow (the lower first, in a layer the one ahead first), each in that order a spot near
    its stop point at the end of the second whose way meets no stop point of a later drone
    (:func:`pick_ranked`), then the schedule on the fine triggers ``stf`` in that order, the
    durations from the check's triggers ``st``. Returns what :func:`_plan_second` returns."""
    s, p, infl, ground = stf["s"], stf["p"], stf["infl"], stf["ground"]
    limits = ctx.limits
    n = s.shape[1]
    vs = float(limits.vertical_scale)
    sq_s = np.ascontiguousarray(squash(s, vs))
    flow = (s[-1] - s[0])[:, :2].sum(axis=0)
    norm = math.hypot(float(flow[0]), float(flow[1]))
    ahead = s[-1, :, :2] @ (flow / norm) if norm > 1e-9 else np.zeros(n)
    key = stf["zlow"] - RANK_TILT * ahead
    order = np.lexsort((np.arange(n), key, ~ground))  # landed drones first (fixed)
    # the grid of spots over the stop points' footprint and SPOT_RADIUS around it
    h = ctx.need_d
    origin = s[-1, :, :2].min(axis=0) - SPOT_RADIUS - h
    dims = (np.ceil((s[-1, :, :2].max(axis=0) + SPOT_RADIUS + h - origin) / h) + 1).astype(np.int64)
    offs = spot_offsets(math.ceil(SPOT_RADIUS / h))
    # neighbours: drones whose stop points can come within reach of a way to a candidate
    reg = np.concatenate([s[..., :2].transpose(1, 0, 2), p[..., :2].transpose(1, 0, 2)], 1)
    lo, hi = reg.min(axis=1), reg.max(axis=1)
    cc, rr = 0.5 * (lo + hi), 0.5 * np.hypot(*(hi - lo).T)
    reach = rr + SPOT_RADIUS + h + float(rr.max()) + ctx.need_d + 2.0 * float(infl.max()) + 1e-6
    nbl = KDTree(cc).query_ball_point(cc, reach)
    counts = np.fromiter((len(x) for x in nbl), dtype=np.int64, count=n)
    nb_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    nb = np.concatenate([np.asarray(x, dtype=np.int64) for x in nbl])
    oi, of, poly = ctx.obs.table
    g_xy, _, clear_any, rank = pick_ranked(order.astype(np.int64), sq_s,
                                     np.ascontiguousarray(squash(p, vs)), infl, nb_start, nb,
                                     ground, float(limits.min_distance) + PAIR_MARGIN, h,
                                     origin, dims, offs, np.ascontiguousarray(st["s"]),
                                     st["ztop"], oi, of, poly,
                                     float(limits.min_clearance) + CHECK_EPS, ctx.need_c,
                                     st["infl_k"])  # fmt: skip
    bad = ~clear_any & ~ground
    for tries in SPOT_TRIES:  # no free spot within reach clear of the solids: the grid's
        if not bad.any():  # nearest ones, as the spot rounds choose them (apart, clear)
            break
        g_xy, got, _ = _spots_for(bad, st, g_xy, ctx, tries=tries)
        bad &= ~got
    D, _ = durations(st, g_xy, limits)
    D, a, unres, n_conf, _, _ = _schedule(stf, g_xy, limits, ctx.skip, rank=rank, D=D)
    near = ~ground
    return g_xy, near, D, a, unres, bad, n_conf, 0


def _plan_second(st: dict, ctx: _Context, max_rounds: int = len(SPOT_TRIES)):
    """One second's targets and schedule (docs/method.md, "Construction"): home where its way
    passes no solid, else a spot; the schedule; while some drones' holds block each other in
    a cycle (or a delay is too long), those drones move to spots whose level flight and column
    pass no other drone's hold, with ever more candidates. Returns the targets, who is off
    home, D, a, the unresolved conflicts per drone, the drones no spot clears of the solids,
    the conflict count and the rounds taken."""
    s, ground = st["s"], st["ground"]
    n = s.shape[1]
    obs = ctx.obs
    g_xy = ctx.home.copy()
    g_xy[ground] = st["p"][0, ground, :2]
    near = np.zeros(n, dtype=bool)  # drones sent to a spot
    bad = np.zeros(n, dtype=bool)  # drones whose way to every spot tried passes a solid
    if obs.m:
        left = ~ctx.home_ok | _blocked(s, g_xy, st["ztop"], st["infl"], obs, ctx.need_c)
        left &= ~ground
        for tries in SPOT_TRIES:
            if not left.any():
                break
            g_xy, got, _ = _spots_for(left, st, g_xy, ctx, tries=tries)
            near |= got
            left &= ~got
        bad = left
    rounds = 0
    while True:
        D, a, unres, n_conf, src, dst = _schedule(st, g_xy, ctx.limits, ctx.skip)
        cyc, comp = in_cycles(n, src, dst)
        stuck = (cyc | (unres > 0)) & ~ground & ~bad
        late = np.zeros(n, dtype=bool)
        if ctx.max_delay_s is not None:
            late = (a > ctx.max_delay_s) & ~near & ~stuck & ~ground & ~bad
        if not (stuck.any() or late.any()) or rounds == max_rounds:
            return g_xy, near, D, a, unres, bad, n_conf, rounds
        # drones in a cycle search ever farther, a late one the nearest spots only
        got = np.zeros(n, dtype=bool)
        for want, tries in ((stuck, SPOT_TRIES[rounds]), (late, SPOT_TRIES[0])):
            if want.any():
                g_xy, got_w, _ = _spots_for(want, st, g_xy, ctx, avoid=near & want,
                                            tries=tries, comp=comp)  # fmt: skip
                got |= got_w
        if not got.any():  # nothing moved: the schedule would be the same
            return g_xy, near, D, a, unres, bad, n_conf, rounds
        rounds += 1
        near |= got


def in_cycles(n: int, src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n,) bool: the drone lies on a cycle of the precedence edges ``src -> dst`` (a strongly
    connected component of more than one drone), and (n,) each drone's component."""
    if src.size == 0:
        return np.zeros(n, dtype=bool), np.arange(n)
    g = csr_matrix((np.ones(src.size), (src, dst)), shape=(n, n))
    _, lab = connected_components(g, directed=True, connection="strong")
    return np.bincount(lab)[lab] > 1, lab


BAND_EDGES = np.arange(DESCENT_BANDS + 1) / DESCENT_BANDS  # fractions of the height, from the top


def durations(st: dict, g_xy: np.ndarray, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
    """(n,) the level flights' durations D towards ``g_xy`` and (n,) their longest length L
    over the second [m]: smoothstep's peak speed 1.5 L / D and acceleration 6 L / D^2 within
    the limits (L + 1 mm: the entries carry the targets rounded to 1 mm)."""
    s, infl = st["s"], st["infl"]
    amax, vxy = float(limits.max_acceleration), float(limits.max_speed_xy)
    lxy = np.hypot(*(s[..., :2] - g_xy).transpose(2, 0, 1)).max(axis=0) + infl + 1e-3
    D = np.ceil(np.maximum(1.5 * lxy / vxy, np.sqrt(6.0 * lxy / amax)) - 1e-9)
    return np.maximum(D, 1).astype(np.int64), lxy


def _schedule(st: dict, g_xy: np.ndarray, limits: Limits, skip: np.ndarray, rank=None,
              D=None):  # fmt: skip
    """Durations, preDelays and the count of unresolved conflicts of one second's entries
    towards the targets ``g_xy`` (module docstring, steps 2-3), the number of conflicts and
    the precedence edges (src, dst): src must go first. ``rank`` (n,): the order among the
    drones ready to go (default: the lower first, in a layer the longer flight first); ``D``
    (n,): the durations (default :func:`durations` of ``st``)."""
    p, s, infl, tbh = st["p"], st["s"], st["infl"], st["tbh"]
    ztop, zlow, ground = st["ztop"], st["zlow"], st["ground"]
    need_d = float(limits.min_distance) + PAIR_MARGIN
    k1, n, _ = s.shape
    gk = np.broadcast_to(g_xy, s[..., :2].shape)
    top = np.concatenate([gk, s[..., 2:3]], axis=-1)
    D_own, lxy = durations(st, g_xy, limits)
    D = D_own if D is None else D
    # phases: segments (k, n, F, 3); the descent's bands between fixed heights
    z_edge = ztop[:, None] * (1.0 - BAND_EDGES)  # (n, B + 1), from the top down
    col = np.concatenate(
        [np.broadcast_to(g_xy[:, None], (n, DESCENT_BANDS + 1, 2)), z_edge[..., None]], -1
    )
    col = np.broadcast_to(col, (k1, *col.shape))
    seg_a = np.concatenate([p[:, :, None], s[:, :, None], s[:, :, None], col[:, :, :-1],
                            col[:, :, -1:]], 2)  # fmt: skip
    seg_b = np.concatenate([s[:, :, None], s[:, :, None], top[:, :, None], col[:, :, 1:],
                            col[:, :, -1:]], 2)  # fmt: skip
    seg_a[:, :, C] = top  # the first band reaches up to the stop point at each trigger
    present = np.ones((n, N_PHASES), dtype=bool)
    present[ground, :L] = False
    # windows [lo0 + alpha a, hi0 + beta a] relative to the trigger [s]
    lo0 = np.zeros((n, N_PHASES))
    hi0 = np.zeros((n, N_PHASES))
    alpha = np.ones((n, N_PHASES))
    beta = np.ones((n, N_PHASES))
    # the braking ends when at rest, whatever the delay: a fixed window (alpha = beta = 0)
    alpha[:, H] = 0.0
    beta[:, H] = 0.0
    hi0[:, H] = tbh
    alpha[:, S] = 0.0
    hi0[:, S] = tbh
    hi0[:, G] = tbh + D
    # band b (heights z_edge[b + 1] .. z_edge[b]) is passed between (zlow - z_edge[b]) / 3 and
    # (ztop - z_edge[b + 1]) / 1 after the descent starts (in [D, D + tbh] after the preDelay);
    # the window is that of the band with its neighbours (heights z_edge[b + 2] .. z_edge[b - 1]),
    # so that it holds the window of any band no taller than one of these that meets it (the
    # check's bands, of its own heights)
    up = z_edge[:, np.maximum(np.arange(DESCENT_BANDS) - 1, 0)]
    down = z_edge[:, np.minimum(np.arange(DESCENT_BANDS) + 2, DESCENT_BANDS)]
    lo0[:, C:L] = D[:, None] + np.maximum(zlow[:, None] - up, 0.0) / DESCENT_FASTEST
    hi0[:, C:L] = (tbh + D)[:, None] + (ztop[:, None] - down) / DESCENT_SLOWEST
    lo0[:, L] = D + zlow / DESCENT_FASTEST
    hi0[:, L] = np.inf
    beta[:, L] = 0.0
    lo0[ground, L] = 0.0
    alpha[ground, L] = 0.0
    pad = infl[:, None, None] + need_d / 2
    # pairs judged as the downwash ellipsoid: the phases squashed in z (core.downwash; segments
    # stay segments, an inflation ball stays within its radius)
    sq_a, sq_b = squash(seg_a, limits.vertical_scale), squash(seg_b, limits.vertical_scale)
    bl = np.minimum(sq_a, sq_b).min(axis=0) - pad
    bh = np.maximum(sq_a, sq_b).max(axis=0) + pad
    rec = phase_conflicts(bl.reshape(-1, 3), bh.reshape(-1, 3), np.ascontiguousarray(sq_a),
                          np.ascontiguousarray(sq_b), present, infl, skip, need_d,
                          2.0 * infl * max(1.0, limits.vertical_scale))  # fmt: skip
    ri, rx, rj, ry = (rec[:, c].astype(np.int64) for c in range(4))
    # precedence: a phase that starts at the command and lasts as long as the delay (the
    # hold) or never ends (on the ground) cannot wait for the other one, so its drone goes
    # first: i -> j when i holds or j is on the ground, j -> i when j holds or i is on the
    # ground (the braking's window does not depend on the delay: it only bounds the other's
    # delay from below, assign_delays)
    i_first = (rx == S) | (ry == L)
    j_first = (ry == S) | (rx == L)
    src = np.concatenate([ri[i_first], rj[j_first]])
    dst = np.concatenate([rj[i_first], ri[j_first]])
    if rank is None:  # the lower first (layers of min_distance); in a layer the longer flight
        rank = np.lexsort((np.arange(n), -lxy, np.floor(s[0, :, 2] / float(limits.min_distance))))
    rk = np.empty(n, np.int64)
    rk[rank] = np.arange(n)
    order = precedence_order(n, rk, src, dst)
    bi = np.concatenate([ri, rj])
    bx = np.concatenate([rx, ry])
    bj = np.concatenate([rj, ri])
    by = np.concatenate([ry, rx])
    srt = np.argsort(bi, kind="stable")
    # windows closer than the gap overlap: the check widens each by its drone's slack
    gap = TIME_GAP + 2.0 * float(st["slack"].max(initial=0.0))
    a, unres = assign_delays(order, bi[srt], bx[srt], bj[srt], by[srt], lo0, hi0, alpha, beta,
                             gap, ground)  # fmt: skip
    return D, a, unres, int(rec.shape[0]), src, dst


def _blocked(s, g_xy, ztop, infl, obs, need_c) -> np.ndarray:
    """(n,) the level flight from the stop points to above ``g_xy`` or the column down onto it
    comes within ``need_c`` of a solid at some trigger (inflated by ``infl``)."""
    oi, of, poly = obs.table
    return blocked_routes(np.ascontiguousarray(s), np.ascontiguousarray(g_xy), ztop, infl, oi,
                          of, poly, need_c)  # fmt: skip


@njit
def blocked_routes(s, g_xy, ztop, infl, oi, of, poly, need) -> np.ndarray:
    """(n,) bool: some level flight ``s[k, i] -> (g_xy[i], s[k, i, 2])`` or the column from
    ``(g_xy[i], 0)`` up to ``ztop[i]`` keeps less than ``need + infl[i]`` from a solid
    (:func:`segment_clear`)."""
    k1, n, _ = s.shape
    out = np.zeros(n, np.bool_)
    top = np.empty(3)
    foot = np.empty(3)
    for i in range(n):
        foot[0] = top[0] = g_xy[i, 0]
        foot[1] = top[1] = g_xy[i, 1]
        foot[2] = 0.0
        top[2] = ztop[i]
        if not segment_clear(foot, top, oi, of, poly, need + infl[i]):
            out[i] = True
            continue
        for k in range(k1):
            top[2] = s[k, i, 2]
            if not segment_clear(s[k, i], top, oi, of, poly, need + infl[i]):
                out[i] = True
                break
    return out


@njit
def segment_clear(a, b, oi, of, poly, need) -> bool:
    """Whether the segment ``a -> b`` keeps ``need`` from every solid: a solid whose bounding
    circle is farther than ``need`` from the segment in plan view is passed; else the clearance
    at points at most :data:`CLEAR_STEP` apart, less half the spacing (1-Lipschitz)."""
    return segment_clear_at(a, b, oi, of, poly, need, CLEAR_STEP)


@njit
def segment_clear_fine(a, b, oi, of, poly, need) -> bool:
    """:func:`segment_clear` with points 1 m, then 10 cm, then :data:`FINE_STEP` apart, as the
    check samples: each is a lower bound of the true clearance, so the first that passes is a
    pass, and only a segment that the coarser cannot confirm is sampled finer."""
    for step in (CLEAR_STEP, 0.1, FINE_STEP):
        if segment_clear_at(a, b, oi, of, poly, need, step):
            return True
    return False


@njit
def segment_clear_at(a, b, oi, of, poly, need, step) -> bool:
    """:func:`segment_clear` with points at most ``step`` apart."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    length = math.sqrt(dx * dx + dy * dy + (b[2] - a[2]) ** 2)
    ll = dx * dx + dy * dy
    parts = max(math.ceil(length / step), 1)
    half = 0.5 * length / parts
    for j in range(oi.shape[0]):
        u = 0.0
        if ll > 0.0:
            u = min(max(((of[j, 0] - a[0]) * dx + (of[j, 1] - a[1]) * dy) / ll, 0.0), 1.0)
        ex, ey = a[0] + u * dx - of[j, 0], a[1] + u * dy - of[j, 1]
        if math.sqrt(ex * ex + ey * ey) - of[j, 2] >= need:
            continue
        for q in range(parts + 1):
            w = q / parts
            x, y, z = a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2])
            if clearance_normal_one(oi, of, poly, j, x, y, z)[0] - half < need:
                return False
    return True


@njit
def way_clear(i, cx, cy, s, ztop, oi, of, poly, need_fly, need_foot, infl_k) -> bool:
    """Whether drone ``i``'s way to the spot (cx, cy) keeps clear of the solids: its column
    (the ground up to ``ztop[i]``) ``need_foot``, its level flight from the stop point
    ``s[k, i]`` at every trigger ``need_fly`` plus that trigger's own inflation ``infl_k[k,
    i]``, sampled as the check samples (:func:`segment_clear_fine`)."""
    c_lo = np.array([cx, cy, 0.0])
    top = np.array([cx, cy, ztop[i]])
    if not segment_clear(c_lo, top, oi, of, poly, need_foot):
        return False
    for k in range(s.shape[0]):
        top[2] = s[k, i, 2]
        if not segment_clear_fine(s[k, i], top, oi, of, poly, need_fly + infl_k[k, i]):
            return False
    return True


@njit
def pick_ranked(order, s, p, infl, nb_start, nb, ground, need, apart, origin, dims, offs, s_c,
                ztop, oi, of, poly, need_fly, need_foot, infl_k):  # fmt: skip
    """Each drone in ``order`` (the rank: lowest first) a spot among its candidates, in their
    order (docs/method.md, "Construction", the ranked targets): the point below its stop
    point at the end of the second, then the points ``offs`` (c, 2) (integer steps, nearest
    first) around it of a square grid of spots (``origin`` (2,), ``dims`` (2,), spacing
    ``apart``: its points are apart from each other). A spot must be ``apart`` from the spots
    taken before it (and from every landed drone); its level flight
    (from the stop points ``s`` (k, n, 3) at every trigger, squashed) and column (the ground
    up to the stop altitude) come within ``need`` plus both inflations of no stop point of a
    drone after it in the order (nor of a landed drone, ``ground``), and whose level flight
    passes no spot of a drone before it: the precedences a hold or a spot on the ground
    imposes then all point forward along the order, so they make no cycle. Of those the first
    that passes no stop point of a drone before it (each such one delays this drone), else the
    one that passes the fewest; every spot's way clear of the solids (:func:`way_clear`, from
    the check's triggers' stop points ``s_c``). ``nb[nb_start[i]:nb_start[i + 1]]``: the
    drones whose stop points or spot can be that near. A drone with no such spot chooses
    again after the others (:data:`DEFERRALS` times at most). Returns (n, 2) spots, (n,) bool:
    such a spot was found (else the first one clear of the solids), (n,) bool: some
    candidate's way is clear of the solids, and (n,) the order in which the drones chose (the
    landed ones first)."""
    k1, n, _ = s.shape
    C = offs.shape[0] + 1
    nx, ny = dims[0], dims[1]
    taken = np.zeros((nx, ny), np.bool_)  # grid points taken
    CAP = 8
    loose = np.zeros((nx, ny, CAP, 2))  # spots off the grid, by the grid cell nearest them
    n_loose = np.zeros((nx, ny), np.int64)
    g = np.zeros((n, 2))
    chosen = np.zeros(n, np.bool_)
    legal = np.ones(n, np.bool_)
    clear_any = np.ones(n, np.bool_)
    a2 = apart * apart
    solids = oi.shape[0] > 0
    top = np.empty(3)
    foot = np.empty(3)
    spot = np.zeros(3)
    # per drone the box of its stop points over the second (squashed z), for a cheap prune
    blo = np.empty((n, 3))
    bhi = np.empty((n, 3))
    for i in range(n):
        for c in range(3):
            blo[i, c] = s[0, i, c]
            bhi[i, c] = s[0, i, c]
        for k in range(1, k1):
            for c in range(3):
                blo[i, c] = min(blo[i, c], s[k, i, c])
                bhi[i, c] = max(bhi[i, c], s[k, i, c])
    # every drone's point below its stop point is kept for it while it has not chosen: a grid
    # spot near it is not taken from it (where its way is clear of the solids)
    held = np.zeros((nx, ny, CAP, 2))
    held_by = np.zeros((nx, ny, CAP), np.int64)
    n_held = np.zeros((nx, ny), np.int64)
    for i in range(n):
        if ground[i]:
            continue
        if solids and not way_clear(i, s[k1 - 1, i, 0], s[k1 - 1, i, 1], s_c, ztop, oi, of, poly,
                                    need_fly, need_foot, infl_k):  # fmt: skip
            continue
        ix = min(max(int(np.floor((s[k1 - 1, i, 0] - origin[0]) / apart + 0.5)), 0), nx - 1)
        iy = min(max(int(np.floor((s[k1 - 1, i, 1] - origin[1]) / apart + 0.5)), 0), ny - 1)
        if n_held[ix, iy] < CAP:
            held[ix, iy, n_held[ix, iy], 0] = s[k1 - 1, i, 0]
            held[ix, iy, n_held[ix, iy], 1] = s[k1 - 1, i, 1]
            held_by[ix, iy, n_held[ix, iy]] = i
            n_held[ix, iy] += 1
    for i in range(n):
        if ground[i]:
            g[i, 0], g[i, 1] = p[0, i, 0], p[0, i, 1]
            chosen[i] = True
            ix = min(max(int(np.floor((g[i, 0] - origin[0]) / apart + 0.5)), 0), nx - 1)
            iy = min(max(int(np.floor((g[i, 1] - origin[1]) / apart + 0.5)), 0), ny - 1)
            if n_loose[ix, iy] < CAP:
                loose[ix, iy, n_loose[ix, iy], 0] = g[i, 0]
                loose[ix, iy, n_loose[ix, iy], 1] = g[i, 1]
                n_loose[ix, iy] += 1
    # the queue: a drone with no such spot is put back at its end (up to DEFERRALS times), so
    # that the drones whose stop points stood in its way choose before it: the rank is the
    # order in which the drones choose, and every drone chose against the stop points of the
    # drones still to choose
    queue = np.empty(n * (DEFERRALS + 1), np.int64)
    queue[:n] = order
    tail = n
    deferred = np.zeros(n, np.int64)
    rank = np.empty(n, np.int64)
    placed = 0
    for i in range(n):
        if ground[i]:
            rank[placed] = i
            placed += 1
    head = 0
    while head < tail:
        i = queue[head]
        head += 1
        if ground[i]:
            continue
        best, best_m = -1, 1 << 60
        worst = -1
        bx, by = -1, -1
        wx, wy = -1, -1
        ix0 = int(np.floor((s[k1 - 1, i, 0] - origin[0]) / apart + 0.5))
        iy0 = int(np.floor((s[k1 - 1, i, 1] - origin[1]) / apart + 0.5))
        for strict in (True, False):  # the held points kept, else not
            if not strict and best >= 0:
                break
            for c in range(C):
                if c == 0:
                    cx, cy = s[k1 - 1, i, 0], s[k1 - 1, i, 1]
                    ix = min(max(ix0, 0), nx - 1)
                    iy = min(max(iy0, 0), ny - 1)
                else:
                    ix, iy = ix0 + offs[c - 1, 0], iy0 + offs[c - 1, 1]
                    if ix < 0 or iy < 0 or ix >= nx or iy >= ny or taken[ix, iy]:
                        continue
                    cx, cy = origin[0] + ix * apart, origin[1] + iy * apart
                ok = True
                for u in range(max(ix - 2, 0), min(ix + 3, nx)):
                    for w in range(max(iy - 2, 0), min(iy + 3, ny)):
                        if c == 0 and taken[u, w]:
                            dx, dy = origin[0] + u * apart - cx, origin[1] + w * apart - cy
                            if dx * dx + dy * dy < a2:
                                ok = False
                        for q in range(n_loose[u, w]):
                            dx, dy = loose[u, w, q, 0] - cx, loose[u, w, q, 1] - cy
                            if dx * dx + dy * dy < a2:
                                ok = False
                        if c > 0 and strict:
                            for q in range(n_held[u, w]):
                                if chosen[held_by[u, w, q]]:
                                    continue
                                dx, dy = held[u, w, q, 0] - cx, held[u, w, q, 1] - cy
                                if dx * dx + dy * dy < a2:
                                    ok = False
                if not ok:
                    continue
                top[0] = foot[0] = cx
                top[1] = foot[1] = cy
                foot[2] = 0.0
                # the way's box: the stop points and the column
                wlo0, whi0 = min(blo[i, 0], cx), max(bhi[i, 0], cx)
                wlo1, whi1 = min(blo[i, 1], cy), max(bhi[i, 1], cy)
                met = 0
                ill = 0
                for e in range(nb_start[i], nb_start[i + 1]):
                    j = nb[e]
                    if j == i:
                        continue
                    later = ground[j] or not chosen[j]
                    reach = need + infl[i] + infl[j]
                    near_j = not (blo[j, 0] - whi0 > reach or wlo0 - bhi[j, 0] > reach
                                  or blo[j, 1] - whi1 > reach or wlo1 - bhi[j, 1] > reach
                                  or blo[j, 2] - bhi[i, 2] > reach)  # fmt: skip
                    if near_j:
                        rate = 2.0 * (infl[i] + infl[j])
                        k = 0
                        hit = False
                        while k < k1:
                            top[2] = s[k, i, 2]
                            dd = min(seg_seg(s[k, i], top, s[k, j], s[k, j]),
                                     seg_seg(foot, top, s[k, j], s[k, j]))  # fmt: skip
                            spare = dd - reach
                            if spare < 0.0:
                                hit = True
                                break
                            k = curve.next_index(k, spare, rate, k1)
                        if hit:
                            if later:
                                ill += 1
                                break
                            met += 1
                    if not later and blo[i, 2] < need + infl[i]:
                        # a low flight over the spot of a drone before it
                        spot[0], spot[1] = g[j, 0], g[j, 1]
                        k = 0
                        while k < k1:
                            top[2] = s[k, i, 2]
                            spare = seg_seg(s[k, i], top, spot, spot) - infl[i] - need
                            if spare < 0.0:
                                ill += 1
                                break
                            k = curve.next_index(k, spare, 2.0 * infl[i], k1)
                        if ill:
                            break
                if (ill and worst >= 0) or met >= best_m:
                    continue
                if solids and not way_clear(i, cx, cy, s_c, ztop, oi, of, poly, need_fly, need_foot,
                                            infl_k):  # fmt: skip
                    continue
                if ill:
                    worst, wx, wy = c, ix, iy
                    continue
                best, best_m, bx, by = c, met, ix, iy
                if met == 0:
                    break
        if best < 0 and deferred[i] < DEFERRALS:
            deferred[i] += 1
            queue[tail] = i
            tail += 1
            continue
        if best < 0:
            legal[i] = False
            best, bx, by = worst, wx, wy
            if best < 0:  # nothing free and clear: below the stop point (reported)
                best = 0
                clear_any[i] = False
                g[i, 0], g[i, 1] = s[k1 - 1, i, 0], s[k1 - 1, i, 1]
                bx = min(max(ix0, 0), nx - 1)
                by = min(max(iy0, 0), ny - 1)
        if best > 0:
            taken[bx, by] = True
            g[i, 0], g[i, 1] = origin[0] + bx * apart, origin[1] + by * apart
        else:
            g[i, 0], g[i, 1] = s[k1 - 1, i, 0], s[k1 - 1, i, 1]
            if n_loose[bx, by] < CAP:
                loose[bx, by, n_loose[bx, by], 0] = g[i, 0]
                loose[bx, by, n_loose[bx, by], 1] = g[i, 1]
                n_loose[bx, by] += 1
        chosen[i] = True
        rank[placed] = i
        placed += 1
    return g, legal, clear_any, rank


@njit
def pick_spots(want, cxy, valid, s, hold_a, hold_b, infl, ztop, comp, nb_start, nb, need, apart_m,
               oi, of, poly, need_fly, need_foot, infl_k):  # fmt: skip
    """For each drone ``want[r]`` in order, the candidate spot ``cxy[r]`` (``valid[r]``) whose
    level flight (from the stop points ``s`` (k, n, 3) to above the spot) and column (the spot
    up to ``ztop``) meet the fewest braking-and-hold segments ``hold_a -> hold_b`` (k, n, 3) of
    its neighbours ``nb[nb_start[r]:nb_start[r + 1]]`` (closer than ``need`` plus both
    inflations at some trigger; a hold of the drone's own component ``comp`` counts more than
    all others together), the first that meets none; a spot ``apart_m`` from the spots
    picked before it, whose flights keep ``need_fly[r]`` plus the trigger's own inflation
    ``infl_k`` (k, n) (sampled every :data:`FINE_STEP`) and whose column ``need_foot`` from
    the solids. Returns (w, 2) spots, (w,) bool: one was found, and (w,) the holds it
    meets."""
    w = want.size
    out = np.zeros((w, 2))
    found = np.zeros(w, np.bool_)
    met = np.zeros(w, np.int64)
    k1 = s.shape[0]
    top = np.empty(3)
    c_hi = np.empty(3)
    c_lo = np.empty(3)
    need2 = apart_m * apart_m
    for r in range(w):
        i = want[r]
        best = -1
        best_n = 1 << 60
        for c in range(cxy.shape[1]):
            if not valid[r, c]:
                continue
            apart = True
            for q in range(r):
                if found[q]:
                    dx = out[q, 0] - cxy[r, c, 0]
                    dy = out[q, 1] - cxy[r, c, 1]
                    if dx * dx + dy * dy < need2:
                        apart = False
                        break
            if not apart:
                continue
            c_hi[0] = c_lo[0] = top[0] = cxy[r, c, 0]
            c_hi[1] = c_lo[1] = top[1] = cxy[r, c, 1]
            c_hi[2] = ztop[i]
            c_lo[2] = 0.0
            if oi.shape[0] and not way_clear(i, cxy[r, c, 0], cxy[r, c, 1], s, ztop, oi, of, poly,
                                             need_fly[r], need_foot, infl_k):  # fmt: skip
                continue
            hits = 0
            for e in range(nb_start[r], nb_start[r + 1]):
                j = nb[e]
                if j == i:
                    continue
                rate = 2.0 * (infl[i] + infl[j])  # segment ends' motion per trigger
                k = 0
                while k < k1:
                    top[2] = s[k, i, 2]
                    dd = seg_seg(s[k, i], top, hold_a[k, j], hold_b[k, j])
                    dd = min(dd, seg_seg(c_hi, c_lo, hold_a[k, j], hold_b[k, j]))
                    spare = dd - infl[i] - infl[j] - need
                    if spare < 0.0:
                        hits += (1 << 20) if comp[j] == comp[i] else 1
                        break
                    k = curve.next_index(k, spare, rate, k1)
                if hits >= best_n:
                    break
            if hits < best_n:
                best, best_n = c, hits
                if hits == 0:
                    break
        if best >= 0:
            out[r, 0] = cxy[r, best, 0]
            out[r, 1] = cxy[r, best, 1]
            found[r] = True
            met[r] = best_n
    return out, found, met


def _spots_for(want, st, g_xy, ctx: _Context, avoid=None, tries: int = 16, comp=None):
    """``g_xy`` with the target of every drone in ``want`` replaced by a spot near it: below
    its stop point at the end of the second, else one of the ``tries`` nearest grid spots
    (:func:`pick_spots`: the first whose level flight and column pass no other drone's hold,
    else the one that passes the fewest, those of its own component ``comp`` (n,) of the
    precedence graph counted first), ``need_d`` from every other drone's target, not its
    own present one where ``avoid`` (n,) bool, and clear of the solids. Also (n,) bool: which
    drones got one, and (n,) the holds each one's new way meets. A drone with no such spot
    keeps its target (and is reported by the caller)."""
    s, infl, p = st["s"], st["infl"], st["p"]
    obs, need_d, need_c = ctx.obs, ctx.need_d, ctx.need_c
    grid, tree = ctx.spots()
    out = g_xy.copy()
    n = want.shape[0]
    got = np.zeros(n, dtype=bool)
    hits = np.zeros(n, dtype=np.int64)
    idx = np.nonzero(want)[0]
    # below the stop point of the second's last trigger: every flight of the second then goes
    # the way the drone flies (a convoy's flights never cross a hold behind them)
    centre = s[-1, idx, :2]
    if tree is not None:
        k_near = min(tries, grid.shape[0])
        _, gi = tree.query(centre, k=k_near)
        gi = np.asarray(gi, dtype=np.int64).reshape(idx.size, k_near)
        cxy = np.concatenate([centre[:, None], grid[gi]], axis=1)
    else:
        cxy = centre[:, None].copy()
    c = cxy.shape[1]
    valid = np.ones((idx.size, c), dtype=bool)
    if avoid is not None:
        valid &= ~(avoid[idx][:, None] & (np.abs(cxy - g_xy[idx][:, None]).max(axis=-1) < 1e-9))
    if n > 1:  # apart from every other drone's present target
        dd, ii = KDTree(g_xy).query(cxy.reshape(-1, 2), k=2)
        own = np.repeat(idx, c)
        dd = np.where(ii[:, 0] == own, dd[:, 1], dd[:, 0])
        valid &= (dd >= need_d).reshape(idx.size, c)
    # a spot's level flights are judged as the check judges them: min_clearance plus the
    # trigger's own inflation, sampled every FINE_STEP (its lower bound within 1 cm of the
    # true clearance, as the check's), plus CHECK_EPS
    need_fly = np.full(idx.size, float(ctx.limits.min_clearance) + CHECK_EPS)
    # neighbours whose hold a flight or a column could meet: in plan view, hold boxes within
    # reach of the region of the drone's stop points and candidates
    hlo = np.minimum(p, s).min(axis=0)[:, :2]
    hhi = np.maximum(p, s).max(axis=0)[:, :2]
    hc, hr = 0.5 * (hlo + hhi), 0.5 * np.hypot(*(hhi - hlo).T)
    region = np.concatenate([cxy, s[:, idx, :2].transpose(1, 0, 2)], axis=1)
    rc = 0.5 * (region.min(axis=1) + region.max(axis=1))
    rr = np.hypot(*(region - rc[:, None]).transpose(2, 0, 1)).max(axis=1)
    reach = rr + float(hr.max()) + need_d + 2.0 * float(infl.max()) + 1e-6
    nbl = KDTree(hc).query_ball_point(rc, reach)
    counts = np.fromiter((len(x) for x in nbl), dtype=np.int64, count=idx.size)
    nb_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    nb = np.concatenate([np.asarray(x, dtype=np.int64) for x in nbl]) if idx.size else \
        np.zeros(0, np.int64)  # fmt: skip
    oi, of, poly = obs.table
    comp = np.zeros(n, np.int64) if comp is None else np.asarray(comp, np.int64)
    pick, ok, met = pick_spots(idx, np.ascontiguousarray(cxy), valid, s, np.ascontiguousarray(p),
                               np.ascontiguousarray(s), infl, st["ztop"], comp, nb_start, nb,
                               float(ctx.limits.min_distance) + PAIR_MARGIN, need_d, oi, of,
                               poly, need_fly, need_c, st["infl_k"])  # fmt: skip
    out[idx[ok]] = pick[ok]
    got[idx[ok]] = True
    hits[idx[ok]] = met[ok]
    return out, got, hits


def rth_paths(show: TimedShow, plan: RthPlan, limits: Limits, t) -> np.ndarray:
    """What the plan would fly from each moment ``t`` (k,) [s]: per drone four points (k, n, 4,
    3) [m]: where it is, its stop point after braking, above its target at the stop altitude,
    its target on the ground (a ``land`` entry: the ground below the stop point). The level
    flight and the descent are straight between them (the execution model of the module
    docstring); the delays are not drawn."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    p, v = curve_state(show, t)
    speed = curve.norm(v)
    s = p + v * (speed / (2.0 * float(limits.max_acceleration)))[..., None]
    sec = np.clip(np.floor(t).astype(np.int64), 0, plan.times.size - 1)
    g = plan.target[sec]  # (k, n, 2)
    land = plan.action[sec] == LAND
    g = np.where(land[..., None], s[..., :2], g)
    top = np.concatenate([g, s[..., 2:3]], axis=-1)
    foot = np.concatenate([g, np.full((*g.shape[:-1], 1), float(limits.min_altitude))], -1)
    return np.stack([p, s, top, foot], axis=2)
