"""Result folders from elsewhere: load_result refuses what it cannot trust, in one line."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest

from skyform import ScenarioError, load_result, load_scenario, plan, save_result
from skyform.io.results import NPZ_KEYS


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    r = plan(load_scenario("goal-near-obstacle"), "improved")
    out = tmp_path_factory.mktemp("good") / "R"
    save_result(r, out)
    return r, out


@pytest.fixture
def copy(good, tmp_path):
    import shutil

    dst = tmp_path / "R"
    shutil.copytree(good[1], dst)
    return dst


def _arrays(folder):
    with np.load(folder / "trajectory.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _refused(folder, words):
    with pytest.raises(ScenarioError) as e:
        load_result(folder)
    line = e.value.line()
    assert "\n" not in line and line.startswith(str(folder)), line
    assert words in line, line
    return line


def test_object_array_is_refused_without_unpickling(copy):
    a = _arrays(copy)
    a["trajectory"] = np.array([object()] * 3, dtype=object)
    np.savez(copy / "trajectory.npz", **a, allow_pickle=True)
    _refused(copy, "trajectory holds object data, expected numbers (no objects, no pickle)")


def test_object_array_refused_by_np_load_too(copy, monkeypatch):
    # the header check is the first line of defence; allow_pickle=False is the second
    from skyform.io import results

    a = _arrays(copy)
    a["reached"] = np.array([True, object()], dtype=object)
    np.savez(copy / "trajectory.npz", **a, allow_pickle=True)
    monkeypatch.setattr(results, "_check_npz", lambda *a: None)
    _refused(copy, "allow_pickle=False")


def _npy_header_only(shape, dtype="<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": dtype, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()  # magic and header, no data


def test_a_header_asking_for_terabytes_is_refused_before_reading(copy):
    # a few hundred bytes that declare a (10^9, 1, 3) trajectory: 24 GB if it were allocated
    a = _arrays(copy)
    with zipfile.ZipFile(copy / "trajectory.npz", "w") as z:
        for k in NPZ_KEYS:
            if k == "trajectory":
                z.writestr("trajectory.npy", _npy_header_only((10**9, 1, 3)))
            else:
                buf = io.BytesIO()
                np.save(buf, a[k])
                z.writestr(f"{k}.npy", buf.getvalue())
    _refused(copy, "trajectory has shape (1000000000, 1, 3), expected (1..3001, 1, 3)")


def test_wrong_shapes_and_missing_arrays(copy):
    a = _arrays(copy)
    np.savez(copy / "trajectory.npz", **{**a, "reached": np.ones(5, bool)})
    _refused(copy, "reached has shape (5,), expected (1,)")
    del a["path_length"]
    np.savez(copy / "trajectory.npz", **a)
    _refused(copy, "no array 'path_length'")


def test_not_a_zip(copy):
    (copy / "trajectory.npz").write_bytes(b"\x80\x04junk that is not a zip")
    _refused(copy, "trajectory.npz: unreadable")


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[1, 2]", "metrics.json: unreadable"),
        ('{"method": "improved", "planning_time_s": "soon"}', "metrics.json: unreadable"),
        ("{not json", "metrics.json: unreadable"),
    ],
)
def test_bad_metrics(copy, text, words):
    (copy / "metrics.json").write_text(text)
    _refused(copy, words)


@pytest.mark.parametrize(
    "row",
    [
        "x,0,d0001,1,2,3,1,,escape",  # iteration not a number
        "5,7,d0001,1,2,3,1,,escape",  # drone 7 of 1
        "99999,0,d0001,1,2,3,1,,escape",  # after the last iteration
    ],
)
def test_bad_events(copy, row):
    header = (copy / "events.csv").read_text().splitlines()[0]
    (copy / "events.csv").write_text(f"{header}\n{row}\n")
    _refused(copy, "events.csv: unreadable")


def test_tampered_scenario_is_a_scenario_error(copy):
    (copy / "scenario.yaml").write_text("name: ../../evil\ndrones: []\n")
    line = _refused(copy, "scenario.yaml: name:")
    assert "no '/'" in line


def test_hand_edited_metrics_do_not_make_drones_arrive(good, copy, tmp_path):
    # the traditional method does not arrive on this scenario; claim that it did
    r = plan(load_scenario("goal-near-obstacle"), "traditional")
    assert not r.reached.any()
    out = tmp_path / "T"
    save_result(r, out)
    m = json.loads((out / "metrics.json").read_text())
    m.update(reached=1, reachability=1.0, max_final_goal_distance_m=0.0)
    (out / "metrics.json").write_text(json.dumps(m))
    back = load_result(out)
    assert not back.reached.any()
    assert back.metrics["reached"] == 0 and back.metrics["reachability"] == 0.0
    assert back.metrics["max_final_goal_distance_m"] > 0.1


def _object_array_folder(folder):
    a = _arrays(folder)
    a["trajectory"] = np.array([object()] * 3, dtype=object)
    np.savez(folder / "trajectory.npz", **a, allow_pickle=True)
    return folder


def test_check_refuses_a_pickled_result_in_one_line(cli, copy):
    r = cli("check", str(_object_array_folder(copy)))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.splitlines() == [
        f"skyform: error: {copy}: trajectory.npz: unreadable (trajectory holds object data, "
        "expected numbers (no objects, no pickle))"
    ]


@pytest.mark.parametrize(
    "argv",
    [
        ["export", "{R}", "--format", "skyc", "--output", "{T}/show.skyc"],
        ["export", "{R}", "--format", "csv", "--output", "{T}/show.zip"],
        ["plot", "{R}", "--out", "{T}/plots"],
        ["animate", "{R}", "--out", "{T}/show.gif"],
        ["view", "{R}", "--out", "{T}/show.html"],
    ],
    ids=lambda a: " ".join(a[:3]),
)
def test_every_command_that_reads_a_result_refuses_pickle(copy, tmp_path, argv, capsys):
    from skyform.cli.app import main

    target = tmp_path / "target"
    target.mkdir()
    folder = _object_array_folder(copy)
    args = [a.format(R=folder, T=target) for a in argv]
    with pytest.raises(SystemExit) as e:
        main(args)
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert err.splitlines() == [
        f"skyform: error: {copy}: trajectory.npz: unreadable (trajectory holds object data, "
        "expected numbers (no objects, no pickle))"
    ]
    assert list(target.iterdir()) == []


def test_without_plan_metrics_nothing_judged_is_kept_from_the_file(good, copy):
    m = json.loads((copy / "metrics.json").read_text())
    m.update(reached=999, safe=True, mean_path_length_m=-1.0, min_separation_m=50.0)
    (copy / "metrics.json").write_text(json.dumps(m))
    r = load_result(copy, plan_safety=False, plan_metrics=False)
    n = r.trajectory.shape[1]
    goals = r.setup.goals
    arrived = int(
        (np.linalg.norm(r.trajectory[-1] - goals, axis=1) <= r.scenario.stop.goal_tolerance).sum()
    )
    assert r.metrics == {
        "scenario": r.scenario.name,
        "method": good[0].method.value,
        "drones": n,
        "reached": arrived,
        "iterations": good[0].trajectory.shape[0] - 1,
        "planning_time_s": m["planning_time_s"],
    }
