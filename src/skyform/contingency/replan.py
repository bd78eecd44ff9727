"""Re-planning around a lost drone (docs/method.md, "Re-planning around a lost drone").

At ``T`` one drone is lost. The new show is the old one up to ``T`` (the samples before ``T``
are copied, not recomputed); from ``T``:

1. **the lost drone** brakes along its velocity at the acceleration limit until at rest, then
   descends vertically to the ground (``descend``: trapezoid at the vertical speed limit and the
   acceleration limit, after a delay if the drones below need time to step aside; first a level
   move to the nearest clear column when the one below it meets a solid) or stays where it
   stopped (``hover``). Every phase has a constant acceleration, so each piece of the new
   curve is exactly the motion (a quadratic is a cubic Hermite piece).
2. **a spare** takes its place: the named one, else the dark drone nearest to the lost drone's
   point, else none (the formations go on one point short). The spare flies one cubic from its
   state at ``T`` to the lost drone's state at a join time ``T_j`` and then flies the lost
   drone's old curve and lights; ``T_j`` is the earliest within the limits whose path keeps
   clear of everyone.
3. **every other drone** keeps its curve, except where it would come closer than
   ``min_distance`` (plus a margin) to the lost drone or the spare: there it side-steps, a
   constant horizontal offset eased in and out with smoothstep (a cubic in time, so the new
   curve is again exact cubic pieces), of the smallest length among 16 directions that clears
   the changed drone and keeps clear of all others.
4. **the followers' time law**: drones whose conflict begins too soon for a side-step (the
   drones behind a braking lost drone) slow down along their own paths, each on a clock that
   brakes to a stop as fast as its path allows, holds, and starts again with one common lag,
   caught up where the group rests in the old show; a drone a slowed one would hit joins it
   (a cascade). Side-steps are then planned on top of the slowed curves.

Inserting a sample inside a piece of an unchanged drone does not change its curve: the cubic
Hermite through the piece's exact position and velocity at the new time is the same cubic.

The result is judged by :func:`skyform.safety.check.check_show` on the whole new show: the
check, not this construction, is the final word.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skyform.contingency.rth import curve_state
from skyform.core import curve
from skyform.core.timed import Lights, TimedShow
from skyform.geometry.obstacles import ObstacleArrays, clearance
from skyform.geometry.swept import swept
from skyform.safety.check import SafetyReport, check_show
from skyform.scenario.model import Limits
from skyform.show.timed import colors_along, colors_at

MODES = ("descend", "hover")
MARGIN = 0.1  # [m] added to min_distance in every test of the construction
SHARE = 1.0 - 1e-6  # the lost drone uses the limits times this (rounding never lifts it over)
STEP_SHARE = 0.5  # of the speed and acceleration limits a side-step may use
SUB = 16  # sub-samples per piece in the conflict search
DIRECTIONS = 16  # horizontal directions a side-step may take
ROUNDS = 4  # rounds of side-steps (a drone that stepped aside is tested again)
MIN_PIECE = 1e-3  # [s] no two sample times closer than this
LIGHT_SWITCH = 0.04  # [s] a light switched off or on takes this long
JOIN_STEP = 0.5  # [s] spacing of the join times tried
JOIN_MAX = 60.0  # [s] the latest join time tried after T
DARK_TRIES = 3  # dark drones tried, nearest first
JOIN_TRIES = 12  # join times tried per spare (those within the limits, earliest first)
JOIN_STEPS_ALLOWED = 3  # a join whose way passes this many drones or fewer: they step aside
SHIFT_STEP = 0.5  # [m] spacing of the level moves tried before a descent
SHIFT_MAX = 30.0  # [m] the longest level move tried
SHIFT_PROBE = 0.25  # [m] spacing of the clearance probes of a column and its way
WARP_SHARE = SHARE  # of the acceleration limit a slowed drone may use (braking and its own)
WARP_PROBE = 0.02  # [s] spacing of the braking's acceleration probes
WARP_TAU_MAX = 3.0  # the longest braking tried, times |v| / a
WARP_SPACING = 0.05  # [s] samples in the clocks' ramps; every braking time a multiple of it
WARP_HOLDS = (1.0, 3.0)  # [s] holds of the slowest-braking drone tried, shortest first
WARP_ROUNDS = 6  # rounds of the cascade (a drone a slowed one would hit joins the group)
WARP_GROUP_MAX = 64  # slowed drones at most


class ReplanInputError(ValueError):
    """Bad input to :func:`replan` (an unknown drone, a time outside the flight, a lit spare).
    One line."""


@dataclass
class Replan:
    """The re-planned show, what was done, and its check (the final word).

    info keys: ``lost``, ``at_s``, ``mode``, ``spare`` (a name or None), ``spare_rule``
    (``named``, ``dark``, ``none``; with no spare also ``no dark drone could join safely`` or
    ``named, no safe way to join found``), ``join_s``, ``brake_s``, ``brake_m``, ``stop``,
    ``descent_delay_s``, ``descent_s``, ``landed_s``, ``stepped_aside`` (names), ``compute_s``.
    """

    show: TimedShow
    info: dict
    report: SafetyReport
    compute_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def safe(self) -> bool:
        return bool(self.report.safe)


# --- the lost drone's motion: phases of constant acceleration ----------------------------


@dataclass(frozen=True)
class Phases:
    """A motion of constant-acceleration phases: phase k starts at ``t[k]`` at ``p[k]`` with
    velocity ``v[k]`` and acceleration ``a[k]``; the last lasts for ever."""

    t: np.ndarray  # (m,) [s]
    p: np.ndarray  # (m, 3)
    v: np.ndarray  # (m, 3)
    a: np.ndarray  # (m, 3)

    def state(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (k, 3) at ``times`` (>= t[0])."""
        k = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, self.t.size - 1)
        tau = (times - self.t[k])[:, None]
        return (
            self.p[k] + self.v[k] * tau + 0.5 * self.a[k] * tau * tau,
            self.v[k] + self.a[k] * tau,
        )


def brake_and_descend(
    p0, v0, t0: float, limits: Limits, mode: str, delay: float = 0.0, shift=None
) -> Phases:
    """The lost drone's motion from ``t0``: braking along ``v0`` at the acceleration limit to
    rest (``|v0| / a`` s, ``|v0|^2 / (2 a)`` m), a hold of ``delay`` s, then (``descend``) a
    level move by ``shift`` when given (rest to rest at the horizontal speed limit: where the
    column below the stop point meets a solid) and down to the ground at the vertical speed
    limit: accelerate, cruise, decelerate at ``a`` (a triangle when the height is below
    ``vz^2 / a``), and rest there; ``hover``: rest at the stop point."""
    p0 = np.asarray(p0, dtype=np.float64)
    v0 = np.asarray(v0, dtype=np.float64)
    a = float(limits.max_acceleration) * SHARE
    speed = float(np.linalg.norm(v0))
    tb = speed / a
    stop = p0 + v0 * (speed / (2.0 * a))
    acc_b = -v0 / speed * a if speed > 0 else np.zeros(3)
    zero = np.zeros(3)
    ts, ps, vs, accs = [t0], [p0], [v0], [acc_b]
    t = t0 + tb
    ts.append(t)
    ps.append(stop)
    vs.append(zero)
    accs.append(zero)
    h = float(stop[2] - limits.min_altitude)
    if mode == "descend" and h > 0:
        t += delay
        moves = []
        if shift is not None and float(np.linalg.norm(shift)) > 0:
            moves.append((np.asarray(shift, dtype=np.float64), float(limits.max_speed_xy)))
        moves.append((np.array([0.0, 0.0, -h]), float(limits.max_speed_z)))
        z = stop.copy()
        for move, vmax in moves:
            for dur, vel, acc in _rest_to_rest(move, vmax * SHARE, a):
                ts.append(t)
                ps.append(z.copy())
                vs.append(vel)
                accs.append(acc)
                z = z + vel * dur + 0.5 * acc * dur * dur
                t += dur
            ts.append(t)
            ps.append(z.copy())
            vs.append(zero)
            accs.append(zero)
        ps[-1] = np.array([z[0], z[1], limits.min_altitude])  # on the ground, exactly
    return Phases(np.array(ts), np.array(ps), np.array(vs), np.array(accs))


