"""A show's phases met by its moving solids on the show's clock (docs/method.md, "Moving solids
in shows").

The straight legs, the layers, the spares and the planner of a show avoid the solids that stand
still. The solids that move, or are there only for a while, are met when the show is timed:
once every phase (the takeoff climb, each leg of each transition, the landing) is timed rest to
rest, its start on the flown clock is known (the phases and holds before it, and the firmware's
start: a ground wait, the takeoff flown ``k`` times slower, :func:`skyform.flight.firmware.
flown_time`), so every drone's flown curve is judged against every moving solid **at the same
instant** (:func:`skyform.safety.moving.moving_clearance`, a lower bound in continuous time).

A phase whose bound is below ``min_clearance + MARGIN`` waits: every drone stays at rest where
the previous phase ended (the hold made longer; before the takeoff, on the ground) for the
smallest wait on a grid of ``WAIT_STEP`` seconds after which both the wait (the drones at rest,
judged against the moving solids the same way) and the phase flown after it keep the margin.
After the last breakpoint of every motion (its last point, its window's end) each solid stands
still or is gone, so a later start changes nothing: the grid ends there. A phase that clears at
no wait of the grid is flown at the wait that kept it furthest from the solid, and reported as
not clear (``check`` then fails, and says where).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skyform.core import curve
from skyform.core.timed import TimedShow
from skyform.geometry.obstacles import ObstacleArrays
from skyform.safety.moving import moving_clearance

MARGIN = 0.25  # [m] kept beyond min_clearance: the export's fit (5 cm by default) and rounding
WAIT_STEP = 0.5  # [s] the grid of waits tried before a phase


@dataclass(frozen=True)
class FlownClock:
    """Show time -> the flown (exported) clock, the moving solids' clock: the firmware's start
    (``wait`` [s] on the ground, then show times up to ``t1`` [s] flown ``k`` times slower,
    later ones shifted) or, with ``k = 1, wait = 0``, the show's own times."""

    k: float = 1.0
    wait: float = 0.0
    t1: float = math.inf

    def __call__(self, t) -> np.ndarray:
        from skyform.flight.firmware import flown_time

        t = np.asarray(t, dtype=np.float64)
        return (
            flown_time(t, self.t1, self.k, self.wait)
            if self.t1 < math.inf
            else (self.wait + self.k * t)
        )


def last_breakpoint(obs: ObstacleArrays) -> float:
    """The latest time [s] at which a moving solid's position or presence changes (-inf if
    none): after it every solid stands still or is gone."""
    out = -math.inf
    for mo in obs.motions:
        if mo is not None and mo.breakpoints().size:
            out = max(out, float(mo.breakpoints().max()))
    return out


def curve_clearance(times, positions, velocities, obs: ObstacleArrays, need: float):
    """The smallest clearance lower bound of a flown curve (samples ``times`` (k,) on the flown
    clock, ``positions`` and ``velocities`` (k, n, 3)) from the moving solids of ``obs``:
    (bound [m], drone, obstacle, time [s]); bounds below ``need`` are refined until tight."""
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    v = np.asarray(velocities, dtype=np.float64)
    h = np.diff(t)[:, None, None]
    acc = curve.segment_bounds(p[:-1], p[1:], v[:-1], v[1:], h)[2]
    _, best = moving_clearance(t, p, v, acc, obs, need, need)
    return best


def rest_clearance(point: np.ndarray, t0: float, t1: float, obs: ObstacleArrays, need: float):
    """:func:`curve_clearance` of every drone at rest at ``point`` (n, 3) from ``t0`` to ``t1``
    on the flown clock."""
    if not t1 > t0:
        return (math.inf, -1, -1, t0)
    p = np.repeat(np.asarray(point, dtype=np.float64)[None], 2, axis=0)
    return curve_clearance(np.array([t0, t1]), p, np.zeros_like(p), obs, need)


