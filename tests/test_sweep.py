"""skyform sweep: the sweep file, the grid, rows on disk, the outputs, interrupt and resume."""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from conftest import SRC, run_cli
from skyform.analysis import sweep
from skyform.analysis.compare import aggregate

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")


def _env(**extra) -> dict:
    env = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.setdefault("MPLBACKEND", "Agg")
    return {**env, **extra}


def quick(name: str, dx: float) -> dict:
    """Two free drones flying 10 + dx m past a cylinder: about a hundred iterations."""
    return {
        "name": name,
        "drones": [
            {"start": [0, 0, 5], "goal": [10 + dx, 0, 5]},
            {"start": [0, 4, 5], "goal": [10 + dx, 4, 5]},
        ],
        "obstacles": [{"type": "cylinder", "x": 5, "y": 0.3, "radius": 1, "height": 10}],
    }


def trapped(name: str, iterations: int, y: float = 0.0) -> dict:
    """One drone the traditional method holds off its goal (next to a cylinder) until
    ``max_iterations``: a plan that takes a while and never arrives."""
    return {
        "name": name,
        "method": "traditional",
        "drones": [{"start": [0, y, 5], "goal": [10, y, 5]}],
        "obstacles": [{"type": "cylinder", "x": 12.5, "y": y, "radius": 1.5, "height": 15}],
        "stop": {"goal_tolerance": 0.1, "max_iterations": iterations},
    }