def _rest_to_rest(move: np.ndarray, vmax: float, a: float) -> list[tuple[float, Any, Any]]:
    """The phases (duration, velocity at its start, acceleration) of a straight move by
    ``move`` from rest to rest: accelerate at ``a`` to ``vmax``, cruise, decelerate (a
    triangle when the move is shorter than ``vmax^2 / a``)."""
    length = float(np.linalg.norm(move))
    e = move / length
    if length >= vmax * vmax / a:  # trapezoid
        ta, cruise = vmax / a, (length - vmax * vmax / a) / vmax
    else:  # triangle
        ta, cruise = math.sqrt(length / a), 0.0
    peak = a * ta
    zero = np.zeros(3)
    out = [(ta, zero, e * a), (cruise, e * peak, zero), (ta, e * peak, -e * a)]
    return [p for p in out if p[0] > 0]


def descent_shift(stop, obs, limits: Limits) -> np.ndarray | None:
    """Where the lost drone descends when the column below its stop point meets a solid: the
    shortest level move (among DIRECTIONS directions, SHIFT_STEP m apart up to SHIFT_MAX m)
    after which the column down to the ground, and the level way to it, keep
    ``min_clearance`` plus the margin from every solid (probes SHIFT_PROBE m apart, less half
    that: the clearance is 1-Lipschitz). Zero when the column below the stop point is clear;
    None when no move within SHIFT_MAX clears it."""
    stop = np.asarray(stop, dtype=np.float64)
    if not obs.m:
        return np.zeros(3)
    need = float(limits.min_clearance) + MARGIN + SHIFT_PROBE / 2
    h = float(stop[2] - limits.min_altitude)
    z = stop[2] - np.linspace(0.0, h, max(2, math.ceil(h / SHIFT_PROBE) + 1))  # (c,)
    below = np.column_stack([np.full(z.size, stop[0]), np.full(z.size, stop[1]), z])
    if clearance(below, obs).min() >= need:  # the column below the stop point is clear
        return np.zeros(3)

    ang = 2 * np.pi * np.arange(DIRECTIONS) / DIRECTIONS
    u = np.column_stack([np.cos(ang), np.sin(ang)])  # (D, 2)
    d = SHIFT_STEP * np.arange(int(SHIFT_MAX / SHIFT_STEP) + 1)  # (k,), 0 first
    xy = stop[:2] + d[None, :, None] * u[:, None, :]  # (D, k, 2)
    pts = np.concatenate([np.broadcast_to(xy[:, :, None, :], (*xy.shape[:2], z.size, 2)),
                          np.broadcast_to(z[None, None, :, None], (*xy.shape[:2], z.size, 1))],
                         axis=-1)  # fmt: skip
    clear = clearance(pts.reshape(-1, 3), obs).min(axis=1).reshape(pts.shape[:3]) >= need
    column = clear.all(axis=2)  # (D, k): the whole column clear
    # the level way: every probe from the stop point to the column's top (SHIFT_PROBE apart)
    fine = SHIFT_PROBE * np.arange(int(SHIFT_MAX / SHIFT_PROBE) + 1)
    top = np.concatenate([stop[:2] + fine[None, :, None] * u[:, None, :],
                          np.full((DIRECTIONS, fine.size, 1), stop[2])], axis=-1)  # fmt: skip
    way = clearance(top.reshape(-1, 3), obs).min(axis=1).reshape(top.shape[:2]) >= need
    way_ok = np.logical_and.accumulate(way, axis=1)  # clear all the way out to fine[i]
    reach = way_ok[:, np.minimum(np.searchsorted(fine, d - 1e-9), fine.size - 1)]  # (D, k)
    ok = column & reach
    if ok[:, 0].any():
        return np.zeros(3)
    if not ok.any():
        return None
    k = np.where(ok.any(axis=0))[0][0]  # the shortest distance, then the first direction
    di = int(np.argmax(ok[:, k]))
    return np.array([d[k] * u[di, 0], d[k] * u[di, 1], 0.0])


def descent_seconds(height: float, limits: Limits) -> float:
    """Time of the vertical descent from rest at ``height`` above the ground to rest on it
    (``h / vz + vz / a`` for the trapezoid, ``2 sqrt(h / a)`` for the triangle)."""
    a = float(limits.max_acceleration) * SHARE
    vz = float(limits.max_speed_z) * SHARE
    if height >= vz * vz / a:
        return height / vz + vz / a
    return 2.0 * math.sqrt(max(height, 0.0) / a)


