"""Shows: the show file, shapes, assignment, transitions, one timed result, lights."""

from __future__ import annotations

import base64
import itertools
import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from cli_helpers import in_process
from skyform.io.export import keyframe_program
from skyform.scenario.errors import ScenarioError
from skyform.scenario.model import closest_pair
from skyform.show import assign, load_show, plan_show, shapes, show_from_data, time_show
from skyform.show.lights import decode
from skyform.show.transitions import closest_approach, segment_clearance, straight_verdict

ROOT = Path(__file__).resolve().parents[1]
HELLO = ROOT / "examples" / "show-hello.yaml"


_cli = in_process


# --- shapes ---------------------------------------------------------------------------------


def test_sphere_points_lie_on_the_sphere_and_spread_evenly():
    p = shapes.sphere_points((1.0, 2.0, 30.0), 10.0, 200)
    assert p.shape == (200, 3)
    np.testing.assert_allclose(np.linalg.norm(p - [1, 2, 30], axis=1), 10.0)
    # Fibonacci lattice: nearest-neighbour distances within a factor 1.5 of each other, and
    # about sqrt(4 pi r^2 / n) (3.5 m here)
    from scipy.spatial import KDTree

    d = KDTree(p).query(p, k=2)[0][:, 1]
    assert d.max() / d.min() < 1.5
    assert (
        0.6 * math.sqrt(4 * math.pi * 100 / 200)
        < d.mean()
        < 1.2 * math.sqrt(4 * math.pi * 100 / 200)
    )


def test_ring_points_are_the_chord_apart():
    p = shapes.ring_points((0.0, 0.0, 20.0), 10.0, 12, "xz")
    assert np.allclose(p[:, 1], 0)
    np.testing.assert_allclose(p[0], [0, 0, 30])  # the first at the top
    chord = 2 * 10 * math.sin(math.pi / 12)
    np.testing.assert_allclose(np.linalg.norm(np.diff(p, axis=0), axis=1), chord)


def test_grid_points_count_and_spacing():
    p = shapes.grid_points((0.0, 0.0, 0.0), 7, 3.0, 3, "xy")
    assert p.shape == (7, 3)
    assert closest_pair(p)[0] == pytest.approx(3.0)
    np.testing.assert_allclose(p[-1], [0, -3, 0])  # the short last row is centred


def test_text_yields_exactly_the_points_asked_for_and_image_takes_pixel_colours(tmp_path):
    p = shapes.text_points("HI", (0.0, 0.0, 40.0), 20.0, 50, "xz")
    assert p.shape == (50, 3) and np.allclose(p[:, 1], 0)
    assert p[:, 2].max() - p[:, 2].min() <= 20.0 + 1e-9
    from PIL import Image

    img = Image.new("RGBA", (40, 20), (0, 0, 0, 0))
    for x in range(40):
        for y in range(20):
            img.putpixel((x, y), (255, 0, 0, 255) if x < 20 else (0, 0, 255, 255))
    img.save(tmp_path / "two.png")
    pts, colors = shapes.image_points(tmp_path / "two.png", (0, 0, 30), 40.0, 8, "xz", 0.2)
    assert pts.shape == (8, 3)
    left = pts[:, 0] < 0
    assert (colors[left] == [255, 0, 0]).all() and (colors[~left] == [0, 0, 255]).all()


# --- assignment -----------------------------------------------------------------------------


@pytest.mark.parametrize("solver", ["lapx", "scipy"])
def test_assignment_is_the_minimum_sum_of_squares(solver):
    rng = np.random.default_rng(3)
    a = rng.uniform(-10, 10, (6, 3))
    b = rng.uniform(-10, 10, (6, 3))
    best = min(itertools.permutations(range(6)), key=lambda s: ((a - b[list(s)]) ** 2).sum())
    x = assign(a, b, solver)
    np.testing.assert_array_equal(x, best)
    # fewer points than drones: exactly k drones get one, the cheapest choice of them
    x = assign(a, b[:2], solver)
    assert (x >= 0).sum() == 2 and sorted(x[x >= 0]) == [0, 1]
    brute = min(
        itertools.permutations(range(6), 2),
        key=lambda s: ((a[list(s)] - b[:2]) ** 2).sum(),
    )
    assert list(np.nonzero(x == 0)[0]) == [brute[0]] and list(np.nonzero(x == 1)[0]) == [brute[1]]


