"""Transitions at scale: storyboards written the way a designer would, flown and checked.

For every storyboard and every transition (each formation scene and the landing) prints, as one
JSON object per storyboard: drones, ``duration_s`` (as timed), ``bound_s`` (every point of the
new formation must be reached by some drone: max over points of min over drones of the
rest-to-rest time; a landing on any home: also every drone at some home's standby point, the
larger of the two; on its own home: each drone to its own standby point), ``ratio``, ``method``,
planning seconds and whether ``check_show`` finds no violation in that transition (and for the
whole show), and ``straight_lines``: the same transition flown as Skybrush flies it
(synchronised straight lines from skyform's assignment, each lasting the slowest drone's
minimum, no obstacle avoidance) with its duration, ratio, smallest pair separation and solid
clearance, which may be below the limits (reported, not refused); ``assignment_floor_s``: no
transition is shorter whatever its assignment (the least, over one-to-one assignments, of the
longest rest-to-rest move; a landing on its own homes has its assignment fixed: its bound), and
``ratio_to_floor``. ``--before`` also flies the
default path (``transition: straight``, ``spares: standby``) in the same run, where it is
feasible; the main figures fly ``transition: timed, spares: stay, landing: any`` (``--landing
home``: every drone back to its own home, the default of a show file; ``any``: the landing
bound is then every home reached and every drone at one).

    PYTHONPATH=src python benchmarks/storyboards.py                 # every storyboard, after only
    PYTHONPATH=src python benchmarks/storyboards.py --before tower-400 text-1000
    PYTHONPATH=src python benchmarks/storyboards.py --plan-only scale-10k    # planning only
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import yaml

from skyform.safety.check import Limits, check_show
from skyform.scenario.errors import ScenarioError
from skyform.scenario.load import builtin_text
from skyform.show import plan_show, show_from_data, time_show
from skyform.show.bottleneck import assignment_floor
from skyform.show.straight import rest_to_rest_time
from skyform.show.transitions import closest_approach, segment_clearance

STORYBOARDS = {
    # a 2,000-drone show: a carpet over the field, a globe, a wall, a word with the rest dark
    "carpet-2000": """
name: carpet-2000
fleet: 2000
homes: {grid: {spacing: 3}}
scenes:
  - name: carpet
    formation: {shape: grid, center: [0, 0, 30], spacing: 3, plane: xy}
    hold_s: 5
    color: "#2040ff"
  - name: globe
    formation: {shape: sphere, center: [0, 0, 70], radius: 38}
    hold_s: 5
    color: "#20ff60"
  - name: wall
    formation: {shape: grid, center: [0, 0, 70], spacing: 2.5, columns: 50, plane: xz}
    hold_s: 5
    color: "#ffffff"
  - name: word
    formation: {shape: text, text: "SKY", center: [0, 0, 70], height: 60, count: 250}
    hold_s: 8
    color: "#ff3030"
""",
    # 400 drones: a wall, then a sphere on the other side of a tower
    "tower-400": """
name: tower-400
fleet: 400
homes: {grid: {spacing: 3, origin: [0, -60]}}
scenes:
  - name: wall
    formation: {shape: grid, center: [0, -40, 45], spacing: 3, columns: 20, plane: xz}
    hold_s: 5
  - name: sphere
    formation: {shape: sphere, center: [0, 40, 45], radius: 18}
    hold_s: 5
    color: "#ffa020"
obstacles:
  - {type: cylinder, x: 0, y: 0, radius: 10, height: 90, name: tower}
""",
    # 1,000 drones: a word of 180 points (820 spares dark), then everyone in a sphere
    "text-1000": """
name: text-1000
fleet: 1000
homes: {grid: {spacing: 3}}
scenes:
  - name: grid
    formation: {shape: grid, center: [0, 0, 50], spacing: 3, columns: 40, plane: xz}
    hold_s: 4
  - name: hello
    formation: {shape: text, text: "HELLO", center: [0, 0, 50], height: 36, count: 180}
    hold_s: 6
    color: "#ff40a0"
  - name: sphere
    formation: {shape: sphere, center: [0, 0, 60], radius: 28}
    hold_s: 5
    color: "#40c0ff"
