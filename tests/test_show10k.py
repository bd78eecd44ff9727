"""The built-in show-10k: the file is its generator's output; a few iterations run (a full plan
is a benchmark, not a test)."""

from importlib import resources

import numpy as np
import pytest

from skyform.analysis.suites import SHOW_10K, large_formation, show_10k_yaml
from skyform.apf.planner import Planner
from skyform.scenario.errors import ScenarioError
from skyform.scenario.load import scenario_from_data
from skyform.scenario.model import MAX_TRAJECTORY_BYTES


def test_file_is_the_generators_output():
    text = (resources.files("skyform.scenario") / "builtin" / "show-10k.yaml").read_text("utf-8")
    assert text == show_10k_yaml()
    assert sum(1 for line in text.splitlines() if line.startswith("- {l: ")) == 9_999


def test_validation_admits_show_10k_and_refuses_a_longer_trajectory():
    """show-10k's trajectory (max_iterations + 1 frames x 10,000 drones) is within validation's
    memory limit; the first max_iterations whose trajectory is over it is refused, by field."""
    data = large_formation(**SHOW_10K, name="show-10k")
    scenario_from_data(data)  # does not raise
    frame = 10_000 * 3 * 8
    over = MAX_TRAJECTORY_BYTES // frame  # (over + 1) frames exceed the limit
    assert SHOW_10K["max_iterations"] < over
    data["stop"] = {**data["stop"], "max_iterations": over}
    with pytest.raises(ScenarioError) as e:
        scenario_from_data(data)
    assert e.value.field == "stop.max_iterations"
    data["stop"]["max_iterations"] = over - 1
    scenario_from_data(data)  # the longest trajectory within the limit: admitted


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
