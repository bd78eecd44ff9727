import json

import pytest

from skyform import ScenarioError, builtin_names, load_scenario
from skyform.scenario.load import scenario_from_data

BASE = {
    "leader": {"start": [0, 0, 5], "goal": [20, 0, 5]},
    "followers": [{"l": 4, "alpha_deg": 30}, {"l": 4, "alpha_deg": -30}],
    "obstacles": [{"type": "cylinder", "x": 10, "y": 10, "radius": 2, "height": 10}],
}


def with_(path, value):
    import copy

    d = copy.deepcopy(BASE)
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = value
    return d


def test_builtins_load():
    names = builtin_names()
    assert {"seed-triangle", "goal-near-obstacle"} <= set(names)
    from skyform.scenario.load import builtin_text
    from skyform.show import load_show

    for n in names:
        if "\nscenes:" in builtin_text(n):  # a show file
            assert load_show(n).spec.name == n
        else:
            assert load_scenario(n).name == n


@pytest.mark.parametrize(
    ("data", "field", "words"),
    [
        (with_(["leader", "colour"], "#fff"), "leader.colour", "unknown key"),
        (with_(["params"], {"k_att": "strong"}), "params.k_att", "valid number"),
        (with_(["params"], {"k_atr": 1}), "params.k_atr", "allowed: k_att"),
        (
            with_(["obstacles", 0, "radius"], 0),
            "obstacles[0].radius",
            "greater than or equal to 0.001",
        ),
        (
            with_(["obstacles", 0, "height"], -3),
            "obstacles[0].height",
            "greater than or equal to 0.001",
        ),
        (with_(["obstacles", 0, "x"], float("nan")), "obstacles[0].x", "finite"),
        (with_(["leader", "goal"], [20, 0, float("inf")]), "leader.goal[2]", "finite"),
        (with_(["leader", "start"], [10, 10, 3]), "leader.start", "inside obstacles[0]"),
        (with_(["leader", "goal"], [10, 11, 3]), "leader.goal", "inside obstacles[0]"),
        (with_(["followers"], [{"l": 2}]), "followers[0].l", "closer than params.rho_rep"),
        (with_(["followers", 1, "start"], [0, 0, 5]), "followers[1].start", "same point"),
        (with_(["params"], {"re": 1.0}), "params.re", "less than 1"),
        (with_(["stop"], {"max_iterations": 0}), "stop.max_iterations", "greater than or equal"),
        (with_(["method"], "improvd"), "method", "traditional"),
        (with_(["leader", "start"], [0, 0, -1]), "leader.start", "below the ground"),
    ],
)
def test_bad_scenarios_name_the_field(data, field, words):
    with pytest.raises(ScenarioError) as e:
        scenario_from_data(data, "f.yaml")
    assert e.value.field == field, e.value.line()
    assert words in e.value.reason
    line = e.value.line()
    assert line.startswith(f"f.yaml: {field}: ") and "\n" not in line


def test_drones_and_leader_are_exclusive():
    d = dict(BASE, drones=[{"start": [0, 0, 1], "goal": [5, 5, 5]}])
    with pytest.raises(ScenarioError, match="either a formation"):
        scenario_from_data(d)


def test_toml_and_json_load(tmp_path):
    (tmp_path / "s.json").write_text(json.dumps(BASE))
    (tmp_path / "s.toml").write_text(
        'name = "t"\n[[drones]]\nstart = [0, 0, 1]\ngoal = [5, 0, 1]\n'
    )
    assert load_scenario(tmp_path / "s.json").n_drones == 3
    assert load_scenario(tmp_path / "s.toml").n_drones == 1


def test_yaml_python_tag_is_refused(tmp_path):
    f = tmp_path / "evil.yaml"
    f.write_text("name: !!python/object/apply:os.system ['echo hi']\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(f)


def test_unknown_builtin_lists_known():
    with pytest.raises(ScenarioError, match=r"known: .*seed-triangle"):
        load_scenario("seed-triangel")


def test_follower_start_defaults_to_its_slot():
    s = scenario_from_data(BASE).setup()
    assert s.starts[1] == pytest.approx([-4 * 0.8660254, -2.0, 5.0])


def test_duplicate_drone_names_are_refused():
    d = {
        "drones": [
            {"start": [0, 0, 1], "goal": [10, 0, 1], "name": "Alpha"},
            {"start": [0, 5, 1], "goal": [10, 5, 1], "name": "alpha"},
        ]
    }
    with pytest.raises(ScenarioError) as e:
        scenario_from_data(d, "f.yaml")
    assert e.value.field == "drones[1].name" and "drones[0]" in e.value.reason
