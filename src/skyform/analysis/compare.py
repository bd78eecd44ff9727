"""The paper's comparison, reproduced: both methods (and the improved method's parts) on the same
generated scenarios, with the same parameters.

:func:`compare` plans every case of a suite (:mod:`skyform.analysis.suites`) with every
configuration of
:data:`CONFIGS` and aggregates per configuration:

``reachability``            drones that ended within goal_tolerance of their goal / all drones
``local_minima_per_show``   local-minimum occurrences (events) per show
``mean_path_length_m``      distance flown per drone, averaged over drones and shows [m]
``step_time_ms``            planning wall time / iterations, over all shows [ms] (each
                            process first plans a few iterations per method, untimed, so
                            compiling or loading the kernels is not counted)
``reversals_per_drone``     heading reversals (consecutive steps turning > 90 deg) per drone
                            per show
``turning_rad``             total turning angle per drone per show [rad]
``min_separation_m``        smallest distance between two drones in any show [m]
``shows_with_collision``    shows in which some pair came closer than ``collision_distance``

and, beside them, ``type1_minima_per_show`` and ``type2_minima_per_show`` (the paper's two
kinds among the occurrences), ``mean_path_length_arrived_m`` (over the drones that arrived:
a drone stuck for the rest of the run adds a step per iteration to the plain mean),
``shows``, ``shows_all_arrived``, ``mean_iterations``,
``min_obstacle_clearance_m`` (smallest true 3D distance to a solid, any show) and
``shows_inside_obstacle`` (shows in which a drone's path entered a solid).

With ``check=True`` (the default) every show is also timed and checked as ``skyform check``
would (:func:`skyform.pipeline.fly`: timed under the scenario's ``limits`` with takeoff and
landing, fitted, and checked against them): ``shows_passing_check`` counts the shows that
pass, ``median_duration_s`` / ``max_duration_s`` are the timed shows' lengths.

Every configuration plans the very same Scenario; only ``method`` and the improved method's
switches (``Params.goal_scaled``, ``escape``, ``weighted``, ``paper_only``) differ, applied with
``params.model_copy(update=...)`` on the scenario's own parameters (the paper's table).

The plans are independent: :func:`compare` hands them to :func:`skyform.analysis.parallel.run_tasks`
(in this process, a local Dask cluster, or a running one) and gathers them in order, so the
figures do not depend on where they ran; only the timings (``planning_time_s``,
``step_time_ms``) do.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from skyform.analysis.suites import generate
from skyform.apf.planner import PlanResult, plan
from skyform.core.params import Method
from skyform.flight.metrics import FLIGHT_KEYS
from skyform.scenario.model import Scenario


@dataclass(frozen=True)
class Config:
    key: str
    label: str
    method: Method
    switches: dict


CONFIGS: tuple[Config, ...] = (
    Config("traditional", "traditional", Method.traditional, {}),
    Config(
        "repulsion_only",
        "improved repulsion only",
        Method.improved,
        {"goal_scaled": True, "escape": False, "weighted": False},
    ),
    Config(
        "plus_type1",
        "+ Type 1 escape",
        Method.improved,
        {"goal_scaled": True, "escape": True, "weighted": False},
    ),
    Config(
        "improved",
        "+ Type 2 weighting (improved)",
        Method.improved,
        {"goal_scaled": True, "escape": True, "weighted": True},
    ),
)
"""The columns: the two methods, and the improved method built up part by part (its last step
is the full improved method)."""

PAPER_ONLY_CONFIGS: tuple[Config, ...] = (
    Config(
        "traditional_paper", "traditional, paper only", Method.traditional, {"paper_only": True}
    ),
    Config("improved_paper", "improved, paper only", Method.improved, {"paper_only": True}),
)
"""The paper's bare loop, every addition of ours off (contracts: ``Params.paper_only``)."""

CONFIGS = CONFIGS + PAPER_ONLY_CONFIGS

METHODS = ("traditional", "improved")
ABLATIONS = ("repulsion_only", "plus_type1", "improved")
PAPER_ONLY = ("traditional_paper", "improved_paper")
CONFIG_BY_KEY = {c.key: c for c in (*CONFIGS, *PAPER_ONLY_CONFIGS)}

PAPER = {
    "reachability": (0.70, 0.98),
    "local_minima_per_show": (15, 2),
    "mean_path_length_m": (120, 110),
    "step_time_ms": (5, 6),
    "oscillation_change": -0.30,
}
"""The paper's claims (10 drones, 5 obstacles; oscillation: 'up to 50 drones')."""