""",
    # 240 drones as a designer writes them, untuned: a ring of 60 over the field, a ball, the
    # word "OK" of 90 points in the ball's middle plane, a 60 m mast at the field's edge
    # (0.3 m beside one drone's standby point, so that drone lands right past it)
    "designer-240": """
name: designer-240
fleet: 240
homes: {grid: {spacing: 3}}
scenes:
  - name: ring
    formation: {shape: ring, center: [0, 0, 30], radius: 20, count: 60, plane: xy}
    hold_s: 5
    color: "#ffd040"
  - name: ball
    formation: {shape: sphere, center: [0, 0, 40], radius: 16}
    hold_s: 5
    color: "#40a0ff"
  - name: ok
    formation: {shape: text, text: "OK", center: [0, 0, 40], height: 24, count: 90}
    hold_s: 6
    color: "#ff4060"
obstacles:
  - {type: cylinder, x: 24, y: 8, radius: 1.5, height: 60, name: mast}
""",
    # 10,000 drones: a carpet, a sphere, home
    "sphere-10k": """
name: sphere-10k
fleet: 10000
homes: {grid: {spacing: 3}}
limits: {max_altitude: 250}
scenes:
  - name: carpet
    formation: {shape: grid, center: [0, 0, 40], spacing: 3, plane: xy}
    hold_s: 5
  - name: sphere
    formation: {shape: sphere, center: [0, 0, 120], radius: 85}
    hold_s: 5
    color: "#ff8000"
""",
}


def _tall(base: str, changes: dict) -> str:
    """Storyboard ``base`` with the values at the dotted paths of ``changes`` (``scenes.0.
    formation.spacing``) replaced and ``-tall`` added to its name: its formations' vertical
    neighbours at least 4 m apart (walls in the xz plane at 4 m, words taller, spheres wider),
    what a downwash limit of 4 m (``--vertical 4``) accepts as written; the originals are
    refused there (docs/benchmarks.md)."""
    data = yaml.safe_load(STORYBOARDS[base])
    data["name"] = f"{base}-tall"
    for path, value in changes.items():
        *head, last = path.split(".")
        node = data
        for key in head:
            node = node[int(key)] if isinstance(node, list) else node[key]
        node[last] = value
    return yaml.safe_dump(data, sort_keys=False)


def scale_storyboard(n: int) -> str:
    """The five-scene storyboard at show scale (n = 10,000 or 20,000 drones): a carpet, a
    sphere, a wall beyond the carpet's edge, a word on the wall lit by a tenth of the fleet (the
    rest dark), and the landing, with two towers just in front of the wall, in the straight
    paths to it and from it."""
    side = math.ceil(math.sqrt(n)) * 3.0  # the carpet's width at 3 m
    radius = round(math.sqrt(n * 9.0 / (4 * math.pi)) + 1, 1)  # about 3 m between points
    columns = 160 if n <= 10000 else 220
    rows = math.ceil(n / columns)
    wall_z = 30 + rows * 2.5 / 2
    wall_y = round(side / 2 + 20, 1)
    tower_x = round(side / 5, 1)
    tower = f"y: {wall_y - 10}, radius: 4, height: {round(wall_z, 1)}"
    return f"""