# --- side-steps ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Step:
    """A side-step of one drone: ``offset`` eased in over [t_a, t_0] and out over [t_1, t_b]
    (smoothstep; the out-ramp is absent when t_b is None: the offset is kept to the end)."""

    drone: int
    offset: np.ndarray  # (3,)
    t_a: float
    t_0: float
    t_1: float
    t_b: float | None

    def times(self) -> list[float]:
        return [t for t in (self.t_a, self.t_0, self.t_1, self.t_b) if t is not None]

    def weight(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The eased weight and its time derivative at ``t``."""
        w = np.zeros_like(t)
        dw = np.zeros_like(t)
        up = (t > self.t_a) & (t < self.t_0)
        x = (t[up] - self.t_a) / (self.t_0 - self.t_a)
        w[up] = x * x * (3.0 - 2.0 * x)
        dw[up] = 6.0 * x * (1.0 - x) / (self.t_0 - self.t_a)
        end = np.inf if self.t_b is None else self.t_b
        w[(t >= self.t_0) & (t <= self.t_1)] = 1.0
        if self.t_b is None:
            w[t > self.t_1] = 1.0
        else:
            dn = (t > self.t_1) & (t < end)
            x = (t[dn] - self.t_1) / (end - self.t_1)
            w[dn] = 1.0 - x * x * (3.0 - 2.0 * x)
            dw[dn] = -6.0 * x * (1.0 - x) / (end - self.t_1)
        return w, dw


def ramp_seconds(length: float, limits: Limits, vertical: bool = False) -> float:
    """The smoothstep ramp over ``length`` m within STEP_SHARE of the limits (the vertical
    speed limit for a ``vertical`` step): peak speed ``1.5 L / tau`` and peak acceleration
    ``6 L / tau^2``."""
    a = STEP_SHARE * float(limits.max_acceleration)
    v = STEP_SHARE * float(limits.max_speed_z if vertical else limits.max_speed_xy)
    return max(math.sqrt(6.0 * length / a), 1.5 * length / v, 0.1)


# --- the followers' time law: one common clock for a group ---------------------------------


@dataclass(frozen=True)
class Warp:
    """A time law for the drones ``group``: each flies its own old path on a clock
    ``sigma(t)`` of its own (path-velocity decomposition: the same points, a new timing). From
    ``t0`` drone k's clock brakes at a constant rate to a stop in ``tau[k]`` s (sigma' from 1
    to 0), holds, starts again at ``t0 + lag`` (the same moment for all) in ``tau[k]`` s
    (sigma' from 0 to 1) and from then runs ``lag`` s behind the show, the same for all: from
    there on drones of the group keep between them exactly the distances the old show had at
    one moment, x_i(sigma) - x_j(sigma). At ``rest`` = (s_a, s_b), an interval of the old
    clock in which every drone of the group is at rest, the clocks catch up (the points are
    the same whatever the clock does there) and are the show's clock again from s_b. With no
    such interval the lag is kept."""

    group: np.ndarray  # (g,) drone indices
    t0: float
    tau: np.ndarray  # (g,) [s]
    lag: float  # [s], >= tau[k] + 0 for every k: the hold of drone k is lag - tau[k]
    rest: tuple[float, float] | None

    @property
    def end(self) -> float | None:
        """The time from which the clocks are the show's again (None: never)."""
        return None if self.rest is None else self.rest[1]

    def clock(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """sigma(t) and sigma'(t), (k, g)."""
        t = np.asarray(t, dtype=np.float64)[:, None]
        tau = self.tau[None, :]
        lag = self.lag
        u = np.broadcast_to(t - self.t0, (t.shape[0], tau.shape[1]))
        tt = np.broadcast_to(t, u.shape)
        s = tt.copy()
        ds = np.ones_like(s)
        m1 = (u > 0) & (u <= tau)
        us, ts_ = u[m1], np.broadcast_to(tau, u.shape)[m1]
        s[m1] = self.t0 + us - us * us / (2 * ts_)
        ds[m1] = 1 - us / ts_
        taub = np.broadcast_to(tau, u.shape)
        m2 = (u > taub) & (u <= lag)
        s[m2] = self.t0 + taub[m2] / 2
        ds[m2] = 0.0
        w = u - lag
        m3 = (w > 0) & (w <= taub)
        s[m3] = self.t0 + taub[m3] / 2 + w[m3] ** 2 / (2 * taub[m3])
        ds[m3] = w[m3] / taub[m3]
        m4 = w > taub
        s[m4] = tt[m4] - lag
        if self.rest is not None:
            sa, sb = self.rest
            tr = sa + lag  # the group reaches the rest on the late clock
            m5 = m4 & (tt > tr) & (tt < sb)
            s[m5] = sa + (tt[m5] - tr) * (sb - sa) / (sb - tr)
            ds[m5] = (sb - sa) / (sb - tr)  # at rest: no motion whatever the rate
            m6 = tt >= sb
            s[m6] = tt[m6]
            ds[m6] = 1.0
        return s, ds

    def late_times(self, s: np.ndarray) -> np.ndarray:
        """The new times at which the group's clocks read the old times ``s``, for ``s`` in
        the late phase and the catch-up (where every drone of the group has one clock:
        ``s + lag``, then the catch-up's line); ``s`` outside that (the ramps, the hold, after
        the catch-up) is left out."""
        s = np.asarray(s, dtype=np.float64)
        s = s[s > self.t0 + float(self.tau.max())]  # every drone's clock past its start ramp
        if self.rest is None:
            return s + self.lag
        sa, sb = self.rest
        tr = sa + self.lag
        late = s[s <= sa] + self.lag
        up = s[(s > sa) & (s < sb)]
        return np.concatenate([late, tr + (up - sa) * (sb - tr) / (sb - sa)])

    def times(self, old: np.ndarray) -> list[float]:
        """The new show's breakpoints for the law: samples every WARP_SPACING s over the
        braking and the start (every tau[k] is a multiple of it, so each phase's end is a
        sample), the old sample times moved by the lag (so that the late curve is the old
        cubic pieces themselves) and the ends of the catch-up."""
        t0, lag = self.t0, self.lag
        k = round(float(self.tau.max()) / WARP_SPACING)
        ramp = t0 + WARP_SPACING * np.arange(k + 1)
        out = ramp.tolist() + (ramp + lag).tolist()
        # where a drone's clock crosses an old sample inside its ramps (its path's acceleration
        # jumps there): a sample, so that no new piece straddles it. Braking: s = t0 + u -
        # u^2 / (2 tau) for s - t0 in [0, tau / 2]; the start: s = t0 + tau / 2 + w^2 / (2 tau)
        # for s - t0 in [tau / 2, tau]
        tau = self.tau[None, :]
        d = (old - t0)[:, None]
        brake = (d > 0) & (d < tau / 2)
        u = tau * (1.0 - np.sqrt(np.clip(1.0 - 2.0 * d / tau, 0.0, None)))
        out += (t0 + u[brake]).tolist()
        start = (d > tau / 2) & (d < tau)
        w = np.sqrt(np.clip(2.0 * tau * (d - tau / 2), 0.0, None))
        out += (t0 + lag + w[start]).tolist()
        s_end = t0 + float(self.tau.min())  # the old clock when a late phase begins
        last = np.inf if self.rest is None else self.rest[0]
        late = old[(old > s_end) & (old <= last)] + lag
        out += late.tolist()
        if self.rest is not None:
            out += [self.rest[0] + lag, self.rest[1]]
        return out


def common_rest(show: TimedShow, group: np.ndarray, after: float, length: float):
    """The first interval (s_a, s_b) of the old clock, s_a >= ``after`` and s_b - s_a >
    ``length``, in which every drone of ``group`` is at rest (two samples with the same
    position and zero velocity at both); None if there is none."""
    times = show.times
    P = show.positions[:, group]
    V = show.curve_velocities()[:, group]
    still = (np.abs(P[1:] - P[:-1]).max(axis=(1, 2)) == 0) & (np.abs(V[1:]).max(axis=(1, 2)) == 0)
    still &= np.abs(V[:-1]).max(axis=(1, 2)) == 0
    k = 0
    m = still.size
    while k < m:
        if not still[k] or times[k] < after:
            k += 1
            continue
        e = k
        while e + 1 < m and still[e + 1]:
            e += 1
        if times[e + 1] - times[k] > length:
            return float(times[k]), float(times[e + 1])
        k = e + 1
    return None


# --- building the new show -----------------------------------------------------------------


class _Builder:
    """The old show, the changes, and the new show's arrays on the merged sample times."""

    def __init__(self, show: TimedShow, at: float, obstacles, limits: Limits):
        self.show = show
        self.v_old = show.curve_velocities()
        self.at = at
        self.limits = limits
        self.need = float(limits.min_distance) + MARGIN
        # a moving solid as the standing prisms it sweeps (conservative; the check sees it move)
        self.obs = swept(ObstacleArrays.of(obstacles if obstacles is not None else []))
        self.lost: int = -1
        self.lost_motion: Phases | None = None
        self.spare: int = -1
        self.join: float = at
        self.steps: list[Step] = []
        self.warp: Warp | None = None
        self.shift: np.ndarray | None = None  # the lost drone's level move before its descent
        self.end = float(show.duration)
        # the old curve at the times asked for so far (sorted), computed once per time
        self._ct = np.zeros(0)
        self._cr = np.zeros(0, dtype=np.int64)  # the row of each time in the store

        self._cp = np.zeros((0, show.n_drones, 3))
        self._cv = np.zeros((0, show.n_drones, 3))

    def grid(self) -> np.ndarray:
        """The new sample times: the old ones, T, every change's breakpoints; a breakpoint
        within MIN_PIECE of a time already there is dropped (the change is exact only at its
        own breakpoints; the check judges what is built)."""
        old = self.show.times
        new = [self.at]
        if self.lost_motion is not None:
            new += self.lost_motion.t.tolist()
        if self.spare >= 0:
            new.append(self.join)
        for s in self.steps:
            new += s.times()
        if self.warp is not None:  # its samples give way to every exact breakpoint
            exact = np.sort(np.concatenate([old, np.array(new)]))
            w = np.array(self.warp.times(old))
            k = np.clip(np.searchsorted(exact, w), 1, exact.size - 1)
            gap = np.minimum(np.abs(w - exact[k - 1]), np.abs(exact[k] - w))
            new += w[gap >= MIN_PIECE].tolist()
        new_arr = np.array([t for t in new if self.at <= t], dtype=np.float64)

        self.end = max(float(old[-1]), float(new_arr.max()) if new_arr.size else 0.0)
        base = old[old < self.at]
        rest = np.unique(np.concatenate([old[old >= self.at], new_arr]))
        keep = [rest[0]]
        for t in rest[1:]:
            if t - keep[-1] >= MIN_PIECE:
                keep.append(t)
            elif t in old:  # an old sample wins over a new breakpoint
                keep[-1] = t
        return np.concatenate([base, np.array(keep)])

    def build(self, times: np.ndarray | None = None, cols: np.ndarray | None = None):
        """(times, P, V) of the new show; of the drones ``cols`` only (in that order) if
        given."""
        times = self.grid() if times is None else times
        show = self.show
        n = show.n_drones
        sel = np.arange(n) if cols is None else np.asarray(cols)
        col = np.full(n, -1)  # a drone's column in the result, -1 if absent
        col[sel] = np.arange(sel.size)
        k_before = int(np.searchsorted(times, self.at, side="left"))
        after = times[k_before:]
        p_a, v_a = self._old_states(after, None if cols is None else sel)
        lost, spare = int(col[self.lost]), (int(col[self.spare]) if self.spare >= 0 else -1)
        if spare >= 0:  # the spare inherits the lost drone's old curve
            p_lost, v_lost = self._old_states(after, np.array([self.lost]))
            p_lost, v_lost = p_lost[:, 0], v_lost[:, 0]
        if self.warp is not None:  # the group's old paths on its own clock
            g = self.warp.group
            inside = col[g] >= 0
            if inside.any():
                sig, dsig = self.warp.clock(after)  # (k, g)
                pw, vw = _old_paths(show, sig[:, inside], g[inside], self.v_old)
                p_a[:, col[g[inside]]] = pw
                v_a[:, col[g[inside]]] = vw * dsig[:, inside, None]
        if self.lost_motion is not None and lost >= 0:
            p_a[:, lost], v_a[:, lost] = self.lost_motion.state(after)
        if spare >= 0:
            pre = after < self.join
            ps, vs = self._spare_path(after[pre])
            p_a[pre, spare], v_a[pre, spare] = ps, vs
            p_a[~pre, spare], v_a[~pre, spare] = p_lost[~pre], v_lost[~pre]
        for s in self.steps:
            if col[s.drone] < 0:
                continue
            w, dw = s.weight(after)
            p_a[:, col[s.drone]] += w[:, None] * s.offset
            v_a[:, col[s.drone]] += dw[:, None] * s.offset
        if cols is None:
            P = np.concatenate([show.positions[:k_before], p_a])
            V = np.concatenate([self.v_old[:k_before], v_a])
        else:
            P = np.concatenate([show.positions[:k_before, sel], p_a])
            V = np.concatenate([self.v_old[:k_before, sel], v_a])
        return times, P, V

    def _old_states(
        self, after: np.ndarray, cols: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Every drone's old curve at the times ``after`` (copies; computed once per time):
        the old samples themselves at old times, held after the old show's end."""
        j = np.searchsorted(self._ct, after)
        known = np.zeros(after.size, dtype=bool)
        if self._ct.size:
            known = (j < self._ct.size) & (self._ct[np.minimum(j, self._ct.size - 1)] == after)
        if not known.all():
            show, old = self.show, self.show.times
            tm = np.unique(after[~known])
            p, v = curve_state(show, tm, self.v_old)
            past = tm > old[-1]  # after the old show's end: held where it ended
            p[past] = show.positions[-1]
            v[past] = 0.0
            idx = np.searchsorted(old, tm)
            hit = (idx < old.size) & (old[np.minimum(idx, old.size - 1)] == tm)
            p[hit] = show.positions[idx[hit]]  # exact old samples at the old times
            v[hit] = self.v_old[idx[hit]]
            m = self._cr.size
            if m + tm.size > self._cp.shape[0]:  # grow the store (amortised doubling)
                cap = max(2 * self._cp.shape[0], m + tm.size, 64)
                grow = np.zeros((cap - self._cp.shape[0], *self._cp.shape[1:]))
                self._cp = np.concatenate([self._cp, grow])
                self._cv = np.concatenate([self._cv, grow])
            self._cp[m : m + tm.size] = p
            self._cv[m : m + tm.size] = v
            ct = np.concatenate([self._ct, tm])
            order = np.argsort(ct, kind="stable")
            self._ct = ct[order]
            self._cr = np.concatenate([self._cr, m + np.arange(tm.size)])[order]
            j = np.searchsorted(self._ct, after)
        rows = self._cr[j]
        if cols is None:
            return self._cp[rows], self._cv[rows]
        return self._cp[np.ix_(rows, cols)], self._cv[np.ix_(rows, cols)]

    def _spare_path(self, t: np.ndarray):
        """The spare's cubic from its state at T to the lost drone's old state at the join."""
        pa, va, pb, vb = self.spare_ends
        h = self.join - self.at
        u = ((t - self.at) / h)[:, None]
        return (
            curve.hermite(pa, pb, va, vb, h, u),
            curve.hermite_velocity(pa, pb, va, vb, h, u),
        )

    def set_spare(self, spare: int, join: float) -> None:
        self.spare, self.join = spare, join
        p, v = curve_state(self.show, np.array([self.at, join]), self.v_old)
        self.spare_ends = (p[0, spare], v[0, spare], p[1, self.lost], v[1, self.lost])


# --- the conflict search -------------------------------------------------------------------


def conflicts(
    times,
    P,
    V,
    changed: np.ndarray,
    t_from: float,
    need: float,
    t_to: float | None = None,
    windows: dict[int, tuple[float, float | None]] | None = None,
) -> np.ndarray:
    """Pieces after ``t_from`` (and up to ``t_to``) on which a drone comes closer than
    ``need`` to a ``changed`` drone: each piece cut in SUB sub-pieces, on each the closest
    approach of the chord of the two drones' relative motion less the curve's deviation from
    it (``(h / SUB)^2 / 8`` times the sum of the largest accelerations: a lower bound, as in
    :func:`skyform.safety.check.check_show`).

    Candidates: per piece, the drones whose Bézier boxes come within ``need`` of the changed
    drone's box (the piece lies in the hull of its control points). ``windows`` limits a
    changed drone's search to the span where its curve is not the old one (two drones on their
    old curves are as the old show had them). Returns (c, 5) rows:
    changed drone, other drone, start of the first and end of the last close sub-piece [s],
    the smallest chord distance [m]."""
    s0 = max(int(np.searchsorted(times, t_from, side="right")) - 1, 0)
    s1 = times.size if t_to is None else min(int(np.searchsorted(times, t_to)) + 1, times.size)
    pa, pb, va, vb = P[s0 : s1 - 1], P[s0 + 1 : s1], V[s0 : s1 - 1], V[s0 + 1 : s1]
    h = np.diff(times[s0:s1])[:, None, None]
    b1, b2 = curve.bezier_controls(pa, pb, va, vb, h)
    lo = np.minimum(np.minimum(pa, pb), np.minimum(b1, b2))
    hi = np.maximum(np.maximum(pa, pb), np.maximum(b1, b2))

    def acc(s, j):  # the largest acceleration on the pieces s of drones j (at an end)
        a0, a1 = curve.end_accelerations(pa[s, j], pb[s, j], va[s, j], vb[s, j], h[s, 0])
        return np.maximum(curve.norm(a0), curve.norm(a1))

    rows = []
    u = (np.arange(SUB + 1) / SUB)[None, :, None]
    starts = times[s0 : s1 - 1]
    for c in changed.tolist():
        k0, k1 = 0, starts.size
        if windows is not None and c in windows:
            w0, w1 = windows[c]
            k0 = max(int(np.searchsorted(starts, w0, side="right")) - 1, 0)
            if w1 is not None:
                k1 = min(int(np.searchsorted(starts, w1)), starts.size)
        if k1 <= k0:
            continue
        gap = np.maximum(lo[k0:k1] - hi[k0:k1, c : c + 1], lo[k0:k1, c : c + 1] - hi[k0:k1])
        gap = np.maximum(np.maximum(gap[..., 0], gap[..., 1]), gap[..., 2])  # (S, n)
        gap[:, c] = np.inf
        ss, jj = np.nonzero(gap < need)
        if ss.size == 0:
            continue
        ss = ss + k0
        hh = h[ss, 0, 0][:, None, None]
        pj = curve.hermite(pa[ss, jj][:, None], pb[ss, jj][:, None], va[ss, jj][:, None],
                           vb[ss, jj][:, None], hh, u)  # fmt: skip
        pc = curve.hermite(pa[ss, c][:, None], pb[ss, c][:, None], va[ss, c][:, None],
                           vb[ss, c][:, None], hh, u)  # fmt: skip
        rel = pj - pc  # (q, SUB + 1, 3)
        # per sub-piece: the chord's closest approach less the curve's deviation from it
        d = curve.closest_approach(rel[:, :-1], rel[:, 1:])  # (q, SUB)
        err = (hh[:, 0, 0] / SUB) ** 2 / 8.0 * (acc(ss, jj) + acc(ss, np.full_like(jj, c)))

        close = d - err[:, None] < need
        anyc = close.any(axis=1)
        if not anyc.any():
            continue
        tt = times[s0 + ss][:, None] + hh[:, 0] * u[0, :, 0][None, :]
        first = np.where(close, tt[:, :-1], np.inf).min(axis=1)
        last = np.where(close, tt[:, 1:], -np.inf).max(axis=1)
        q = np.nonzero(anyc)[0]
        rows.append(np.column_stack([np.full(q.size, c), jj[q], first[q], last[q],
                                     d[q].min(axis=1)]))  # fmt: skip
    if not rows:
        return np.zeros((0, 5))
    r = np.concatenate(rows)
    # one row per (changed, other): the union of its windows
    key = r[:, 0] * (P.shape[1] + 1) + r[:, 1]
    out = []
    for k in np.unique(key):
        m = r[key == k]
        out.append([m[0, 0], m[0, 1], m[:, 2].min(), m[:, 3].max(), m[:, 4].min()])
    return np.array(out)


# --- the re-plan -----------------------------------------------------------------------------


def lit_at(show: TimedShow, t: float) -> np.ndarray:
    """(n,) bool: the drone's light is on (not black) at ``t``."""
    if show.lights is None:
        return np.array([c.lower() != "#000000" for c in show.colors])
    return colors_at(show, [t])[0].astype(np.int64).sum(axis=1) > 0


def dark_after(show: TimedShow, t: float) -> np.ndarray:
    """(n,) bool: the drone is dark from ``t`` to the end (every keyframe after and at t)."""
    lit = lit_at(show, t)
    if show.lights is None:
        return ~lit
    later = show.lights.times > t
    on_later = (show.lights.colors[later].astype(np.int64).sum(axis=2) > 0).any(axis=0)
    return ~lit & ~on_later


def replan(
    show: TimedShow,
    obstacles,
    limits: Limits,
    lost: str,
    at: float,
    spare: str | None = None,
    mode: str = "descend",
) -> Replan:
    """The show re-planned around the drone ``lost`` lost at ``at`` (module docstring).

    Raises
    ------
    ReplanInputError
        An unknown drone, a time outside the flight, a spare that is lit at ``at`` (or is the
        lost drone), an unknown mode.
    """
    t_start = _time.perf_counter()
    names = list(show.names)
    if mode not in MODES:
        raise ReplanInputError(f"--lost-mode: must be 'descend' or 'hover', got {mode!r}")
    if lost not in names:
        raise ReplanInputError(f"--lost: no drone {lost!r} in the show ({_some(names)})")
    if not (isinstance(at, int | float) and math.isfinite(at) and 0 <= at < show.duration):
        raise ReplanInputError(
            f"--at: must be within the flight, 0 <= T < {show.duration:g} s, got {at!r}"
        )
    li = names.index(lost)
    lit = lit_at(show, float(at))
    si = -1
    rule = "none"
    if spare is not None:
        if spare not in names:
            raise ReplanInputError(f"--spare: no drone {spare!r} in the show ({_some(names)})")
        si = names.index(spare)
        if si == li:
            raise ReplanInputError(f"--spare: {spare} is the lost drone")
        if lit[si]:
            raise ReplanInputError(
                f"--spare: {spare} is lit at t = {at:g} s (a spare must be dark then)"
            )
        rule = "named"
    # T on an old sample when within MIN_PIECE of one (no piece shorter than that)
    T = float(at)
    near = np.abs(show.times - T)
    if near.min() < MIN_PIECE:
        T = float(show.times[int(np.argmin(near))])
    b = _Builder(show, T, obstacles, limits)
    b.lost = li
    p0, v0 = curve_state(show, np.array([T]), b.v_old)
    b.lost_motion = brake_and_descend(p0[0, li], v0[0, li], T, limits, mode)
    if mode == "descend":  # a column below the stop point that meets a solid: move it
        b.shift = descent_shift(b.lost_motion.p[1], b.obs, limits)
        b.lost_motion = brake_and_descend(p0[0, li], v0[0, li], T, limits, mode, shift=b.shift)
    info: dict = {"lost": lost, "at_s": round(T, 6), "mode": mode}
    # the spare
    candidates = [si] if si >= 0 else []
    if si < 0:
        # dark at T; those dark to the end first (a drone lit later has a role of its own,
        # which it then leaves), each group nearest first
        dark = np.nonzero(~lit)[0]
        dark = dark[dark != li]
        if dark.size:
            d = np.linalg.norm(p0[0, dark] - p0[0, li], axis=1)
            later = ~dark_after(show, T)[dark]
            candidates = dark[np.lexsort((d, later))][:DARK_TRIES].tolist()
    chosen = -1
    for c in candidates:
        join = _join_time(b, c)
        if join is not None:
            b.set_spare(c, join)
            chosen = c
            break
    if chosen >= 0:
        rule = "named" if si >= 0 else "dark"
    elif si >= 0:
        rule = "named, no safe way to join found"
    else:
        rule = "none" if not candidates else "no dark drone could join safely"
    # side-steps, and a descent delay when the drones below have no time for them
    start = (p0[0, li], v0[0, li])
    ok, delay, failed, worst, late = _settle(b, start, mode)
    # the followers' time law: the drones no step cleared, whose conflict begins too soon
    # for a step, slow down along their paths
    soon = float(b.lost_motion.t[1]) + 2.0 * ramp_seconds(b.need, limits)
    seeds = {j for j, t0 in failed.items() if t0 < soon}
    if not ok and seeds:
        best: tuple[float, list[Step], Phases | None, float, Warp | None] = (
            worst,
            b.steps,
            b.lost_motion,
            delay,
            None,
        )
        # the steps alone wanted a delay: the slowed attempts start with one ramp of it
        first = ramp_seconds(b.need, limits) if late and mode == "descend" else 0.0
        for hold in WARP_HOLDS:
            b.steps = []
            b.lost_motion = brake_and_descend(start[0], start[1], T, limits, mode, first, b.shift)
            if not _follow(b, seeds, hold):
                break
            ok, delay, _, worst, _ = _settle(b, start, mode, first)
            if ok or worst > best[0]:
                best = (worst, b.steps, b.lost_motion, delay, b.warp)
            if ok or worst >= float(limits.min_distance) + MARGIN / 2:
                break
        _, b.steps, b.lost_motion, delay, b.warp = best

    times, P, V = b.build()
    new = _new_show(show, b, times, P, V)
    compute_s = _time.perf_counter() - t_start
    lm = b.lost_motion
    assert lm is not None  # set above
    speed = float(np.linalg.norm(v0[0, li]))
    amax = float(limits.max_acceleration) * SHARE
    info.update(
        {
            "spare": names[chosen] if chosen >= 0 else None,
            "spare_rule": rule,
            "join_s": round(b.join, 6) if chosen >= 0 else None,
            "brake_s": round(speed / amax, 6),
            "brake_m": round(speed * speed / (2 * amax), 6),
            "stop": [round(float(x), 6) for x in lm.p[1]],
            "descent_delay_s": round(delay, 6) if mode == "descend" else None,
            "descent_moved_m": (
                round(float(np.linalg.norm(b.shift)), 6) if b.shift is not None else None
            ),
            "landed_s": round(float(lm.t[-1]), 6) if mode == "descend" else None,
            "stepped_aside": sorted({names[s.drone] for s in b.steps}),
            "slowed": [names[i] for i in b.warp.group] if b.warp is not None else [],
            "slowed_brake_s": round(float(b.warp.tau.max()), 6) if b.warp is not None else None,
            "slowed_lag_s": round(b.warp.lag, 6) if b.warp is not None else None,
            "slowed_caught_up_s": (
                round(b.warp.end, 6) if b.warp is not None and b.warp.end is not None else None
            ),
            "compute_s": round(compute_s, 4),
        }
    )
    report = check_show(new, obstacles, limits)
    info["check_s"] = round(report.elapsed_s, 4)
    new.info["replan"] = info
    return Replan(new, info, report, compute_s)


def _some(names: list[str]) -> str:
    return f"{len(names)} drones, {names[0]} .. {names[-1]}" if names else "no drones"


def _join_time(b: _Builder, c: int) -> float | None:
    """The earliest join time of spare ``c`` whose cubic keeps the limits and whose path (the
    cubic, then the lost drone's old curve) keeps ``need`` from the lost drone and from the
    other drones; else the one that passes the fewest (at most JOIN_STEPS_ALLOWED) other drones,
    which then step aside; None if none within JOIN_MAX s."""
    show, lim = b.show, b.limits
    T = b.at
    tj = T + JOIN_STEP * np.arange(1, int(JOIN_MAX / JOIN_STEP) + 1)
    tj = tj[tj < show.duration]
    if tj.size == 0:
        return None
    p, v = curve_state(show, np.concatenate([[T], tj]), b.v_old)
    pa, va = np.broadcast_to(p[0, c], (tj.size, 3)), np.broadcast_to(v[0, c], (tj.size, 3))
    pb, vb = p[1:, b.lost], v[1:, b.lost]
    h = (tj - T)[:, None]
    sxy, sz, acc, zmax, zmin = curve.segment_bounds(pa, pb, va, vb, h)
    ok = ((sxy <= lim.max_speed_xy * SHARE) & (sz <= lim.max_speed_z * SHARE)
          & (acc <= lim.max_acceleration * SHARE) & (zmax <= lim.max_altitude)
          & (zmin >= lim.min_altitude))  # fmt: skip
    best: tuple[int, float] | None = None
    cand = np.nonzero(ok)[0]  # JOIN_TRIES of them spread over JOIN_MAX, the earliest first
    cand = cand[:: max(1, math.ceil(cand.size / JOIN_TRIES))][:JOIN_TRIES]
    for k in cand.tolist():
        b.set_spare(c, float(tj[k]))
        if b.obs.m and not _clear_of_solids(b):
            continue
        times, P, V = b.build()
        # on its way: against everyone; from the join on it flies the lost drone's old curve,
        # which only the lost drone's new motion can come near
        pair = [c, b.lost]
        if conflicts(times, P[:, pair], V[:, pair], np.array([0]), T, b.need).shape[0]:
            continue
        rows = conflicts(times, P, V, np.array([c]), T, b.need, b.join)
        if rows.shape[0] == 0:
            return float(tj[k])
        if rows.shape[0] <= JOIN_STEPS_ALLOWED and (best is None or rows.shape[0] < best[0]):
            best = (rows.shape[0], float(tj[k]))  # the others may step aside
    b.spare = -1
    return None if best is None else best[1]


def _clear_of_solids(b: _Builder) -> bool:
    """The spare's cubic keeps ``min_clearance`` plus the margin from every solid at samples
    every 0.25 m (less half that: the clearance is 1-Lipschitz)."""
    h = b.join - b.at
    pa, _, pb, _ = b.spare_ends
    length = float(np.linalg.norm(pb - pa)) + 1.0
    k = max(8, int(length / 0.25) * 2)
    t = b.at + h * np.arange(k + 1) / k
    pts, _ = b._spare_path(t)
    gap = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).max())
    return bool(clearance(pts, b.obs).min() - gap / 2 >= b.limits.min_clearance + MARGIN)


def _settle(
    b: _Builder, start, mode: str, delay: float = 0.0
) -> tuple[bool, float, dict[int, float], float, bool]:
    """Side-steps, and a descent delay (from ``delay``, up to twice more) when a step had no
    time before its conflict after the lost drone stopped. Returns (clear, the delay, the
    drones no step cleared with the start of their conflict, the smallest distance left [m],
    whether the last attempt wanted more delay)."""
    b.lost_motion = brake_and_descend(start[0], start[1], b.at, b.limits, mode, delay, b.shift)
    for attempt in range(3):
        ok, late, failed, worst = _step_aside(b)
        if ok or not late or mode != "descend" or attempt == 2:
            break
        stopped = float(b.lost_motion.t[1])
        if b.warp is None and any(t0 < stopped for t0 in failed.values()):
            break  # a conflict during the braking: no delay helps it, the time law may
        if b.warp is not None and worst >= float(b.limits.min_distance) + MARGIN / 2:
            break  # slowed: what is left keeps min_distance by the bound; the check judges
        b.steps = []
        delay += ramp_seconds(b.need, b.limits)
        b.lost_motion = brake_and_descend(start[0], start[1], b.at, b.limits, mode, delay, b.shift)
    return ok, delay, failed, worst, late


def _brake_seconds(b: _Builder, group: np.ndarray) -> np.ndarray | None:
    """Each drone's shortest braking time tau (a multiple of WARP_SPACING) of a clock it can
    follow: along its path x(sigma) the acceleration is x''(sigma) sigma'^2 + x'(sigma) sigma''
    with sigma' = 1 - u / tau, sigma'' = -1 / tau while braking and sigma' = u / tau, sigma'' =
    1 / tau while starting again (the next stretch of the path); it is evaluated every
    WARP_PROBE s of both (on the old cubic pieces, exactly) and must stay within WARP_SHARE of
    the limit.
    Tried from |v| / a (as fast as the lost drone brakes) up to WARP_TAU_MAX times that; None
    if a drone has none."""
    show = b.show
    times = show.times
    g = group
    a = WARP_SHARE * float(b.limits.max_acceleration)
    _, v0 = curve_state(show, np.array([b.at]), b.v_old)
    speed = curve.norm(v0[0, g])  # (g,)
    tau = np.full(g.size, np.nan)
    k0 = max(1, math.floor(float(speed.min()) / a / WARP_SPACING))
    k1 = max(k0 + 1, math.ceil(WARP_TAU_MAX * float(speed.max()) / a / WARP_SPACING))
    for k in range(k0, k1 + 1):
        todo = np.isnan(tau)
        if not todo.any():
            break
        t = k * WARP_SPACING
        m = np.nonzero(todo & (speed <= a * t * (1 + 1e-9)))[0]
        if m.size == 0:
            continue
        u = np.linspace(0.0, t, math.ceil(t / WARP_PROBE - 1e-9) + 1)  # both ends probed
        # the braking (sigma from T to T + t/2, sigma' 1 -> 0, sigma'' = -1/t) and the start
        # (sigma from T + t/2 to T + t, sigma' 0 -> 1, sigma'' = +1/t): different stretches of
        # the path, both judged
        sig = np.concatenate([b.at + u - u * u / (2 * t), b.at + t / 2 + u * u / (2 * t)])
        ds = np.concatenate([1.0 - u / t, u / t])
        dds = np.concatenate([np.full(u.size, -1.0 / t), np.full(u.size, 1.0 / t)])
        i = np.clip(np.searchsorted(times, sig, side="right") - 1, 0, times.size - 2)
        h = (times[i + 1] - times[i])[:, None, None]
        x = ((sig - times[i])[:, None, None]) / h
        gm = g[m]
        pa, pb = show.positions[i][:, gm], show.positions[i + 1][:, gm]
        va, vb = b.v_old[i][:, gm], b.v_old[i + 1][:, gm]
        a0, a1 = curve.end_accelerations(pa, pb, va, vb, h)
        acc = a0 * (1 - x) + a1 * x  # linear along a cubic piece
        vel = curve.hermite_velocity(pa, pb, va, vb, h, x)
        new = acc * (ds * ds)[:, None, None] + vel * dds[:, None, None]
        ok = curve.norm(new).max(axis=0) <= a
        tau[m[ok]] = t
    if np.isnan(tau).any():
        return None
    return tau


def _follow(b: _Builder, seeds: set[int], hold: float) -> bool:
    """Slow the drones ``seeds`` down (:class:`Warp`: each brakes as fast as its path allows,
    the slowest-braking one holds ``hold`` s, one common lag), and with them every drone a
    slowed one would come within ``need`` of (a cascade, up to WARP_ROUNDS rounds and
    WARP_GROUP_MAX drones). Sets ``b.warp``; False when a drone has no clock it can follow or
    the group grows too large."""
    keep = {b.lost, b.spare} - {-1}
    group = set(seeds) - keep
    for _ in range(WARP_ROUNDS):
        if not group or len(group) > WARP_GROUP_MAX:
            return False
        g = np.array(sorted(group))
        tau = _brake_seconds(b, g)
        if tau is None:
            return False
        lag = float(tau.max()) + hold
        rest = common_rest(b.show, g, b.at + float(tau.max()), lag + WARP_SPACING)
        b.warp = Warp(g, b.at, tau, lag, rest)
        times, P, V = b.build()
        win: dict[int, tuple[float, float | None]] = {int(i): (b.at, b.warp.end) for i in g}
        rows = conflicts(times, P, V, g, b.at, b.need, windows=win)
        new = {int(j) for j in rows[:, 1]} - group - keep
        if not new:
            break
        group |= new
    return True


def _step_aside(b: _Builder) -> tuple[bool, bool, dict[int, float], float]:
    """Side-steps for the drones that come too close to the lost drone or the spare (rounds:
    a drone that stepped aside is itself tested against everyone). Returns (no conflict is
    left, some step needed more time before its conflict than there is after the lost drone
    stopped: a descent delay would give it that time, the drones no step cleared with the
    start of their conflict, the smallest distance of a conflict left [m])."""
    fixed = {b.lost, b.spare} - {-1}
    group = set(b.warp.group.tolist()) if b.warp is not None else set()
    changed = np.array(sorted(fixed | group))
    stepped: dict[int, Step] = {}
    failed: dict[int, float] = {}  # drone -> start of its conflict
    late = False
    stopped = float(b.lost_motion.t[1]) if b.lost_motion is not None else b.at
    landed = float(b.lost_motion.t[-1]) if b.lost_motion is not None else b.at
    windows: dict[int, tuple[float, float | None]] = {c: (b.at, None) for c in fixed}
    if b.warp is not None:  # a slowed drone: where its clock is not the show's
        windows.update({g: (b.at, b.warp.end) for g in group})
    for _ in range(ROUNDS):
        times, P, V = b.build()
        rows = conflicts(times, P, V, changed, b.at, b.need, windows=windows)
        movers = []
        for ci, j, t0, t1, _d in rows.tolist():
            ci, j = int(ci), int(j)
            # the spare and the lost drone: the join time settles it; a drone that stepped
            # aside (or found no step) is not moved twice
            if j in fixed or j in stepped or j in failed:
                continue
            movers.append((j, ci, t0, t1))
        if not movers:
            break
        for j, ci, t0, t1 in movers:
            st, clear = _best_step(b, times, P, V, j, ci, t0, t1)
            if not clear:
                failed.setdefault(j, t0)
                late |= stopped <= t0 < landed  # during the descent: a delay gives it time
            if st is not None:
                stepped[j] = st
                b.steps.append(st)
                windows[j] = (st.t_a, st.t_b)
        changed = np.array(sorted(fixed | group | set(stepped)))
    times, P, V = b.build()
    left = conflicts(times, P, V, changed, b.at, b.need, windows=windows)
    for row in left.tolist():
        failed.setdefault(int(row[1]), row[2])
    worst = float(left[:, 4].min()) if left.shape[0] else np.inf
    return left.shape[0] == 0 and not failed, late, failed, worst


def _best_step(
    b: _Builder, times, P, V, j: int, c: int, t0: float, t1: float
) -> tuple[Step | None, bool]:
    """The shortest side-step of drone ``j`` among DIRECTIONS horizontal ones that keeps
    ``need`` from drone ``c`` over [t0, t1] (sampled every 0.05 s) and, with its ramps, from
    every other drone; and whether it clears them all (if none does: the first within the
    limits, or None)."""
    lim = b.limits
    pad = 0.25
    ts = np.arange(t0 - pad, t1 + pad + 1e-9, 0.05)
    ts = ts[(ts >= b.at) & (ts <= b.end)]
    if ts.size == 0:
        ts = np.array([max(t0, b.at)])
    pos = _positions(times, P, V, ts)
    r = pos[:, j] - pos[:, c]  # (f, 3)
    ang = 2 * np.pi * np.arange(DIRECTIONS) / DIRECTIONS
    u = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(DIRECTIONS)])  # (D, 3)
    if b.warp is not None and j in b.warp.group:  # a slowed drone may also step down or up
        u = np.concatenate([u, [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]])
    ru = r @ u.T  # (f, D)
    rr = np.einsum("ij,ij->i", r, r)[:, None]
    need = b.need + 0.05
    disc = ru * ru - rr + need * need
    amp = np.where(disc > 0, -ru + np.sqrt(np.maximum(disc, 0.0)), 0.0).max(axis=0)  # (D,)
    order = np.argsort(amp, kind="stable")
    tried = order[: DIRECTIONS // 2]
    # the drones a step of j can come near: boxes over the widest window any candidate spans
    reach = float(amp[tried][np.isfinite(amp[tried])].max(initial=0.0))
    span = 2.5 * ramp_seconds(reach, lim, True) + pad
    cols = np.union1d(_near(times, P, V, j, t0 - span, t1 + span, b.need + reach + 0.5), [j, c])
    jc = int(np.searchsorted(cols, j))
    best = None
    for d in order.tolist()[: DIRECTIONS // 2]:
        A = float(amp[d])
        if A <= 0:
            return None, False
        for slow in (1.0, 1.6, 2.5):  # longer ramps where the drone's own motion needs room
            tau = slow * ramp_seconds(A, lim, d >= DIRECTIONS)

            ta, tb_ = t0 - pad - tau, t1 + pad + tau
            early = ta < b.at  # no time for the ramp before the conflict: start it at T, and
            if early:  # the conflict, judged as a whole, decides whether that is enough
                if slow > 1.0:
                    break
                ta = b.at
                st = Step(j, A * u[d], ta, ta + tau, max(t1 + pad, ta + tau),
                          tb_ if tb_ < b.end else None)  # fmt: skip
            else:
                st = Step(j, A * u[d], ta, t0 - pad, t1 + pad, tb_ if tb_ < b.end else None)
            b.steps.append(st)
            tt, PP, VV = b.build(cols=cols)
            b.steps.pop()
            if not _within_limits(tt, PP, VV, jc, ta, lim):
                continue
            rows = conflicts(tt, PP, VV, np.array([jc]), ta, b.need, st.t_b)
            bad = rows[(cols[rows[:, 1].astype(int)] != c) | early] if rows.shape[0] else rows
            if bad.shape[0] == 0:
                return st, True
            if best is None:
                best = st
            break
    return best, False


def _near(times, P, V, j: int, t0: float, t1: float, reach: float) -> np.ndarray:
    """The drones whose curve over [t0, t1] comes within ``reach`` of drone ``j``'s: their
    boxes over the pieces of the span (each piece lies in the hull of its control points)."""
    s0 = max(int(np.searchsorted(times, t0, side="right")) - 1, 0)
    s1 = min(max(int(np.searchsorted(times, t1)), s0 + 1), times.size - 1)
    pa, pb, va, vb = P[s0:s1], P[s0 + 1 : s1 + 1], V[s0:s1], V[s0 + 1 : s1 + 1]
    h = np.diff(times[s0 : s1 + 1])[:, None, None]
    b1, b2 = curve.bezier_controls(pa, pb, va, vb, h)
    lo = np.minimum(np.minimum(pa, pb), np.minimum(b1, b2)).min(axis=0)  # (n, 3)
    hi = np.maximum(np.maximum(pa, pb), np.maximum(b1, b2)).max(axis=0)
    gap = np.maximum(lo - hi[j], lo[j] - hi).max(axis=1)
    return np.nonzero(gap < reach)[0]


def _within_limits(times, P, V, j: int, t_from: float, lim: Limits) -> bool:
    """Drone ``j``'s pieces after ``t_from`` keep the speed and acceleration limits (the
    check's bounds, :func:`skyform.core.curve.segment_bounds`)."""
    s0 = max(int(np.searchsorted(times, t_from, side="right")) - 1, 0)
    h = np.diff(times[s0:])
    sxy, sz, acc, _, _ = curve.segment_bounds(P[s0:-1, j], P[s0 + 1 :, j], V[s0:-1, j],
                                              V[s0 + 1 :, j], h[:, None])  # fmt: skip
    return bool((sxy <= lim.max_speed_xy).all() and (sz <= lim.max_speed_z).all()
                and (acc <= lim.max_acceleration).all())  # fmt: skip


def _old_paths(show: TimedShow, sig: np.ndarray, g: np.ndarray, v_old: np.ndarray):
    """Positions and velocities (k, g, 3) of drones ``g`` on the old curve, drone ``g[m]`` at
    its own old time ``sig[:, m]`` (clipped to the flight)."""
    times = show.times
    sc = np.clip(sig, 0.0, times[-1])
    i = np.clip(np.searchsorted(times, sc, side="right") - 1, 0, times.size - 2)  # (k, g)
    h = (times[i + 1] - times[i])[..., None]
    u = ((sc - times[i])[..., None]) / h
    pa, pb = show.positions[i, g[None, :]], show.positions[i + 1, g[None, :]]
    va, vb = v_old[i, g[None, :]], v_old[i + 1, g[None, :]]
    return curve.hermite(pa, pb, va, vb, h, u), curve.hermite_velocity(pa, pb, va, vb, h, u)


def _positions(times, P, V, t: np.ndarray) -> np.ndarray:
    """Positions (k, n, 3) of the curve (times, P, V) at ``t``."""
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
    h = (times[i + 1] - times[i])[:, None, None]
    u = ((t - times[i])[:, None, None]) / h
    return curve.hermite(P[i], P[i + 1], V[i], V[i + 1], h, np.clip(u, 0.0, 1.0))


def _warped_lights(probe: TimedShow, w: Warp, lt, cols, T: float, end: float):
    """The keyframes with the group of ``w`` lit as its clocks read the old show: drone k
    shows at t the old colour at sigma_k(t) (the same points, the same colours, a new timing).
    Keyframes are added where a clock reads an old keyframe (the late phase and the catch-up:
    one clock for the group) and at the ramps' samples; between them the fade is linear."""
    assert probe.lights is not None
    kt = probe.lights.times
    ramp = w.t0 + WARP_SPACING * np.arange(round(float(w.tau.max()) / WARP_SPACING) + 1)
    add = [ramp, ramp + w.lag, w.late_times(kt)]
    if w.rest is not None:
        add.append(np.array([w.rest[0] + w.lag, w.rest[1]]))
    new = np.concatenate(add)
    new = new[(new >= T) & (new <= end)]
    lt2 = np.unique(np.concatenate([lt, new]))
    keep = np.searchsorted(lt, lt2)
    at_old = (keep < lt.size) & (lt[np.minimum(keep, lt.size - 1)] == lt2)
    cols2 = colors_at(probe, lt2)
    cols2[at_old] = cols[keep[at_old]]  # the keyframes already built (and those before T)
    later = lt2 >= T
    sig, _ = w.clock(lt2[later])
    cols2[np.ix_(later, w.group)] = colors_along(probe, sig, w.group)
    return lt2, cols2, cols2.copy()


def _new_show(show: TimedShow, b: _Builder, times, P, V) -> TimedShow:
    """The new TimedShow: samples, lights (the lost drone dark from T, the spare dark until it
    joins and then the lost drone's lights), segments as before."""
    T = b.at
    li = show.lights if show.lights is not None else Lights.constant(show.colors)
    probe = show.with_(lights=li)
    kt = li.times
    extra = [T, T + LIGHT_SWITCH]
    if b.spare >= 0:
        extra += [max(b.join - LIGHT_SWITCH, T + 2 * LIGHT_SWITCH), b.join]
    lt = np.unique(np.concatenate([kt, np.array(extra)]))
    lt = lt[lt <= times[-1]]
    before = lt < T
    cols = colors_at(probe, lt)
    cols[before] = li.colors[np.searchsorted(kt, lt[before])]
    old_at = cols.copy()
    if b.warp is not None:  # the slowed drones' lights on their own clocks
        lt, cols, old_at = _warped_lights(probe, b.warp, lt, cols, T, float(times[-1]))
    off = lt >= T + LIGHT_SWITCH - 1e-12
    cols[off, b.lost] = 0
    if b.spare >= 0:
        cols[off & (lt < b.join), b.spare] = 0
        cols[lt >= b.join, b.spare] = old_at[lt >= b.join, b.lost]
    return TimedShow(
        times=times,
        positions=P,
        names=show.names,
        colors=show.colors,
        duration=float(times[-1]),
        velocities=V,
        info=dict(show.info),
        lights=Lights(lt, cols),
        segments=show.segments,
    )
