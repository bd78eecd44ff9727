"""The block flight against the previous timing, in the same run (JSON on stdout).

For each large formation (``skyform.analysis.suites.large_formation``): the block flight
(:mod:`skyform.flight.block`, checked) and, unless ``--no-baseline``, the plan of the improved
method timed as before (``time_grouped`` synchronous above 500 drones). Example::

    PYTHONPATH=src python benchmarks/block_flight.py --drones 1000 --solids 2 --seeds 0 1 2
"""

import argparse
import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from skyform import plan  # noqa: E402
from skyform.analysis.suites import large_formation  # noqa: E402
from skyform.flight.block import time_block  # noqa: E402
from skyform.flight.metrics import ideal_duration  # noqa: E402
from skyform.flight.retime import time_grouped  # noqa: E402
from skyform.safety.check import check_show  # noqa: E402
from skyform.scenario.model import Scenario  # noqa: E402


def one(n: int, solids: int, seed: int, baseline: bool) -> dict:
    scn = Scenario.model_validate(large_formation(n, solids, seed=seed))
    st, lim = scn.setup(), scn.limits
    ideal = ideal_duration(st.starts, st.goals, lim)
    row: dict = {"drones": n, "solids": solids, "seed": seed, "ideal_s": round(ideal, 3)}
    t = time.perf_counter()
    out = time_block(SimpleNamespace(setup=st, trajectory=st.starts[None]), lim)
    if isinstance(out, str):
        row["block"] = {"why_not": out, "seconds": round(time.perf_counter() - t, 2)}
    else:
        show, _ = out
        rep = check_show(show, st.obstacles, lim)
        row["block"] = {
            "duration_s": show.duration,
            "duration_ratio": round(show.duration / ideal, 3),
            "safe": bool(rep.safe and rep.total_violations == 0),
            "deviating": show.info["block"]["deviating"],
            "seconds": round(time.perf_counter() - t, 2),
        }
    if baseline:
        t = time.perf_counter()
        res = plan(scn)
        t_plan = time.perf_counter() - t
        show = time_grouped(res, lim)
        row["before"] = {
            "duration_s": show.duration,
            "duration_ratio": round(show.duration / ideal, 3),
            "planning_s": round(t_plan, 1),
            "timing_s": round(time.perf_counter() - t - t_plan, 1),
        }
        if "duration_s" in row["block"]:
            row["ratio_block_to_before"] = round(row["block"]["duration_s"] / show.duration, 4)
    return row


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", type=int, default=1000)
    ap.add_argument("--solids", type=int, default=2)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--no-baseline", action="store_true")
    a = ap.parse_args()
    rows = [one(a.drones, a.solids, s, not a.no_baseline) for s in a.seeds]
    print(json.dumps(rows, indent=1))
