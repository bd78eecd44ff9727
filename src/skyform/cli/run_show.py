"""``skyform run SHOW``: plan a show file, save it, print a summary (one call for the CLI)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from skyform.show.model import show_from_data
from skyform.show.plan import plan_show


def run_show(
    data,
    source: str,
    base: Path,
    method=None,
    out_dir: Path | None = None,
    as_json: bool = False,
    no_escape: bool = False,
    no_weighted: bool = False,
    no_goal_scaled: bool = False,
    console=None,
    progress_cls=None,
    no_safety: bool = False,
    paper_only: bool = False,
):
    from skyform.io.atomic import check_result_target
    from skyform.io.results import save_result

    show = show_from_data(data, source, base)
    from skyform.pipeline import switch_updates

    off = switch_updates(
        no_escape=no_escape, no_weighted=no_weighted, no_goal_scaled=no_goal_scaled,
        no_safety=no_safety, paper_only=paper_only,
    )  # fmt: skip
    upd: dict = {}
    if off:
        upd["params"] = show.spec.params.model_copy(update=off)
    if method is not None:
        upd["method"] = method
    if upd:
        show = dataclasses.replace(show, spec=show.spec.model_copy(update=upd))
    if out_dir is not None:
        check_result_target(out_dir)
    if progress_cls is not None:
        with progress_cls(f"planning show {show.spec.name}") as bar:
            result = plan_show(show, progress=bar)
    else:
        result = plan_show(show)
    if out_dir is not None:
        save_result(result, out_dir)
    m = result.metrics
    if as_json:
        print(json.dumps(m))
        return result
    p = console.print if console is not None else print
    arrived = all(r.get("reached", 0) == m["drones"] or r.get("kind") == "fly_to"
                  for r in result.scenes)  # fmt: skip
    p(
        f"{m['scenario']}: show of {m['drones']} drones, {len(result.scenes) - 2} scenes, "
        f"{m['iterations']} frames, planned in {m['planning_time_s']:.1f} s"
    )
    for r in result.scenes:
        extra = f", {r['parked']} spare (dark)" if r.get("parked") else ""
        if r.get("spares_aside"):
            extra += f", {r['spares_aside']['moved']} of them stepped aside first"
        hold = f", hold {r['hold_s']:g} s" if r.get("hold_s") else ""
        flies = ""
        if r.get("duration_s") is not None and r.get("bound_s"):
            flies = (
                f", flies {r['duration_s']:g} s = {r['ratio']:g} x its lower bound "
                f"{r['bound_s']:g} s"
            )
        elif r.get("bound_s"):  # timed with the show: check and scenes.json give the seconds
            flies = f", lower bound {r['bound_s']:g} s (check gives its flown seconds)"
        p(
            f"  {r['kind']:9} {r['name']:16} {r['transition']}: {r['reached']} arrived"
            f"{extra}{hold}{flies}"
        )
        if r.get("moving_fallback"):  # a transition no wait for the moving solids cleared
            p(f"  {'':9} {'':16} {r['moving_fallback']}")
    if any(o.motion is not None or o.active is not None for o in show.spec.obstacles):
        p("  moving solids: each phase waits for them when the show is timed (see check)")
    if not arrived:
        p("  NOT every drone reached every formation (see scenes.json)")
    if out_dir is not None:
        p(f"  wrote {out_dir}")
    return result
