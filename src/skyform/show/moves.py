"""A show's transitions with the timed straight-line planner (``transition: timed``).

:func:`formation_move` takes the drones' positions and the next formation's points: the
sum-of-squares assignment and, where it shortens the longest move, the bottleneck assignment
(:mod:`skyform.show.bottleneck`); the spares' end points by the show's policy
(:mod:`skyform.show.spares`); the schedule (:func:`skyform.show.straight.schedule`), with the
planner's paths for drones whose corridor a solid blocks; the lines parted around a solid that
blocks them (:func:`skyform.show.layers.parted_lines`). Of the assignments tried, the one whose
timed transition is shortest is kept. :func:`lower_bound` is the transition's lower bound.
"""

from __future__ import annotations

import time

import numpy as np

from skyform.core import curve
from skyform.show import layers, straight
from skyform.show.assign import assign
from skyform.show.bottleneck import bottleneck_assign
from skyform.show.spares import normal_targets, spare_targets
from skyform.show.transitions import straight_verdict

RETRIES = 1  # schedules tried again with the drones that found no option first
LAYERS_FIRST = 1.15  # normal layers within this share of the longest line (+ 1 s) are kept
FEW_PAIRS = 20  # with layers at hand the schedule is tried only for this many conflicts (or n/20)
OWN_PACE_MAX = 3000  # drones at most for which the schedule is also tried at each drone's pace
COMPARE_MAX = 500  # drones at most for which the schedule is compared with layers kept at once


def planner_detour(spec):
    """A ``detour`` for :func:`skyform.show.straight.schedule`: the show's planner (its method
    and parameters) for the drones given, around the solids; their paths (k, 3) [m]."""

    def detour(idx, a, b):
        from skyform.show.transitions import planned

        frames, _ = planned(spec, a, b)
        return [frames[:, j] for j in range(a.shape[0])]

    return detour


def timed_move(
    show, pos: np.ndarray, target: np.ndarray, first=None, quick: bool = False, normal=None,
    within: float | None = None,
):  # fmt: skip
    """The timed transition of every drone from ``pos`` to ``target`` (n, 3) [m] (its ``ok``
    False when the schedule found no safe option for some drone). ``quick``: one wave and no
    second try (another transition is at hand); ``normal``: the points' plane normal (the
    schedule's shapes across and along it); ``within``: with ``quick``, the duration [s] of
    the transition at hand (no drone of the schedule ends later,
    :func:`skyform.show.straight.schedule`)."""
    detour = planner_detour(show.spec)
    lim, obs = show.spec.limits, show.obstacles
    trans = straight.waves(pos, target, lim, obs, detour, first, max_waves=1 if quick else 3,
                           normal=normal, within=within if quick else None)  # fmt: skip
    trans = _own_pace(show, pos, target, first, trans, quick, normal, within)
    if quick:
        return trans
    tries = [trans.info]
    ahead = np.zeros(pos.shape[0], bool) if first is None else first.copy()
    for _ in range(RETRIES):  # the drones that found no option go first next time
        if trans.ok or not trans.info.get("failed_drones"):
            break
        ahead[trans.info["failed_drones"]] = True
        trans = straight.schedule(pos, target, lim, obs, detour, ahead, normal=normal)
        tries.append(trans.info)
    if not trans.ok and trans.info.get("blocked"):  # the planner's paths for every blocked drone
        trans = straight.schedule(pos, target, lim, obs, detour, first, side=False, normal=normal)
        tries.append(trans.info)
    if len(tries) > 1:
        trans.info["earlier_tries"] = tries[:-1]
    return trans


