"""Saving a PlanResult to a result folder and reading it back.

A result folder holds ``trajectory.csv`` (iteration, drone, x, y, z), ``trajectory.npz``,
``metrics.json``, ``events.csv`` and ``scenario.yaml`` (the validated scenario, so every later
command works from the folder alone); a show's folder also holds ``scenes.json`` (one record per
phase: takeoff, each scene, landing; see :mod:`skyform.show.plan`).
"""

from __future__ import annotations

import csv
import json
import zipfile
from pathlib import Path

import numpy as np
import yaml

from skyform.apf.minima import Event
from skyform.apf.planner import PlanResult
from skyform.core.params import Method
from skyform.io import text
from skyform.io.atomic import atomic_dir
from skyform.scenario.errors import ScenarioError
from skyform.scenario.load import load_scenario

NPZ_KEYS = ("trajectory", "reached", "min_separation", "path_length")


_XYZ_ENDS = np.frombuffer(b",,\n", dtype=np.uint8).reshape(3, 1)  # after x, y and z


def write_trajectory_csv(path: Path, trajectory: np.ndarray, names) -> None:
    """``iteration,drone,name,x,y,z`` per iteration and drone, coordinates with 6 decimals
    [m]. The text of a block of frames is made by numpy (:mod:`skyform.io.text`), no Python
    loop over the rows; the trajectory is read a block at a time (it may be memory-mapped)."""
    frames, n, _ = trajectory.shape
    who = text.join_rows([text.constant(",", n), text.integers(np.arange(n)),
                          text.constant(",", n), text.strings(names),
                          text.constant(",", n)])  # fmt: skip
    per = max(1, 500_000 // max(1, n))  # frames at a time
    with open(path, "wb") as fh:
        fh.write(b"iteration,drone,name,x,y,z\n")
        for f0 in range(0, frames, per):
            block = np.asarray(trajectory[f0 : f0 + per], dtype=np.float64)
            fb = block.shape[0]
            rows = fb * n
            w = text.fixed(block.reshape(-1), 6)  # x, y, z of every row, one width
            nums = np.concatenate(
                [w.reshape(rows, 3, -1), np.broadcast_to(_XYZ_ENDS, (rows, 3, 1))], axis=2
            ).reshape(rows, -1)
            its = text.integers(np.repeat(np.arange(f0, f0 + fb), n))
            mat = text.join_rows([its, np.tile(who, (fb, 1)), nums])
            fh.write(text.to_bytes(mat))


EVENT_FIELDS = ("iteration", "drone", "name", "x", "y", "z", "type", "obstacles", "escape",
                "duration", "detections")  # fmt: skip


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
                    e.duration,
                    e.detections,
                ]
            )


def save_result(result: PlanResult, out: str | Path) -> Path:
    """Write ``result`` to the folder ``out`` atomically (see
    :func:`skyform.io.atomic.atomic_dir`)."""
    with atomic_dir(out) as tmp:
        np.savez(
            tmp / "trajectory.npz",
            # numpy's stubs: an unpacked dict of arrays might also fill allow_pickle (a bool)
            **{k: np.asarray(getattr(result, k)) for k in NPZ_KEYS},  # type: ignore[arg-type]
            goals=result.goals,
        )
        (tmp / "metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n")
        (tmp / "scenario.yaml").write_text(
            yaml.safe_dump(result.scenario.to_dict(), sort_keys=False)
        )
        write_events_csv(tmp / "events.csv", result.events, result.names)
        write_trajectory_csv(tmp / "trajectory.csv", result.trajectory, result.names)
        if result.scenes is not None:
            (tmp / "scenes.json").write_text(json.dumps(result.scenes, indent=1) + "\n")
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
                    duration=int(row.get("duration") or 0),
                    detections=int(row.get("detections") or 1),
                )
            )
    return out


