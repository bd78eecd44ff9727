"""Regression tests for the fixes the property tests and the bad-input catalogue led to."""

from __future__ import annotations

import time

import numpy as np
import pytest

from skyform import Cone, Cylinder, Params, ScenarioError, load_scenario, plan
from skyform.apf.field import field
from skyform.scenario.load import scenario_from_data

ONE = {"drones": [{"start": [0, 0, 1], "goal": [5, 0, 1]}]}


def bad(data, source="f.yaml") -> ScenarioError:
    with pytest.raises(ScenarioError) as e:
        scenario_from_data(data, source)
    line = e.value.line()
    assert "\n" not in line and line.startswith(source + ": ")
    return e.value


# --- obstacles of at least 1 mm ------------------------------------------------------------


def test_subnormal_obstacle_height_is_refused():
    # A cone 5e-324 m high has slope r / h = inf: its force was NaN and froze the drone beside it
    # (found by test_plan_properties). Now refused at the file.
    obs = {"type": "cone", "x": 0, "y": 0, "radius": 0.45, "height": 5e-324}
    e = bad({**ONE, "obstacles": [obs]})
    assert e.field == "obstacles[0].height" and "greater than or equal to 0.001" in e.reason


def test_smallest_valid_obstacles_give_a_finite_field():
    # the extreme valid shapes: slope r / h = 1e4 / 1e-3 = 1e7, and a 1 mm needle
    obstacles = [Cone(0, 0, 1e4, 1e-3), Cylinder(30, 0, 1e-3, 1e-3), Cone(-30, 0, 1e-3, 1e4)]
    pts = np.array([[0, 1.5e4, 0], [30, 0.5, 0.0005], [-30, 0.2, 5], [3, 1, 0]], dtype=float)
    goals = pts + 10.0
    for method in ("traditional", "improved"):
        u, f = field(pts, goals, obstacles, Params(), method)
        assert np.isfinite(u).all() and np.isfinite(f).all()


# --- booleans are not numbers ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "where"),
    [
        ({**ONE, "params": {"k_rep": False}}, "params.k_rep"),
        ({"drones": [{"start": [0, True, 1], "goal": [5, 0, 1]}]}, "drones[0].start[1]"),
        ({**ONE, "stop": {"max_iterations": True}}, "stop.max_iterations"),
        (
            {"leader": {"start": [0, 0, 5], "goal": [9, 0, 5]}, "followers": [{"l": True}]},
            "followers[0].l",
        ),
    ],
)
def test_true_false_are_not_numbers(data, where):
    # YAML reads yes/no/on/off as booleans; pydantic would take them as 1 and 0
    e = bad(data)
    assert e.field == where and "not true/false" in e.reason


def test_yaml_off_is_not_zero(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("drones: [{start: [0, 0, 1], goal: [5, 0, 1]}]\nparams: {k_rep: off}\n")
    with pytest.raises(ScenarioError, match=r"params\.k_rep: must be a number, not true/false"):
        load_scenario(f)


# --- lower bounds where the field underflows or flips sign ---------------------------------


@pytest.mark.parametrize(
    ("key", "value"), [("k_att", 5e-324), ("k_att", 1e-7), ("rho_rep", 1e-7), ("rho_obs", 1e-9)]
)
def test_degenerate_gains_and_thresholds_are_refused(key, value):
    e = bad({**ONE, "params": {key: value}})
    assert e.field == f"params.{key}" and "greater than or equal to" in e.reason


def test_smallest_k_att_still_moves_a_free_drone():
    # with K_att = 5e-324 the attraction underflowed to 0 and the drone never left its start
    s = scenario_from_data({**ONE, "params": {"k_att": 1e-6}, "stop": {"max_iterations": 3}})
    r = plan(s, "traditional")
    np.testing.assert_allclose(r.trajectory[:, 0, 0], [0, 0.1, 0.2, 0.3], atol=1e-12)


def test_smallest_rho_rep_still_repels():
    # at rho_rep < RHO_FLOOR the clamped distance made (1/rho - 1/rho_rep) negative: attraction
    prm = Params(rho_rep=1e-3, k_att=1e-6)
    pts = np.array([[0.0, 0, 5], [2e-4, 0, 5]])
    _, f = field(pts, pts + np.array([0.0, 50, 0]), [], prm, "traditional")
    assert f[0, 0] < 0 < f[1, 0]  # pushed apart along x


# --- messages a user can act on --------------------------------------------------------------


@pytest.mark.parametrize(
    ("start", "got"),
    [([0, 0], "a list of 2"), ([0, 0, 1, 2], "a list of 4"), ("0,0,1", "the text '0,0,1'")],
)
def test_a_bad_vector_is_named_as_a_vector(start, got):
    # pydantic said "start[2]: required key is missing" and "valid tuple"
    e = bad({"drones": [{"start": start, "goal": [5, 0, 1]}]})
    assert e.field == "drones[0].start"
    assert e.reason == f"must be a list of three numbers [x, y, z] (metres), got {got}"


def test_name_pattern_is_explained():
    e = bad({**ONE, "name": "../../evil"})
    assert e.field == "name" and "no '/'" in e.reason and "'../../evil'" in e.reason
    assert "^[A-Za-z0-9]" not in e.reason  # no regular expression thrown at the user


def test_whole_number_message_says_got_once():
    e = bad({**ONE, "stop": {"max_iterations": 10.5}})
    assert e.reason == "must be a whole number, got 10.5"


def test_list_limits_are_counted():
    obs = [
        {"type": "cone", "x": 900 + i, "y": 900, "radius": 0.1, "height": 1} for i in range(1001)
    ]
    e = bad({**ONE, "obstacles": obs})
    assert (e.field, e.reason) == ("obstacles", "1001 obstacles is more than the limit of 1000")


def test_a_huge_drone_list_fails_fast():
    # 20,001 drones are refused by their count before 20,001 specs are validated one by one
    t = time.perf_counter()
    e = bad({"drones": [{"start": [0, 0, 1], "goal": [5, 0, 1]}] * 20_001})
    assert e.field == "drones" and "20001 drones is more than the limit of 20000" in e.reason
    assert time.perf_counter() - t < 2.0


def test_alias_bomb_is_reported_in_bounded_time(tmp_path):
    # nine levels of nine YAML aliases: 9^9 references to one list. The error message used
    # repr() of the input, which never finished; now it is shortened.
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, 9):
        lines.append(f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]")
    f = tmp_path / "bomb.yaml"
    f.write_text("\n".join(lines) + "\ndescription: *a8\n")
    t = time.perf_counter()
    with pytest.raises(ScenarioError) as e:
        load_scenario(f)
    assert time.perf_counter() - t < 5.0
    assert e.value.field == "description" and len(e.value.line()) < 300