def _own_pace(show, pos, target, first, trans, quick: bool, normal, within=None):
    """``trans`` (the schedule with the synchronised lines' common shape), or the same schedule
    with each line on its own fastest profile when that is shorter (tried up to
    ``OWN_PACE_MAX`` drones and ``FEW_PAIRS`` drones blocked by a solid, when the common shape
    is longer than the longest line: the exact check judges both alike)."""
    if pos.shape[0] > OWN_PACE_MAX or trans.info.get("blocked", 0) > FEW_PAIRS:
        return trans  # many drones a solid blocks: their paths again from the planner
    tau, longest = trans.info.get("tau_s", 0.0), trans.info.get("longest_line_s")
    if trans.ok and longest is not None and trans.duration <= longest + 2.0 * tau + 1e-9:
        return trans  # as short as each line's own fastest profile, rounded to blocks
    lim, obs = show.spec.limits, show.obstacles
    own = straight.waves(pos, target, lim, obs, planner_detour(show.spec), first,
                         max_waves=1 if quick else 3, normal=normal, pace="own",
                         within=within if quick else None)  # fmt: skip
    if own.duration < trans.duration:
        own.info["pace"] = {"own": round(own.duration, 3),
                            "common": round(trans.duration, 3) if trans.ok else None}  # fmt: skip
        return own
    return trans


