"""The paper's comparison, reproduced: both methods (and the improved method's parts) on the same
generated scenarios, with the same parameters.

:func:`compare` plans every case of a suite (:mod:`skyform.suites`) with every configuration of
:data:`CONFIGS` and aggregates per configuration:

``reachability``            drones that ended within goal_tolerance of their goal / all drones
``local_minima_per_show``   local-minimum occurrences (events) per show
``mean_path_length_m``      distance flown per drone, averaged over drones and shows [m]
``step_time_ms``            planning wall time / iterations, over all shows [ms]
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

Every configuration plans the very same Scenario; only ``method`` and the improved method's
switches (``Params.goal_scaled``, ``escape``, ``weighted``) differ, applied with
``params.model_copy(update=...)`` on the scenario's own parameters (the paper's table).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from .params import Method
from .planner import PlanResult, plan
from .scenario import Scenario
from .suites import generate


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

METHODS = ("traditional", "improved")
ABLATIONS = ("repulsion_only", "plus_type1", "improved")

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
    }


Progress = Callable[[int, int, str], None]
"""progress(done, total, label)"""


def compare(
    suite: str,
    runs: int,
    seed: int = 0,
    collision_distance: float = 1.0,
    configs: Iterable[Config] = CONFIGS,
    progress: Progress | None = None,
    on_scenario: Callable[[Scenario], None] | None = None,
) -> dict:
    """Plan ``runs`` cases of ``suite`` (seed ``seed``) with every configuration.

    Returns
    -------
    dict
        ``{"suite", "runs", "seed", "collision_distance_m", "methods": {"traditional": {...},
        "improved": {...}}, "ablations": {"repulsion_only": ..., "plus_type1": ...,
        "improved": ...}, "records": {config key: [per-show records]}}``; the metric keys are
        :data:`METRIC_KEYS` (plus the extras listed in the module docstring).
    """
    configs = tuple(configs)
    records: dict[str, list[dict]] = {c.key: [] for c in configs}
    total = runs * len(configs)
    done = 0
    for i in range(runs):
        scn = generate(suite, seed, i)
        if on_scenario is not None:
            on_scenario(scn)
        for cfg in configs:
            if progress is not None:
                progress(done, total, f"{scn.name} {cfg.key}")
            res = plan(configured(scn, cfg), cfg.method)
            records[cfg.key].append(run_record(res, collision_distance))
            done += 1
    if progress is not None:
        progress(done, total, "done")
    summary = {c.key: aggregate(records[c.key]) for c in configs}
    return {
        "suite": suite,
        "runs": runs,
        "seed": seed,
        "collision_distance_m": collision_distance,
        "methods": {k: summary[k] for k in METHODS if k in summary},
        # the improved method part by part (its last step is the full improved method)
        "ablations": (
            {k: summary[k] for k in ABLATIONS if k in summary}
            if "repulsion_only" in summary
            else {}
        ),
        "records": records,
    }
