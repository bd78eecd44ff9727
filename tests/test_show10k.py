"""The built-in show-10k: the file is its generator's output; a few iterations run (a full plan
is a benchmark, not a test)."""

from importlib import resources

import numpy as np

from skyform.planner import Planner
from skyform.scenario import scenario_from_data
from skyform.suites import SHOW_10K, large_formation, show_10k_yaml


def test_file_is_the_generators_output():
    text = (resources.files("skyform") / "scenarios" / "show-10k.yaml").read_text("utf-8")
    assert text == show_10k_yaml()
    assert sum(1 for line in text.splitlines() if line.startswith("- {l: ")) == 9_999


def test_trajectory_fits_in_memory():
    frames = SHOW_10K["max_iterations"] + 1
    assert frames * SHOW_10K["n"] * 3 * 8 < 2 * 10**9


def test_a_few_iterations_of_show_10k():
    scn = scenario_from_data(large_formation(**SHOW_10K, name="show-10k"))
    pl = Planner(scn, "improved")
    assert pl.n == 10_000 and pl.obs.m == 20
    start = pl.p.copy()
    for _ in range(3):
        pl.step()
    steps = np.linalg.norm(pl.p - start, axis=1)
    assert steps.max() <= 3 * scn.params.step + 1e-9
    assert np.count_nonzero(steps > 0.29) > 9_000  # the block moves on as one
