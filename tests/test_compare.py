"""skyform compare: aggregation by hand, configurations, and the command end to end."""

import json

import pytest
from scipy.spatial.distance import pdist

from skyform import load_scenario, plan
from skyform.analysis import compare
from skyform.analysis.compare import CONFIGS, aggregate, configured, run_record
from skyform.analysis.suites import generate
from skyform.core.params import Method


def rec(**kw):
    base = {
        "scenario": "x",
        "drones": 10,
        "reached": 10,
        "iterations": 100,
        "planning_time_s": 0.01,
        "local_minima": 0,
        "local_minima_type1": 0,
        "local_minima_type2": 0,
        "mean_path_length_m": 80.0,
        "path_length_arrived_sum_m": 800.0,
        "reversals_per_drone": 1.0,
        "turning_rad": 2.0,
        "min_separation_m": 2.0,
        "collision": False,
        "min_obstacle_clearance_m": 0.5,
        "inside_obstacle": False,
    }
    return {**base, **kw}


def test_aggregate_by_hand():
    a = rec()
    b = rec(
        reached=3,
        iterations=300,
        planning_time_s=0.05,
        local_minima=4,
        local_minima_type1=3,
        mean_path_length_m=120.0,
        path_length_arrived_sum_m=210.0,
        reversals_per_drone=5.0,
        turning_rad=6.0,
        min_separation_m=0.8,
        collision=True,
        min_obstacle_clearance_m=-0.1,
        inside_obstacle=True,
    )
    g = aggregate([a, b])
    assert g["reachability"] == pytest.approx(13 / 20)
    assert g["local_minima_per_show"] == 2.0 and g["type1_minima_per_show"] == 1.5
    assert g["mean_path_length_m"] == 100.0
    assert g["mean_path_length_arrived_m"] == pytest.approx(1010 / 13, abs=1e-6)
    assert g["step_time_ms"] == pytest.approx(1e3 * 0.06 / 400)
    assert g["reversals_per_drone"] == 3.0 and g["turning_rad"] == 4.0
    assert g["min_separation_m"] == 0.8 and g["shows_with_collision"] == 1
    assert g["shows"] == 2 and g["shows_all_arrived"] == 1
    assert g["min_obstacle_clearance_m"] == -0.1 and g["shows_inside_obstacle"] == 1


def test_configurations_change_only_method_and_switches():
    scn = generate("seed-10x5", 0, 1)
    by = {c.key: c for c in CONFIGS}
    assert configured(scn, by["traditional"]) is scn
    only = configured(scn, by["repulsion_only"])
    assert only.params.goal_scaled and not only.params.escape and not only.params.weighted
    assert only.model_copy(update={"params": scn.params}) == scn
    full = configured(scn, by["improved"])
    assert full.params == scn.params  # the paper's table with every part on: the default
    methods = [Method.traditional] + [Method.improved] * 3 + [Method.traditional, Method.improved]
    assert [c.method for c in CONFIGS] == methods
    for c in CONFIGS[-2:]:  # the paper's bare loop: every addition of ours off
        assert configured(scn, c).params.paper_only


def test_run_record_from_a_plan():
    r = plan(load_scenario("seed-triangle"), "improved")
    x = run_record(r, collision_distance=1.0)
    assert x["drones"] == 6 and x["reached"] == 6 and not x["collision"]
    # recomputed here from the trajectory, every frame, every pair
    want = min(pdist(f).min() for f in r.trajectory)
    assert x["min_separation_m"] == pytest.approx(want, abs=1e-6)
    y = run_record(r, collision_distance=x["min_separation_m"] + 1e-6)
    assert y["collision"]  # strictly closer than the collision distance


