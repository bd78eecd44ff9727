"""Timing a planned show, its lights and segments, and the worst moment of each scene.

Each moving phase (takeoff climb, every transition, landing) is timed rest to rest under the
show's limits (``time_frames``); the phases are joined with the holds (``concat``). Planned
phases (the planner's frames zig-zag at its step) are smoothed first, never closer than the raw
plan; straight lines are timed as they are (the common progress keeps them synchronised).

Lights: every phase record carries each drone's colour during its scene. The transition into a
scene fades from the previous colours to the scene's (a keyframe at its start and one at its
end), the hold keeps them, so ``TimedShow.lights`` is (keyframe times (K,), colours (K, n, 3)).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import KDTree

from skyform.core.timed import Lights, TimedShow, concat
from skyform.flight.profile import time_frames
from skyform.flight.smooth import smooth_frames
from skyform.geometry.neighbours import closest_pair_series
from skyform.geometry.obstacles import clearance


def _rgb(colors: list[str]) -> np.ndarray:
    return np.array(
        [[int(c[1:3], 16), int(c[3:5], 16), int(c[5:7], 16)] for c in colors], dtype=np.uint8
    )


def _phases(records: list[dict]):
    """(record index, f0, f1, smooth, timed_dt) of each moving phase in order; ``timed_dt`` is
    the sample spacing of a leg already timed by the planner (show.straight), else None."""
    out = []
    for k, r in enumerate(records):
        timed = r.get("timed_dt")
        planned = not str(r.get("transition", "straight")).startswith("straight")
        planned = planned and timed is None
        legs = r.get("legs") or [r["frames"]]
        for j, (f0, f1) in enumerate(legs):
            # a landing's last leg is the vertical descent (straight whatever came before)
            smooth = planned and not (r["kind"] == "landing" and j == len(legs) - 1 and j > 0)
            out.append((k, f0, f1, smooth, float(timed) if timed is not None and j == 0 else None))
    return out


def pretimed(frames: np.ndarray, dt: float, names, colors) -> TimedShow:
    """A leg the planner timed itself: ``frames`` (k, n, 3) are samples ``dt`` [s] apart, one
    quadratic per block of two intervals (show.straight), velocities recovered exactly."""
    from skyform.show.straight import block_velocities

    times = np.arange(frames.shape[0], dtype=np.float64) * dt
    return TimedShow(
        times=times,
        positions=np.asarray(frames, dtype=np.float64),
        names=tuple(names),
        colors=tuple(colors),
        duration=float(times[-1]),
        velocities=block_velocities(frames, dt),
        info={"pretimed_dt": dt},
    )


def time_show(result, limits=None, rate_hz: float = 5.0, progress=None,
              firmware: bool = True) -> TimedShow:  # fmt: skip
    """Time a show's PlanResult (``result.scenes`` set) into one TimedShow (with lights and
    segments).

    With moving solids (``result.setup.obstacles`` carries their motions) each phase may wait
    before it starts, at rest where the previous one ended, until it keeps clear of them at the
    same instant (:func:`skyform.show.moving.schedule`) on the flown clock: the firmware's start
    (:func:`skyform.flight.firmware.firmware_start`, a ground wait and a slower takeoff) if
    ``firmware``, which the pipeline applies when the show starts on the ground."""
    lim = limits if limits is not None else result.scenario.limits
    traj = np.asarray(result.trajectory, dtype=np.float64)
    records = result.scenes
    prm = result.params
    setup = result.setup
    shows, holds, owner = [], [], []
    phases = _phases(records)
    # the smoothing keeps clear of the standing solids; the moving ones are met on the clock
    still = setup.obstacles
    if still.moving.any():
        still = still.subset(np.nonzero(~still.moving)[0])
    for c, (k, f0, f1, planned, timed_dt) in enumerate(phases):
        if progress is not None:
            progress(c, len(phases))
        frames = traj[f0 : f1 + 1]
        if timed_dt is not None and frames.shape[0] >= 3 and frames.shape[0] % 2 == 1:
            shows.append(pretimed(frames, timed_dt, setup.names, setup.colors))
            last = c + 1 == len(phases) or phases[c + 1][0] != k
            holds.append(float(records[k].get("hold_s", 0.0)) if last else 0.0)
            owner.append(k)
            continue
        if planned:  # the planner's zig-zags, smoothed never closer than the raw frames
            guard = max(prm.rho_rep, 3.0)
            frames, _ = smooth_frames(frames, 1.0 / prm.step, still, 0.02, guard, guard,
                                      vertical_scale=lim.vertical_scale)  # fmt: skip
        sh = time_frames(
            frames, lim, names=setup.names, colors=setup.colors, rate_hz=rate_hz, segment=None
        )
        shows.append(sh)
        last = c + 1 == len(phases) or phases[c + 1][0] != k
        holds.append(float(records[k].get("hold_s", 0.0)) if last else 0.0)
        owner.append(k)
    moving_info = None
    if setup.obstacles.moving.any():
        from skyform.show.moving import schedule

        waits, moving_info, _ = schedule(shows, holds, setup.obstacles, lim, firmware=firmware)
        for c in range(1, len(shows)):
            holds[c - 1] += waits[c]
        if waits[0] > 0:  # the takeoff waits on the ground (a phase at rest, the takeoff's)
            home = np.repeat(np.asarray(shows[0].positions[:1], dtype=np.float64), 2, axis=0)
            rest = TimedShow(times=np.array([0.0, waits[0]]), positions=home,
                             names=tuple(setup.names), colors=tuple(setup.colors),
                             duration=float(waits[0]), velocities=np.zeros_like(home))  # fmt: skip
            shows.insert(0, rest)
            holds.insert(0, 0.0)
            owner.insert(0, owner[0])
        for rec in moving_info:
            k = phases[rec["phase"]][0]
            last_leg = rec["phase"] + 1 == len(phases) or phases[rec["phase"] + 1][0] != k
            rec.update(record=records[k]["name"], record_index=k, last_leg=last_leg)
    whole = concat(shows, holds[:-1])  # the last phase (landing) has no hold after it
    # phase boundaries in time
    t = 0.0
    spans: dict[int, list[float]] = {}
    moving_end: dict[int, float] = {}
    for sh, h, k in zip(shows, holds, owner, strict=True):
        spans.setdefault(k, [t, t])
        t += float(sh.times[-1])
        moving_end[k] = t
        t += h
        spans[k][1] = t
    key_t, key_c = [], []
    prev = _rgb(records[0]["colors"])
    for k, r in enumerate(records):
        t0, t1 = spans[k]
        cols = _rgb(r["colors"])
        key_t += [t0, moving_end[k]]
        key_c += [prev, cols]
        if t1 > moving_end[k]:
            key_t.append(t1)
            key_c.append(cols)
        prev = cols
    kt = np.asarray(key_t)
    kc = np.stack(key_c)
    keep = np.append(np.diff(kt) > 1e-9, True)  # equal times: a jump, keep the later colour
    kt, kc = kt[keep], kc[keep]
    segments = [
        (r["name"], round(spans[k][0], 3), round(spans[k][1], 3)) for k, r in enumerate(records)
    ]
    first = spans[0][1]
    last = spans[len(records) - 1][0]
    segments = [
        ("takeoff", 0.0, round(first, 3)),
        ("show", round(first, 3), round(last, 3)),
        ("landing", round(last, 3), round(whole.duration, 3)),
    ] + [(f"scene:{name}", a, b) for name, a, b in segments[1:-1]]
    info = {
        "show": True,
        "limits": lim.model_dump(),
        "rate_hz": float(rate_hz),
        "phases": len(shows),
        "scenes": scene_figures(records, shows, owner),
    }
    if moving_info is not None:
        info["moving_solids"] = {
            "clear": all(r["clear"] for r in moving_info),
            "waited_s": round(float(sum(r["wait_s"] for r in moving_info)), 3),
            "phases": moving_info,
        }
    return TimedShow(
        times=whole.times,
        positions=whole.positions,
        names=tuple(setup.names),
        colors=tuple(setup.colors),
        duration=whole.duration,
        velocities=whole.velocities,
        info=info,
        lights=Lights(kt, kc),
        segments=tuple(segments),
    )


def scene_figures(records: list[dict], shows: list[TimedShow], owner: list[int]) -> list[dict]:
    """Per phase record: the transition's flown duration (its first leg, or every leg but a
    landing's descent) [s], the record's lower bound, their ratio and how it was flown."""
    dur: dict[int, float] = {}
    total = {k: owner.count(k) for k in set(owner)}
    seen: dict[int, int] = {}
    for sh, k in zip(shows, owner, strict=True):
        seen[k] = seen.get(k, 0) + 1
        if records[k]["kind"] == "landing" and seen[k] == total[k] and total[k] > 1:
            continue  # the vertical descent
        dur[k] = dur.get(k, 0.0) + float(sh.duration)
    out = []
    for k, r in enumerate(records):
        d = round(dur.get(k, 0.0), 3)
        b = r.get("bound_s")
        out.append(
            {
                "name": r["name"],
                "kind": r["kind"],
                "method": r.get("method"),
                "duration_s": d,
                "bound_s": b,
                "ratio": round(d / b, 3) if isinstance(b, int | float) and b > 0 else None,
            }
        )
    return out


def colors_at(show, t) -> np.ndarray:
    """The lights at times ``t``: (k, n, 3) uint8 (linear between keyframes)."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    return colors_along(show, t[:, None], None)


