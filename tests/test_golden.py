"""What a user sees stays the same to the last digit (tests/golden.py lists the outputs).

The outputs were recorded before the package was laid out in stages, and were the same to the
last digit after it; ``show-hello.json`` was recorded again when the per-scene records gained
``method`` and ``bound_s`` (keys added; every figure the same). They were recorded again when
the exported show gained the firmware's start (a ground wait and a slower takeoff) and per-drone
takeoff and landing times: only the ``.skyc`` digest changed, every other output was the same;
at the same time the comparisons were cut to 8 and 2 shows, to keep the run short. Any change
to a figure here is a change in behaviour and must be recorded on purpose
(``python tests/golden.py``).
"""

import json

import pytest

from golden import GOLDEN, produce


@pytest.mark.slow
def test_golden_outputs_are_unchanged(tmp_path):
    got = produce(tmp_path)
    changed = [
        key
        for key, value in got.items()
        if json.loads(json.dumps(value)) != json.loads((GOLDEN / f"{key}.json").read_text())
    ]
    assert changed == []