def test_compare_command_json_saves_and_reruns(cli, tmp_path):
    scn_dir, out = tmp_path / "scn", tmp_path / "cmp"
    # --no-check: the timed check of every show is the slow test's (test_parallel)
    r = cli(
        "compare", "--suite", "seed-10x5", "--runs", "2", "--seed", "3", "--json",
        "--no-ablation", "--no-check", "--save-scenarios", str(scn_dir), "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1
    m = json.loads(lines[0])
    assert (m["suite"], m["runs"], m["seed"]) == ("seed-10x5", 2, 3)
    keys = {
        "reachability",
        "local_minima_per_show",
        "mean_path_length_m",
        "step_time_ms",
        "reversals_per_drone",
        "turning_rad",
        "min_separation_m",
        "shows_with_collision",
    }
    assert set(m["methods"]) == {"traditional", "improved"}
    for v in m["methods"].values():
        assert keys <= set(v) and v["shows"] == 2
        assert 0.0 <= v["reachability"] <= 1.0
    # the saved scenarios are the generated ones, and rerun to the same result
    files = sorted(scn_dir.glob("*.yaml"))
    assert [f.name for f in files] == ["seed-10x5-s3-000.yaml", "seed-10x5-s3-001.yaml"]
    assert load_scenario(files[1]) == generate("seed-10x5", 3, 1)
    saved = json.loads((out / "compare.json").read_text())
    assert saved["methods"] == m["methods"]
    one = json.loads(cli("run", str(files[1]), "--method", "traditional", "--json").stdout)
    rec1 = saved["records"]["traditional"][1]
    assert one["reached"] == rec1["reached"] and one["iterations"] == rec1["iterations"]
    # a header and one row per (column, show): traditional, improved and their paper-only twins
    assert (out / "runs.csv").read_text().count("\n") == 1 + 4 * 2
    assert set(m["paper_only"]) == {"traditional", "improved"}


@pytest.mark.parametrize(
    "args, where",
    [
        (["--suite", "seed-11"], "--suite"),
        (["--collision-distance", "0"], "--collision-distance"),
        (["--collision-distance", "nan"], "--collision-distance"),
        (["--runs", "0"], "--runs"),
    ],
)
def test_compare_bad_options_one_line_exit_2(cli, args, where):
    r = cli("compare", *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and where in lines[0] and "Traceback" not in r.stderr


def test_compare_refuses_a_foreign_out_folder(cli, tmp_path):
    keep = tmp_path / "mine"
    keep.mkdir()
    (keep / "notes.txt").write_text("precious")
    r = cli("compare", "--runs", "1", "--out", str(keep))
    assert r.returncode == 2 and "not replacing" in r.stderr
    assert (keep / "notes.txt").read_text() == "precious"


# --- the check columns, the paper-only columns, the table ----------------------------------


def _scn(data):
    from skyform.scenario.load import scenario_from_data

    return scenario_from_data(data)


def test_check_record_passes_a_lone_drone_and_fails_a_close_pass():
    from skyform.analysis.compare import check_record

    lone = _scn({"name": "lone", "drones": [{"start": [0, 0, 5], "goal": [8, 0, 5]}]})
    x = check_record(plan(lone, "improved"))
    assert x["passes_check"] and x["failed_checks"] == ""
    assert x["check_min_separation_m"] == float("inf")  # no pair at all
    # rest to rest over 8 m at <= 8 m/s and 4 m/s^2 takes at least 2 * sqrt(8 / 4) s
    assert x["duration_s"] >= 2 * (8 / 4) ** 0.5
    # two drones crossing, the paper's bare loop with no inter-drone repulsion: at the crossing
    # they pass 0.5 m apart vertically, below the 2 m the check asks for (starts and goals are
    # 3 m apart, so the scenario is valid)
    pair = _scn(
        {
            "name": "pair",
            "params": {"k_rep": 0.0, "safety": False},
            "drones": [
                {"start": [0, 0, 5], "goal": [8, 3, 5.5]},
                {"start": [0, 3, 5], "goal": [8, 0, 5]},
            ],
        }
    )
    y = check_record(plan(pair, "traditional"))
    assert not y["passes_check"] and "separation" in y["failed_checks"].split()
    assert y["check_min_separation_m"] < 1.0


def test_aggregate_counts_shows_passing_check_by_hand():
    a = rec(passes_check=True, check_min_separation_m=2.5, duration_s=30.0)
    b = rec(passes_check=False, check_min_separation_m=1.5, duration_s=50.0)
    c = rec(passes_check=True, check_min_separation_m=float("inf"), duration_s=40.0)
    g = aggregate([a, b, c])
    assert g["shows_passing_check"] == 2 and g["min_separation_check_m"] == 1.5
    assert g["median_duration_s"] == 40.0 and g["max_duration_s"] == 50.0
    assert "median_duration_ratio" not in g  # not measured: not claimed
    assert "shows_passing_check" not in aggregate([rec(), rec()])  # --no-check


def test_paper_only_columns_are_the_bare_loop_of_each_method():
    from skyform.analysis.compare import CONFIG_BY_KEY, PAPER_ONLY_CONFIGS
    from skyform.core.params import Params

    assert [(c.key, c.method, c.switches) for c in PAPER_ONLY_CONFIGS] == [
        ("traditional_paper", Method.traditional, {"paper_only": True}),
        ("improved_paper", Method.improved, {"paper_only": True}),
    ]
    # they are columns exactly when the planner has the switch (contracts item 1)
    has = "paper_only" in Params.model_fields
    assert all((c in CONFIGS) == has for c in PAPER_ONLY_CONFIGS)
    assert set(CONFIG_BY_KEY) >= {"traditional_paper", "improved_paper", "improved"}


def test_table_shows_every_column_given_and_only_rows_measured():
    from rich.console import Console

    from skyform.cli.analysis import compare_table

    col = aggregate([rec(passes_check=True, check_min_separation_m=2.5, duration_s=30.0)])
    summary = {
        "suite": "seed-10x5",
        "runs": 1,
        "seed": 0,
        "collision_distance_m": 1.0,
        "methods": {"traditional": col, "improved": col},
        "ablations": {},
        "paper_only": {"traditional": col, "improved": col},
    }
    con = Console(width=250, record=True)
    con.print(compare_table(summary))
    text = con.export_text()
    assert "traditional, paper only" in text and "improved, paper only" in text
    assert "shows passing skyform check" in text and "1 / 1" in text
    assert "duration / ideal" not in text  # no duration_ratio measured, no row


# The compare cases where the improved method left drones short (seed 0, before the approach
# and the followers' sub-goals): each now reaches every drone and passes the check.
@pytest.mark.slow
@pytest.mark.parametrize(
    "suite, index, before",
    [("seed-10x5", 77, 9), ("seed-50", 1, 47), ("seed-50", 4, 49)],
)
def test_suite_cases_the_improved_method_used_to_leave_short(suite, index, before):
    from skyform.analysis.compare import CONFIG_BY_KEY, configured, plan_case
    from skyform.analysis.suites import generate

    cfg = CONFIG_BY_KEY["improved"]
    scn = configured(generate(suite, 0, index), cfg)
    rec = plan_case(scn, cfg.method.value, 1.0, True)
    assert rec["reached"] == rec["drones"] > before
    assert rec["passes_check"], rec["failed_checks"]


def test_first_plan_per_method_is_warmed_once_with_a_short_plan(monkeypatch):
    """Compiling (or loading) the kernels is not counted in step_time_ms: each process plans a
    few iterations of its first case once per method before timing it."""

    calls = []
    monkeypatch.setattr(compare, "_WARM", set())
    monkeypatch.setattr(
        compare, "plan", lambda scn, method: calls.append((method, scn.stop.max_iterations))
    )
    scn = generate("seed-10x5", 0, 0)
    compare._warm(scn, "improved")
    compare._warm(scn, "improved")
    compare._warm(scn, "traditional")
    assert calls == [
        ("improved", compare.WARM_ITERATIONS),
        ("traditional", compare.WARM_ITERATIONS),
    ]