name: scale-{n // 1000}k
fleet: {n}
homes: {{grid: {{spacing: 3}}}}
limits: {{max_altitude: {math.ceil(max(wall_z + rows * 1.25, 30 + 2 * radius) + 30)}}}
scenes:
  - name: carpet
    formation: {{shape: grid, center: [0, 0, 40], spacing: 3, plane: xy}}
    hold_s: 5
  - name: sphere
    formation: {{shape: sphere, center: [0, 0, {round(50 + radius, 1)}], radius: {radius}}}
    hold_s: 5
    color: "#ff8000"
  - name: wall
    formation: {{shape: grid, center: [0, {wall_y}, {wall_z}], spacing: 2.5,
                columns: {columns}, plane: xz}}
    hold_s: 5
    color: "#ffffff"
  - name: word
    formation: {{shape: text, text: "SKYFORM", center: [0, {wall_y}, {wall_z}],
                height: {round(rows * 2.5 * 0.6, 1)}, count: {n // 10}}}
    hold_s: 8
    color: "#ff3030"
obstacles:
  - {{type: cylinder, x: {tower_x}, {tower}, name: east}}
  - {{type: cylinder, x: {-tower_x}, {tower}, name: west}}
"""


STORYBOARDS["text-1000-tall"] = _tall("text-1000", {
    "scenes.0.formation.center": [0, 0, 62], "scenes.0.formation.spacing": 4,
    "scenes.1.formation.center": [0, 0, 62], "scenes.1.formation.height": 48,
    "scenes.2.formation.center": [0, 0, 58], "scenes.2.formation.radius": 38,
})  # fmt: skip
STORYBOARDS["tower-400-tall"] = _tall("tower-400", {
    "scenes.0.formation.spacing": 4,
    "scenes.1.formation.center": [0, 44, 45], "scenes.1.formation.radius": 24,
})  # fmt: skip
STORYBOARDS["carpet-2000-tall"] = _tall("carpet-2000", {
    "limits": {"max_altitude": 200},
    "scenes.1.formation.center": [0, 0, 80], "scenes.1.formation.radius": 52,
    "scenes.2.formation.center": [0, 0, 92], "scenes.2.formation.spacing": 4,
    "scenes.3.formation.center": [0, 0, 92], "scenes.3.formation.height": 80,
})  # fmt: skip
STORYBOARDS["designer-240-tall"] = _tall("designer-240", {
    "scenes.1.formation.center": [0, 0, 42], "scenes.1.formation.radius": 20,
    "scenes.2.formation.center": [0, 0, 42], "scenes.2.formation.height": 48,
})  # fmt: skip
STORYBOARDS["show-1k"] = builtin_text("show-1k")  # the built-in show (a fly_to scene too)
STORYBOARDS["show-1k-tall"] = _tall("show-1k", {
    "scenes.0.formation.center": [0, 60, 62], "scenes.0.formation.spacing": 4,
})  # fmt: skip
STORYBOARDS["scale-10k"] = scale_storyboard(10000)
STORYBOARDS["scale-20k"] = scale_storyboard(20000)


SEPARATION_REACH = 4.0  # [m] pairs farther than this apart all the way are not measured


def straight_lines(a, b, limits, obstacles) -> dict:
    """The same transition as Skybrush flies it: every drone on its straight line a_i -> b_i
    (skyform's assignment and end points), all with one common progress lasting the slowest
    drone's minimum (rest to rest at the limits), no obstacle avoidance; its duration, its
    smallest pair separation (exact for synchronised lines; which may be below min_distance)
    and smallest solid clearance (may be < 0)."""
    lim = limits
    t = rest_to_rest_time(b - a, lim.max_speed_xy, lim.max_speed_z, lim.max_acceleration)
    _, dist, _ = closest_approach(a, b, SEPARATION_REACH)
    cl, _ = segment_clearance(a, b, obstacles)
    return {
        "duration_s": round(float(t.max(initial=0.0)), 3),
        "min_pair_distance_m": round(float(dist.min()), 3) if dist.size else None,
        "pairs_below_min_distance": int((dist < limits.min_distance).sum()),
        "min_clearance_m": round(float(cl.min()), 3) if np.isfinite(cl).any() else None,
    }


def _fly(data: dict, plan_only: bool = False) -> dict:
    t0 = time.perf_counter()
    show = show_from_data(data)
    result = plan_show(show)
    t1 = time.perf_counter()
    if plan_only:  # the plan's own figures; neither timed nor checked
        timed = report = None
        figures = {r["name"]: r for r in result.scenes}
        spans: dict = {}
    else:
        timed = time_show(result)
        report = check_show(timed, result.setup.obstacles, Limits.from_scenario(show.spec.limits))
        figures = {f["name"]: f for f in timed.info["scenes"]}
        spans = {name.removeprefix("scene:"): (a, b) for name, a, b in timed.segments}
    t2 = time.perf_counter()
    rows = []
    points = {sc.name: sc.points for sc in show.scenes}
    for rec in result.scenes:
        if rec["kind"] not in ("formation", "landing"):
            continue
        f = figures[rec["name"]]
        bad = None
        if timed is not None and report is not None:
            a, b = spans.get(rec["name"], (0.0, timed.duration))
            bad = [v for v in report.violations if v.start <= b and v.end >= a]
        f0, f1 = rec["legs"][0]
        sky = straight_lines(
            result.trajectory[f0], result.trajectory[f1], show.spec.limits, show.obstacles
        )
        if f.get("bound_s") and sky["duration_s"]:
            sky["ratio"] = round(sky["duration_s"] / f["bound_s"], 3)
        # no assignment does better: a landing on its own homes has it fixed (its bound), a
        # formation's (and a landing on any home) is the least longest move over one-to-one
        # assignments
        floor = f.get("bound_s")
        if rec["kind"] == "formation":
            floor = assignment_floor(result.trajectory[f0], points[rec["name"]], show.spec.limits)
        elif rec.get("landing") == "any":  # the homes assigned like a formation's points
            floor = assignment_floor(result.trajectory[f0], show.standby, show.spec.limits)
        dur = f.get("duration_s")
        rows.append(
            {
                "transition": rec["name"],
                "drones": show.n,
                "moving": rec.get("points", show.n),
                "duration_s": f.get("duration_s"),
                "bound_s": f.get("bound_s"),
                "ratio": f.get("ratio"),
                "method": rec.get("method"),
                "transition_name": rec["transition"],
                "planning_s": rec.get("planning_s"),
                "spares_moved": rec.get("spares_moved"),
                "check_passes": None if bad is None else not bad,
                "assignment_floor_s": None if floor is None else round(floor, 3),
                "ratio_to_floor": round(dur / floor, 3) if dur and floor else None,
                "straight_lines": sky,
            }
        )
    out = {"transitions": rows, "plan_s": round(t1 - t0, 2)}
    if timed is not None and report is not None:
        out.update(
            time_and_check_s=round(t2 - t1, 2),
            flight_s=round(timed.duration, 1),
            safe=report.safe,
            failed_checks=[c.name for c in report.failed()],
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help=f"storyboards (default all: {', '.join(STORYBOARDS)})")
    ap.add_argument(
        "--before", action="store_true", help="also fly the default transitions (straight, standby)"
    )
    ap.add_argument(
        "--plan-only",
        action="store_true",
        help="plan only (no timing, no check): the transitions' planned figures",
    )
    ap.add_argument(
        "--landing",
        choices=("any", "home"),
        default="any",
        help="the landing of the main figures: on any home (default) or each on its own",
    )
    ap.add_argument(
        "--vertical",
        type=float,
        default=None,
        metavar="V",
        help="also fly it with limits.min_vertical_distance = V [m] (downwash), in the same run",
    )
    args = ap.parse_args()
    for name in args.names or list(STORYBOARDS):
        data = yaml.safe_load(STORYBOARDS[name])
        out: dict = {"storyboard": name, "drones": data["fleet"], "landing": args.landing}
        timed = {**data, "transition": "timed", "spares": "stay", "landing": args.landing}
        out["after"] = _fly(timed, args.plan_only)
        if args.vertical is not None:
            limits = {**data.get("limits", {}), "min_vertical_distance": args.vertical}
            out["vertical"] = {"min_vertical_distance": args.vertical}
            try:
                out["vertical"].update(_fly({**timed, "limits": limits}, args.plan_only))
            except ScenarioError as e:  # a formation whose own points break the ellipsoid
                out["vertical"]["refused"] = str(e)
        if args.before:
            out["before"] = _fly({**data, "transition": "straight", "spares": "standby"})
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