def _npz_headers(path: Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Shape and dtype of every array in an .npz, read from the .npy headers alone (no data)."""
    out = {}
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            if not info.filename.endswith(".npy"):
                continue
            with z.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
                elif version == (2, 0):
                    shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
                else:
                    raise ValueError(f"{info.filename}: unsupported .npy version {version}")
            out[info.filename[: -len(".npy")]] = (shape, dtype)
    return out


def _check_npz(path: Path, n: int, max_iterations: int) -> None:
    """Refuse, before any data is read, arrays of the wrong shape or kind: an object array (it
    would need pickle), or a header that declares more than the scenario can hold (a few bytes
    could otherwise ask for terabytes, or a compressed member inflate to fill the memory)."""
    heads = _npz_headers(path)
    frames = None
    for key in NPZ_KEYS:
        if key not in heads:
            raise ValueError(f"no array {key!r}")
        shape, dtype = heads[key]
        if dtype.hasobject or dtype.kind not in "fb":
            raise ValueError(f"{key} holds {dtype} data, expected numbers (no objects, no pickle)")
        if key == "trajectory":
            if len(shape) != 3 or shape[1:] != (n, 3) or not 1 <= shape[0] <= max_iterations + 1:
                raise ValueError(
                    f"trajectory has shape {shape}, expected (1..{max_iterations + 1}, {n}, 3)"
                )
            frames = shape[0]
    for key, want in (("reached", (n,)), ("path_length", (n,)), ("min_separation", (frames,))):
        if heads[key][0] != want:
            raise ValueError(f"{key} has shape {heads[key][0]}, expected {want}")


def _count(v) -> int:
    """A non-negative count from metrics.json (informational; 0 when absent or malformed)."""
    return v if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else 0


def load_result(
    folder: str | Path, plan_safety: bool = True, plan_metrics: bool = True
) -> PlanResult:
    """Read a result folder written by :func:`save_result` (or ``skyform run --out``).

    Little in the folder is trusted: ``scenario.yaml`` is validated like any scenario file, the
    arrays are checked against it from their headers before they are read (and read with
    ``allow_pickle=False``), ``reached`` and the metrics are recomputed from the trajectory. Not
    verified: the stored per-iteration ``min_separation`` series (a safety check must compute
    its own from the trajectory).

    With ``plan_safety`` False the plan's continuous-time verdict (``safe``,
    ``min_separation_continuous_m``, ... of :func:`skyform.safety.verdict.plan_safety`; 23 s on
    ``show-10k``) is not recomputed and not kept from the file either: the metrics then have no
    such keys. ``check``, ``export`` and ``view`` load so: they judge the flown curve themselves
    (:func:`skyform.safety.check.check_show`).

    With ``plan_metrics`` False no plan metric is recomputed (path lengths, oscillation,
    clearances of the raw plan: a pass over every frame, 20 s at 3,000 drones) and none is kept
    from the file: ``metrics`` then holds only the scenario, the method, the drones, how many
    arrived (recomputed), the iterations and the planning time. The pipeline loads so.

    Raises
    ------
    ScenarioError
        One line naming the folder (or the file) and what is wrong.
    """
    folder = Path(folder)
    src = str(folder)
    if not folder.is_dir():
        raise ScenarioError("no such result folder", source=src)
    for name in ("trajectory.npz", "metrics.json", "scenario.yaml"):
        if not (folder / name).is_file():
            raise ScenarioError(f"missing {name}: not a skyform result folder", source=src)
    scenario = load_scenario(folder / "scenario.yaml")
    try:
        if (folder / "metrics.json").stat().st_size > 2**20:
            raise ValueError("larger than 1 MiB")
        metrics = json.loads((folder / "metrics.json").read_text())
        method = Method(metrics["method"])
        planning_time_s = float(metrics.get("planning_time_s") or 0.0)
    except (ValueError, KeyError, TypeError, AttributeError, OSError) as e:
        raise ScenarioError(f"metrics.json: unreadable ({e})", source=src) from None
    setup = scenario.setup()
    n = setup.starts.shape[0]
    try:
        _check_npz(folder / "trajectory.npz", n, scenario.stop.max_iterations)
        with np.load(folder / "trajectory.npz", allow_pickle=False) as z:
            arrays = {k: z[k] for k in NPZ_KEYS}
    except (ValueError, KeyError, OSError, zipfile.BadZipFile, EOFError) as e:
        raise ScenarioError(f"trajectory.npz: unreadable ({e})", source=src) from None
    try:
        events = _read_events(folder / "events.csv")
        frames = arrays["trajectory"].shape[0]
        for ev in events:
            if not (0 <= ev.drone < n and 0 <= ev.iteration < frames):
                raise ValueError(f"event at iteration {ev.iteration} of drone {ev.drone}")
    except (ValueError, KeyError, TypeError, AttributeError, csv.Error, OSError) as e:
        raise ScenarioError(f"events.csv: unreadable ({e})", source=src) from None
    traj = np.asarray(arrays["trajectory"], dtype=np.float64)
    if traj.ndim != 3 or traj.shape[1:] != (setup.starts.shape[0], 3):
        raise ScenarioError(
            f"trajectory.npz: shape {traj.shape} does not match {setup.starts.shape[0]} drones",
            source=src,
        )
    if not np.isfinite(traj).all():
        raise ScenarioError("trajectory.npz: trajectory holds NaN or infinity", source=src)
    result = PlanResult(
        scenario=scenario,
        method=method,
        params=scenario.params,
        setup=setup,
        trajectory=traj,
        # recomputed, never trusted from the file: arrived means within tolerance at the end
        reached=np.linalg.norm(traj[-1] - setup.goals, axis=1) <= scenario.stop.goal_tolerance,
        min_separation=np.asarray(arrays["min_separation"], dtype=np.float64),
        path_length=np.asarray(arrays["path_length"], dtype=np.float64),
        events=events,
        planning_time_s=planning_time_s,
        metrics=metrics,
        guard_stops=_count(metrics.get("guard_stops")),
    )
    # the metrics that judge the plan are recomputed from the trajectory, not read from the
    # file (a hand-edited metrics.json must not make drones arrive); min_separation_m still
    # comes from the stored per-iteration series
    if (folder / "scenes.json").exists():
        from skyform.io.scenes import read_scenes

        try:
            result.scenes = read_scenes(folder / "scenes.json", n, traj.shape[0])
        except ValueError as e:
            raise ScenarioError(f"scenes.json: unreadable ({e})", source=src) from None
    from skyform.apf.metrics import PLAN_SAFETY_KEYS, compute_metrics

    if not plan_metrics:
        result.metrics = {
            "scenario": scenario.name,
            "method": method.value,
            "drones": n,
            "reached": int(np.count_nonzero(result.reached)),
            "iterations": int(traj.shape[0] - 1),
            "planning_time_s": planning_time_s,
        }
        return result
    if not plan_safety:
        metrics = {k: v for k, v in metrics.items() if k not in PLAN_SAFETY_KEYS}
    result.metrics = {**metrics, **compute_metrics(result, plan_safety)}
    return result
