"""The whole show as one plan: takeoff, every transition and hold, landing.

:func:`plan_show` returns a :class:`~skyform.apf.planner.PlanResult` whose ``trajectory`` holds
every
moving phase's frames one after the other (consecutive phases share their boundary frame) and
whose ``scenes`` lists one record per phase (takeoff, each scene, landing): its frames, how it was
flown (straight lines or the planner), its hold and the colour of every drone. Holds take no
frames: they are time, added when the show is timed (:func:`time_show`).

Phases:

- **takeoff**: every drone climbs vertically from its home on the ground (z = 0) to its standby
  point ``standby_altitude`` above it (parallel vertical lines at the same speed: the homes'
  spacing holds throughout);
- **a formation scene**: the drones are assigned to the formation's points (minimum sum of
  squared distances, :func:`skyform.show.assign.assign`); spare drones, lights off, stay near
  where they are (or go to their standby points, or home: ``spares``); the transition is
  straight lines where they are safe, else the planner; then the hold;
- **a fly_to scene**: the drones of the current formation fly as one leader-follower formation
  (the planner's formation mode, the paper's case); staying spares in its way step aside first;
- **landing**: every drone back to its standby point (straight lines where safe, else the
  planner), then vertically down to its home; with ``landing: any`` to the standby point of a
  home assigned like a formation's point (every home gets one drone), then down onto it.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import numpy as np

from skyform.apf.metrics import nearest_neighbour_series
from skyform.apf.minima import Event
from skyform.core.params import Method
from skyform.scenario.errors import ScenarioError
from skyform.show import moves, straight
from skyform.show import transitions as tr
from skyform.show.assign import assign
from skyform.show.model import Show
from skyform.show.spares import spare_targets

OFF = (0, 0, 0)
DEFAULT_RGB = (255, 255, 255)


def _hex(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(x) for x in rgb))


def _hexes(colors: np.ndarray) -> list[str]:
    return [_hex(c) for c in colors]


class _Builder:
    def __init__(self, show: Show, progress=None):
        self.show = show
        self.progress = progress
        self.chunks: list[np.ndarray] = []  # frames of each phase, the first frame dropped after #0
        self.seps: list[np.ndarray] = []
        self.events: list[Event] = []
        self.frames = 0
        self.records: list[dict] = []
        self.pos = show.homes.copy()
        self.colors = np.tile(np.array(OFF, dtype=np.uint8), (show.n, 1))
        self.path = np.zeros(show.n)
        self.guard_stops = 0

    def _append(self, frames: np.ndarray, sep: np.ndarray | None = None) -> tuple[int, int]:
        if sep is None:
            sep = nearest_neighbour_series(frames)
        f0 = max(self.frames - 1, 0)
        if self.chunks:
            frames, sep = frames[1:], sep[1:]
        self.chunks.append(frames)
        self.seps.append(sep)
        self.frames += frames.shape[0]
        self.path += path_lengths(self.pos, frames)
        self.pos = frames[-1].copy()
        return f0, self.frames - 1

    def _straight_plan(self, target: np.ndarray):
        """The first safe way of straight legs to ``target``, or None, and the verdicts.

        Tried in order (ours, docs/method.md "Shows: transitions"): one synchronised straight
        line each; level first (horizontally at the current altitude to above or below the
        point, then vertically); vertical first (to the point's altitude, then horizontally).
        Every leg is checked on its own (all drones move together on a leg, rest between legs)."""
        lim = self.show.spec.limits
        a = self.pos
        mid_level = np.column_stack([target[:, :2], a[:, 2]])
        mid_vertical = np.column_stack([a[:, :2], target[:, 2]])
        ways = {
            "straight": [a, target],
            "straight (level, then vertical)": [a, mid_level, target],
            "straight (vertical, then level)": [a, mid_vertical, target],
        }
        layer = straight.layer_of(a, target, lim.min_distance)
        obs = self.show.obstacles
        top = float((obs.h).max()) + lim.min_clearance + 1.0 if obs.m else 0.0
        base = max(top, float(min(a[:, 2].min(), target[:, 2].min())))
        # layers one above the other: the downwash ellipsoid's vertical distance apart
        alt = base + layer * (lim.min_distance / lim.vertical_scale + 2 * tr.MARGIN)
        ways[f"straight (layered: {int(layer.max()) + 1} altitudes)"] = [
            a,
            np.column_stack([a[:, :2], alt]),
            np.column_stack([target[:, :2], alt]),
            target,
        ]
        verdicts = {}
        judge = (self.show.obstacles, lim.min_distance, lim.min_clearance, lim.vertical_scale)
        for name, pts in ways.items():
            vs = [tr.straight_verdict(p, q, *judge) for p, q in itertools.pairwise(pts)]
            verdicts[name] = vs[0] if len(vs) == 1 else {"legs": vs}
            if all(v["safe"] for v in vs):
                return name, pts, verdicts
        return None, None, verdicts

    def move(
        self,
        target: np.ndarray,
        moving: np.ndarray | None = None,
        planned: bool = False,
        around: dict | None = None,
    ) -> dict:
        """Move every drone to ``target``: straight legs if safe, else (or if ``planned``) the
        planner; with ``around`` (:func:`skyform.show.transitions.planned`'s ``extra`` and
        ``margin``) the planner around those solids too, else as without it if the drones do
        not fit them."""
        spec = self.show.spec
        if around is not None:
            try:
                frames, res = tr.planned(spec, self.pos, target, progress=self.progress, **around)
            except ScenarioError as e:
                back = self.move(target, moving, planned)
                back["moving_fallback"] = f"not planned around the stopped solids: {e}"
                return back
            out = self._planned({"straight_check": {}}, frames, res)
            out["moving_fallback"] = "planned around where the moving solids stop"
            return out
        name, pts, verdicts = (None, None, {}) if planned else self._straight_plan(target)
        how: dict = {"straight_check": verdicts}
        if name is not None and pts is not None:
            legs = []
            for p, q in itertools.pairwise(pts):
                if np.abs(q - p).max() < 1e-9:
                    continue
                legs.append(list(self._append(tr.straight_frames(p, q))))
            if not legs:
                legs = [[max(self.frames - 1, 0)] * 2]
            how.update(transition=name, reached=self.show.n, legs=legs)
            how["frames"] = [legs[0][0], legs[-1][1]]
            return how
        frames, res = tr.planned(spec, self.pos, target, progress=self.progress)
        return self._planned(how, frames, res)

    def _planned(self, how: dict, frames: np.ndarray, res) -> dict:
        """Append the planner's ``frames`` (its result ``res``) as the move ``how``."""
        start = max(self.frames - 1, 0)
        for e in res.events:
            self.events.append(
                Event(e.iteration + start, e.drone, e.position, e.type, e.obstacles, e.escape)
            )
        self.guard_stops += res.guard_stops
        f0, f1 = self._append(frames, np.asarray(res.min_separation, dtype=np.float64))
        how.update(
            legs=[[f0, f1]],
            transition=f"planned ({res.method.value})",
            reached=int(res.reached.sum()),
            iterations=res.iterations,
            local_minima=len(res.events),
        )
        how["frames"] = [f0, f1]
        return how

    # --- transition: timed (show.straight; docs/method.md, "Transitions at scale") ----------

    def move_timed(self, trans, target: np.ndarray, bound_s: float) -> dict:
        """Append a timed transition (or, if None, the straight-else-planner move)."""
        if not trans.ok:  # the straight-else-planner move, and why
            how = self.move(target)
            how.update(method=_legacy_method(how["transition"]), bound_s=round(bound_s, 3),
                       schedule=trans.info)  # fmt: skip
            return how
        f0, f1 = self._append(trans.samples)
        dur = trans.duration
        return {
            "transition": _timed_name(trans),
            "method": trans.method,
            "legs": [[f0, f1]],
            "frames": [f0, f1],
            "reached": self.show.n,
            "timed_dt": trans.dt,
            "duration_s": round(dur, 3),
            "bound_s": round(bound_s, 3),
            "ratio": round(dur / bound_s, 3) if bound_s > 0 else None,
            "schedule": trans.info,
        }

    def fly(self, active: np.ndarray, target: np.ndarray, around: dict | None = None) -> dict:
        """The ``active`` drones fly as one formation to ``target``; with ``around`` (as in
        :meth:`move`) around those solids too, else as without it if the drones do not fit."""
        spec = self.show.spec
        idx = np.nonzero(active)[0]
        if around is not None:
            from skyform.scenario.errors import ScenarioError

            try:
                got = tr.formation_flight(spec, self.pos[idx], target, self.progress, **around)
            except ScenarioError as e:
                back = self.fly(active, target)
                back["moving_fallback"] = f"not planned around the stopped solids: {e}"
                return back
            out = self._fly(idx, *got)
            out["moving_fallback"] = "planned around where the moving solids stop"
            return out
        return self._fly(idx, *tr.formation_flight(spec, self.pos[idx], target, self.progress))

    def _fly(self, idx: np.ndarray, frames_k: np.ndarray, res, lead: int, order) -> dict:
        """Append the formation flight of the drones ``idx`` (:func:`tr.formation_flight`)."""
        frames = np.repeat(self.pos[None], frames_k.shape[0], axis=0)
        frames[:, idx] = frames_k
        start = max(self.frames - 1, 0)
        for e in res.events:
            self.events.append(
                Event(
                    e.iteration + start,
                    int(idx[order[e.drone]]),
                    e.position,
                    e.type,
                    e.obstacles,
                    e.escape,
                )
            )
        self.guard_stops += res.guard_stops
        f0, f1 = self._append(frames)
        return {
            "legs": [[f0, f1]],
            "transition": f"formation ({res.method.value}, leader-follower)",
            "leader": int(idx[lead]),
            "reached": int(res.reached.sum()),
            "iterations": res.iterations,
            "local_minima": len(res.events),
            "frames": [f0, f1],
        }


def plan_show(show: Show, progress=None):
    """Plan a whole show; see the module's docstring. Returns a PlanResult with ``scenes``.

    With moving solids the plan is timed (:func:`skyform.show.timed.time_show`); a formation's
    transition, a ``fly_to`` (or the landing's way back) that no wait keeps clear of them
    (:func:`skyform.show.moving.schedule`) is planned again, by the planner, around the solids
    where they stop (:func:`skyform.show.moving.stopped_solids`; it then waits until they do),
    one such transition after the other."""
    t0 = time.perf_counter()
    res = _plan(show, progress, {}, t0)
    solids = show.solids
    if solids is None or not solids.moving.any():
        return res
    from skyform.show import moving
    from skyform.show.timed import time_show

    t_last = moving.last_breakpoint(solids)
    extra = tuple(moving.stopped_solids(show.spec.obstacles, t_last))
    around = {"extra": extra, "margin": moving.MARGIN}
    tried: dict[int, dict] = {}
    while True:
        phases = time_show(res, firmware=True).info["moving_solids"]["phases"]
        kinds = [r["kind"] for r in res.scenes]
        todo = [
            r["record_index"]
            for r in phases
            if not r["clear"]
            and r["record_index"] not in tried
            and (kinds[r["record_index"]] in ("formation", "fly_to")
                 or (kinds[r["record_index"]] == "landing" and not r["last_leg"]))
        ]  # fmt: skip
        if not todo:
            return res
        tried[todo[0]] = around
        res = _plan(show, progress, tried, t0)


def _plan(show: Show, progress, around: dict[int, dict], t0: float):
    """:func:`plan_show` with the records ``around`` (record index -> ``Builder.move``'s
    ``around``) planned around extra solids."""
    from skyform.apf.planner import PlanResult

    spec = show.spec
    n = show.n
    b = _Builder(show, progress)
    # takeoff: vertical climbs
    f0, f1 = b._append(np.linspace(show.homes, show.standby, 2 + int(spec.standby_altitude / 0.5)))
    b.records.append(
        {
            "kind": "takeoff",
            "name": "takeoff",
            "frames": [f0, f1],
            "legs": [[f0, f1]],
            "transition": "straight",
            "reached": n,
            "hold_s": 0.0,
            "colors": _hexes(b.colors),
        }
    )
    active = np.zeros(n, dtype=bool)
    for sc in show.scenes:
        rec: dict = {"kind": "formation" if sc.points is not None else "fly_to", "name": sc.name}
        if sc.points is not None:
            t_scene = time.perf_counter()
            ainfo: dict[str, Any]
            if spec.transition == "timed":
                fm = moves.formation_move(show, b.pos, sc.points)
                x, ainfo, target = fm["x"], fm["assignment"], fm["target"]
            else:
                ainfo = {}
                x = assign(b.pos, sc.points, info=ainfo)
                goals = np.zeros_like(b.pos)
                goals[x >= 0] = sc.points[x[x >= 0]]
                target, _ = spare_targets(spec.spares, b.pos, x >= 0, goals, show.standby,
                                          show.homes, spec.limits.min_distance,
                                          vertical_scale=spec.limits.vertical_scale)  # fmt: skip
            active = x >= 0
            colors = np.tile(np.array(OFF, dtype=np.uint8), (n, 1))
            if sc.colors is not None:
                colors[active] = sc.colors[x[active]]
            else:
                colors[active] = DEFAULT_RGB
            r = len(b.records)
            if r in around:
                bound = moves.lower_bound(b.pos, sc.points, spec.limits)
                rec.update(b.move(target, around=around[r]))
                rec.update(bound_s=round(bound, 3), method=_legacy_method(rec["transition"]))
                if spec.transition == "timed":
                    del fm
            elif spec.transition == "timed":
                rec.update(b.move_timed(fm["transition"], target, fm["bound_s"]))
                rec["spares_moved"] = fm["spares_moved"]
                del fm  # its samples are the builder's now (released as they are joined)
            else:
                bound = moves.lower_bound(b.pos, sc.points, spec.limits)
                rec.update(b.move(target, planned=spec.transition == "planned"))
                rec.update(bound_s=round(bound, 3), method=_legacy_method(rec["transition"]))
            rec["planning_s"] = round(time.perf_counter() - t_scene, 3)
            rec.update(
                points=int(sc.points.shape[0]),
                parked=int(n - active.sum()),
                assignment=ainfo,
                arrival_error_m=float(np.sqrt(((b.pos - target) ** 2).sum(axis=1)).max()),
            )
            b.colors = colors
        else:
            if sc.color is not None:
                b.colors = b.colors.copy()
                b.colors[active] = np.array(
                    [int(sc.color[k : k + 2], 16) for k in (1, 3, 5)], dtype=np.uint8
                )
            assert sc.target is not None  # a scene without points is a fly_to, to its target
            aside = _spares_aside(show, b.pos, active, sc.target)
            legs: list = []
            if aside is not None:  # staying spares in the formation's way step aside first
                step = b.move(aside[0])
                legs = step["legs"]
                rec["spares_aside"] = {"moved": aside[1], "transition": step["transition"]}
            rec.update(b.fly(active, sc.target, around.get(len(b.records))))
            if legs:
                rec["legs"] = legs + rec["legs"]
                rec["frames"] = [legs[0][0], rec["legs"][-1][1]]
            rec.update(points=int(active.sum()), parked=int(n - active.sum()))
        rec.update(hold_s=float(sc.hold_s), colors=_hexes(b.colors))
        b.records.append(rec)
    # landing: back above the homes (each its own, or any: assigned), then down
    rec = {"kind": "landing", "name": "landing", "landing": spec.landing}
    t_scene = time.perf_counter()
    spot = np.arange(n)  # the home each drone lands on
    lm: dict | None = None
    if spec.landing == "any":  # the homes' standby points as a formation's points
        if spec.transition == "timed" and len(b.records) not in around:
            lm = moves.formation_move(show, b.pos, show.standby)
            spot, rec["assignment"] = lm["x"], lm["assignment"]
        else:
            rec["assignment"] = {}
            spot = assign(b.pos, show.standby, info=rec["assignment"])
        rec["own_home"] = int((spot == np.arange(n)).sum())
        # every home's standby point reached by some drone, every drone at one
        bound = moves.any_home_bound(b.pos, show.standby, spec.limits)
    else:
        bound = moves.own_points_bound(b.pos, show.standby, spec.limits)  # each its own home
    above = show.standby[spot]
    if len(b.records) in around:
        rec.update(b.move(above, around=around[len(b.records)]))
        rec.update(bound_s=round(bound, 3), method=_legacy_method(rec["transition"]))
    elif spec.transition == "timed":
        trans = lm["transition"] if lm is not None else moves.best_move(show, b.pos, above)[0]
        del lm
        rec.update(b.move_timed(trans, above, bound))
        del trans
    else:
        rec.update(b.move(above, planned=spec.transition == "planned"))
        rec.update(bound_s=round(bound, 3), method=_legacy_method(rec["transition"]))
    rec["planning_s"] = round(time.perf_counter() - t_scene, 3)
    down_from = b.pos.copy()
    ground = down_from.copy()
    ground[:, 2] = 0.0
    f0, f1 = b._append(np.linspace(down_from, ground, 2 + int(spec.standby_altitude / 0.5)))
    rec["frames"] = [rec["frames"][0], f1]
    rec["legs"] = [*rec["legs"], [f0, f1]]
    rec.update(hold_s=0.0, colors=_hexes(b.colors))
    b.records.append(rec)
    traj = _join(b.chunks)
    sep = np.concatenate(b.seps)
    elapsed = time.perf_counter() - t0
    scn = envelope_scenario(show, traj.shape[0] - 1, spot)
    res = PlanResult(
        scenario=scn,
        method=Method(spec.method),
        params=scn.params,
        setup=scn.setup(),
        trajectory=traj,
        reached=np.linalg.norm(traj[-1] - show.homes[spot], axis=1) <= scn.stop.goal_tolerance,
        min_separation=sep,
        path_length=b.path,
        events=b.events,
        planning_time_s=elapsed,
        guard_stops=b.guard_stops,
    )
    res.scenes = b.records
    from skyform.apf.metrics import compute_metrics

    res.metrics = compute_metrics(res)
    res.metrics["show"] = show_summary(res.scenes)
    return res


PATH_BLOCK = 256  # frames per block of :func:`path_lengths` (bounds its temporary arrays)


def path_lengths(start: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(n,) length [m] of each drone's polyline start -> frames[0] -> ... -> frames[-1],
    summed over blocks of frames (no copy of the whole phase)."""
    out = np.zeros(start.shape[0])
    prev = start
    for t0 in range(0, frames.shape[0], PATH_BLOCK):
        blk = frames[t0 : t0 + PATH_BLOCK]
        out += np.sqrt(((blk[0] - prev) ** 2).sum(axis=-1))
        if blk.shape[0] > 1:
            out += np.sqrt((np.diff(blk, axis=0) ** 2).sum(axis=-1)).sum(axis=0)
        prev = blk[-1]
    return out


def _join(chunks: list[np.ndarray]) -> np.ndarray:
    """The phases' frames one after the other, (F, n, 3); ``chunks`` is emptied as it is
    copied, so the plan is not held twice (the output's pages are touched only as each phase
    is copied in, and each phase is released right after)."""
    total = sum(c.shape[0] for c in chunks)
    out = np.empty((total, *chunks[0].shape[1:]), dtype=np.result_type(*chunks))
    at = 0
    chunks.reverse()
    while chunks:
        c = chunks.pop()
        out[at : at + c.shape[0]] = c
        at += c.shape[0]
        del c
    return out


def _timed_name(trans) -> str:
    """``transition`` of a timed move: straight lines (synchronised, delayed or with some
    drones layered), or the planner's paths for the drones a solid blocks."""
    if trans.method == "planned":
        return f"planned (timed: {trans.info['drones_by_method']['planned']} drones around solids)"
    return f"straight (timed: {trans.method})"


def _spares_aside(show: Show, pos: np.ndarray, active: np.ndarray, target):
    """Where every drone is to be before a ``fly_to`` of the ``active`` drones to ``target``
    (their centroid's end), and how many spares move: with ``spares: stay``, the spares within
    ``min_distance`` + margin of the formation's straight corridors (each drone shifted by
    ``target`` - centroid) moved off them the least way
    (:func:`skyform.show.spares.spare_targets`), every other drone where it is; None when no
    spare is in the way (or the policy keeps them at standby or home)."""
    spec = show.spec
    if spec.spares != "stay" or active.all() or not active.any():
        return None
    goals = pos + (np.asarray(target, dtype=np.float64) - pos[active].mean(axis=0))
    goals = np.where(active[:, None], goals, pos)
    aside, moved = spare_targets("stay", pos, active, goals, show.standby, show.homes,
                                 spec.limits.min_distance,
                                 vertical_scale=spec.limits.vertical_scale)  # fmt: skip
    if not moved.any():
        return None
    return np.where(active[:, None], pos, aside), int(moved.sum())


def _legacy_method(transition: str) -> str:
    """``method`` of a straight-else-planner move (show.straight's names)."""
    if transition.startswith("planned"):
        return "planned"
    return "layered" if "layered" in transition else "synchronised"


def show_summary(records: list[dict]) -> list[dict]:
    return [
        {
            k: r[k]
            for k in (
                "name",
                "kind",
                "transition",
                "reached",
                "hold_s",
                "points",
                "parked",
                "method",
                "duration_s",
                "bound_s",
                "ratio",
            )
            if k in r
        }
        for r in records
    ]


def envelope_scenario(show: Show, iterations: int, spot: np.ndarray | None = None):
    """The Scenario a show's result folder carries: independent drones from home to the home
    they land on (``spot`` (n,): its index, default each drone's own), the show's obstacles,
    limits and method; ``rho_rep`` at most 0.95 x the homes' spacing (the scenario check's
    rule for goals)."""
    from skyform.scenario.model import Scenario

    spec = show.spec
    rho = tr.transition_rho(show.homes, spec.params.rho_rep)
    homes = show.homes.tolist()
    lands = homes if spot is None else show.homes[spot].tolist()
    return Scenario.model_validate(
        {
            "name": spec.name,
            "description": spec.description,
            "method": spec.method.value,
            "params": spec.params.model_copy(update={"rho_rep": rho}).model_dump(),
            "drones": [{"start": h, "goal": g} for h, g in zip(homes, lands, strict=True)],
            "obstacles": [o.model_dump() for o in spec.obstacles],
            "stop": {
                "goal_tolerance": spec.stop.goal_tolerance,
                "max_iterations": max(1, iterations),
            },
            "limits": spec.limits.model_dump(),
        }
    )