def write_suite(folder: Path, scenarios: list[dict]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for s in scenarios:
        (folder / f"{s['name']}.yaml").write_text(yaml.safe_dump(s))
    return folder


def write_sweep(path: Path, **spec) -> Path:
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# --- the sweep file -------------------------------------------------------------------------


def test_ranges_by_hand():
    assert sweep.Range(start=4, stop=10, step=2).values() == [4, 6, 8, 10]
    assert sweep.Range(start=0, stop=1, step=0.3).values() == [0, 0.3, 0.6, 0.9]  # stop not reached
    assert sweep.Range(start=0.05, stop=0.2, num=4).values() == pytest.approx(
        [0.05, 0.1, 0.15, 0.2]
    )
    assert sweep.Range(start=2, stop=2, num=1).values() == [2]


def test_points_are_the_product_methods_outermost(tmp_path):
    f = write_sweep(
        tmp_path / "g.yaml",
        suite="seed-10x5",
        runs=1,
        methods=["traditional", "improved"],
        axes={"params.k_rep": [5, 10], "limits.max_speed_xy": {"start": 4, "stop": 8, "step": 2}},
    )
    spec, base = sweep.load_sweep(f)
    assert spec.name == "g" and base == tmp_path.resolve()
    pts = sweep.points(spec)
    assert len(pts) == 2 * 2 * 3
    assert [p.index for p in pts] == list(range(12))
    assert pts[0].row() == {
        "point": 0,
        "method": "traditional",
        "params.k_rep": 5,
        "limits.max_speed_xy": 4,
    }
    assert pts[1].values == {"params.k_rep": 5, "limits.max_speed_xy": 6}
    assert pts[3].values == {"params.k_rep": 10, "limits.max_speed_xy": 4}
    assert {p.method for p in pts[6:]} == {"improved"}
    # a point's values reach the scenario it plans, and its method's configuration
    scn = sweep.shows(spec, base)[0]
    at = sweep.at_point(scn, pts[11])
    assert at.params.k_rep == 10 and at.limits.max_speed_xy == 8
    assert at.params.model_copy(update={"k_rep": scn.params.k_rep}) == scn.params
    # an axis over a switch the method's configuration sets wins over the configuration
    f2 = write_sweep(
        tmp_path / "sw.yaml", suite="seed-10x5", runs=1, methods=["repulsion_only"],
        axes={"params.escape": [True, False]},
    )  # fmt: skip
    s2, _ = sweep.load_sweep(f2)
    on, off = (sweep.at_point(scn, p) for p in sweep.points(s2))
    assert on.params.escape and not off.params.escape
    assert on.params.goal_scaled and not on.params.weighted  # the rest of repulsion_only
    hm = spec.heatmap_spec()
    assert hm.axes == ["params.k_rep", "limits.max_speed_xy"]
    assert hm.metrics == ["reachability", "shows_passing_check"]


@pytest.mark.parametrize(
    "spec, field, words",
    [
        ({"suite": "seed-10x5", "bogus": 1}, "bogus", "unknown key 'bogus'"),
        ({"suite": "seed-10x5", "axes": {"params.nope": [1]}}, "axes.params.nope", "not a param"),
        ({"suite": "seed-10x5", "axes": {"speed": [1]}}, "axes.speed", "not a parameter"),
        ({"suite": "seed-10x5", "axes": {"params.re": [0.5, 1.5]}}, "axes.params.re[1]", "less"),
        ({"suite": "seed-10x5", "axes": {"limits.max_speed_xy": [0]}}, "[0]", "greater"),
        (
            {"suite": "seed-10x5", "axes": {"params.step": {"start": 1, "stop": 2}}},
            "axes.params.step",
            "exactly one of num and step",
        ),
        (
            {"suite": "seed-10x5", "axes": {"params.step": {"start": 2, "stop": 1, "num": 2}}},
            "axes.params.step",
            "below start",
        ),
        ({"suite": "seed-10x5", "axes": {"params.k_rep": [5, 5]}}, "params.k_rep", "twice"),
        ({"suite": "seed-10x5", "methods": ["fast"]}, "methods[0]", "unknown 'fast'"),
        (
            {
                "suite": "seed-10x5",
                "axes": {"params.k_rep": [5]},
                "heatmap": {"axes": ["params.k_att"]},
            },
            "heatmap.axes[0]",
            "not one of the axes",
        ),
        (
            {
                "suite": "seed-10x5",
                "axes": {"params.k_rep": [5]},
                "heatmap": {"axes": ["params.k_rep"], "metrics": ["beauty"]},
            },
            "heatmap.metrics[0]",
            "unknown 'beauty'",
        ),
        (
            {
                "suite": "seed-10x5",
                "axes": {"params.k_rep": [5]},
                "check": False,
                "heatmap": {"axes": ["params.k_rep"], "metrics": ["shows_passing_check"]},
            },
            "heatmap.metrics[0]",
            "only with check: true",
        ),
        ({"suite": "seed-10x5", "runs": 0}, "runs", "greater"),
        ({"suite": "seed-10x5", "axes": {"params.k_rep": ["a"]}}, "params.k_rep[0]", "number"),
        ({"suite": "seed-10x5", "axes": {"params.k_rep": 5}}, "axes.params.k_rep", "a range"),
        ({"methods": ["improved"]}, "suite", "missing"),
        ({"suite": "no-such-folder"}, "suite", "neither a built-in suite"),
        # seed-10x5's slots are 3.5-5 m apart: rho_rep = 6 m would never let them arrive
        ({"suite": "seed-10x5", "runs": 1, "axes": {"params.rho_rep": [3, 6]}}, "", "rho_rep"),
    ],
)
def test_bad_sweep_is_one_line_naming_file_and_field(tmp_path, spec, field, words):
    f = write_sweep(tmp_path / "bad.yaml", **spec)
    out = tmp_path / "out"
    with pytest.raises(sweep.SweepError) as e:
        loaded, base = sweep.load_sweep(f)
        sweep.run_sweep(loaded, base, out, workers=1, source=str(f))
    msg = str(e.value)
    assert msg.startswith(f"{f}: ") and "\n" not in msg, msg
    assert field in msg and words in msg, msg
    assert not out.exists()


@pytest.mark.parametrize(
    "spec, words",
    [
        ({"suite": "seed-10x5", "axes": {"params.k_rep": [5, 10]}, "bogus": 1}, "bogus"),
        ({"suite": "seed-10x5", "runs": 1, "axes": {"params.rho_rep": [3, 6]}}, "rho_rep"),
    ],
)
def test_bad_sweep_command_exit_2_nothing_written(tmp_path, spec, words):
    f = write_sweep(tmp_path / "bad.yaml", **spec)
    out = tmp_path / "out"
    r = run_cli("sweep", str(f), "--out", str(out), "--workers", "1")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"skyform: error: {f}: ") and words in lines[0], lines[0]
    assert not out.exists()


def test_not_yaml_and_not_a_mapping(tmp_path):
    for text, words in (("a: [1, 2\n", "not valid YAML"), ("- 1\n- 2\n", "mapping")):
        f = tmp_path / "x.yaml"
        f.write_text(text)
        r = run_cli("sweep", str(f), "--out", str(tmp_path / "o"))
        assert r.returncode == 2 and words in r.stderr and len(r.stderr.splitlines()) == 1


# --- rows on disk ---------------------------------------------------------------------------


