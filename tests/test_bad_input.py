"""The bad-input catalogue (tests/data/bad/, table in EXPECTED.yaml) through the CLI.

Every file, through ``skyform run FILE --out DIR``: exit status 2, exactly one line on stderr
naming the file, the field and the reason, no traceback, nothing on stdout, nothing written to
DIR or beside it, nothing left beside the input.

Every case runs through the CLI's entry point (``skyform.cli.app.main``, what the ``skyform`` script
calls) in this process; a dozen of them, one per layer that can refuse input, also run as a real
``python -m skyform`` process (a process costs ~1 s to start, the whole catalogue would be ~60).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import yaml

from cli_helpers import in_process
from conftest import run_cli
from skyform.scenario.errors import one_line
from skyform.scenario.model import MAX_DRONES, MAX_FILE_BYTES, MAX_OBSTACLES

BAD = Path(__file__).parent / "data" / "bad"
TABLE = yaml.safe_load((BAD / "EXPECTED.yaml").read_text())
FILES, GENERATED = TABLE["files"], TABLE["generated"]
ALL = {**FILES, **GENERATED}
# every file also goes through the CLI in this process (test_bad_input_through_the_cli); these
# few go through a real interpreter too, for what only a process shows: the parser's and the
# reader's errors at start-up, the recursion limit, and stderr as the terminal gets it
IN_A_PROCESS = [
    "yaml-syntax.yaml",  # the parser
    "binary-junk.yaml",  # reading bytes
    "deep-nesting.json",  # RecursionError
    "unknown-key.yaml",  # the schema
    "control-characters.yaml",  # one line whatever the file holds
]


def _generate(folder: Path) -> dict[str, Path]:
    """The cases too large to commit (or not files at all), built in ``folder``."""
    out = {}
    drone = "{start: [0, 0, 1], goal: [5, 0, 1]}"
    f = out["too-many-drones.yaml"] = folder / "too-many-drones.yaml"
    f.write_text(f"drones:\n  - &d {drone}\n" + "  - *d\n" * MAX_DRONES)
    f = out["too-many-followers.yaml"] = folder / "too-many-followers.yaml"
    f.write_text(
        "leader: {start: [0, 0, 10], goal: [50, 0, 10]}\nfollowers:\n  - &f {l: 4}\n"
        + "  - *f\n" * (MAX_DRONES - 1)
    )
    f = out["too-many-obstacles.yaml"] = folder / "too-many-obstacles.yaml"
    f.write_text(
        f"drones: [{drone}]\nobstacles:\n"
        + "".join(
            f"  - {{type: cone, x: {500 + i}, y: 500, radius: 0.2, height: 2}}\n"
            for i in range(MAX_OBSTACLES + 1)
        )
    )
    f = out["too-large.yaml"] = folder / "too-large.yaml"
    f.write_text(f"drones: [{drone}]\n" + "#" * MAX_FILE_BYTES + "\n")
    d = out["a-folder.yaml"] = folder / "a-folder.yaml"
    d.mkdir()
    out["missing.yaml"] = folder / "missing.yaml"
    out["new\nline.yaml"] = folder / "new\nline.yaml"  # printed as new\x0aline.yaml
    return out


_in_process = in_process


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    gen = _generate(tmp_path_factory.mktemp("generated"))
    return {**{k: BAD / k for k in FILES}, **gen}


def _run_all(cases, names, runner, tmp_path_factory, workers=1):
    work = {k: tmp_path_factory.mktemp("out") for k in names}
    before = sorted(p.name for p in BAD.iterdir())

    def one(name):
        r = runner("run", str(cases[name]), "--out", str(work[name] / "R"))
        return r, cases[name], sorted(p.name for p in work[name].iterdir())

    with ThreadPoolExecutor(max_workers=workers) as ex:
        results = dict(zip(names, ex.map(one, names), strict=True))
    assert sorted(p.name for p in BAD.iterdir()) == before, "something was written beside input"
    return results


@pytest.fixture(scope="module")
def runs(cases, tmp_path_factory):
    return _run_all(cases, list(cases), _in_process, tmp_path_factory)


@pytest.fixture(scope="module")
def process_runs(cases, tmp_path_factory):
    """Real processes, two at a time (the machine has two cores)."""
    return _run_all(
        cases, IN_A_PROCESS, lambda *a: run_cli(*a, timeout=120), tmp_path_factory, workers=2
    )


def test_catalogue_is_complete_and_each_fault_different():
    on_disk = {p.name for p in BAD.iterdir()} - {"EXPECTED.yaml"}
    assert on_disk == set(FILES), "every file in tests/data/bad/ needs a line in EXPECTED.yaml"
    assert len(ALL) >= 25
    assert not set(FILES) & set(GENERATED)


def check(result, want) -> None:
    r, path, written = result
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    line = lines[0]
    head = f"skyform: error: {one_line(str(path))}: "
    assert line.startswith(head), line
    if want["field"]:
        assert line.startswith(f"{head}{want['field']}: "), line
    else:  # the file as a whole: no field, the reason follows the file name
        assert not line[len(head) :].startswith(("drones", "leader", "followers", "params"))
    assert want["reason"] in line, line
    assert written == [], f"--out wrote {written}"


@pytest.mark.parametrize("name", sorted(ALL))
def test_bad_input_through_the_cli(runs, name):
    check(runs[name], ALL[name])


@pytest.mark.parametrize("name", IN_A_PROCESS)
def test_bad_input_through_a_real_process(process_runs, name):
    check(process_runs[name], ALL[name])