# --- loading: nesting, duplicate keys, unreadable files --------------------------------------


@pytest.mark.parametrize(
    ("suffix", "text"),
    [
        (".json", '{"drones": ' + "[" * 100_000 + "]" * 100_000 + "}"),
        (".toml", "drones = " + "[" * 5000 + "]" * 5000),
    ],
    ids=["json", "toml"],
)
def test_deep_nesting_is_one_line_not_a_recursion_error(tmp_path, suffix, text):
    # json and tomllib recurse, and raised RecursionError (a traceback) on these
    f = tmp_path / f"deep{suffix}"
    f.write_text(text)
    with pytest.raises(ScenarioError, match="nested too deeply"):
        load_scenario(f)


def test_deep_yaml_is_one_line(tmp_path):
    f = tmp_path / "deep.yaml"
    f.write_text("drones: " + "[" * 5000 + "]" * 5000)
    with pytest.raises(ScenarioError) as e:
        load_scenario(f)
    # PyYAML >= 6.0.4 stops at its own depth limit; older ones parse it and the schema refuses
    # it. Either way: one line, naming the place.
    line = e.value.line()
    assert "\n" not in line
    assert "nesting depth" in line or (e.value.field == "drones[0]" and "mapping" in line)


def test_yaml_duplicate_key_is_refused(tmp_path):
    f = tmp_path / "dup.yaml"
    f.write_text(
        "drones:\n  - {start: [0, 0, 1], goal: [5, 0, 1]}\n"
        "obstacles:\n  - type: cylinder\n    x: 9\n    y: 9\n    radius: 2\n    height: 3\n"
        "    radius: 20\n"
    )
    with pytest.raises(ScenarioError) as e:
        load_scenario(f)
    assert "line 9" in e.value.reason and "'radius' given twice (first on line 7)" in e.value.reason


def test_yaml_merge_keys_may_still_override(tmp_path):
    f = tmp_path / "merge.yaml"
    f.write_text(
        "base: &b {type: cylinder, x: 9, y: 9, radius: 2, height: 3}\n"
        "drones: [{start: [0, 0, 1], goal: [5, 0, 1]}]\n"
        "obstacles:\n  - {<<: *b, radius: 1}\n"
    )
    with pytest.raises(ScenarioError, match="unknown key 'base'"):
        load_scenario(f)  # the merge itself was accepted; only the helper key is unknown


def test_json_duplicate_key_is_refused(tmp_path):
    f = tmp_path / "dup.json"
    f.write_text('{"drones": [{"start": [0, 0, 1], "goal": [5, 0, 1]}], "name": "a", "name": "b"}')
    with pytest.raises(ScenarioError, match="key 'name' given twice"):
        load_scenario(f)


def test_unreadable_file_is_one_line(tmp_path, monkeypatch):
    f = tmp_path / "s.yaml"
    f.write_text("drones: []\n")
    from pathlib import Path

    def denied(self):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", denied)
    with pytest.raises(ScenarioError, match=r"s\.yaml: cannot be read \(Permission denied\)"):
        load_scenario(f)


# --- validation order and memory --------------------------------------------------------------


def test_equal_slots_are_reported_as_slots_not_starts():
    e = bad({"leader": {"start": [0, 0, 5], "goal": [9, 0, 5]}, "followers": [{"l": 4}, {"l": 4}]})
    assert e.field == "followers[1].l" and "coincide" in e.reason and "rho_rep" in e.reason


def test_clearance_check_is_chunked_and_exact():
    from skyform.geometry.obstacles import ObstacleArrays, clearance
    from skyform.scenario.model import _first_inside

    rng = np.random.default_rng(7)
    m = 1000  # 2,000 points per chunk: 2,500 points cross a chunk boundary
    obs = ObstacleArrays.of([Cylinder(float(x), 0.0, 0.5, 2.0) for x in rng.uniform(100, 900, m)])
    pts = rng.uniform([0, 5, 0], [1000, 10, 10], (2500, 3))
    assert _first_inside(pts, obs) is None
    pts[2100] = [obs.x[37], 0.0, 1.0]  # inside obstacle 37, in the second chunk
    assert _first_inside(pts, obs) == (2100, 37)
    assert (clearance(pts[2100:2101], obs)[0, 37]) < 0


def test_nan_clearance_counts_as_inside():
    from skyform.geometry.obstacles import ObstacleArrays
    from skyform.scenario.model import _first_inside

    nan_obs = ObstacleArrays(
        x=np.array([0.0]),
        y=np.array([0.0]),
        r=np.array([np.nan]),
        h=np.array([1.0]),
        cone=np.array([False]),
    )
    assert _first_inside(np.array([[50.0, 0, 0]]), nan_obs) == (0, 0)
