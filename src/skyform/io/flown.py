"""A flown show stored in a result folder: ``flown.npz`` and ``flown.json``.

A result folder normally holds a plan, which ``check``, ``export`` and ``view`` time into the
show that flies. A re-planned show (``skyform replan``) is already the show that flies: it is
stored as its samples (``flown.npz``: times, positions, velocities, light keyframes) and its
names, colours, segments and record (``flown.json``), and the pipeline checks it as it is.
Read with ``allow_pickle=False``, shapes checked from the headers before any data is read.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from skyform.core.timed import Lights, TimedShow
from skyform.scenario.errors import ScenarioError

FLOWN_NPZ = "flown.npz"
FLOWN_JSON = "flown.json"
MAX_SAMPLES = 10_000_000  # samples x drones kept in a flown show
_KEYS = ("times", "positions", "velocities", "light_times", "light_colors")


def has_flown(folder: str | Path) -> bool:
    """The folder holds a flown show."""
    return (Path(folder) / FLOWN_NPZ).is_file()


def write_flown(show: TimedShow, folder: Path, record: dict) -> None:
    """Write ``show`` and ``record`` (JSON-able) into ``folder`` (a temporary folder of
    :func:`skyform.io.atomic.atomic_dir`)."""
    li = show.lights if show.lights is not None else Lights.constant(show.colors)
    np.savez(
        folder / FLOWN_NPZ,
        times=np.asarray(show.times, dtype=np.float64),
        positions=np.asarray(show.positions, dtype=np.float64),
        velocities=show.curve_velocities(),
        light_times=li.times,
        light_colors=li.colors,
    )
    meta = {
        "names": list(show.names),
        "colors": list(show.colors),
        "segments": [[nm, t0, t1] for nm, t0, t1 in show.segments],
        "info": show.info,
        "record": record,
    }
    (folder / FLOWN_JSON).write_text(json.dumps(meta, indent=1, default=_plain) + "\n")


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON-able: {type(x).__name__}")


def read_flown(folder: str | Path, n: int) -> tuple[TimedShow, dict]:
    """The flown show of ``folder`` (``n`` drones) and its record.

    Raises
    ------
    ScenarioError
        One line naming the folder and what is wrong.
    """
    folder = Path(folder)
    src = str(folder)
    try:
        if (folder / FLOWN_JSON).stat().st_size > 2**24:
            raise ValueError("larger than 16 MiB")
        meta = json.loads((folder / FLOWN_JSON).read_text())
        names, colors = tuple(meta["names"]), tuple(meta["colors"])
        segments = tuple((str(a), float(b), float(c)) for a, b, c in meta["segments"])
        info, record = dict(meta.get("info") or {}), dict(meta.get("record") or {})
        if len(names) != n or len(colors) != n:
            raise ValueError(f"{len(names)} names for {n} drones")
    except (ValueError, KeyError, TypeError, OSError) as e:
        raise ScenarioError(f"{FLOWN_JSON}: unreadable ({e})", source=src) from None
    try:
        with zipfile.ZipFile(folder / FLOWN_NPZ) as z:
            heads = {}
            for zi in z.infolist():
                with z.open(zi) as fh:
                    np.lib.format.read_magic(fh)
                    shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
                heads[zi.filename.removesuffix(".npy")] = (shape, dtype)
        for key in _KEYS:
            if key not in heads:
                raise ValueError(f"no array {key!r}")
            if heads[key][1].hasobject:
                raise ValueError(f"{key} holds objects (no pickle)")
        k = heads["times"][0]
        if len(k) != 1 or not 1 <= k[0] * n <= MAX_SAMPLES:
            raise ValueError(f"times has shape {k}")
        for key in ("positions", "velocities"):
            if heads[key][0] != (k[0], n, 3):
                raise ValueError(f"{key} has shape {heads[key][0]}, expected ({k[0]}, {n}, 3)")
        kl = heads["light_times"][0]
        if len(kl) != 1 or heads["light_colors"][0] != (kl[0], n, 3):
            raise ValueError("light keyframes of the wrong shape")
        with np.load(folder / FLOWN_NPZ, allow_pickle=False) as z:
            arr = {key: z[key] for key in _KEYS}
        times = np.asarray(arr["times"], dtype=np.float64)
        show = TimedShow(
            times=times,
            positions=np.asarray(arr["positions"], dtype=np.float64),
            names=names,
            colors=colors,
            duration=float(times[-1]),
            velocities=np.asarray(arr["velocities"], dtype=np.float64),
            info=info,
            lights=Lights(arr["light_times"], np.asarray(arr["light_colors"], dtype=np.uint8)),
            segments=segments,
        )
    except (ValueError, KeyError, OSError, zipfile.BadZipFile, EOFError) as e:
        raise ScenarioError(f"{FLOWN_NPZ}: unreadable ({e})", source=src) from None
    return show, record


PLAN_FILES = ("trajectory.npz", "metrics.json", "scenario.yaml", "events.csv", "trajectory.csv",
              "scenes.json")  # fmt: skip
"""The plan's files of a result folder, copied into a re-planned show's folder."""


def save_flown(out: str | Path, source: str | Path, show: TimedShow, record: dict) -> Path:
    """A result folder ``out``: the plan's files of ``source`` and the flown ``show``, written
    to a temporary folder and renamed (:func:`skyform.io.atomic.atomic_dir`)."""
    import shutil

    from skyform.io.atomic import atomic_dir

    with atomic_dir(out) as tmp:
        for name in PLAN_FILES:
            if (Path(source) / name).is_file():
                shutil.copyfile(Path(source) / name, tmp / name)
        write_flown(show, tmp, record)
    return Path(out)
