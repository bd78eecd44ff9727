"""Saving a PlanResult to a result folder and reading it back.

A result folder holds ``trajectory.csv`` (iteration, drone, x, y, z), ``trajectory.npz``,
``metrics.json``, ``events.csv`` and ``scenario.yaml`` (the validated scenario, so every later
command works from the folder alone).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import yaml

from .atomic import atomic_dir
from .minima import Event
from .params import Method
from .planner import PlanResult
from .scenario import ScenarioError, load_scenario

NPZ_KEYS = ("trajectory", "reached", "min_separation", "path_length")


def write_trajectory_csv(path: Path, trajectory: np.ndarray, names) -> None:
    frames, n, _ = trajectory.shape
    it = np.repeat(np.arange(frames), n)
    drone = np.tile(np.arange(n), frames)
    flat = trajectory.reshape(-1, 3)
    with open(path, "w", newline="") as fh:
        fh.write("iteration,drone,name,x,y,z\n")
        name_arr = np.asarray(names, dtype=object)[drone]
        chunk = 200_000
        for s in range(0, flat.shape[0], chunk):
            e = s + chunk
            rows = zip(
                it[s:e].tolist(),
                drone[s:e].tolist(),
                name_arr[s:e].tolist(),
                *(np.round(flat[s:e, c], 6).tolist() for c in range(3)),
                strict=True,
            )
            fh.writelines(f"{a},{b},{c},{x!r},{y!r},{z!r}\n" for a, b, c, x, y, z in rows)


EVENT_FIELDS = ("iteration", "drone", "name", "x", "y", "z", "type", "obstacles", "escape")


def write_events_csv(path: Path, events: list[Event], names) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(EVENT_FIELDS)
        for e in events:
            w.writerow(
                [
                    e.iteration,
                    e.drone,
                    names[e.drone],
                    *e.position,
                    e.type,
                    " ".join(str(j) for j in e.obstacles),
                    e.escape,
                ]
            )


def save_result(result: PlanResult, out: str | Path) -> Path:
    """Write ``result`` to the folder ``out`` atomically (see :func:`skyform.atomic.atomic_dir`)."""
    with atomic_dir(out) as tmp:
        np.savez(
            tmp / "trajectory.npz",
            **{k: np.asarray(getattr(result, k)) for k in NPZ_KEYS},
            goals=result.goals,
        )
        (tmp / "metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n")
        (tmp / "scenario.yaml").write_text(
            yaml.safe_dump(result.scenario.to_dict(), sort_keys=False)
        )
        write_events_csv(tmp / "events.csv", result.events, result.names)
        write_trajectory_csv(tmp / "trajectory.csv", result.trajectory, result.names)
    return Path(out)


def _read_events(path: Path) -> list[Event]:
    if not path.is_file():
        return []
    out = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            out.append(
                Event(
                    iteration=int(row["iteration"]),
                    drone=int(row["drone"]),
                    position=(float(row["x"]), float(row["y"]), float(row["z"])),
                    type=int(row["type"]),
                    obstacles=tuple(int(v) for v in row["obstacles"].split()),
                    escape=row["escape"],
                )
            )
    return out


def load_result(folder: str | Path) -> PlanResult:
    """Read a result folder written by :func:`save_result` (or ``skyform run --out``)."""
    folder = Path(folder)
    src = str(folder)
    if not folder.is_dir():
        raise ScenarioError("no such result folder", source=src)
    for name in ("trajectory.npz", "metrics.json", "scenario.yaml"):
        if not (folder / name).is_file():
            raise ScenarioError(f"missing {name}: not a skyform result folder", source=src)
    scenario = load_scenario(folder / "scenario.yaml")
    try:
        metrics = json.loads((folder / "metrics.json").read_text())
        method = Method(metrics["method"])
    except (ValueError, KeyError, TypeError) as e:
        raise ScenarioError(f"metrics.json: unreadable ({e})", source=src) from None
    try:
        with np.load(folder / "trajectory.npz", allow_pickle=False) as z:
            arrays = {k: z[k] for k in NPZ_KEYS}
    except (ValueError, KeyError, OSError) as e:
        raise ScenarioError(f"trajectory.npz: unreadable ({e})", source=src) from None
    setup = scenario.setup()
    traj = np.asarray(arrays["trajectory"], dtype=np.float64)
    if traj.ndim != 3 or traj.shape[1:] != (setup.starts.shape[0], 3):
        raise ScenarioError(
            f"trajectory.npz: shape {traj.shape} does not match {setup.starts.shape[0]} drones",
            source=src,
        )
    if not np.isfinite(traj).all():
        raise ScenarioError("trajectory.npz: trajectory holds NaN or infinity", source=src)
    return PlanResult(
        scenario=scenario,
        method=method,
        params=scenario.params,
        setup=setup,
        trajectory=traj,
        # recomputed, never trusted from the file: arrived means within tolerance at the end
        reached=np.linalg.norm(traj[-1] - setup.goals, axis=1) <= scenario.stop.goal_tolerance,
        min_separation=np.asarray(arrays["min_separation"], dtype=np.float64),
        path_length=np.asarray(arrays["path_length"], dtype=np.float64),
        events=_read_events(folder / "events.csv"),
        planning_time_s=float(metrics.get("planning_time_s") or 0.0),
        metrics=metrics,
    )