def test_rows_round_trip_and_a_torn_last_line_is_dropped(tmp_path):
    path = tmp_path / "runs.csv"
    rows = [
        {"point": 0, "method": "improved", "show": 0, "x": 0.1 + 0.2, "ok": True, "sep": math.inf,
         "failed_checks": "", "scenario": "007", "n": None},
        {"point": 1, "method": "traditional", "show": 2, "x": -1e-300, "ok": False, "sep": 2.5,
         "failed_checks": "separation clearance", "scenario": "a,b", "n": 3},
    ]  # fmt: skip
    log = sweep.RowLog(path, list(rows[0]))
    for r in rows:
        log.append(r)
    log.close()
    with open(path, "ab") as fh:
        fh.write(b"2,improved,1,0.5,Tr")  # what a kill -9 in the middle of a write would leave
    header, back = sweep.read_rows(path)
    assert header == list(rows[0])
    expect = [dict(r) for r in rows]
    expect[0]["failed_checks"] = None  # an empty text reads back as nothing
    assert back == expect  # every type back as it was, the float to the last bit
    assert path.read_bytes().endswith(b"\n") and path.read_text().count("\n") == 3
    # appending again continues the file with the same header
    log = sweep.RowLog(path, header)
    log.append({**rows[1], "point": 5})
    log.close()
    assert [r["point"] for r in sweep.read_rows(path)[1]] == [0, 1, 5]


# --- end to end -----------------------------------------------------------------------------


@pytest.mark.slow  # 12 s; the default suite keeps the interrupt-and-resume test in process
def test_sweep_end_to_end_and_resume_of_a_complete_sweep(tmp_path):
    import pyarrow.parquet as pq

    write_suite(tmp_path / "shows", [quick("near", 0.0), quick("far", 4.0)])
    f = write_sweep(
        tmp_path / "speeds.yaml",
        suite="shows",
        methods=["traditional", "improved"],
        axes={"params.step": [0.1, 0.2], "limits.max_speed_xy": [2, 8]},
        heatmap={"axes": ["params.step", "limits.max_speed_xy"],
                 "metrics": ["reachability", "mean_iterations", "median_duration_s"]},
    )  # fmt: skip
    out = tmp_path / "out"
    r = run_cli("sweep", str(f), "--out", str(out), "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert "8 points x 2 shows; planned 16" in r.stdout
    rows = read_csv(out / "runs.csv")
    assert len(rows) == 16
    assert [(int(x["point"]), int(x["show"])) for x in rows] == [
        (p, s) for p in range(8) for s in range(2)
    ]
    assert {x["scenario"] for x in rows} == {"near", "far"}  # folder files, sorted: far, near
    assert [x["scenario"] for x in rows[:2]] == ["far", "near"]
    # the typed copy holds the same rows
    table = pq.read_table(out / "runs.parquet").to_pylist()
    assert len(table) == 16
    assert [t["iterations"] for t in table] == [int(x["iterations"]) for x in rows]
    assert table[0]["passes_check"] in (True, False) and isinstance(table[0]["duration_s"], float)

    def one(point, show):
        return next(t for t in table if t["point"] == point and t["show"] == show)

    # the axes reach the plan and its timing: a double step halves the iterations of a free
    # flight; a quarter of the horizontal speed limit makes the same path slower to fly (show 0
    # is "far")
    for show in (0, 1):
        slow_small, fast_small = one(0, show), one(1, show)  # step 0.1: 2 m/s, 8 m/s
        fast_big = one(3, show)  # step 0.2, 8 m/s
        assert fast_big["iterations"] < 0.6 * fast_small["iterations"]
        assert slow_small["duration_s"] > fast_small["duration_s"]
        straight = {0: 14.0, 1: 10.0}[show]  # m, "far" and "near"
        assert slow_small["duration_s"] >= straight / 2  # at 2 m/s at most
        assert slow_small["iterations"] == fast_small["iterations"]  # limits: timing only
    # one summary row per point, the aggregate of its shows
    summary = read_csv(out / "summary.csv")
    assert [int(s["point"]) for s in summary] == list(range(8))
    for s in summary:
        mine = [t for t in table if t["point"] == int(s["point"])]
        assert float(s["reachability"]) == pytest.approx(
            sum(t["reached"] for t in mine) / sum(t["drones"] for t in mine)
        )
        assert int(s["shows_passing_check"]) == sum(t["passes_check"] for t in mine)
        assert float(s["mean_iterations"]) == pytest.approx(aggregate(mine)["mean_iterations"])
        assert s["method"] == ("traditional" if int(s["point"]) < 4 else "improved")
    for m in ("reachability", "mean_iterations", "median_duration_s"):
        assert (out / f"heatmap-{m}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left

    # resuming a complete sweep plans nothing and changes no row
    before = (out / "runs.csv").read_bytes()
    r = run_cli("sweep", str(f), "--out", str(out), "--resume", "--workers", "1")
    assert r.returncode == 0 and "planned 0" in r.stdout and "16 from before" in r.stdout
    assert (out / "runs.csv").read_bytes() == before
    # without --resume the folder is not touched
    r = run_cli("sweep", str(f), "--out", str(out), "--workers", "1")
    assert r.returncode == 2 and "--resume" in r.stderr and len(r.stderr.splitlines()) == 1
    # a different sweep does not continue this one
    write_sweep(tmp_path / "speeds.yaml", suite="shows", axes={"params.step": [0.1, 0.3]})
    r = run_cli("sweep", str(f), "--out", str(out), "--resume", "--workers", "1")
    assert r.returncode == 2 and "different sweep" in r.stderr
    assert (out / "runs.csv").read_bytes() == before


INTERRUPT_SPEC = {
    "suite": "shows",
    "methods": ["traditional"],
    "axes": {"params.k_rep": [5, 10], "params.k_att": [1, 2]},
    "check": False,
}


def _interrupt_then_resume(tmp_path: Path, engine: tuple[str, ...]) -> None:
    """A 2 x 2 sweep on 3 shows: SIGINT once the first rows are on disk, then --resume; no row
    missing or doubled, the rows from before the interrupt kept as they were."""
    write_suite(
        tmp_path / "shows",
        [quick("a-quick", 0.0), trapped("b-held", 1500), trapped("c-held", 1500, y=3.0)],
    )
    f = write_sweep(tmp_path / "sw.yaml", **INTERRUPT_SPEC)
    out = tmp_path / "out"
    args = [sys.executable, "-m", "skyform", "sweep", str(f), "--out", str(out), *engine]
    p = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env()
    )
    try:
        deadline = time.monotonic() + 240
        while True:
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, "no row in 240 s"
            runs = out / "runs.csv"
            if runs.is_file() and runs.read_text().count("\n") >= 2:  # header + a row
                break
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=30)
    assert p.returncode == 130, err
    assert err.strip().splitlines() == [
        "skyform: interrupted; nothing half-written was left behind"
    ]
    kept = (out / "runs.csv").read_text().splitlines()
    partial = read_csv(out / "runs.csv")
    keys = [(x["point"], x["show"]) for x in partial]
    assert 1 <= len(partial) < 12 and len(set(keys)) == len(keys)
    assert sorted(p.name for p in out.iterdir()) == ["runs.csv", "sweep.json"]  # nothing else

    r = run_cli("sweep", str(f), "--out", str(out), "--resume", *engine, timeout=600)
    assert r.returncode == 0, r.stderr
    assert f"planned {12 - len(partial)}" in r.stdout and f"{len(partial)} from before" in r.stdout
    final = read_csv(out / "runs.csv")
    assert [(int(x["point"]), int(x["show"])) for x in final] == [
        (p, s) for p in range(4) for s in range(3)
    ]
    lines = (out / "runs.csv").read_text().splitlines()
    assert lines[0] == kept[0] and set(kept[1:]) <= set(lines[1:])  # rows from before, as were
    # facts of the shows: the quick one arrives, the held ones never do
    for x in final:
        assert (x["reached"] == x["drones"]) == (x["scenario"] == "a-quick")
        if x["scenario"] != "a-quick":
            assert x["iterations"] == "1500"


