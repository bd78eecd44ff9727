"""The text ``skyform run`` prints: a plan's summary and its safety verdict."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from skyform.safety.rth import RthReport


def safety_verdict(m: dict) -> str:
    """One line for ``skyform run``: the plan's verdict from :func:`plan_safety`'s keys in the
    metrics ``m`` (rich markup)."""
    lim = f"{m['min_distance_limit_m']:g} m apart, {m['min_clearance_limit_m']:g} m from solids"
    if m["safe"]:
        return (
            f"[green]safe[/] as planned ({lim}): closest approach "
            f"{m['min_separation_continuous_m']} m between iterations, "
            f"layer interventions {m['safety_interventions']}"
        )
    wp, wc = m["worst_pair"], m["worst_clearance"]
    why = []
    sep = m["min_separation_continuous_m"]
    if wp is not None and (sep or 0) < m["min_distance_limit_m"]:
        why.append(f"{wp[0]} and {wp[1]} come within {sep} m between iterations {wp[2]} and "
                   f"{wp[2] + 1}")  # fmt: skip
    clr = m["min_clearance_continuous_m"]
    if wc is not None and clr is not None and clr < m["min_clearance_limit_m"]:
        why.append(f"{wc[0]} comes within {clr} m of obstacles[{wc[1]}] between iterations "
                   f"{wc[2]} and {wc[2] + 1}")  # fmt: skip
    if m["min_altitude_m"] is not None and m["min_altitude_m"] < 0:
        why.append(f"a drone goes below the ground (z = {m['min_altitude_m']} m)")
    return f"[red]NOT safe[/] as planned ({lim}): " + "; ".join(why)


def run_summary(m: dict) -> list[str]:
    """``skyform run``'s lines (rich markup) from a plan's metrics."""
    verdict = "all arrived" if m["reached"] == m["drones"] else "NOT all arrived"
    lines = [
        f"[bold]{m['scenario']}[/] ({m['method']}): {m['reached']}/{m['drones']} drones "
        f"reached their goals ({verdict}) in {m['iterations']} iterations",
        f"  mean path {m['mean_path_length_m']} m, min separation {m['min_separation_m']} m, "
        f"min obstacle clearance {m['min_obstacle_clearance_m']} m, "
        f"local minima {m['local_minima']}, {m['step_time_ms']} ms/step",
    ]
    if m["duration_s"] is not None:
        lines.append(
            f"  flies in {m['duration_s']} s, {m['duration_ratio']} x the straight-line minimum "
            f"{m['ideal_duration_s']} s (takeoff and landing not counted)"
        )
    lines.append("  " + safety_verdict(m))
    return lines


def rth_summary(report: RthReport) -> list[str]:
    """``check --rth``'s lines: the return-to-home plan's verdict and its worst moments."""
    head = "return-to-home: SAFE" if report.safe else "return-to-home: NOT SAFE"

    def fig(x: float, unit: str) -> str:  # a figure, or "-" where there is none (one drone)
        return f"{x:.2f} {unit}" if math.isfinite(x) else "-"

    lines = [
        f"{head} from {report.triggers} trigger moments: closest pair "
        f"{fig(report.worst_distance, 'm')} ({' / '.join(report.worst_pair) or '-'}), "
        f"clearance {fig(report.worst_clearance, 'm')}, speed {report.max_speed:.2f} m/s, "
        f"acceleration {report.max_acceleration:.2f} m/s^2, landing spots "
        f"{fig(report.spot_distance, 'm')} apart"
    ]
    if report.worst_trigger is not None and report.worst_moment is not None:
        lines.append(
            f"  worst pair: command at {report.worst_trigger:.2f} s, closest at "
            f"{report.worst_moment:.2f} s ({' / '.join(report.worst_phases)})"
        )
    lines += [f"  {f}" for f in report.failures[:10]]
    return lines
