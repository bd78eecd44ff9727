"""``scenes.json``: a show's phase records in a result folder, read back without trust."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

MAX_BYTES = 64 * 2**20
KINDS = ("takeoff", "formation", "fly_to", "landing")
_COLOR = re.compile(r"^#[0-9a-fA-F]{6}$")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def _frames(v, frames: int, what: str) -> list[int]:
    if (
        not isinstance(v, list)
        or len(v) != 2
        or not all(isinstance(x, int) and not isinstance(x, bool) for x in v)
        or not 0 <= v[0] <= v[1] < frames
    ):
        raise ValueError(f"{what} must be [first, last] frames within 0..{frames - 1}, got {v!r}")
    return v


def _check_timed(r: dict, legs: list, at: str) -> None:
    """``timed_dt``: a first leg timed by the planner (show.straight) has samples this far apart
    [s], an odd number of them (blocks of two intervals)."""
    dt = r.get("timed_dt")
    if dt is None:
        return
    if not isinstance(dt, int | float) or isinstance(dt, bool) or not (0 < dt <= 1):
        raise ValueError(f"{at}: timed_dt must be a number of seconds in (0, 1]")
    count = legs[0][1] - legs[0][0] + 1
    if count < 3 or count % 2 == 0:
        raise ValueError(f"{at}: a timed leg needs an odd number >= 3 of frames, got {count}")


def read_scenes(path: Path, n: int, frames: int) -> list[dict]:
    """The records of ``scenes.json``, checked against the trajectory (n drones, frames)."""
    if path.stat().st_size > MAX_BYTES:
        raise ValueError(f"larger than {MAX_BYTES // 2**20} MiB")
    data = json.loads(path.read_text("utf-8"))
    if not isinstance(data, list) or len(data) < 2:
        raise ValueError("expected a list of phase records (takeoff, scenes, landing)")
    prev_end = 0
    for k, r in enumerate(data):
        at = f"record {k}"
        if not isinstance(r, dict):
            raise ValueError(f"{at} is not a mapping")
        if r.get("kind") not in KINDS:
            raise ValueError(f"{at}: kind must be one of {', '.join(KINDS)}")
        if not isinstance(r.get("name"), str) or not _NAME.match(r["name"]):
            raise ValueError(f"{at}: bad name")
        f0, f1 = _frames(r.get("frames"), frames, f"{at}: frames")
        if f0 != prev_end:
            raise ValueError(f"{at}: frames start at {f0}, the previous phase ended at {prev_end}")
        prev_end = f1
        legs = r.get("legs", [[f0, f1]])
        if not isinstance(legs, list) or not legs or len(legs) > 10:
            raise ValueError(f"{at}: legs must be a list of 1 to 10 frame spans")
        at_frame = f0
        for leg in legs:
            a, b = _frames(leg, frames, f"{at}: legs")
            if a != at_frame:
                raise ValueError(f"{at}: legs must follow each other within the phase")
            at_frame = b
        if at_frame != f1:
            raise ValueError(f"{at}: legs end at {at_frame}, the phase at {f1}")
        _check_timed(r, legs, at)
        h = r.get("hold_s", 0.0)
        if not isinstance(h, int | float) or isinstance(h, bool) or not (0 <= h <= 3600):
            raise ValueError(f"{at}: hold_s must be 0..3600 s")
        if not math.isfinite(float(h)):
            raise ValueError(f"{at}: hold_s must be finite")
        c = r.get("colors")
        if (
            not isinstance(c, list)
            or len(c) != n
            or not all(isinstance(x, str) and _COLOR.match(x) for x in c)
        ):
            raise ValueError(f"{at}: colors must be {n} '#rrggbb' strings")
    if data[0]["kind"] != "takeoff" or data[-1]["kind"] != "landing":
        raise ValueError("the first record must be the takeoff and the last the landing")
    if prev_end != frames - 1:
        raise ValueError(f"the phases end at frame {prev_end}, the trajectory at {frames - 1}")
    return data
