"""Golden outputs: what a user sees, recorded once and compared to the last digit.

``produce(workdir)`` runs, through the command line and the benchmark script as a user would:

- ``skyform compare --suite seed-10x5 --runs 8 --seed 0 --json`` and ``--suite seed-50
  --runs 2 --seed 11``;
- ``benchmarks/swaps.py --no-orca``: per case the drones arrived, closest approaches and
  iterations;
- ``skyform run show-hello --json``;
- ``skyform run seed-triangle --out R`` then ``skyform export R -o R/show.skyc``: the SHA-256 of
  the archive's ``show.json`` (the archive's own bytes carry the time it was written).

Wall-clock figures (planning and step times) and the machine's load are dropped; every other
value is kept as printed.
``python tests/golden.py`` records them into ``tests/data/golden/``.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "golden"
# wall-clock figures: they differ run to run
VOLATILE = {"step_time_ms", "planning_time_s", "wall_s", "seconds", "elapsed_s", "time_s",
            "orca", "wall_ratio", "planning_s", "load"}  # fmt: skip


def _strip(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE and "time_ms" not in k}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _run(args: list[str], cwd: Path) -> str:
    done = subprocess.run(args, cwd=cwd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(args)}: exit {done.returncode}: {done.stderr[-2000:]}")
    return done.stdout


def produce(workdir: Path) -> dict[str, Any]:
    """Every golden output, produced afresh in ``workdir``."""
    sky = [sys.executable, "-m", "skyform"]
    out: dict[str, Any] = {}
    for suite, runs, seed in (("seed-10x5", 8, 0), ("seed-50", 2, 11)):
        text = _run([*sky, "compare", "--suite", suite, "--runs", str(runs), "--seed",
                     str(seed), "--json", "--workers", "2"], workdir)  # fmt: skip
        out[f"compare-{suite}"] = _strip(json.loads(text))
    swaps = json.loads(_run([sys.executable, str(ROOT / "benchmarks" / "swaps.py"), "--no-orca"],
                            workdir))  # fmt: skip
    out["swaps"] = _strip(swaps)
    out["show-hello"] = _strip(json.loads(_run([*sky, "run", "show-hello", "--json"], workdir)))
    _run([*sky, "run", "seed-triangle", "--out", "tri"], workdir)
    _run([*sky, "export", "tri", "-o", "tri/show.skyc"], workdir)
    with zipfile.ZipFile(workdir / "tri" / "show.skyc") as zf:
        out["seed-triangle-skyc"] = {"show.json sha256": hashlib.sha256(zf.read("show.json"))
                                     .hexdigest()}  # fmt: skip
    return out


def main() -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        got = produce(Path(tmp))
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for key, value in got.items():
        (GOLDEN / f"{key}.json").write_text(json.dumps(value, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