METRIC_KEYS = (
    "reachability",
    "local_minima_per_show",
    "mean_path_length_m",
    "step_time_ms",
    "reversals_per_drone",
    "turning_rad",
    "min_separation_m",
    "shows_with_collision",
)


def configured(scenario: Scenario, cfg: Config) -> Scenario:
    """The scenario with the configuration's switches set on its own parameters."""
    if not cfg.switches:
        return scenario
    params = scenario.params.model_copy(update=cfg.switches)
    return scenario.model_copy(update={"params": params})


def run_record(result: PlanResult, collision_distance: float) -> dict:
    """The per-show numbers the aggregate is made of."""
    m = result.metrics
    n = m["drones"]
    sep = m["min_separation_m"]
    sep = math.inf if sep is None else float(sep)
    clear = m["min_obstacle_clearance_m"]
    clear = math.inf if clear is None else float(clear)
    return {
        "scenario": m["scenario"],
        "drones": n,
        "reached": m["reached"],
        "iterations": m["iterations"],
        "planning_time_s": result.planning_time_s,
        "local_minima": m["local_minima"],
        "local_minima_type1": sum(e.type == 1 for e in result.events),
        "local_minima_type2": sum(e.type == 2 for e in result.events),
        "mean_path_length_m": float(result.path_length.mean()),
        "path_length_arrived_sum_m": float(result.path_length[result.reached].sum()),
        "reversals_per_drone": m["reversals_per_drone"],
        "turning_rad": m["turning_rad"],
        "min_separation_m": sep,
        "collision": sep < collision_distance,
        "min_obstacle_clearance_m": clear,
        "inside_obstacle": clear < 0,
    }


def check_record(result: PlanResult) -> dict:
    """Time the plan under the scenario's limits and check it as ``skyform check`` does
    (:func:`skyform.pipeline.fly`: takeoff and landing, the fitted curve, the scenario's limits);
    the record carries its verdict and every flight metric (``report.extra["flight"]``)."""
    from skyform.pipeline import fly

    report = fly(result).report
    metrics = {k: report.extra.get("flight", {}).get(k) for k in FLIGHT_KEYS}
    sep = next((c.worst for c in report.checks if c.name == "separation"), None)
    return {
        "passes_check": bool(report.safe),
        "failed_checks": " ".join(c.name for c in report.failed()),
        # continuous time, over the timed curve; inf when no pair came within 1.5 x the limit
        "check_min_separation_m": math.inf if sep is None else float(sep),
        **metrics,
    }


_WARM: set = set()
WARM_ITERATIONS = 30


def _warm(scenario: Scenario, method: str) -> None:
    """Once per process and method: plan ``scenario`` for a few iterations first, so that
    compiling the kernels (or loading them from the cache) is not counted in the first show's
    planning time (``step_time_ms``)."""
    key = str(method)
    if key in _WARM:
        return
    stop = scenario.stop.model_copy(update={"max_iterations": WARM_ITERATIONS})
    plan(scenario.model_copy(update={"stop": stop}), method)
    _WARM.add(key)


def plan_case(scenario: Scenario, method: str, collision_distance: float, check: bool) -> dict:
    """One show: plan, record and (``check``) time and check it. The task a worker runs."""
    _warm(scenario, method)
    res = plan(scenario, method)
    rec = run_record(res, collision_distance)
    if check:
        rec.update(check_record(res))
    return rec


def aggregate(records: list[dict]) -> dict:
    """The comparison's figures for one configuration from its per-show records."""
    if not records:
        return {}
    drones = sum(r["drones"] for r in records)
    reached = sum(r["reached"] for r in records)
    iters = sum(r["iterations"] for r in records)
    sep = min(r["min_separation_m"] for r in records)
    clear = min(r["min_obstacle_clearance_m"] for r in records)

    def mean(key):
        return float(np.mean([r[key] for r in records]))

    def num(x):
        return None if not math.isfinite(x) else round(float(x), 6)

    return {
        "reachability": round(reached / drones, 6),
        "local_minima_per_show": round(mean("local_minima"), 6),
        "type1_minima_per_show": round(mean("local_minima_type1"), 6),
        "type2_minima_per_show": round(mean("local_minima_type2"), 6),
        "mean_path_length_m": round(mean("mean_path_length_m"), 6),
        "mean_path_length_arrived_m": num(
            sum(r["path_length_arrived_sum_m"] for r in records) / reached if reached else math.nan
        ),
        "step_time_ms": round(1e3 * sum(r["planning_time_s"] for r in records) / max(iters, 1), 6),
        "reversals_per_drone": round(mean("reversals_per_drone"), 6),
        "turning_rad": round(mean("turning_rad"), 6),
        "min_separation_m": num(sep),
        "shows_with_collision": sum(r["collision"] for r in records),
        "shows": len(records),
        "shows_all_arrived": sum(r["reached"] == r["drones"] for r in records),
        "mean_iterations": round(iters / len(records), 3),
        "min_obstacle_clearance_m": num(clear),
        "shows_inside_obstacle": sum(r["inside_obstacle"] for r in records),
        **_check_aggregate(records, num),
    }


