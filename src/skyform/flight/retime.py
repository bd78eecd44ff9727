"""Per-drone time laws, synchronised only where drones interact (docs/method.md, "Timing").

Synchronous timing (:func:`skyform.flight.smooth.time_synchronous`) gives every drone the same path
parameter, so a drone that zig-zags, reverses or crawls at some iteration slows every other
drone at that iteration. :func:`time_grouped` instead starts from **independent time laws**:
each drone flies its own smoothed path (the same corridor-smoothed frames) rest to rest as fast
as the limits allow, its frames where it does not move taking no time. Drones are then
**synchronised in groups**: every group shares one path parameter (the synchronous timing of
its columns). A formation (a leader and its followers) is always one group, so that its slots
hold as planned; an independent drone starts as a group of one.

Whether desynchronising is safe is not argued but verified: the show is checked
(:func:`skyform.safety.check.check_show`, continuous time, the whole curve) and compared with the
synchronous timing's check. Every pair that comes closer than ``min_distance`` in the grouped
show but not in the synchronous one has its two groups merged (connected components), and the
show is timed again; after ``rounds`` merges without success, or for more than ``max_drones``
drones, the synchronous timing is used. So the result never fails a check that the synchronous
timing passes: separation, clearance, speeds, acceleration, altitude, over the whole curve.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from skyform.core import curve
from skyform.core.timed import TimedShow, scaled_progress
from skyform.core.types import Progress
from skyform.flight.corridor import within_corridor
from skyform.flight.metrics import own_path_times
from skyform.flight.profile import time_path
from skyform.flight.smooth import refuse_moving, smoothed_frames, time_synchronous
from skyform.safety.check import SafetyReport, check_show
from skyform.scenario.model import Limits

MAX_DRONES = 500  # larger shows are timed synchronously (each round costs a full check and
# one profile per group)
# (smoothing, corridor?, then within the corridor around that [all x smooth_m])
SYNC_CANDIDATES = (
    (0.35, False, 2.0),
    (0.2, False, 2.0),
    (0.35, False, 0.0),
    (1.0, False, 0.0),
    (1.0, True, 0.0),
)


def own_path_max(q: np.ndarray, limits: Limits, fill: float, per: int = 1000) -> float:
    """The longest of the drones' own-path times on the frames ``q`` [s] (:func:`own_path_times`;
    each drone alone, so ``per`` drones at a time: the memory of a chunk, not of the show)."""
    best = 0.0
    for a in range(0, q.shape[1], per):
        own = own_path_times(q[:, a : a + per], limits, fill=fill)
        best = max(best, float(own.max()) if own.size else 0.0)
    return best


def time_groups(
    frames: np.ndarray,
    labels: np.ndarray,
    limits: Limits,
    rate_hz: float,
    names,
    colors,
    fill: float = 0.97,
    exact: bool = False,
) -> tuple[TimedShow, np.ndarray]:
    """Time every group of drones (same label) on its own path parameter; all groups on one
    sample clock, a group that is done hovering at its end. Returns the show and (n,) each
    drone's own end time [s]."""
    n = frames.shape[1]
    parts = []
    for c in np.unique(labels):
        g = np.nonzero(labels == c)[0]
        t, p, v, _ = time_path(frames[:, g], limits, rate_hz, fill, exact)
        parts.append((g, t, p, v))
    k = max(t.size for _, t, _, _ in parts)
    pos = np.empty((k, n, 3))
    vel = np.zeros((k, n, 3))
    ends = np.zeros(n)
    for g, t, p, v in parts:
        pos[: t.size, g] = p
        pos[t.size :, g] = p[-1]
        vel[: t.size, g] = v
        ends[g] = t[-1]
    times = np.arange(k, dtype=np.float64) / rate_hz
    show = TimedShow(
        times=times,
        positions=pos,
        names=tuple(names),
        colors=tuple(colors),
        duration=float(times[-1]),
        velocities=vel,
    )
    return show, ends


