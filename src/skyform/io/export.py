"""Export a timed show: a Skybrush ``.skyc`` file, or a ZIP of per-drone CSV files.

``.skyc`` (Skybrush's compiled show, version 1) is a ZIP with ``show.json`` at its root. Each
drone's trajectory is written as timed points with cubic Bézier segments — exactly the pieces of
the flown curve (:mod:`skyform.core.curve`, after the fit of :mod:`skyform.flight.fit`) that the
safety
check judged — or a straight segment where the piece is one. Each drone's ``home`` is its first
point (on the ground after the takeoff is added), ``takeoffTime`` and ``landingTime`` the starts
of the ``takeoff`` and ``landing`` segments, ``meta.segments`` their spans. The lights program
is the show's keyframes, or one constant colour (the scenario's ``color``, or white)::

    SET_COLOR (opcode 4), r, g, b, duration; FADE_TO_COLOR (8), r, g, b, duration; END (0)

with durations as unsigned LEB128 in 20 ms ticks. Before writing, each drone's size in
Skybrush's binary trajectory encoding is estimated (:func:`trajectory_sizes`); a show over
65,535 bytes per drone is refused (:class:`TooLargeError`) unless ``force``.

A show that fails the safety check is refused (:class:`UnsafeShowError`) unless ``force``.
Every file is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import base64
import contextlib
import csv
import io
import itertools
import json
import math
import zipfile
from pathlib import Path

import numpy as np

from skyform.core import curve
from skyform.core.timed import TimedShow
from skyform.core.types import Progress
from skyform.io.atomic import atomic_file
from skyform.safety.check import SafetyReport
from skyform.scenario.model import Limits

# Skybrush Live, the operator's console, takes a mission of at most 5,000 drones (MAX_DRONE_COUNT
# of its show format package, checked when the mission's mapping is sized): a larger show is
# written as several files, one per console.
SKYC_DRONES_PER_FILE = 5000
DRONES_PER_BLOCK = 500  # drones whose pieces the .skyc writer computes together
# deflate level of show.json: 1, the fastest (measured at 3,000 drones: 18 s of a 38 s write
# at the default 6); any level reads the same
SKYC_DEFLATE = 1
TICKS_PER_SECOND = 50  # lights durations are counted in 20 ms ticks
OP_END, OP_SET_COLOR, OP_FADE_TO_COLOR = 0, 4, 8
FORMATS = ("skyc", "csv")
SUFFIX = {"skyc": ".skyc", "csv": ".zip"}


class ExportError(ValueError):
    """A show that cannot be written in the requested format. ``str()`` is one line."""


class UnsafeShowError(Exception):
    """The show failed the safety check and ``force`` was not given."""

    def __init__(self, report: SafetyReport, why: str | None = None):
        self.report = report
        if why is None:
            names = ", ".join(c.name for c in report.failed())
            why = f"the show fails the safety check ({names})"
        super().__init__(f"{why}; nothing was written")


class TooLargeError(Exception):
    """A drone's trajectory is over Skybrush's size limit and ``force`` was not given."""


# --- the size of a trajectory in Skybrush's binary encoding ---------------------------------
#
# Read from Skybrush's public trajectory decoder (libskybrush, src/trajectory/trajectory.c): a
# header byte (yaw flag and coordinate scale) and the start point as four 16-bit integers (x, y,
# z, yaw); then per segment one format byte (2 bits per axis: constant, linear, Bézier or 7-point
# polynomial), its duration as an unsigned 16-bit count of milliseconds, and per axis the
# segment's control points after the start as 16-bit integers: none for a constant axis, 1 for a
# linear one, 3 for a cubic Bézier. So a cubic segment costs 3 + 3 x 3 x 2 = 21 bytes, a
# straight one 9, a hover 3, and a segment lasts at most 65.535 s.

SKYBRUSH_MAX_TRAJECTORY_BYTES = 65_535
_HEADER_BYTES = 1 + 4 * 2
_SEGMENT_BYTES = 1 + 2
_MAX_SEGMENT_S = 65.535


def _axis_coords(pa, c1, c2, pb, eps: float = 5e-4) -> np.ndarray:
    """(..., 3) control points per axis that the encoding needs: 0 constant, 1 linear, 3 cubic
    (to ``eps`` m, half the 1 mm resolution of the encoding at its finest scale)."""
    const = (np.abs(c1 - pa) < eps) & (np.abs(c2 - pa) < eps) & (np.abs(pb - pa) < eps)
    d = pb - pa
    lin = (np.abs(c1 - (pa + d / 3)) < eps) & (np.abs(c2 - (pa + 2 * d / 3)) < eps)
    return np.where(const, 0, np.where(lin, 1, 3))


def trajectory_sizes(show: TimedShow) -> np.ndarray:
    """(n,) bytes of each drone's trajectory in Skybrush's binary encoding (see above),
    computed for a block of drones at a time (memory: a block's pieces, not the show's)."""
    n = show.n_drones
    if show.n_samples < 2:
        return np.full(n, _HEADER_BYTES)
    vel = show.curve_velocities()  # the spline couples every sample: once, not per block
    h = np.diff(show.times)
    # a piece longer than the longest encodable segment is split (a hover or a line: exact)
    parts = np.ceil(h / _MAX_SEGMENT_S).astype(np.int64)[:, None]
    out = np.empty(n, dtype=np.int64)
    for d0 in range(0, n, DRONES_PER_BLOCK):
        block = slice(d0, min(n, d0 + DRONES_PER_BLOCK))
        p = np.asarray(show.positions[:, block], dtype=np.float64)
        v = np.asarray(vel[:, block], dtype=np.float64)
        c1, c2 = curve.bezier_controls(p[:-1], p[1:], v[:-1], v[1:], h[:, None, None])
        coords = _axis_coords(p[:-1], c1, c2, p[1:]).sum(axis=-1)  # (k-1, block)
        out[block] = _HEADER_BYTES + (parts * (_SEGMENT_BYTES + 2 * coords)).sum(axis=0)
    return out


def check_sizes(show: TimedShow, force: bool = False) -> np.ndarray:
    """The sizes of :func:`trajectory_sizes`; raises :class:`TooLargeError` naming the largest
    drone over the limit unless ``force``."""
    sizes = trajectory_sizes(show)
    over = np.nonzero(sizes > SKYBRUSH_MAX_TRAJECTORY_BYTES)[0]
    if over.size and not force:
        w = int(over[np.argmax(sizes[over])])
        more = f" (and {over.size - 1} more drones)" if over.size > 1 else ""
        raise TooLargeError(
            f"drone {show.names[w]}: trajectory of {int(sizes[w]):,} bytes in Skybrush's binary "
            f"encoding, over its limit of {SKYBRUSH_MAX_TRAJECTORY_BYTES:,} bytes per drone{more}"
        )
    return sizes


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


def _ticks(t: float) -> int:
    return max(0, round(t * TICKS_PER_SECOND))


def keyframe_program(times: np.ndarray, colors: np.ndarray, duration_s: float) -> bytes:
    """Bytecode of light keyframes of one drone: the first colour held until the first
    keyframe (SET_COLOR), a linear FADE_TO_COLOR to each next one, the last colour held to the
    end (SET_COLOR), END. Durations are differences of times rounded to 20 ms ticks, so the
    rounding never accumulates."""
    c = np.asarray(colors, dtype=np.uint8)
    out = bytearray([OP_SET_COLOR, *c[0].tolist()]) + leb128(_ticks(times[0]))
    for k in range(1, len(times)):
        out += bytes([OP_FADE_TO_COLOR, *c[k].tolist()])
        out += leb128(_ticks(times[k]) - _ticks(times[k - 1]))
    out += bytes([OP_SET_COLOR, *c[-1].tolist()])
    out += leb128(max(0, _ticks(duration_s) - _ticks(times[-1])))
    return bytes(out) + bytes([OP_END])


def drone_lights(show: TimedShow, i: int) -> bytes:
    """The lights bytecode of drone ``i``: its keyframes, or its constant colour."""
    if show.lights is None:
        return lights_program(show.colors[i], show.duration)
    return keyframe_program(show.lights.times, show.lights.colors[:, i], show.duration)


# --- trajectories --------------------------------------------------------------------------


def bezier_pieces(show: TimedShow, drones: slice | None = None):
    """Inner control points of every piece, (k-1, n, 3) twice, and a (k-1, n) mask of pieces
    that are straight (control points at the thirds of the chord, to 0.1 mm); with ``drones``
    only those drones' (the export takes a block of drones at a time)."""
    sel = slice(None) if drones is None else drones
    p = np.asarray(show.positions[:, sel], dtype=np.float64)
    if show.velocities is not None:
        v = np.asarray(show.velocities[:, sel], dtype=np.float64)
    else:
        v = show.curve_velocities()[:, sel]
    h = np.diff(show.times)[:, None, None]
    c1, c2 = curve.bezier_controls(p[:-1], p[1:], v[:-1], v[1:], h)
    d = p[1:] - p[:-1]
    straight = (curve.norm(c1 - (p[:-1] + d / 3)) < 1e-4) & (
        curve.norm(c2 - (p[:-1] + 2 * d / 3)) < 1e-4
    )
    return c1, c2, straight