def best_move(
    show,
    pos: np.ndarray,
    target: np.ndarray,
    first=None,
    layer_target=None,
    normal=None,
    points_normal=None,
):
    """The shortest of the timed transitions: the lines parted around the solid that blocks
    them (:func:`skyform.show.layers.parted_lines`, to ``target``; kept at once when they fly
    within ``LAYERS_FIRST`` x the longest straight line + 1 s), the three-phase layers along
    the normal (:func:`skyform.show.layers.normal_layers`, to ``layer_target``, default
    ``target``) and the schedule of straight lines, delays, detours and waves
    (:func:`timed_move`, to ``target``). Where the synchronised straight lines are safe they
    are flown (the schedule finds them first). The layers go along ``normal`` (the
    formation's plane, if given), then the directions of
    :func:`skyform.show.layers.candidate_normals`. The schedule is not tried when the layers
    fly within ``LAYERS_FIRST`` x the longest straight line + 1 s, nor, above ``COMPARE_MAX``
    drones, when the straight lines have more than ``FEW_PAIRS`` (or n / 20) pairs too close
    (delays resolve a few conflicts cheaply, many slowly; a small fleet tries it anyway).
    ``points_normal``: the new formation's plane normal, for the
    schedule's shapes across and along it (:func:`skyform.show.straight.schedule`).
    Returns (transition, the end points it flies to)."""
    lim, obs = show.spec.limits, show.obstacles
    verdict = straight_verdict(pos, target, obs, lim.min_distance, lim.min_clearance,
                               lim.vertical_scale, fine=True)  # fmt: skip
    if verdict["safe"]:  # synchronised straight lines: nothing is shorter
        return timed_move(show, pos, target, first, normal=points_normal), target
    t_line = straight.rest_to_rest_time(
        target - pos, lim.max_speed_xy, lim.max_speed_z, lim.max_acceleration
    )
    longest = float(t_line.max(initial=0.0))
    parted = None
    if verdict["drones_too_close_to_obstacles"]:  # the lines parted around the solid
        parted = layers.parted_lines(pos, target, lim, obs)
        if parted.ok and parted.duration <= LAYERS_FIRST * longest + 1.0:
            return parted, target
    found = [] if parted is None or not parted.ok else [(parted, target)]
    lt = target if layer_target is None else layer_target
    lay = layers.normal_layers(pos, lt, lim, obs, None if normal is None else [normal])
    few = verdict["pairs_too_close"] <= max(FEW_PAIRS, pos.shape[0] // 20)
    at_once = lay.duration <= LAYERS_FIRST * longest + 1.0 and pos.shape[0] > COMPARE_MAX
    small = pos.shape[0] <= COMPARE_MAX  # a small fleet: the schedule is cheap, try it too
    if lay.ok and (at_once or (not few and not small)):
        return _shortest([(lay, lt), *found])
    at_hand = [t.duration for t in (lay, *(f[0] for f in found)) if t.ok]
    trans = timed_move(show, pos, target, first, quick=bool(at_hand), normal=points_normal,
                       within=min(at_hand) if at_hand else None)  # fmt: skip
    trans.info["normal_layers"] = {k: v for k, v in lay.info.items() if k != "drones_by_method"}
    if parted is not None:
        trans.info["parted"] = {k: v for k, v in parted.info.items() if k != "drones_by_method"}
    if lay.ok and (not trans.ok or lay.duration < trans.duration):
        lay.info["schedule"] = {"duration_s": trans.duration if trans.ok else None,
                                "failed": trans.info.get("failed")}  # fmt: skip
        return _shortest([(lay, lt), *found])
    return _shortest([(trans, target), *found])


def _shortest(cands: list) -> tuple:
    """Of (transition, end points) pairs, the first whose transition is shortest (a failed
    one is infinitely long)."""
    return min(cands, key=lambda c: c[0].duration)


def formation_move(show, pos: np.ndarray, points: np.ndarray, prev_active=None) -> dict:
    """Assignment, spares and the timed transition to a formation's ``points`` (k, 3) [m].

    Returns a dict: ``x`` (n,) each drone's point or -1, ``target`` (n, 3), ``transition``
    (a :class:`~skyform.show.straight.Transition`), ``assignment`` (info) and
    ``bound_s``.
    """
    spec = show.spec
    lim = spec.limits
    ainfo: dict = {}
    x0 = assign(pos, points, info=ainfo)
    cands = [("sum of squares", x0)]
    binfo: dict = {}
    xb = bottleneck_assign(pos, points, lim, x0, binfo)
    if xb is not None and binfo.get("longest_s", np.inf) < 0.97 * binfo["longest_s_sum_sq"]:
        cands.append(("bottleneck", xb))
    ainfo["bottleneck"] = binfo
    best = None
    normal = layers.plane_normal(np.vstack([pos, points]), layers.PLANAR_TOL * lim.min_distance)
    points_normal = layers.plane_normal(points, layers.PLANAR_TOL * lim.min_distance)
    for name, x in cands:
        t0 = time.perf_counter()
        active = x >= 0
        goals = np.zeros_like(pos)
        goals[active] = points[x[active]]
        target, first = spare_targets(
            spec.spares,
            pos,
            active,
            goals,
            show.standby,
            show.homes,
            lim.min_distance,
            vertical_scale=lim.vertical_scale,
        )
        layer_target = None
        if spec.spares == "stay":  # layers leave the plane: spares clear the points only
            if normal is not None:
                layer_target = normal_targets(pos, active, goals, normal, lim.min_distance,
                                              lim.vertical_scale)  # fmt: skip
            else:
                layer_target, _ = spare_targets(
                    spec.spares, pos, active, goals, show.standby, show.homes,
                    lim.min_distance, corridors=False, vertical_scale=lim.vertical_scale,
                )  # fmt: skip
        trans, target = best_move(show, pos, target, first, layer_target, normal, points_normal)
        dur = trans.duration
        ainfo.setdefault("tried", []).append(
            {"assignment": name, "duration_s": round(dur, 3) if np.isfinite(dur) else None,
             "method": trans.method if trans.ok else None,
             "seconds": round(time.perf_counter() - t0, 3)}
        )  # fmt: skip
        if best is None or dur < best[0]:
            moved = int((curve.norm(target - pos) > 1e-9)[~active].sum())
            best = (dur, name, x, target, trans, moved)
    assert best is not None  # the loop above ran at least once
    _, name, x, target, trans, moved = best
    ainfo["used"] = name
    return {
        "x": x,
        "target": target,
        "transition": trans,
        "assignment": ainfo,
        "spares_moved": moved,
        "bound_s": lower_bound(pos, points, lim),
    }


def lower_bound(pos: np.ndarray, points: np.ndarray, limits) -> float:
    """max over ``points`` of min over drones ``pos`` of the rest-to-rest time [s]."""
    return straight.lower_bound(pos, points, limits)


def own_points_bound(pos: np.ndarray, points: np.ndarray, limits) -> float:
    """The lower bound [s] when every drone's point is its own (landing: each drone to its own
    standby point): max over drones of the rest-to-rest time of its straight move."""
    t = straight.rest_to_rest_time(
        points - pos, limits.max_speed_xy, limits.max_speed_z, limits.max_acceleration
    )
    return float(t.max(initial=0.0))


def any_home_bound(pos: np.ndarray, above: np.ndarray, limits) -> float:
    """The lower bound [s] of a landing on any home (``above``: the homes' standby points, as
    many as drones): every point must be reached by some drone and every drone must reach some
    point, so the larger of :func:`lower_bound` both ways (the rest-to-rest time of a move and
    of its reverse are the same)."""
    return max(lower_bound(pos, above, limits), lower_bound(above, pos, limits))
