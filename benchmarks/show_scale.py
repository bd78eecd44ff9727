"""A storyboard at show scale, run as a user would: plan, check and export, each timed.

Writes the storyboard (``benchmarks/storyboards.py``: ``scale-10k``, ``scale-20k``, or any
other entry; ``scale-Nk`` for any N builds :func:`scale_storyboard` of N thousand drones) to a
temporary folder and runs, each under ``/usr/bin/time -v``::

    skyform run S.yaml --out R
    skyform check R --json
    skyform export R -o R/show.skyc

Prints one JSON object: per stage its wall time [s] and peak resident set size [GB] (from
``/usr/bin/time``'s "Elapsed (wall clock) time" and "Maximum resident set size"), its exit
status, the check's verdict, the total, and pass/fail against the targets (10,000 drones: 5 min
and 4 GB in all; 20,000: 12 min and 8 GB; the peak is the largest of the three stages).

    PYTHONPATH=src python benchmarks/show_scale.py scale-10k
    PYTHONPATH=src python benchmarks/show_scale.py scale-3k --transition straight --spares stay
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from storyboards import STORYBOARDS, scale_storyboard

# drones -> (seconds, GB) for plan + check + export together
TARGETS = {10_000: (300.0, 4.0), 20_000: (720.0, 8.0)}


def storyboard(name: str) -> str:
    if name in STORYBOARDS:
        return STORYBOARDS[name]
    m = re.fullmatch(r"scale-(\d+)k", name)
    if m:
        return scale_storyboard(int(m.group(1)) * 1000)
    raise SystemExit(f"unknown storyboard {name!r} (known: {', '.join(STORYBOARDS)}, scale-Nk)")


def parse_time_v(text: str) -> tuple[float, float]:
    """(wall seconds, peak RSS in GB) from the report of ``/usr/bin/time -v``."""
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", text)
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", text)
    if wall is None or rss is None:
        raise ValueError("no /usr/bin/time -v report in the output")
    seconds = 0.0
    for part in wall.group(1).split(":"):
        seconds = 60.0 * seconds + float(part)
    return seconds, int(rss.group(1)) / 2**20


def stage(name: str, args: list[str], log: Path, timeout_s: float) -> dict:
    """One CLI call under ``/usr/bin/time -v``: its wall time, peak RSS, exit status, stdout.
    Past ``timeout_s`` the whole process group is ended and the stage reported as timed out."""
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "skyform", *args]
    print(f"{name}: {' '.join(args)}", file=sys.stderr, flush=True)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=os.environ.copy(), process_group=0)  # fmt: skip
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return {"s": None, "rss_gb": None, "exit": None, "error": f"over {timeout_s:g} s"}
    log.write_text(stderr)
    wall, rss = parse_time_v(stderr)
    out = {"s": round(wall, 1), "rss_gb": round(rss, 3), "exit": proc.returncode}
    print(f"{name}: {out}", file=sys.stderr, flush=True)
    if proc.returncode not in (0, 1):  # 1 is check's "unsafe"; anything else is a failure
        tail = [ln for ln in stderr.splitlines() if ln.strip()][-25:]
        out["error"] = "\n".join(ln for ln in tail if not ln.startswith("\t"))
    out["stdout"] = stdout
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name", help="a storyboard: scale-10k, scale-20k, scale-3k, ...")
    ap.add_argument("--transition", choices=("timed", "straight", "planned"), default="timed")
    ap.add_argument("--spares", choices=("stay", "standby", "home"), default="stay")
    ap.add_argument("--keep", help="run in this folder and keep it (default: a temporary one)")
    ap.add_argument("--skip-run", action="store_true", help="with --keep: reuse its result")
    ap.add_argument("--timeout", type=float, default=1800.0, help="per stage [s]")
    args = ap.parse_args()
    data = yaml.safe_load(storyboard(args.name))
    data.update(transition=args.transition, spares=args.spares)
    n = int(data["fleet"])
    with tempfile.TemporaryDirectory() as tmp_dir:
        work = Path(args.keep) if args.keep else Path(tmp_dir)
        work.mkdir(parents=True, exist_ok=True)
        sb, res = work / "S.yaml", work / "R"
        sb.write_text(yaml.safe_dump(data, sort_keys=False))
        out: dict = {
            "storyboard": args.name,
            "drones": n,
            "transition": args.transition,
            "spares": args.spares,
            "load_before": [round(x, 2) for x in os.getloadavg()],
            "stages": {},
        }
        st = out["stages"]
        if not args.skip_run:
            st["run"] = stage(
                "run", ["run", str(sb), "--out", str(res)], work / "run.log", args.timeout
            )
            if st["run"]["exit"] != 0:
                print(json.dumps(out))
                return
        st["check"] = stage(
            "check", ["check", str(res), "--json"], work / "check.log", args.timeout
        )
        st["export"] = stage(
            "export",
            ["export", str(res), "-o", str(res / "show.skyc")],
            work / "export.log",
            args.timeout,
        )
        check_stdout = st["check"].get("stdout", "")
        for v in st.values():
            v.pop("stdout", None)
        try:
            rep = json.loads(check_stdout)
            sep = next(c for c in rep["checks"] if c["name"] == "separation")
            out["check"] = {
                "safe": rep["safe"],
                "failed": [c["name"] for c in rep["checks"] if not c["ok"]],
                "min_separation_m": sep["worst"],
                "samples": rep["samples"],
                "flight_s": rep["duration_s"],
                "check_time_s": rep["check_time_s"],
            }
        except (ValueError, KeyError, StopIteration):
            out["check"] = None
        if (res / "show.skyc").exists():
            out["skyc_mb"] = round((res / "show.skyc").stat().st_size / 2**20, 1)
        if any(v["s"] is None for v in st.values()):
            print(json.dumps(out))
            return
        total = sum(v["s"] for v in st.values())
        peak = max(v["rss_gb"] for v in st.values())
        out["total_s"] = round(total, 1)
        out["peak_rss_gb"] = round(peak, 3)
        ok = all(v["exit"] == 0 for v in st.values())
        if n in TARGETS:
            t_max, gb_max = TARGETS[n]
            out["target"] = {"s": t_max, "rss_gb": gb_max}
            out["time_ok"] = total <= t_max
            out["memory_ok"] = peak <= gb_max
            out["passes"] = ok and total <= t_max and peak <= gb_max
        out["all_exit_0"] = ok
        out["load_after"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