# one point of ``points``: [t, [x, y, z], []] after a straight piece (and for the first point),
# [t, [x, y, z], [[control 1], [control 2]]] after a cubic one
_POINT_STRAIGHT = "[%.3f,[%.3f,%.3f,%.3f],[]]"
_POINT_CUBIC = "[%.3f,[%.3f,%.3f,%.3f],[[%.3f,%.3f,%.3f],[%.3f,%.3f,%.3f]]]"


def points_json(times, p, c1, c2, straight) -> str:
    """The ``points`` list of one drone as JSON text (``p`` (k, 3), ``c1``, ``c2`` (k - 1,
    3), ``straight`` (k - 1,)), at 1 ms and 1 mm: the numbers laid out by numpy in the order
    they are written, the text made by one ``%`` formatting of the whole list from a template
    of its points (no Python loop over the samples)."""
    k = len(times)
    vals = np.empty((k, 10))
    vals[:, 0] = times
    vals[:, 1:4] = p
    vals[1:, 4:7] = c1
    vals[1:, 7:10] = c2
    cubic = np.zeros(k, dtype=bool)
    cubic[1:] = ~np.asarray(straight, dtype=bool)
    take = np.ones((k, 10), dtype=bool)
    take[~cubic, 4:] = False  # a straight piece writes no control points
    template = ",".join(np.where(cubic, _POINT_CUBIC, _POINT_STRAIGHT).tolist())
    return "[" + template % tuple(vals[take].tolist()) + "]"