def test_assignment_swaps_crossing_drones():
    a = np.array([[0.0, 0, 10], [10.0, 0, 10]])
    b = np.array([[10.0, 0, 10], [0.0, 0, 10]])
    np.testing.assert_array_equal(assign(a, b), [1, 0])  # nobody moves


# --- straight lines ----------------------------------------------------------------------


def test_closest_approach_of_crossing_lines_is_exact():
    a = np.array([[0.0, 0, 10], [5.0, -5, 10], [100.0, 0, 10]])
    b = np.array([[10.0, 0, 10], [5.0, 5, 11], [100.0, 10, 10]])
    pairs, dist, s = closest_approach(a, b, 2.0)
    assert pairs.tolist() == [[0, 1]]
    # d(s) = (-5, 5, 0) + s (10, -10, -1): minimum at s = 100 / 201
    s0 = 100 / 201
    assert s[0] == pytest.approx(s0)
    assert dist[0] == pytest.approx(
        np.linalg.norm(np.array([-5, 5, 0]) + s0 * np.array([10, -10, -1]))
    )


def test_straight_lines_through_a_tree_are_refused_and_beside_it_allowed():
    from skyform.geometry.obstacles import Cone, ObstacleArrays

    obs = ObstacleArrays.of([Cone(10, 0, 3, 20)])
    a = np.array([[0.0, 0, 5]])
    through = np.array([[20.0, 0, 5]])
    beside = np.array([[20.0, 8, 5]])
    assert not straight_verdict(a, through, obs, 2.0, 0.2)["safe"]
    assert straight_verdict(a, beside, obs, 2.0, 0.2)["safe"]
    cl, which = segment_clearance(a, through, obs)
    assert cl[0] < 0 and which[0] == 0


# --- show files: bad input -------------------------------------------------------------------

BASE = {
    "name": "t",
    "fleet": 4,
    "homes": {"grid": {"spacing": 3}},
    "scenes": [{"name": "a", "formation": {"shape": "ring", "center": [0, 0, 20], "radius": 5}}],
}


def _with(path: str, value):
    data = json.loads(json.dumps(BASE))
    keys = path.split(".")
    d = data
    for k in keys[:-1]:
        d = d[int(k)] if k.isdigit() else d[k]
    if value is KeyError:
        del d[keys[-1]]
    else:
        d[keys[-1]] = value
    return data