def colors_along(show, s: np.ndarray, drones: np.ndarray | None) -> np.ndarray:
    """The lights of ``drones`` (g,), each at its own times: drone ``drones[m]`` at
    ``s[:, m]`` ((k, g), or (k, 1) for one time per row); (k, g, 3) uint8, linear between
    keyframes. ``drones`` None: every drone, ``s`` of shape (k, 1)."""
    kt, kc = show.lights.times, show.lights.colors
    s = np.asarray(s, dtype=np.float64)
    j = np.clip(np.searchsorted(kt, s, side="right") - 1, 0, kt.size - 1)
    j1 = np.minimum(j + 1, kt.size - 1)
    span = kt[j1] - kt[j]
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(span > 0, (s - kt[j]) / np.where(span > 0, span, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)[..., None]
    if drones is None:  # one time per row: whole rows of keyframes
        a, b = kc[j[:, 0]], kc[j1[:, 0]]
    else:
        a, b = kc[j, drones[None, :]], kc[j1, drones[None, :]]
    return np.round(a * (1 - w) + b * w).astype(np.uint8)


WORST_CELL = 5.0  # [m] the cell grid's side (a sample with no pair this close: a k-d tree)
WORST_CHUNK = 64  # samples per call of the compiled closest pair


def _closest_pairs(pos: np.ndarray, samples: np.ndarray):
    """(sample, distance [m], i, k) of the closest pair at each of ``samples`` of ``pos``
    (F, n, 3): the compiled cell grid (:func:`skyform.geometry.neighbours.closest_pair_series`),
    a k-d tree for a sample with no pair within ``WORST_CELL``."""
    if pos.shape[1] < 2:
        return
    for c0 in range(0, samples.size, WORST_CHUNK):
        ks = samples[c0 : c0 + WORST_CHUNK]
        d, pi, pk = closest_pair_series(pos[ks], WORST_CELL)
        for t, k in enumerate(ks.tolist()):
            if np.isfinite(d[t]):
                yield k, float(d[t]), int(pi[t]), int(pk[t])
                continue
            dd, j = KDTree(pos[k]).query(pos[k], k=2)
            i = int(np.argmin(dd[:, 1]))
            yield k, float(dd[i, 1]), i, int(j[i, 1])


def scene_worst(show, obstacles) -> list[dict]:
    """Per segment of the show (takeoff, each scene, landing): the smallest distance between two
    drones and to an obstacle at the samples, and when. (The safety check itself covers the whole
    curve between samples; this says *where in the show* the tight moments are.)"""
    out = []
    times = np.asarray(show.times)
    pos = np.asarray(show.positions)
    figures = {f["name"]: f for f in (show.info or {}).get("scenes", [])}
    for name, t0, t1 in show.segments:
        if name == "show":
            continue
        s = np.nonzero((times >= t0 - 1e-9) & (times <= t1 + 1e-9))[0]
        best: tuple[float, float | None, tuple[str, str] | None] = (math.inf, None, None)
        cl_best: tuple[float, float | None, str | None, int | None] = (math.inf, None, None, None)
        step = max(1, s.size // 400)  # at most ~400 samples per scene
        for k, d, i, j in _closest_pairs(pos, s[::step]):
            if d < best[0]:
                best = (d, float(times[k]), (show.names[i], show.names[j]))
            if obstacles.m:  # moving solids where they are at that sample
                c = clearance(pos[k], obstacles.at(float(times[k])))
                a = np.unravel_index(int(np.argmin(c)), c.shape)
                if c[a] < cl_best[0]:
                    cl_best = (float(c[a]), float(times[k]), show.names[a[0]], int(a[1]))
        out.append(
            {
                "segment": name.removeprefix("scene:"),
                "start_s": t0,
                "end_s": t1,
                "min_separation_m": None if not math.isfinite(best[0]) else round(best[0], 3),
                "separation_time_s": best[1],
                "separation_drones": list(best[2]) if best[2] else [],
                "min_clearance_m": None if not math.isfinite(cl_best[0]) else round(cl_best[0], 3),
                "clearance_time_s": cl_best[1],
                "clearance_drone": cl_best[2],
                "clearance_obstacle": cl_best[3],
            }
        )
        fig = figures.get(name.removeprefix("scene:"))
        if fig is not None and (name.startswith("scene:") or name == "landing"):
            out[-1].update({k: fig[k] for k in ("method", "duration_s", "bound_s", "ratio")})
    return out