def show_spans(show: TimedShow) -> dict[str, tuple[float, float]]:
    """(t0, t1) of ``takeoff``, ``show`` and ``landing`` [s] (empty spans where absent)."""
    t_end = float(show.duration)
    sh = show.segment("show") or (0.0, t_end)
    return {
        "takeoff": show.segment("takeoff") or (0.0, 0.0),
        "show": sh,
        "landing": show.segment("landing") or (sh[1], sh[1]),
    }


VERTICAL_TOLERANCE = 0.05  # [m] horizontal drift still called vertical (libskybrush's default)


def ground_times(show: TimedShow) -> tuple[np.ndarray, np.ndarray]:
    """(n,) ``takeoffTime`` and (n,) ``landingTime`` [s] of every drone, as Skybrush means
    them: the start of the sample interval at whose end the drone is first more than 1 mm from
    its first position, and the start of its final descent (the first interval of the last run
    of intervals in which it moves only down, within :data:`VERTICAL_TOLERANCE` of its last
    position horizontally). A drone that never moves takes off at 0; one that does not end
    with a descent (or never moves) has its ``landingTime`` at the end."""
    t = np.asarray(show.times, dtype=np.float64)
    p = np.asarray(show.positions, dtype=np.float64)
    k = t.size
    if k < 2:
        return np.zeros(show.n_drones), np.zeros(show.n_drones)
    moved = np.sqrt(((p - p[:1]) ** 2).sum(axis=-1)) > 1e-3  # (k, n)
    first = np.where(moved.any(axis=0), np.argmax(moved, axis=0), 0)
    takeoff = t[np.maximum(first - 1, 0)]
    dxy = np.sqrt(((p[:-1, :, :2] - p[-1:, :, :2]) ** 2).sum(axis=-1))  # (k - 1, n)
    dz = p[1:, :, 2] - p[:-1, :, 2]
    down = (dxy <= VERTICAL_TOLERANCE) & (dz <= 1e-6)  # interval j: vertical, not up
    tail = np.flip(np.logical_and.accumulate(np.flip(down, axis=0), axis=0), axis=0)
    start = np.where(tail.any(axis=0), np.argmax(tail, axis=0), k - 1)  # first of the run
    falls = tail & (dz < -1e-6)  # its intervals that descend
    j = np.arange(k - 1)[:, None]
    first_fall = np.where(falls & (j >= start), j, k - 1).min(axis=0)
    landing = np.where(falls.any(axis=0), t[first_fall], t[-1])
    return np.round(takeoff, 3), np.round(landing, 3)