def schedule(shows: list[TimedShow], holds: list[float], obs: ObstacleArrays, limits,
             firmware: bool = True) -> tuple[list[float], list[dict], FlownClock]:  # fmt: skip
    """The wait [s] before each phase of ``shows`` (each timed from 0, rest to rest; ``holds[c]``
    the hold after phase c, the first phase the takeoff from the ground), so that each phase
    and each rest keeps ``min_clearance + MARGIN`` from the moving solids of ``obs`` on the flown
    clock (the firmware's start if ``firmware``). Returns (waits, one record per phase: its wait,
    its start on the flown clock, its smallest clearance bound from a moving solid and whether
    it keeps the margin, the flown clock)."""
    from skyform.flight.firmware import GROUND_WAIT, slowdown

    need = float(limits.min_clearance) + MARGIN
    k, gw = (slowdown(limits), GROUND_WAIT) if firmware else (1.0, 0.0)
    clock = FlownClock(k, gw)
    t_last = last_breakpoint(obs)
    waits: list[float] = []
    out: list[dict] = []
    end = 0.0  # show time at which the previous phase ended (its hold not included)
    for c, sh in enumerate(shows):
        rest0 = end + (holds[c - 1] if c else 0.0)  # the phase's earliest start
        # a wait before the takeoff or the first transition lies in the takeoff segment (the
        # takeoff record's hold), which the firmware flies k times slower: its end t1 is
        # known once the first transition's wait is
        slow = k if c <= 1 else 1.0

        def clock_for(w: float, c=c, rest0=rest0, after=clock) -> FlownClock:
            if c == 0:
                return FlownClock(k, gw)
            return FlownClock(k, gw, rest0 + w) if c == 1 else after

        # the waits to try: up to the start at the last breakpoint (nothing changes after it)
        span = (t_last - float(clock_for(0.0)(rest0))) / slow
        grid = np.arange(0.0, span, WAIT_STEP) if span > 0 else np.zeros(0)
        grid = np.append(grid, max(span, 0.0))
        v = sh.curve_velocities()
        best: tuple[float, float, tuple] | None = None  # (bound, wait, where)
        rest_hit = False  # the search stopped where the drones at rest meet a solid
        for w in grid.tolist():
            cw = clock_for(w)
            if c:  # the drones wait where the previous phase ended (on the ground: homes are
                # clear of every moving solid at every time, checked when the show is built)
                r = rest_clearance(shows[c - 1].positions[-1], float(cw(end)),
                                   float(cw(rest0 + w)), obs, need)  # fmt: skip
                if r[0] < need:  # a longer wait only adds time at rest there
                    if best is None:
                        best = (r[0], w, r[1:])
                    rest_hit = True
                    break
            t = float(cw(rest0 + w)) + (k if c == 0 else 1.0) * np.asarray(sh.times)
            vel = v / k if c == 0 else v
            b = curve_clearance(t, sh.positions, vel, obs, need)
            if best is None or b[0] > best[0]:
                best = (b[0], w, b[1:])
            if b[0] >= need:
                best = (b[0], w, b[1:])
                break
        assert best is not None
        bound, w, where = best
        waits.append(float(w))
        start = rest0 + w
        clock = clock_for(w)
        out.append(
            {
                "phase": c,
                "wait_s": round(float(w), 3),
                "start_s": round(float(clock(start)), 3),
                "end_s": round(float(clock(start + float(sh.duration))), 3),
                "min_clearance_m": None if not math.isfinite(bound) else round(float(bound), 3),
                "drone": int(where[0]) if math.isfinite(bound) else None,
                "obstacle": int(where[1]) if math.isfinite(bound) else None,
                "clear": bool(bound >= need),
                "rest_hit": rest_hit and not bound >= need,
            }
        )
        end = start + float(sh.duration)
    if len(shows) == 1:
        clock = FlownClock(k, gw, end)
    return waits, out, clock


def stopped_solids(obstacles, t_last: float) -> list[dict]:
    """The file's moving obstacles (ObstacleSpec) as they stand after ``t_last`` [s], the last
    breakpoint of every motion: standing obstacle dicts at the end of their paths, without the
    ones whose window has closed by then."""
    out = []
    for o in obstacles:
        if o.motion is None and o.active is None:
            continue
        if o.active is not None and not o.active[1] > t_last:
            continue  # gone for good
        d = o.model_dump(exclude_none=True)
        d.pop("active", None)
        mo = d.pop("motion", None)
        if mo is not None:
            (_, x0, y0), (_, x1, y1) = mo["path"][0], mo["path"][-1]
            if o.type == "prism":
                d["vertices"] = [[vx + x1 - x0, vy + y1 - y0] for vx, vy in d["vertices"]]
            else:
                d["x"], d["y"] = x1, y1
        out.append(d)
    return out
