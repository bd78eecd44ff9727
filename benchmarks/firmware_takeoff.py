"""The takeoff time Skybrush's firmware library would compute for an exported show.

Plans a built-in scenario or show, exports it with ``skyform export`` and reads the ``.skyc``
back: for every drone, the first time its exported Bézier curve is 2.5 m above its first point
(each segment evaluated at 2,001 points, as Skybrush's segments are defined), less the 1.75 s of
libskybrush's automatic takeoff (2.5 m at 2 m/s, 4 m/s^2). Prints JSON: the smallest and
largest of those times, the ``takeoffTime`` and ``landingTime`` written, and the segments.

    PYTHONPATH=src python benchmarks/firmware_takeoff.py show-hello
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np

FIRMWARE_CLIMB_S = 1.75  # libskybrush: 2.5 m rest to rest at 2 m/s and 4 m/s^2
HEIGHT = 2.5


def _bezier(p0, c, p1, u):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    if not c:
        return (1 - u) * p0 + u * p1
    c1, c2 = np.asarray(c[0], float), np.asarray(c[1], float)
    return (1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * c1 + 3 * (1 - u) * u**2 * c2 + u**3 * p1


def firmware_takeoff(points) -> float:
    """The first time the trajectory is HEIGHT above its start, less FIRMWARE_CLIMB_S."""
    z0 = points[0][1][2]
    u = np.linspace(0.0, 1.0, 2001)[:, None]
    for (t0, p0, _), (t1, p1, c) in itertools.pairwise(points):
        z = _bezier(p0, c, p1, u)[:, 2]
        if (z >= z0 + HEIGHT).any():
            return float(t0 + (t1 - t0) * u[int(np.argmax(z >= z0 + HEIGHT)), 0]) - FIRMWARE_CLIMB_S
    return float("inf")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name", nargs="?", default="show-hello", help="built-in scenario or show")
    args = ap.parse_args()
    sky = [sys.executable, "-m", "skyform"]
    with tempfile.TemporaryDirectory() as tmp:
        res = Path(tmp) / "R"
        subprocess.run([*sky, "run", args.name, "--out", str(res)], check=True,
                       capture_output=True)  # fmt: skip
        out = res / "show.skyc"
        subprocess.run([*sky, "export", str(res), "-o", str(out)], check=True,
                       capture_output=True)  # fmt: skip
        doc = json.loads(zipfile.ZipFile(out).read("show.json"))
    drones = [d["settings"]["trajectory"] for d in doc["swarm"]["drones"]]
    fw = [firmware_takeoff(tr["points"]) for tr in drones]
    print(
        json.dumps(
            {
                "name": args.name,
                "drones": len(drones),
                "firmware_takeoff_s": {"min": round(min(fw), 3), "max": round(max(fw), 3)},
                "takeoffTime_s": sorted({tr["takeoffTime"] for tr in drones})[:5],
                "landingTime_s": {
                    "min": min(tr["landingTime"] for tr in drones),
                    "max": max(tr["landingTime"] for tr in drones),
                },
                "segments": doc["meta"]["segments"],
            }
        )
    )


if __name__ == "__main__":
    main()