BAD = {
    "unknown shape": (
        _with("scenes.0.formation", {"shape": "star", "center": [0, 0, 9]}),
        "scenes[0].formation.shape",
        "unknown shape 'star'",
    ),
    "unknown key": (
        _with("scenes.0.formation", {"shape": "ring", "center": [0, 0, 20], "radius": 5, "r": 1}),
        "scenes[0].formation.r",
        "unknown key 'r' (allowed: shape, center, radius, count, plane)",
    ),
    "fly_to first": (
        _with("scenes", [{"name": "go", "fly_to": [9, 0, 9]}]),
        "scenes[0].fly_to",
        "put a formation scene before it",
    ),
    "more points than drones": (
        _with(
            "scenes.0.formation", {"shape": "ring", "center": [0, 0, 20], "radius": 5, "count": 5}
        ),
        "scenes[0].formation.count",
        "5 points for a fleet of 4 drones",
    ),
    "points too close": (
        _with("scenes.0.formation", {"shape": "ring", "center": [0, 0, 20], "radius": 1}),
        "scenes[0].formation",
        "closer than limits.min_distance = 2 m (scene 'a')",
    ),
    "inside a solid": (
        {
            **_with("scenes.0.formation", {"shape": "ring", "center": [0, 0, 20], "radius": 5}),
            "obstacles": [{"type": "cylinder", "x": 0, "y": 0, "radius": 8, "height": 40}],
        },
        "homes.grid",
        "lies inside obstacles[0]",
    ),
    "formation inside a solid": (
        {
            **BASE,
            "obstacles": [{"type": "cylinder", "x": 0, "y": 30, "radius": 40, "height": 50}],
            "homes": {"points": [[0, -80], [3, -80], [6, -80], [9, -80]]},
        },
        "scenes[0].formation",
        "lies inside obstacles[0]",
    ),
    "homes too close": (
        _with("homes", {"points": [[0, 0], [1, 0], [5, 0], [9, 0]]}),
        "homes.points",
        "closer than limits.min_distance",
    ),
    "unreadable image": (
        _with(
            "scenes.0.formation",
            {"shape": "image", "file": "not-an-image.png", "center": [0, 0, 30], "width": 20},
        ),
        "scenes[0].formation.file",
        "cannot be read as an image",
    ),
    "text with nothing to light": (
        _with(
            "scenes.0.formation",
            {"shape": "text", "text": "  ", "center": [0, 0, 60], "height": 20},
        ),
        "scenes[0].formation.text",
        "renders to no lit pixels",
    ),
    "no formation or fly_to": (
        _with("scenes", [{"name": "x", "hold_s": 3}]),
        "scenes[0].formation",
        "exactly one of formation or fly_to",
    ),
    "negative hold": (_with("scenes.0.hold_s", -1), "scenes[0].hold_s", "(scene 'a')"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_show_is_one_line_naming_scene_and_key(case, tmp_path):
    data, field, reason = BAD[case]
    (tmp_path / "not-an-image.png").write_text("this is text")
    f = tmp_path / "show.yaml"
    f.write_text(yaml.safe_dump(data))
    r = _cli("run", str(f), "--out", str(tmp_path / "S"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"skyform: error: {f}: {field}: "), lines[0]
    assert reason in lines[0]
    assert not (tmp_path / "S").exists()


def test_spare_drones_wait_at_standby_with_lights_off():
    data = _with(
        "scenes.0.formation", {"shape": "ring", "center": [0, 0, 20], "radius": 5, "count": 3}
    )
    res = plan_show(show_from_data(data))
    rec = res.scenes[1]
    assert rec["points"] == 3 and rec["parked"] == 1
    f1 = rec["frames"][1]
    spare = [i for i, c in enumerate(rec["colors"]) if c == "#000000"]
    assert len(spare) == 1
    i = spare[0]
    np.testing.assert_allclose(res.trajectory[f1, i], [*res.trajectory[0, i, :2], 5.0])


def test_staying_spares_step_aside_before_a_fly_to_through_them():
    # a wall of 3 rows (z = 17, 20, 23), then its middle row alone: 16 spares stay in the wall;
    # the row then rises 6 m as one formation, straight through the top row's spares (each
    # right above a lit drone, at distance 0 on the way); the 8 of the top row step aside
    # first, the 8 of the bottom row (3 m below the way) stay
    from skyform.safety.check import check_show

    grid = {"shape": "grid", "center": [0, 0, 20], "spacing": 3, "columns": 8}
    data = {
        "name": "rise", "fleet": 24, "standby_altitude": 5,
        "homes": {"grid": {"spacing": 3, "origin": [-10.5, -20]}},
        "scenes": [{"name": "wall", "formation": grid, "hold_s": 1},
                   {"name": "row", "formation": {**grid, "count": 8}, "hold_s": 1},
                   {"name": "rise", "fly_to": [0, 0, 26]}],
    }  # fmt: skip
    show = show_from_data(data)
    assert show.spec.spares == "stay"  # the default
    res = plan_show(show)
    row, rise = res.scenes[2], res.scenes[3]
    at = res.trajectory[row["frames"][1]]
    lit = np.array([c != "#000000" for c in row["colors"]])
    top = ~lit & (np.abs(at[:, 2] - 23.0) < 1e-6)
    assert lit.sum() == 8 and top.sum() == 8
    for p in at[top]:  # each top spare sits on a lit drone's way up
        assert np.min(np.hypot(*(at[lit, :2] - p[:2]).T)) < 1e-6
    assert rise["spares_aside"]["moved"] == 8
    before = res.trajectory[rise["frames"][0]]
    after = res.trajectory[rise["legs"][0][1] if len(rise["legs"]) == 2 else rise["legs"][-2][1]]
    moved = np.linalg.norm(after - before, axis=1) > 1e-6
    assert np.array_equal(moved, top)
    # the least move off a 2.05 m capsule round a vertical way: 2.05 m sideways
    np.testing.assert_allclose(np.linalg.norm((after - before)[top], axis=1), 2.05, atol=1e-3)
    timed = time_show(res, show.spec.limits)
    assert check_show(timed, show.obstacles, show.spec.limits).safe
    t = np.arange(0.0, timed.duration, 0.005)  # an independent dense look at every pair
    q = timed.at(t)
    i, j = np.triu_indices(q.shape[1], 1)
    assert np.linalg.norm(q[:, i] - q[:, j], axis=2).min() >= 2.0 - 1e-3


# --- the whole show, end to end ----------------------------------------------------------


def _estimated_binary_bytes(points) -> int:
    """Skybrush's binary trajectory, estimated from above: a header, then per segment one byte
    of flags, two of duration and 2 bytes per coordinate of each point it stores (the end point
    and up to two control points)."""
    total = 16
    for _, _, ctl in points[1:]:
        total += 1 + 2 + 6 * (1 + len(ctl))
    return total


@pytest.fixture(scope="module")
def hello(tmp_path_factory):
    out = tmp_path_factory.mktemp("hello") / "S"
    r = _cli("run", str(HELLO), "--out", str(out))
    assert r.returncode == 0, r.stderr
    (out.parent / "run.txt").write_text(r.stdout)
    return out


def test_run_prints_each_formations_lower_bound_as_scenes_json_has_it(hello):
    lines = (hello.parent / "run.txt").read_text().splitlines()
    scenes = json.loads((hello / "scenes.json").read_text())
    bounded = [s for s in scenes if s.get("bound_s")]
    assert {s["name"] for s in bounded} >= {"ring", "ball", "hi"}
    for s in bounded:
        (line,) = [ln for ln in lines if ln.split()[1:2] == [s["name"]]]
        assert f"lower bound {s['bound_s']:g} s" in line, line


def test_hello_runs_checks_and_exports_a_skyc_that_reads_back(hello):
    r = _cli("check", str(hello))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "SAFE" in r.stdout and " ring " in r.stdout and " hi " in r.stdout  # worst per scene
    skyc = hello / "show.skyc"
    r = _cli("export", str(hello), "--format", "skyc", "-o", str(skyc))
    assert r.returncode == 0, r.stderr
    doc = json.loads(zipfile.ZipFile(skyc).read("show.json"))
    drones = doc["swarm"]["drones"]
    assert len(drones) == 100
    scenes = json.loads((hello / "scenes.json").read_text())
    cues = {c["name"]: c["time"] for c in doc["settings"]["cues"]["items"]}
    assert [s["name"] for s in scenes[1:-1]] == ["ring", "ball", "move", "hi"]
    for d in drones:
        st = d["settings"]
        pts = st["trajectory"]["points"]
        # homes on the ground, the trajectory starts and ends there
        assert st["home"][2] == 0.0
        assert pts[0][1] == st["home"] and pts[-1][1][2] == pytest.approx(0.0, abs=1e-3)
        np.testing.assert_allclose(pts[-1][1][:2], st["home"][:2], atol=1e-3)
        assert _estimated_binary_bytes(pts) <= 65_535
        # the lights: the colour held during each scene's hold is the scene's
        ops = decode(base64.b64decode(st["lights"]["data"]))
        t, timeline, prev = 0.0, [], None
        for op, rgb, dur in ops:
            # a fade to the colour it already shows is a hold of that colour
            held = op == "set" or (op == "fade" and rgb == prev)
            timeline.append((t, t + dur, held, rgb))
            t += dur
            prev = rgb
        assert [op for op in ops if op[0] == "fade"]  # fades during transitions

        def colour_at(time, timeline=timeline):
            for a, b, held, rgb in timeline:
                if a <= time < b and held:
                    return rgb
            return None

        i = drones.index(d)
        for name in ("ring", "ball", "hi"):
            rec = next(s for s in scenes if s["name"] == name)
            want = tuple(int(rec["colors"][i][k : k + 2], 16) for k in (1, 3, 5))
            nxt = min(
                v for v in [*cues.values(), doc["meta"]["segments"]["landing"][0]] if v > cues[name]
            )
            got = colour_at(nxt - 0.5)  # late in the scene's hold
            assert got == want, (name, st["name"], got, want)
    # the colours change at the scene boundaries: ring red, ball blue, hi yellow
    lit = [s for s in scenes if s["name"] in ("ring", "ball", "hi")]
    assert [sorted(set(s["colors"]) - {"#000000"}) for s in lit] == [
        ["#ff3030"],
        ["#3080ff"],
        ["#ffd040"],
    ]


def test_hello_result_folder_round_trips_and_scenes_are_checked(hello, tmp_path):
    from skyform.io.results import load_result

    res = load_result(hello)
    assert res.scenes is not None and res.scenes[0]["kind"] == "takeoff"
    # a transition through the trees was flown as the planner's formation (the paper's case)
    move = next(s for s in res.scenes if s["name"] == "move")
    assert move["transition"].startswith("formation")
    show = time_show(res)
    names = [s[0] for s in show.segments]
    assert names[:3] == ["takeoff", "show", "landing"] and "scene:hi" in names
    # tampered scenes.json is refused with one line
    import shutil

    bad = tmp_path / "B"
    shutil.copytree(hello, bad)
    recs = json.loads((bad / "scenes.json").read_text())
    recs[1]["frames"] = [5, 99999]
    (bad / "scenes.json").write_text(json.dumps(recs))
    with pytest.raises(ScenarioError, match=r"scenes\.json: unreadable"):
        load_result(bad)


def test_light_program_round_trips():
    t = np.array([0.0, 2.0, 5.0, 5.0001, 9.0])
    c = np.array([[0, 0, 0], [0, 0, 0], [255, 0, 0], [255, 0, 0], [0, 0, 255]], dtype=np.uint8)
    ops = decode(keyframe_program(t, c, 10.0))
    assert ops == [
        ("set", (0, 0, 0), 0.0),  # the first colour until the first keyframe
        ("fade", (0, 0, 0), 2.0),  # to the same colour: a hold
        ("fade", (255, 0, 0), 3.0),
        ("fade", (255, 0, 0), 0.0),  # 0.1 ms apart: the same 20 ms tick
        ("fade", (0, 0, 255), 4.0),
        ("set", (0, 0, 255), 1.0),  # the last colour held to the end of the show
    ]


def test_load_show_refuses_a_scenario():
    with pytest.raises(ScenarioError, match="not a show file"):
        load_show("seed-triangle")


@pytest.mark.slow
def test_hello_pictures_label_the_scenes_and_play_the_lights(hello, tmp_path):
    from skyform.io.results import load_result
    from skyform.viz.plots import figures
    from skyform.viz.viewer import build_figure

    res = load_result(hello)
    figs = figures(res)
    axes = figs["scenes.png"].axes
    assert [a.get_title().split("\n")[0] for a in axes] == [
        "1. ring (formation): 80 lit",
        "2. ball (formation): 100 lit",
        "3. move (fly_to): 100 lit",
        "4. hi (formation): 100 lit",
    ]
    from skyform.pipeline import time_plan

    fig, notes = build_figure(res, show=time_plan(res), max_frames=60)
    bands = notes["scenes"]
    assert [(b["name"], b["color"]) for b in bands] == [
        ("ring", "#ff3030"),
        ("ball", "#3080ff"),
        ("move", "#3080ff"),
        ("hi", "#ffd040"),
    ]
    # the cores' colours differ between a frame in the ring's hold and one in the hi's hold
    labels = [s["label"] for s in fig.layout.sliders[0].steps]
    ring = next(k for k, lab in enumerate(labels) if lab.endswith("· ring"))
    hi = max(k for k, lab in enumerate(labels) if lab.endswith("· hi"))
    c_ring = set(fig.frames[ring].data[2].marker.color) if ring else set()
    c_hi = set(fig.frames[hi].data[2].marker.color)
    assert "rgb(255,208,64)" in c_hi and "rgb(255,208,64)" not in c_ring
    out = tmp_path / "v.html"
    r = _cli("view", str(hello), "-o", str(out))
    assert r.returncode == 0, r.stderr
    page = out.read_text()
    assert 'id="timeline"' in page and 'title="hi: ' in page


def test_the_builtin_show_hello_is_the_example():
    from skyform.scenario.load import builtin_text

    assert builtin_text("show-hello") == HELLO.read_text()


@pytest.mark.slow
def test_show_1k_passes_the_check():
    from skyform.safety.check import check_show
    from skyform.scenario.model import Limits

    res = plan_show(load_show("show-1k"))
    assert res.trajectory.shape[1] == 1000 and len(res.scenes) == 6
    report = check_show(time_show(res), res.setup.obstacles, Limits())
    assert report.safe, [c.name for c in report.failed()]


def test_head_on_swap_fails_straight_and_flies_in_two_layers():
    from skyform.show.plan import _Builder

    show = show_from_data(_with("fleet", 2) | {"homes": {"points": [[0, 0], [10, 0]]}})
    b = _Builder(show)
    b.pos = np.array([[0.0, 0, 20], [10.0, 0, 20]])
    how = b.move(np.array([[10.0, 0, 20], [0.0, 0, 20]]))
    straight = how["straight_check"]["straight"]
    assert not straight["safe"] and straight["min_pair_distance_m"] == pytest.approx(0.0)
    assert how["transition"] == "straight (layered: 2 altitudes)"
    traj = np.concatenate(b.chunks)
    d = np.linalg.norm(traj[:, 0] - traj[:, 1], axis=1)
    # level flight 2.1 m apart in altitude (2 m + 2 x 5 cm margin): never closer
    assert d.min() == pytest.approx(2.1)
    np.testing.assert_allclose(b.pos, [[10, 0, 20], [0, 0, 20]])


def test_csv_colours_light_the_drones_and_json_shows_load(tmp_path):
    (tmp_path / "pts.csv").write_text(
        "x,y,z,r,g,b\n0,0,20,255,0,0\n5,0,20,0,255,0\n10,0,20,0,0,255\n15,0,20,9,9,9\n"
    )
    data = {
        "fleet": 4,
        "homes": {"points": [[0, 0], [5, 0], [10, 0], [15, 0]]},
        "scenes": [{"name": "dots", "formation": {"shape": "csv", "file": "pts.csv"}}],
    }
    (tmp_path / "show.json").write_text(json.dumps(data))
    res = plan_show(load_show(tmp_path / "show.json"))
    rec = res.scenes[1]
    # every drone straight up to the point above its home: its colour is that point's
    assert rec["transition"].startswith("straight")
    assert rec["colors"] == ["#ff0000", "#00ff00", "#0000ff", "#090909"]
    f1 = rec["frames"][1]
    np.testing.assert_allclose(res.trajectory[f1, :, 0], [0, 5, 10, 15])
