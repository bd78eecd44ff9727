"""The return-to-home plan of a built-in show: build it and check it, timed. Prints one JSON
object.

Target: computing and verifying the RTH plan of a 1,000-drone show (show-1k) takes <= 60 s on
the development machine, and the plan passes its check. The show itself is planned, timed and
checked first (not part of the figure).

    python benchmarks/rth.py [show-1k | show-hello | a result folder] [--no-brake] [--skyc F]

A built-in scenario that is not a show (trap-type1, ...) is measured from its result folder:
``skyform run trap-type1 --out R`` first, then ``python benchmarks/rth.py R``.

The flight is slowed beside walls first, as ``skyform check --rth`` does
(:mod:`skyform.flight.brake`); ``flight_s`` is the slowed flight, ``flight_unbraked_s`` the same
run's flight before the slowing. ``--no-brake`` plans and checks the flight as it is.
``--skyc F`` also writes the flight with the plan it checked to the Skybrush file F (what
``skyform export R --rth -o F`` writes, without planning it again), for
``benchmarks/rth_resim.py``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from skyform.contingency.rth import plan_rth
from skyform.io.export import write_skyc
from skyform.pipeline import TimingOptions, fly
from skyform.safety.rth import check_rth
from skyform.show import load_show, plan_show


def main() -> None:
    argv = sys.argv[1:]
    skyc = None
    if "--skyc" in argv:
        k = argv.index("--skyc")
        skyc = argv[k + 1]
        argv = argv[:k] + argv[k + 2 :]
    args = [a for a in argv if a != "--no-brake"]
    brake = "--no-brake" not in argv
    source = args[0] if args else "show-1k"
    t0 = time.perf_counter()
    flight = fly(
        source if Path(source).is_dir() else plan_show(load_show(source)),
        timing=TimingOptions(brake=brake),
    )
    t1 = time.perf_counter()
    braked = flight.report.extra.get("brake", {})
    obs = flight.result.setup.obstacles
    load = os.getloadavg()[0]
    plan = plan_rth(flight.show, obs, flight.limits)
    t2 = time.perf_counter()
    rep = check_rth(flight.show, plan, obs, flight.limits)
    t3 = time.perf_counter()
    info = plan.info
    if skyc is not None:
        write_skyc(flight.show, skyc, flight.limits, title=flight.result.scenario.name,
                   rth_plan=plan)  # fmt: skip
    print(
        json.dumps(
            {
                "show": source,
                "drones": flight.show.n_drones,
                "flight_s": round(flight.show.duration, 3),
                "flight_unbraked_s": braked.get("duration_s", round(flight.show.duration, 3)),
                "brake": braked or None,
                "show_plan_s": round(t1 - t0, 2),
                "rth_plan_s": round(t2 - t1, 2),
                "rth_check_s": round(t3 - t2, 2),
                "rth_total_s": round(t3 - t1, 2),
                "target_s": 60.0,
                "safe": rep.safe,
                "failures": rep.failures,
                "worst_distance_m": round(rep.worst_distance, 3),
                "worst_clearance_m": round(rep.worst_clearance, 3),
                "unresolved": info["unresolved"],
                "unresolved_seconds": info["unresolved_seconds"],
                "unresolved_at": info["unresolved_at"],
                "spots_off_home": info["spots_off_home"],
                "max_pre_delay_s": info["max_pre_delay_s"],
                "max_return_s": info["max_return_s"],
                "load_1min": round(load, 2),
                "skyc": skyc,
            }
        )
    )


if __name__ == "__main__":
    main()
