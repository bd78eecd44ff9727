"""Export a timed show: a Skybrush ``.skyc`` file, or a ZIP of per-drone CSV files.

``.skyc`` (Skybrush's compiled show, version 1) is a ZIP with ``show.json`` at its root. Each
drone's trajectory is written as timed points with cubic Bézier segments — exactly the pieces of
the flown curve (:mod:`skyform.curve`) that the safety check judged — or a straight segment
where the piece is one. The lights program is one constant colour (the scenario's ``color``, or
white) for the whole show::

    SET_COLOR (opcode 4), r, g, b, duration as unsigned LEB128 in 20 ms ticks; END (opcode 0)

A show that fails the safety check is refused (:class:`UnsafeShowError`) unless ``force``.
Every file is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import base64
import csv
import io
import json
import math
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import curve
from .atomic import atomic_file
from .safety import SafetyLimits, SafetyReport, check_show
from .timing import TimedShow

Progress = Callable[..., None]

SKYC_MAX_DRONES = 5000  # the Skybrush loader accepts at most this many drones per file
TICKS_PER_SECOND = 50  # lights durations are counted in 20 ms ticks
OP_END, OP_SET_COLOR = 0, 4
FORMATS = ("skyc", "csv")
SUFFIX = {"skyc": ".skyc", "csv": ".zip"}


class ExportError(ValueError):
    """A show that cannot be written in the requested format. ``str()`` is one line."""


class UnsafeShowError(Exception):
    """The show failed the safety check and ``force`` was not given."""

    def __init__(self, report: SafetyReport):
        self.report = report
        names = ", ".join(c.name for c in report.failed())
        super().__init__(f"the show fails the safety check ({names}); nothing was written")


# --- lights --------------------------------------------------------------------------------


def leb128(value: int) -> bytes:
    """Unsigned LEB128: 7 bits per byte, least significant first, high bit = more follows."""
    if value < 0:
        raise ValueError(f"LEB128 needs a non-negative integer, got {value}")
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def hex_rgb(color: str) -> tuple[int, int, int]:
    """``"#rrggbb"`` -> (r, g, b), 0..255 each."""
    c = color.lstrip("#")
    if len(c) != 6:
        raise ValueError(f"colour must be #rrggbb, got {color!r}")
    return int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16)


def lights_program(color: str, duration_s: float) -> bytes:
    """Bytecode of a constant colour held for ``duration_s`` (rounded up to whole 20 ms ticks)."""
    r, g, b = hex_rgb(color)
    ticks = max(0, math.ceil(round(duration_s * TICKS_PER_SECOND, 6)))
    return bytes([OP_SET_COLOR, r, g, b]) + leb128(ticks) + bytes([OP_END])


def _lights(show: TimedShow, i: int) -> bytes:
    lights = getattr(show, "lights", None)
    if lights is None:
        return lights_program(show.colors[i], show.duration)
    from .show.lights import program  # merge: flight's export writes TimedShow.lights

    return program(lights.times, lights.colors[:, i])


# --- trajectories --------------------------------------------------------------------------


def bezier_pieces(show: TimedShow):
    """Inner control points of every piece, (k-1, n, 3) twice, and a (k-1, n) mask of pieces
    that are straight (control points at the thirds of the chord, to 0.1 mm)."""
    p = np.asarray(show.positions, dtype=np.float64)
    v = show.curve_velocities()
    h = np.diff(show.times)[:, None, None]
    c1, c2 = curve.bezier_controls(p[:-1], p[1:], v[:-1], v[1:], h)
    d = p[1:] - p[:-1]
    straight = (curve.norm(c1 - (p[:-1] + d / 3)) < 1e-4) & (
        curve.norm(c2 - (p[:-1] + 2 * d / 3)) < 1e-4
    )
    return c1, c2, straight


def _xyz(a) -> str:
    return f"[{a[0]:.3f},{a[1]:.3f},{a[2]:.3f}]"


def _points_json(times, p, c1, c2, straight) -> str:
    """The ``points`` list of one drone as JSON text (fast path: hand formatting)."""
    parts = [f"[{times[0]:.3f},{_xyz(p[0])},[]]"]
    for k in range(1, len(times)):
        if straight[k - 1]:
            ctl = "[]"
        else:
            ctl = f"[{_xyz(c1[k - 1])},{_xyz(c2[k - 1])}]"
        parts.append(f"[{times[k]:.3f},{_xyz(p[k])},{ctl}]")
    return "[" + ",".join(parts) + "]"


def skyc_document_head(show: TimedShow, limits: SafetyLimits, title: str) -> dict:
    """Everything in ``show.json`` except the drones."""
    t_end = round(float(show.duration), 3)
    segments = {"takeoff": [0.0, 0.0], "show": [0.0, t_end], "landing": [t_end, t_end]}
    cues = [{"name": "show start", "time": 0.0}]
    for name, a, b in getattr(show, "segments", ()):  # merge: flight's meta.segments / cues
        if name in segments:
            segments[name] = [round(a, 3), round(b, 3)]
        else:
            cues.append({"name": name.removeprefix("scene:"), "time": round(a, 3)})
    return {
        "version": 1,
        "environment": {"type": "outdoor"},
        "meta": {
            "title": title,
            "generator": "skyform",
            "segments": segments,
        },
        "settings": {
            "validation": limits.skyc_validation(),
            "cues": {"version": 1, "items": cues},
        },
    }


def write_skyc(
    show: TimedShow,
    path: str | Path,
    limits: SafetyLimits,
    title: str = "skyform show",
    progress: Progress | None = None,
) -> Path:
    """Write ``show`` as a Skybrush ``.skyc`` file (atomically).

    Raises
    ------
    ExportError
        More than :data:`SKYC_MAX_DRONES` drones.
    """
    n = show.n_drones
    if n > SKYC_MAX_DRONES:
        raise ExportError(
            f"{n} drones is more than the {SKYC_MAX_DRONES} a .skyc file may hold; "
            f"use --format csv or split the show"
        )
    times = np.round(np.asarray(show.times, dtype=np.float64), 3)
    p = np.asarray(show.positions, dtype=np.float64)
    c1, c2, straight = bezier_pieces(show)
    head = skyc_document_head(show, limits, title)
    t_end = round(float(show.duration), 3)
    path = Path(path)
    with atomic_file(path, "wb") as fh:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            with zf.open("show.json", "w") as raw:
                out = io.TextIOWrapper(raw, encoding="utf-8")
                text = json.dumps(head, separators=(",", ":"))
                out.write(text[:-1] + ',"swarm":{"drones":[')
                for i in range(n):
                    settings = {
                        "name": show.names[i],
                        "home": [round(float(x), 3) for x in p[0, i]],
                        "lights": {
                            "version": 1,
                            "data": base64.b64encode(_lights(show, i)).decode("ascii"),
                        },
                    }
                    body = json.dumps(settings, separators=(",", ":"))[:-1]
                    traj = (
                        f'"trajectory":{{"version":1,"points":'
                        f"{_points_json(times, p[:, i], c1[:, i], c2[:, i], straight[:, i])},"
                        f'"takeoffTime":0.0,"landingTime":{t_end}}}'
                    )
                    out.write(("," if i else "") + '{"type":"generic","settings":')
                    out.write(body + "," + traj + "}}")
                    if progress is not None and i % 50 == 0:
                        progress(i, n)
                out.write("]}}")
                out.flush()
                out.detach()
    return path


def csv_member_names(names) -> list[str]:
    """File names inside the CSV ZIP: ``NAME.csv``, or ``00001_NAME.csv`` if two names would
    clash (names are compared case-insensitively, as some file systems do)."""
    folded = [nm.casefold() for nm in names]
    if len(set(folded)) == len(folded):
        return [f"{nm}.csv" for nm in names]
    return [f"{i:05d}_{nm}.csv" for i, nm in enumerate(names, start=1)]


CSV_HEADER = ("time_s", "x_m", "y_m", "z_m", "r", "g", "b")


def write_csv_zip(show: TimedShow, path: str | Path, progress: Progress | None = None) -> Path:
    """A ZIP of one CSV per drone: ``time_s,x_m,y_m,z_m,r,g,b`` per sample (atomically)."""
    path = Path(path)
    times = np.asarray(show.times, dtype=np.float64)
    p = np.asarray(show.positions, dtype=np.float64)
    n = show.n_drones
    with atomic_file(path, "wb") as fh:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for i, member in enumerate(csv_member_names(show.names)):
                r, g, b = hex_rgb(show.colors[i])
                buf = io.StringIO()
                w = csv.writer(buf, lineterminator="\n")
                w.writerow(CSV_HEADER)
                tail = f",{r},{g},{b}\n"
                buf.writelines(
                    f"{t:.3f},{x:.3f},{y:.3f},{z:.3f}{tail}"
                    for t, (x, y, z) in zip(times.tolist(), p[:, i].tolist(), strict=True)
                )
                zf.writestr(member, buf.getvalue())
                if progress is not None and i % 50 == 0:
                    progress(i, n)
    return path


# --- from a result folder --------------------------------------------------------------------


def _peek_drones(folder: str | Path) -> int | None:
    """The number of drones in a result folder's trajectory, read from the array header only
    (None if it cannot be read: the full loading then reports why)."""
    try:
        with (
            zipfile.ZipFile(Path(folder) / "trajectory.npz") as zf,
            zf.open("trajectory.npy") as f,
        ):
            major, _ = np.lib.format.read_magic(f)
            read = (
                np.lib.format.read_array_header_1_0
                if major == 1
                else np.lib.format.read_array_header_2_0
            )
            shape, _, _ = read(f)
        return int(shape[1]) if len(shape) == 3 else None
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def export_folder(
    folder: str | Path,
    fmt: str,
    out: str | Path,
    force: bool = False,
    rate_hz: float = 5.0,
    progress: Progress | None = None,
    **limit_overrides,
) -> SafetyReport:
    """Time and check the result in ``folder``, then write it as ``fmt`` to ``out``.

    Raises
    ------
    ExportError
        Unknown format, a file name without the format's suffix, or too many drones for .skyc
        (checked before anything is computed).
    UnsafeShowError
        The show fails the safety check and ``force`` is False; nothing is written.
    """
    from .results import load_result
    from .timing import time_result

    if fmt not in FORMATS:
        raise ExportError(f"unknown format {fmt!r} (allowed: {', '.join(FORMATS)})")
    out = Path(out)
    if out.suffix.lower() != SUFFIX[fmt]:
        raise ExportError(f"{out}: a {fmt} export must be named *{SUFFIX[fmt]}")
    if out.is_dir():
        raise ExportError(f"{out}: is a folder, expected a file name")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ExportError(f"{out}: folder {parent} does not exist")
    n = _peek_drones(folder) if fmt == "skyc" else None  # refuse before the slow loading
    if n is None or n <= SKYC_MAX_DRONES:
        result = load_result(folder)
        n = result.setup.starts.shape[0]
    if fmt == "skyc" and n > SKYC_MAX_DRONES:
        raise ExportError(
            f"{folder}: {n} drones is more than the {SKYC_MAX_DRONES} a .skyc file may hold; "
            f"use --format csv or split the show"
        )
    limits = SafetyLimits.from_scenario(result.scenario.limits, **limit_overrides)
    show = time_result(result, result.scenario.limits, rate_hz=rate_hz, progress=progress)
    report = check_show(show, result.setup.obstacles, limits, progress=progress)
    if not report.safe and not force:
        raise UnsafeShowError(report)
    if fmt == "skyc":
        write_skyc(show, out, limits, title=result.scenario.name, progress=progress)
    else:
        write_csv_zip(show, out, progress=progress)
    report.extra["written"] = str(out)
    return report
