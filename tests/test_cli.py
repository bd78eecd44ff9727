import json

import numpy as np

CONTRACT = {
    "drones",
    "reached",
    "reachability",
    "iterations",
    "mean_path_length_m",
    "step_time_ms",
    "min_separation_m",
}


def test_run_json_contract(cli):
    r = cli("run", "seed-triangle", "--json")
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert CONTRACT <= set(m)
    assert m["reachability"] == 1.0 and m["min_separation_m"] > 1.0


def test_goal_near_obstacle_methods(cli):
    t = json.loads(cli("run", "goal-near-obstacle", "--method", "traditional", "--json").stdout)
    i = json.loads(cli("run", "goal-near-obstacle", "--method", "improved", "--json").stdout)
    assert t["reachability"] < 1.0
    assert i["reachability"] == 1.0


def test_run_out_writes_a_result(cli, tmp_path):
    out = tmp_path / "R"
    r = cli("run", "goal-near-obstacle", "--out", str(out))
    assert r.returncode == 0, r.stderr
    names = {p.name for p in out.iterdir()}
    assert {
        "trajectory.csv",
        "trajectory.npz",
        "metrics.json",
        "scenario.yaml",
        "events.csv",
    } <= names
    with np.load(out / "trajectory.npz", allow_pickle=False) as z:
        traj = z["trajectory"]
    m = json.loads((out / "metrics.json").read_text())
    assert traj.shape == (m["iterations"] + 1, 1, 3)
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "iteration,drone,name,x,y,z"
    assert len(lines) == traj.shape[0] + 1
    last = lines[-1].split(",")
    np.testing.assert_allclose([float(v) for v in last[3:]], traj[-1, 0], atol=1e-6)
    # nothing temporary left beside it
    assert [p.name for p in tmp_path.iterdir()] == ["R"]


def test_result_round_trips(tmp_path):
    from skyform import load_result, load_scenario, plan, save_result

    r = plan(load_scenario("seed-triangle"))
    save_result(r, tmp_path / "R")
    back = load_result(tmp_path / "R")
    np.testing.assert_array_equal(back.trajectory, r.trajectory)
    np.testing.assert_array_equal(back.reached, r.reached)
    assert back.scenario == r.scenario


def test_bad_file_one_line_exit_2_nothing_written(cli, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "drones:\n  - {start: [0, 0, 1], goal: [5, 0, 1]}\nobstacles:\n"
        "  - {type: cylinder, x: 9, y: 9, radius: -1, height: 3}\n"
    )
    out = tmp_path / "R"
    r = cli("run", str(bad), "--out", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert str(bad) in lines[0] and "obstacles[0].radius" in lines[0]
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_unknown_builtin_lists_names(cli):
    r = cli("run", "nope")
    assert r.returncode == 2
    assert "seed-triangle" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_bad_option_is_exit_2(cli):
    r = cli("run", "seed-triangle", "--method", "magic")
    assert r.returncode == 2
    assert "traditional" in r.stderr and "Traceback" not in r.stderr


def test_scenarios_lists_builtins(cli):
    r = cli("scenarios")
    assert r.returncode == 0
    assert "seed-triangle" in r.stdout and "goal-near-obstacle" in r.stdout


def test_refuses_to_replace_a_foreign_folder(cli, tmp_path):
    keep = tmp_path / "mine"
    keep.mkdir()
    (keep / "notes.txt").write_text("precious")
    r = cli("run", "goal-near-obstacle", "--out", str(keep))
    assert r.returncode == 2 and "not replacing" in r.stderr
    assert (keep / "notes.txt").read_text() == "precious"


def test_outputs_get_ordinary_permissions(cli, tmp_path):
    import os
    import stat

    old = os.umask(0o022)
    try:
        r = cli("run", "goal-near-obstacle", "--out", str(tmp_path / "R"))
    finally:
        os.umask(old)
    assert r.returncode == 0, r.stderr
    assert stat.S_IMODE((tmp_path / "R").stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "R" / "metrics.json").stat().st_mode) == 0o644