def formation_groups(leader_of: np.ndarray) -> np.ndarray:
    """(n,) group labels: every follower in its leader's group (a formation flies on one path
    parameter, so its slots hold as planned), every independent drone alone."""
    n = leader_of.size
    f = np.nonzero(leader_of >= 0)[0]
    graph = coo_matrix((np.ones(f.size), (f, leader_of[f])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


WARP_WINDOW = 60  # [iterations] how far a follower may run ahead of (or behind) its leader
WARP_SIGMA = 10.0  # [iterations] smoothing of the shift
WARP_BLEND_SIGMA = 20.0  # [iterations] smoothing of the corridor share of the warp


def slot_warp(
    q: np.ndarray,
    leader_of: np.ndarray,
    offsets: np.ndarray,
    window: int = WARP_WINDOW,
    sigma: float = WARP_SIGMA,
) -> np.ndarray:
    """(F, n, 3) frames where every follower (whose leader is no follower) is re-indexed along
    its own path: at frame k it stands where its path is at ``u(k) = k + delta(k)``, ``delta``
    the shift within ``+-window`` that brings it closest to its slot (leader at k + offset),
    Gaussian-smoothed, ``u`` made non-decreasing, from 0 to the last frame. The path itself is
    unchanged (linear interpolation between frames); only which point is flown at which frame,
    so a follower that trails its slot flies ahead along its own path. The result is not argued
    safe: :func:`time_grouped` checks it and keeps it only if it is no worse."""
    from scipy.ndimage import gaussian_filter1d

    frames = q.shape[0]
    f = np.nonzero((leader_of >= 0) & (leader_of[np.maximum(leader_of, 0)] < 0))[0]
    if f.size == 0 or frames < 3:
        return q
    slot = q[:, leader_of[f]] + offsets[f]  # (F, nf, 3)
    best = np.full((frames, f.size), np.inf)
    shift = np.zeros((frames, f.size))
    k = np.arange(frames)
    for d in range(-window, window + 1):
        idx = np.clip(k + d, 0, frames - 1)
        err = curve.norm(q[idx][:, f] - slot)
        better = err < best - 1e-9
        best = np.where(better, err, best)
        shift = np.where(better, float(d), shift)
    shift = gaussian_filter1d(shift, sigma, axis=0, mode="nearest")
    ramp = np.minimum(1.0, np.minimum(k, frames - 1 - k) / max(1.0, 3 * sigma))
    u = k[:, None] + shift * ramp[:, None]
    u = np.clip(np.maximum.accumulate(u, axis=0), 0.0, frames - 1.0)
    u[0], u[-1] = 0.0, frames - 1.0
    lo = np.minimum(np.floor(u).astype(np.intp), frames - 2)
    lam = (u - lo)[..., None]
    cols = f[None, :]
    out = q.copy()
    out[:, f] = (1.0 - lam) * q[lo, cols] + lam * q[lo + 1, cols]
    return out


def _new_pairs(report: SafetyReport, baseline: SafetyReport, index: dict) -> np.ndarray:
    """(p, 2) drone pairs too close in ``report`` but not in ``baseline``."""
    old = {tuple(v.drones) for v in baseline.pairs}
    new = {tuple(v.drones) for v in report.pairs} - old
    return np.array([[index[a], index[b]] for a, b in sorted(new)], dtype=np.intp).reshape(-1, 2)


def _no_worse(report: SafetyReport, baseline: SafetyReport) -> bool:
    ok = {c.name: c.ok for c in baseline.checks}
    return all(c.ok or not ok.get(c.name, True) for c in report.checks)


def _warped(result, q, lim, rate_hz, sync: TimedShow, base: SafetyReport) -> TimedShow:
    """The synchronous show with every follower re-indexed toward its slot within the corridor
    (:func:`slot_warp`, :func:`skyform.flight.corridor.within_corridor`), if its check is no worse
    than
    ``base``."""
    from skyform.flight.corridor import corridor_radii

    st = result.setup
    radii = corridor_radii(
        q, st.obstacles, lim.min_distance, lim.min_clearance, lim.min_altitude, lim.max_altitude,
        vertical_scale=lim.vertical_scale,
    )  # fmt: skip
    q2 = within_corridor(q, slot_warp(q, st.leader_of, st.offsets), radii, WARP_BLEND_SIGMA)
    show, _ = time_groups(q2, np.zeros(q.shape[1], np.intp), lim, rate_hz, st.names, st.colors)
    if not _no_worse(check_show(show, st.obstacles, lim), base):
        sync.info["why"] = "the followers' warp was not as safe"
        return sync
    info = {**sync.info, "method": "warped", "synchronous_duration_s": sync.duration}
    return show.with_(info=info)


HELD_ONE = False  # the formation-holding shortcuts are timed with the plain ones' best candidate
FORMATION_COST = 0.03  # the formation-holding shortcuts are used if their show is at most this
# much longer (relative) than the plain shortcuts' (docs/method.md, "Timing", layer 0)


def _best_synchronous(result, lim, rate_hz, progress, smooth_m, frames, only=None):
    """The synchronous candidates (SYNC_CANDIDATES, or only the one ``only``) of ``frames``
    timed and checked; the one that fails least, then the shortest: (key, show, report,
    smoothed frames, candidate). Checked in order of duration until one passes (it is then
    the best: no shorter one passed), every one if none does."""
    cands = SYNC_CANDIDATES if only is None else (only,)
    timed = []
    for k, cand in enumerate(cands):
        sm, corr, then = cand
        part = scaled_progress(progress, 8 * k, 8 * k + 8)
        q, stats = smoothed_frames(
            result, lim, sm * smooth_m, corridor=corr, then_corridor_m=then * smooth_m,
            frames=frames,
        )  # fmt: skip
        show = time_synchronous(result, lim, rate_hz, part, smooth_m=0.0, corridor=False, frames=q)
        show.info["smoothing"] = stats
        timed.append((show.duration, k, show, q, cand))
    best = None
    for dur, k, show, q, cand in sorted(timed, key=lambda x: (x[0], x[1])):
        rep = check_show(show, result.setup.obstacles, lim)
        key = (not rep.safe, rep.total_violations, dur)
        if best is None or (key, k) < (best[0], best[-1]):
            best = (key, show, rep, q, cand, k)
        if rep.safe and rep.total_violations == 0:
            break
    return best[:5]


def _obstacles_behind(result) -> int:
    """The first frame of the plan from which on no drone is within rho_obs (the paper's
    distance, where the obstacles act) of any obstacle; the last frame if one acts there."""
    from skyform.geometry.obstacles import paper_distance

    obs = result.setup.obstacles
    q = np.asarray(result.trajectory, dtype=np.float64)
    if obs.m == 0:
        return 0
    n = q.shape[1]
    block = max(1, 200_000 // max(n * obs.m, 1))
    end = q.shape[0]
    while end > 0:
        start = max(0, end - block)
        rho, _ = paper_distance(q[start:end].reshape(-1, 3), obs)
        acting = (rho.reshape(end - start, -1) <= result.params.rho_obs).any(axis=1)
        if acting.any():
            return min(start + int(np.nonzero(acting)[0][-1]) + 1, q.shape[0] - 1)
        end = start
    return 0


def time_grouped(
    result,
    limits: Limits | None = None,
    rate_hz: float = 5.0,
    progress: Progress | None = None,
    *,
    smooth_m: float = 1.0,
    rounds: int = 6,
    max_drones: int = MAX_DRONES,
    fill: float = 0.97,
    warp_followers: bool = False,
    shortcut: bool = True,
    hold_formation: bool = True,
    elastic: bool = True,
    block: bool = True,
) -> TimedShow:
    """Time a plan with per-drone time laws, synchronised in groups where drones interact
    (module docstring). ``info["method"]`` says what was used: ``"grouped"`` (with the number
    of groups) or ``"synchronous"`` (and why). With ``warp_followers`` (opt-in, ours) every
    follower is instead re-indexed along its own path toward its slot, within the corridor
    (:func:`slot_warp`): a smaller formation error for a longer show (docs/method.md). With
    ``shortcut`` (default) the plan's frames are first shortened by time-indexed chords that
    keep its guarantees (:func:`skyform.flight.shortcut.shortcut`), and everything after is timed on
    them. With ``hold_formation`` (default) and followers, the shortcuts are also computed so
    that followers keep to their slots after the last obstacle
    (:func:`skyform.flight.shortcut.shortcut` with ``leader_of``), and those are used where their
    show
    is at most ``FORMATION_COST`` longer. With ``elastic`` (default, after the shortcuts) every
    set of shortcut frames is then relaxed as a whole, straight and even in time, and verified
    (:func:`skyform.flight.elastic.relax`). With ``block`` (default, ours) a formation of more than
    ``max_drones`` that flies one horizontal translation is first tried as a block
    (:mod:`skyform.flight.block`: one body, only the drones near a solid stepping aside),
    checked, and used if its check passes; otherwise (and under ``paper_only``, whose shows fly
    the planned paths) the synchronous timing as before, ``info["block_why"]`` saying why."""
    lim = limits if limits is not None else result.scenario.limits
    n = result.setup.starts.shape[0]
    obstacles = result.setup.obstacles
    refuse_moving(obstacles, "time_grouped")
    if n > max_drones:
        why = None
        if block and not result.params.paper_only:
            from skyform.flight.block import time_block

            out = time_block(result, lim, rate_hz, fill)
            if isinstance(out, str):
                why = out
            else:
                shown, q_block = out
                rep = check_show(shown, obstacles, lim)
                if rep.safe and rep.total_violations == 0:
                    shown.info["own_path_time_s"] = own_path_max(q_block, lim, fill)
                    return shown
                why = "the block's show fails its check"
        sync = time_synchronous(
            result, lim, rate_hz, progress, smooth_m=smooth_m, corridor=False,
            own_path=own_path_max,
        )  # fmt: skip
        sync.info["why"] = f"over {max_drones} drones: one synchronous timing"
        if why is not None:
            sync.info["block_why"] = why
        return sync
    frames, sc_stats = None, None
    held = unrelaxed = None
    if shortcut:
        from skyform.flight.elastic import relax as _relax
        from skyform.flight.shortcut import shortcut as _shortcut

        args = (obstacles, lim.min_distance, lim.min_clearance, lim.min_altitude, lim.max_altitude)
        vs = lim.vertical_scale  # pairs as the downwash ellipsoid (core.downwash)
        frames, sc_stats = _shortcut(result.trajectory, *args, vertical_scale=vs)
        unrelaxed = frames
        if elastic:
            frames, el_stats = _relax(frames, *args, vertical_scale=vs)
            sc_stats = {**sc_stats, "elastic": el_stats}
        if hold_formation and (result.setup.leader_of >= 0).any():
            form = dict(
                leader_of=result.setup.leader_of, offsets=result.setup.offsets,
                hold_from=_obstacles_behind(result),
            )  # fmt: skip
            held = _shortcut(result.trajectory, *args, **form, vertical_scale=vs)
            if held[1]["formation_drops"] == 0:
                held = None  # the same chords: nothing to choose
            elif elastic:
                q_held, el_stats = _relax(held[0], *args, **form, vertical_scale=vs)
                held = (q_held, {**held[1], "elastic": el_stats})
    # synchronous candidates: the re-checked Gaussian (light and default smoothing) and the
    # corridor smoothing; the shortest of those that fail least
    best = _best_synchronous(result, lim, rate_hz, progress, smooth_m, frames)
    if held is not None:
        assert sc_stats is not None  # held is made only with the shortcuts, which set sc_stats
        # the formation-holding shortcuts, where they cost at most FORMATION_COST of the show
        alt = _best_synchronous(
            result, lim, rate_hz, progress, smooth_m, held[0], best[4] if HELD_ONE else None
        )
        cost = alt[1].duration / best[1].duration - 1.0
        keep = alt[0][:2] <= best[0][:2] and cost <= FORMATION_COST
        if keep:
            best, frames, sc_stats = alt, held[0], held[1]
        sc_stats = {**sc_stats, "formation_held": keep, "formation_cost": round(cost, 4)}
    if elastic and unrelaxed is not None and best[0][:2] != (False, 0):
        assert sc_stats is not None  # unrelaxed is made only with the shortcuts, as sc_stats
        # a relaxed show that fails a check: the shortcuts as they are, where they fail less
        alt = _best_synchronous(result, lim, rate_hz, progress, smooth_m, unrelaxed)
        if alt[0] < best[0]:
            best, sc_stats = alt, {**sc_stats, "elastic_used": False}
    _, sync, base, q, _ = best
    sync.info["candidates"] = len(SYNC_CANDIDATES)
    if sc_stats is not None:
        sync.info["shortcut"] = sc_stats
    own = own_path_times(q, lim, fill=fill)
    sync.info["own_path_time_s"] = float(own.max()) if own.size else 0.0
    if n < 2 or q.shape[0] < 3:
        sync.info["why"] = "one drone" if n < 2 else "no motion"
        return sync
    if warp_followers and (result.setup.leader_of >= 0).any():
        return _warped(result, q, lim, rate_hz, sync, base)
    index = {nm: i for i, nm in enumerate(result.setup.names)}
    labels = formation_groups(result.setup.leader_of)
    for rnd in range(1, rounds + 1):
        if progress is not None:
            progress(round(30 + 70 * rnd / (rounds + 1)), 100)
        show, _ = time_groups(q, labels, lim, rate_hz, result.setup.names, result.setup.colors)
        if show.duration >= sync.duration:
            break
        report = check_show(show, obstacles, lim)
        new = _new_pairs(report, base, index)
        if new.size == 0 and _no_worse(report, base):
            groups = int(np.unique(labels).size)
            return show.with_(
                info={
                    **sync.info,
                    "method": "grouped",
                    "groups": groups,
                    "merge_rounds": rnd - 1,
                    "synchronous_duration_s": sync.duration,
                }
            )
        if new.size == 0:
            break  # worse in a check that merging pairs cannot fix
        m = int(labels.max()) + 1
        a, b = labels[new[:, 0]], labels[new[:, 1]]
        graph = coo_matrix((np.ones(a.size), (a, b)), shape=(m, m))
        _, comp = connected_components(graph, directed=False)
        labels = comp[labels]
    sync.info["why"] = "grouped timing was not shorter or not as safe"
    return sync
