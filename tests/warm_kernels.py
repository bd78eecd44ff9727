"""Compile skyform's kernels into its cache: ``python tests/warm_kernels.py``.

``conftest.py`` starts this in a second process when the cache is empty (a fresh checkout, or
an edit of a compiled file), so that numba compiles the planner's step, the safety layer, the
timing, the show check and the return-to-home check on the machine's second core while the first
tests run on the first. The tests compute the same either way: a kernel the tests reach first
they compile themselves (numba writes a cache file whole, then renames it), and what this
process compiled they load from the cache.
"""

from __future__ import annotations

import dataclasses

from skyform import load_scenario, load_show, pipeline, plan, plan_show
from skyform.contingency.rth import plan_rth
from skyform.safety.rth import check_rth


def main() -> None:
    result = plan(load_scenario("seed-triangle"))
    flight = pipeline.fly(result, timing=dataclasses.replace(pipeline.DEFAULT_TIMING, brake=True))
    obstacles = result.setup.obstacles
    check_rth(flight.show, plan_rth(flight.show, obstacles, flight.limits), obstacles,
              flight.limits)  # fmt: skip
    plan_show(load_show("show-hello"))


if __name__ == "__main__":
    main()