@pytest.mark.slow
def test_sweep_interrupted_and_resumed_in_process(tmp_path):
    _interrupt_then_resume(tmp_path, ("--workers", "1"))


@pytest.mark.slow  # 17 s: a cluster's start and stop; the default suite interrupts in process
def test_sweep_interrupted_and_resumed_on_two_workers(tmp_path):
    _interrupt_then_resume(tmp_path, ("--workers", "2"))


# --- without the extra ----------------------------------------------------------------------


@pytest.mark.slow
def test_without_the_cluster_extra_sweep_stops_compare_runs(tmp_path):
    """With ``distributed`` not importable (a shadowing module), sweep names the extra in one
    line, exit 2; compare runs in this process."""
    shadow = tmp_path / "shadow"
    shadow.mkdir()
    (shadow / "distributed.py").write_text("raise ImportError('not installed (test)')\n")
    env = _env()
    env["PYTHONPATH"] = str(shadow) + os.pathsep + env["PYTHONPATH"]
    f = write_sweep(tmp_path / "s.yaml", suite="seed-10x5", runs=1)
    r = subprocess.run(
        [sys.executable, "-m", "skyform", "sweep", str(f), "--out", str(tmp_path / "o")],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "skyform: error: skyform sweep needs dask.distributed and pyarrow, the 'cluster' extra: "
        "pip install 'skyform[cluster]'"
    ]
    assert not (tmp_path / "o").exists()
    r = subprocess.run(
        [sys.executable, "-m", "skyform", "compare", "--runs", "1", "--no-ablation",
         "--no-check", "--json"],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "skyform", "compare", "--runs", "1", "--workers", "2"],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2 and "skyform[cluster]" in r.stderr