def _check_aggregate(records: list[dict], num) -> dict:
    if not all("passes_check" in r for r in records):
        return {}
    out: dict[str, Any] = {
        "shows_passing_check": sum(bool(r["passes_check"]) for r in records),
        "min_separation_check_m": num(min(r["check_min_separation_m"] for r in records)),
    }
    for key in FLIGHT_KEYS:
        vals = [r[key] for r in records if r.get(key) is not None]
        if len(vals) == len(records):
            out[f"median_{key}"] = round(float(np.median(vals)), 6)
            out[f"max_{key}"] = round(float(np.max(vals)), 6)
    return out


Progress = Callable[[int, int], None]
"""progress(done, total)"""


def compare(
    suite: str,
    runs: int,
    seed: int = 0,
    collision_distance: float = 1.0,
    configs: Iterable[Config] = CONFIGS,
    progress: Progress | None = None,
    on_scenario: Callable[[Scenario], None] | None = None,
    *,
    check: bool = True,
    engine=None,
) -> dict:
    """Plan ``runs`` cases of ``suite`` (seed ``seed``) with every configuration.

    ``engine`` (:class:`skyform.analysis.parallel.Engine`, default
    :func:`skyform.analysis.parallel.choose`) says
    where the plans run; the result is the same wherever they ran (timings aside).

    Returns
    -------
    dict
        ``{"suite", "runs", "seed", "collision_distance_m", "check", "methods": {"traditional":
        {...}, "improved": {...}}, "ablations": {"repulsion_only": ..., "plus_type1": ...,
        "improved": ...}, "paper_only": {"traditional": ..., "improved": ...}, "records":
        {config key: [per-show records]}}``; the metric keys are :data:`METRIC_KEYS` (plus the
        extras listed in the module docstring).
    """
    from skyform.analysis.parallel import choose, run_tasks

    configs = tuple(configs)
    tasks = []
    for i in range(runs):
        scn = generate(suite, seed, i)
        if on_scenario is not None:
            on_scenario(scn)
        for cfg in configs:
            tasks.append((configured(scn, cfg), cfg.method.value, collision_distance, check))
    engine = engine or choose(len(tasks))
    flat = run_tasks(plan_case, tasks, engine, progress=progress, label="compare")
    records: dict[str, list[dict]] = {c.key: flat[j :: len(configs)] for j, c in enumerate(configs)}
    summary = {c.key: aggregate(records[c.key]) for c in configs}
    return {
        "suite": suite,
        "runs": runs,
        "seed": seed,
        "collision_distance_m": collision_distance,
        "check": check,
        "methods": {k: summary[k] for k in METHODS if k in summary},
        # the improved method part by part (its last step is the full improved method)
        "ablations": (
            {k: summary[k] for k in ABLATIONS if k in summary}
            if "repulsion_only" in summary
            else {}
        ),
        # the paper's bare loop (Params.paper_only), keyed by method
        "paper_only": {k.removesuffix("_paper"): summary[k] for k in PAPER_ONLY if k in summary},
        "records": records,
    }


def write_compare(out_dir: str | Path, summary: dict) -> None:
    """``compare.json`` (the summary with its records) and ``runs.csv`` (a row per show and
    configuration), written as one folder that replaces ``out_dir`` whole (atomic)."""
    import csv

    from skyform.io.atomic import atomic_dir

    with atomic_dir(out_dir, marker="compare.json") as tmp:
        (tmp / "compare.json").write_text(json.dumps(summary, indent=2) + "\n")
        rows = [{"config": key, **rec} for key, recs in summary["records"].items() for rec in recs]
        with open(tmp / "runs.csv", "w", newline="") as fh:
            if rows:
                names = list(dict.fromkeys(k for r in rows for k in r))
                w = csv.DictWriter(fh, fieldnames=names)
                w.writeheader()
                w.writerows(rows)