def skyc_document_head(show: TimedShow, limits: Limits, title: str) -> dict:
    """Everything in ``show.json`` except the drones."""
    spans = show_spans(show)
    cues = [{"name": "show start", "time": round(spans["show"][0], 3)}]
    for name, t0, _ in show.segments:
        if name not in spans:  # scenes of a show
            cues.append({"name": name.removeprefix("scene:"), "time": round(float(t0), 3)})
    return {
        "version": 1,
        "environment": {"type": "outdoor"},
        "meta": {
            "title": title,
            "generator": "skyform",
            "segments": {k: [round(a, 3), round(b, 3)] for k, (a, b) in spans.items()},
        },
        "settings": {
            "validation": limits.skyc_validation(),
            "cues": {"version": 1, "items": cues},
        },
    }


def skyc_paths(path: str | Path, n: int, per_file: int = SKYC_DRONES_PER_FILE) -> list[Path]:
    """The files a show of ``n`` drones is written to: ``path`` itself when ``n <= per_file``,
    else ``STEM-1of3.skyc``, ``STEM-2of3.skyc``, ... beside it (as few parts as ``per_file``
    allows, of nearly equal size)."""
    path = Path(path)
    parts = max(1, math.ceil(n / max(1, per_file)))
    if parts == 1:
        return [path]
    return [path.with_name(f"{path.stem}-{k}of{parts}{path.suffix}") for k in range(1, parts + 1)]


def write_skyc(
    show: TimedShow,
    path: str | Path,
    limits: Limits,
    title: str = "skyform show",
    progress: Progress | None = None,
    rth_plan=None,
    per_file: int = SKYC_DRONES_PER_FILE,
) -> list[Path]:
    """Write ``show`` as Skybrush ``.skyc`` files (atomically), and return their paths.

    A show of more than ``per_file`` drones (default :data:`SKYC_DRONES_PER_FILE`, Skybrush
    Live's largest mission) is written as :func:`skyc_paths` parts, each a complete show of a
    block of consecutive drones on the same clock (one console flies each). Every part is
    written under a temporary name, and all are renamed only when all are complete.

    ``rth_plan``: an RTH plan (an object with ``to_json()``, e.g.
    :class:`skyform.contingency.rth.RthPlan`, or a sequence of per-drone
    ``{"version": 1, "entries": [...]}``), written as each drone's ``settings.rthPlan``.
    """
    n = show.n_drones
    if show.velocities is None:  # the spline couples every sample: once, not per block
        show = show.with_(velocities=show.curve_velocities())
    paths = skyc_paths(path, n, per_file)
    cuts = np.linspace(0, n, len(paths) + 1).round().astype(int)
    times = np.round(np.asarray(show.times, dtype=np.float64), 3)
    head = json.dumps(skyc_document_head(show, limits, title), separators=(",", ":"))
    t_takeoff, t_landing = ground_times(show)
    rth = rth_documents(rth_plan, n)
    with contextlib.ExitStack() as stack:  # renamed together when every part is complete
        for part, out_path in enumerate(paths):
            fh = stack.enter_context(atomic_file(out_path, "wb"))
            with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED, compresslevel=SKYC_DEFLATE) as zf:
                with zf.open("show.json", "w") as raw:
                    out = io.TextIOWrapper(raw, encoding="utf-8")
                    out.write(head[:-1] + ',"swarm":{"drones":[')
                    for i in range(cuts[part], cuts[part + 1]):
                        b = (i - cuts[part]) % DRONES_PER_BLOCK
                        if b == 0:  # the next block's pieces (memory: a block, not the show)
                            block = slice(i, min(i + DRONES_PER_BLOCK, int(cuts[part + 1])))
                            p = np.asarray(show.positions[:, block], dtype=np.float64)
                            c1, c2, straight = bezier_pieces(show, block)
                        settings = {
                            "name": show.names[i],
                            "home": [round(float(x), 3) for x in p[0, b]],
                            "lights": {
                                "version": 1,
                                "data": base64.b64encode(drone_lights(show, i)).decode("ascii"),
                            },
                        }
                        if rth is not None:
                            settings["rthPlan"] = rth[i]
                        body = json.dumps(settings, separators=(",", ":"))[:-1]
                        traj = (
                            f'"trajectory":{{"version":1,"points":'
                            f"{points_json(times, p[:, b], c1[:, b], c2[:, b], straight[:, b])},"
                            f'"takeoffTime":{t_takeoff[i]},"landingTime":{t_landing[i]}}}'
                        )
                        out.write(("," if i > cuts[part] else "") + '{"type":"generic","settings":')
                        out.write(body + "," + traj + "}}")
                        if progress is not None and i % 50 == 0:
                            progress(i, n)
                    out.write("]}}")
                    out.flush()
                    out.detach()
    return paths


# --- the RTH plan in show.json -------------------------------------------------------------


def rth_documents(plan, n: int) -> list[dict] | None:
    """(n,) ``settings.rthPlan`` per drone from ``plan`` (see :func:`write_skyc`), checked:
    ``{"version": 1, "entries": [...]}``, whole seconds, strictly increasing times; None if
    ``plan`` is None."""
    if plan is None:
        return None
    docs = plan.to_json() if hasattr(plan, "to_json") else list(plan)
    if len(docs) != n:
        raise ExportError(f"the RTH plan has {len(docs)} drones, the show {n}")
    out = []
    for d in docs:
        entries = list(d["entries"])
        times = [e["time"] for e in entries]
        if any(float(t) != int(t) for t in times) or any(
            b <= a for a, b in itertools.pairwise(times)
        ):
            raise ExportError("RTH entry times must be whole seconds, strictly increasing")
        out.append({"version": 1, "entries": entries})
    return out


def csv_member_names(names) -> list[str]:
    """File names inside the CSV ZIP: ``NAME.csv``, or ``00001_NAME.csv`` if two names would
    clash (names are compared case-insensitively, as some file systems do)."""
    folded = [nm.casefold() for nm in names]
    if len(set(folded)) == len(folded):
        return [f"{nm}.csv" for nm in names]
    return [f"{i:05d}_{nm}.csv" for i, nm in enumerate(names, start=1)]


CSV_HEADER = ("time_s", "x_m", "y_m", "z_m", "r", "g", "b")
CSV_CHUNK_POINTS = 2_000_000  # samples x drones resampled at a time for the CSV ZIP


def _at(show: TimedShow, t: np.ndarray, d0: int, d1: int) -> np.ndarray:
    """:meth:`TimedShow.at` for the drones d0..d1 only, (k, d1 - d0, 3)."""
    sub = show.with_(
        positions=show.positions[:, d0:d1],
        velocities=None if show.velocities is None else show.velocities[:, d0:d1],
        names=show.names[d0:d1],
        colors=show.colors[d0:d1],
        lights=None,
    )
    return sub.at(t)


def write_csv_zip(
    show: TimedShow,
    path: str | Path,
    progress: Progress | None = None,
    rate_hz: float | None = None,
) -> Path:
    """A ZIP of one CSV per drone: ``time_s,x_m,y_m,z_m,r,g,b`` per sample (atomically);
    with ``rate_hz`` the flown curve is sampled at that rate (the last sample at the end)."""
    path = Path(path)
    times = np.asarray(show.times, dtype=np.float64)
    resample = rate_hz is not None and show.duration > 0
    if resample:
        assert rate_hz is not None  # resample needs a rate
        k = math.ceil(show.duration * rate_hz - 1e-9)
        times = np.append(np.arange(k, dtype=np.float64) / rate_hz, show.duration)
        times = np.unique(np.round(times, 9))
    n = show.n_drones
    per = max(1, CSV_CHUNK_POINTS // max(1, times.size))  # drones resampled at a time
    with atomic_file(path, "wb") as fh:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for i, member in enumerate(csv_member_names(show.names)):
                if i % per == 0:  # the next drones' samples (memory: a chunk, not the show)
                    if resample:
                        p = _at(show, times, i, i + per)
                    else:
                        p = np.asarray(show.positions[:, i : i + per], dtype=np.float64)
                r, g, b = hex_rgb(show.colors[i])
                buf = io.StringIO()
                w = csv.writer(buf, lineterminator="\n")
                w.writerow(CSV_HEADER)
                tail = f",{r},{g},{b}\n"
                buf.writelines(
                    f"{t:.3f},{x:.3f},{y:.3f},{z:.3f}{tail}"
                    for t, (x, y, z) in zip(times.tolist(), p[:, i % per].tolist(), strict=True)
                )
                zf.writestr(member, buf.getvalue())
                if progress is not None and i % 50 == 0:
                    progress(i, n)
    return path


# --- from a result folder --------------------------------------------------------------------


def check_target(fmt: str, out: str | Path) -> Path:
    """Refuse, before anything is computed, an unknown format, a file name without the
    format's suffix or a missing folder."""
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
    return out
