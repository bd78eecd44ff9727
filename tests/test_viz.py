"""Pictures, animation and the viewer: the content of what is written, not only that it exists."""

from __future__ import annotations

import dataclasses
import html
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from skyform import load_scenario, plan
from skyform.apf.minima import Event
from skyform.scenario.load import scenario_from_data
from skyform.viz import common
from skyform.viz.animate import animate_result, animation_times
from skyform.viz.plots import EVENT_STYLE, block_min, figures, plot_result
from skyform.viz.viewer import build_figure, render_page, write_viewer


@pytest.fixture(scope="module")
def seed():
    return plan(load_scenario("seed-triangle"))


@pytest.fixture(scope="module")
def seed_show(seed):
    from skyform.flight.smooth import time_synchronous

    return time_synchronous(seed)


def _pixels(path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def _count(px: np.ndarray, hex_color: str, tol: int = 0) -> int:
    c = np.array([int(hex_color[k : k + 2], 16) for k in (1, 3, 5)])
    return int(np.count_nonzero(np.abs(px.astype(int) - c).max(axis=-1) <= tol))


def _distinct(px: np.ndarray) -> int:
    flat = px.reshape(-1, 3).astype(np.int64)
    return np.unique(flat[:, 0] * 65536 + flat[:, 1] * 256 + flat[:, 2]).size


# --- shared helpers ----------------------------------------------------------------------------


def test_spread_and_stride_by_hand():
    np.testing.assert_array_equal(common.spread(5, 10), [0, 1, 2, 3, 4])
    np.testing.assert_array_equal(common.spread(10, 4), [0, 3, 6, 9])
    idx = common.frame_stride(1001, 100)
    assert idx.size <= 100 and idx[0] == 0 and idx[-1] == 1000
    assert set(np.diff(idx[:-1])) == {11}


def test_drawn_sample_is_uniform_and_repeatable():
    d = common.drawn(10_000, 400)
    assert d.idx.size == 400 and np.unique(d.idx).size == 400 and np.all(np.diff(d.idx) > 0)
    np.testing.assert_array_equal(d.idx, common.drawn(10_000, 400).idx)
    assert d.note() == " (400 of 10000 paths drawn)"
    assert common.drawn(7, 400).all and common.drawn(7, 400).note() == ""
    # on a 100 x 100 grid (index = 100 row + column) each quadrant gets about a quarter
    row, col = d.idx // 100, d.idx % 100
    quads = np.bincount(2 * (row >= 50) + (col >= 50), minlength=4)
    assert quads.min() > 70, quads


def test_block_min_keeps_the_dip():
    s = np.full(10_000, 5.0)
    s[4321] = 0.4  # one frame below any limit
    x, y = block_min(s, 50)
    assert y.size <= 50
    assert y.min() == 0.4 and 4321 in x


def test_resample_is_linear_between_samples():
    t = np.array([0.0, 1.0, 3.0])
    p = np.zeros((3, 1, 3))
    p[:, 0, 0] = [0.0, 2.0, 6.0]
    out = common.resample(t, p, np.array([0.5, 2.0, 9.0]))
    np.testing.assert_allclose(out[:, 0, 0], [1.0, 4.0, 6.0])


@pytest.mark.parametrize("cone", [False, True])
def test_obstacle_mesh_is_closed_and_on_the_solid(cone):
    v, f = common.obstacle_mesh(3.0, -2.0, 1.5, 10.0, cone, sides=24)
    # closed: every edge belongs to exactly two triangles
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert set(counts) == {2}
    d = np.hypot(v[:, 0] - 3.0, v[:, 1] + 2.0)
    rim = d > 1e-9
    if cone:
        np.testing.assert_allclose(d[rim], 1.5)
        assert np.all(v[rim, 2] == 0) and v[:, 2].max() == 10.0
    else:
        np.testing.assert_allclose(d[rim], 1.5)
        assert set(np.round(v[:, 2], 9)) == {0.0, 10.0}


def test_path_colors_replace_white_only():
    assert common.path_colors(["#ffffff", "#123456", "#ffffff"]) == [
        common.TAB10[0],
        "#123456",
        common.TAB10[2],
    ]


def test_distance_to_goal_subset_matches_full(seed):
    idx = np.array([0, 2, 5])
    np.testing.assert_allclose(
        common.distance_to_goal(seed, idx), seed.distance_to_goal()[:, idx], atol=1e-12
    )


def test_missing_extra_is_one_line(monkeypatch, seed, seed_show, tmp_path):
    monkeypatch.setitem(sys.modules, "plotly", None)  # import plotly -> ImportError
    with pytest.raises(common.VizDependencyError, match=r"skyform\[viz\]"):
        write_viewer(seed, tmp_path / "v.html", show=seed_show)
    assert list(tmp_path.iterdir()) == []


SRC = Path(__file__).resolve().parents[1] / "src"


def _python(code: str) -> subprocess.CompletedProcess:
    """Run ``python -c code`` against this checkout's sources."""
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)


def test_math_layers_do_not_import_viz():
    code = (
        "import sys, skyform, skyform.apf.planner, skyform.apf.metrics, skyform.flight.profile, "
        "skyform.flight.smooth, skyform.io.results;"
        "bad = [m for m in ('skyform.viz', 'matplotlib', 'plotly') if m in sys.modules];"
        "print(bad)"
    )
    out = _python(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
    code = (
        "import sys, skyform.cli.app;"
        "print([m for m in ('matplotlib', 'plotly') if m in sys.modules])"
    )
    out = _python(code)
    assert out.stdout.strip() == "[]", out.stderr


# --- PNG pictures ------------------------------------------------------------------------------


def test_plot_writes_four_pngs_with_paths(seed, tmp_path):
    paths = plot_result(seed, tmp_path / "plots", dpi=60)
    assert [p.name for p in paths] == ["3d.png", "top.png", "distance.png", "separation.png"]
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == sorted(
        p.name for p in paths
    )  # nothing temporary left
    sizes = {p.name: Image.open(p).size for p in paths}
    assert sizes["3d.png"] == (600, 450)
    assert sizes["distance.png"] == (600, 330)
    for p in paths:
        px = _pixels(p)
        assert px.std() > 10 and _distinct(px) > 50, p.name
    # every drone's path is drawn in its own colour (all are the default white here; the
    # leader's path is partly under f004's, which flies straight behind it)
    top = _pixels(paths[1])
    for c in common.TAB10[:6]:
        assert _count(top, c, tol=8) > 10, c
    assert _count(top, common.TAB10[6], tol=8) == 0  # no seventh drone
    # the separation limit is drawn as a red dashed line
    assert _count(_pixels(paths[3]), "#d62728", tol=10) > 100


def test_plot_marks_local_minimum_events(seed, tmp_path):
    it = 300
    ev = [
        Event(it, 5, tuple(seed.trajectory[it, 5]), 1, (0,), "virtual"),
        Event(500, 3, tuple(seed.trajectory[500, 3]), 2, (1,), "virtual"),
    ]
    with_events = dataclasses.replace(seed, events=ev)
    before = plot_result(seed, tmp_path / "a", dpi=80)
    after = plot_result(with_events, tmp_path / "b", dpi=80)
    for name_idx in (0, 1, 2):  # 3D, top and distance views mark them
        for t, (_, color, _) in EVENT_STYLE.items():
            assert _count(_pixels(before[name_idx]), color, tol=6) == 0
            assert _count(_pixels(after[name_idx]), color, tol=6) > 10, (name_idx, t)
    figs = figures(with_events)
    assert "2 local-minimum events" in figs["top.png"].axes[0].get_title()
    labels = figs["distance.png"].axes[0].get_legend_handles_labels()[1]
    assert "local minimum, type 1 (1)" in labels and "local minimum, type 2 (1)" in labels


def _grid_result(n: int, iterations: int = 3):
    """A hand-made plan of n independent drones flying straight up (no planning run)."""
    side = int(np.ceil(np.sqrt(n)))
    xy = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 4.0
    starts = np.column_stack([xy, np.full(n, 1.0)])
    goals = starts + np.array([0, 0, 10.0])
    scn = scenario_from_data(
        {
            "name": "grid",
            "drones": [
                {"start": s.tolist(), "goal": g.tolist()}
                for s, g in zip(starts, goals, strict=True)
            ],
            "obstacles": [{"type": "cone", "x": -20, "y": -20, "radius": 5, "height": 10}],
            "stop": {"max_iterations": iterations},
        }
    )
    from skyform.apf.planner import PlanResult

    w = np.linspace(0, 1, iterations + 1)[:, None, None]
    traj = starts + w * (goals - starts)
    return PlanResult(
        scenario=scn,
        method=scn.method,
        params=scn.params,
        setup=scn.setup(),
        trajectory=traj,
        reached=np.ones(n, bool),
        min_separation=np.full(iterations + 1, 4.0),
        path_length=np.full(n, 10.0),
        events=[],
        planning_time_s=0.0,
    )


def test_big_show_is_bounded_and_says_so():
    r = _grid_result(2500)
    figs = figures(r, max_paths=50)
    assert "50 of 2500 paths drawn" in figs["3d.png"].axes[0].get_title()
    assert "50 of 2500 drones drawn" in figs["distance.png"].axes[0].get_title()
    lines = figs["top.png"].axes[0].collections
    assert max(len(c.get_segments()) for c in lines if hasattr(c, "get_segments")) == 50


# --- animation ---------------------------------------------------------------------------------


def test_animation_times_by_hand():
    t, speed = animation_times(5.0, 10, 150)
    assert t.size == 51 and speed == 1.0 and t[-1] == pytest.approx(5.0)
    t, speed = animation_times(41.0, 10, 150)
    assert t.size == 150 and t[-1] == pytest.approx(41.0)
    assert speed == pytest.approx(41.0 / 149 * 10)


def test_gif_has_the_frames_and_moves(seed, seed_show, tmp_path):
    out = tmp_path / "show.gif"
    calls = []
    written = animate_result(
        seed,
        out,
        fps=4,
        max_frames=6,
        mp4=False,
        show=seed_show,
        progress=lambda d, t: calls.append((d, t)),
        dpi=40,
    )
    assert written == [out]
    assert [p.name for p in tmp_path.iterdir()] == ["show.gif"]
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 6 and im.size == (320, 240)
        assert im.info["duration"] == 250
        frames = []
        for k in (0, 5):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB")))
    assert calls[-1] == (6, 6)
    for f in frames:
        assert _distinct(f) > 20 and f.std() > 5
    assert np.abs(frames[0].astype(int) - frames[1]).sum() > 0  # the drones moved


@pytest.mark.skipif(
    not __import__("matplotlib.animation").animation.writers.is_available("ffmpeg"),
    reason="ffmpeg is not installed: no MP4",
)
def test_mp4_beside_the_gif(seed, seed_show, tmp_path):
    written = animate_result(seed, tmp_path / "s.gif", max_frames=4, show=seed_show, dpi=40)
    assert [p.name for p in written] == ["s.gif", "s.mp4"]
    assert (tmp_path / "s.mp4").read_bytes()[4:8] == b"ftyp"


# --- the viewer --------------------------------------------------------------------------------

HOSTILE = '<script>alert("pwned")</script> & <img src=x onerror=alert(1)> "quoted"'


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    import yaml

    path = tmp_path_factory.mktemp("hostile") / "hostile.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "hostile-show",
                "description": HOSTILE,
                "drones": [
                    {"start": [0, 0, 5], "goal": [6, 0, 5], "color": "#ff3300", "name": "a-1"},
                    {"start": [0, 5, 5], "goal": [6, 5, 5], "color": "#00ccff", "name": "b.2"},
                ],
                "obstacles": [{"type": "cylinder", "x": 3, "y": 12, "radius": 1, "height": 6}],
            }
        )
    )
    r = plan(load_scenario(path))
    assert r.reached.all()
    return r


class _Report:
    def __init__(self, safe, lines):
        self.safe, self._lines = safe, lines

    def summary_lines(self):
        return self._lines


def test_viewer_figure_structure(seed, seed_show):
    fig, notes = build_figure(seed, show=seed_show, max_frames=12)
    kinds = [type(t).__name__ for t in fig.data]
    assert kinds.count("Mesh3d") == 2  # the cylinder and the cone
    assert len(fig.frames) == 12 and notes["frames"] == 12
    assert [float(s["label"]) for s in fig.layout.sliders[0].steps][-1] == pytest.approx(
        seed_show.duration, abs=0.05
    )
    labels = [b["label"] for b in fig.layout.updatemenus[0].buttons]
    assert any("play" in b for b in labels) and any("pause" in b for b in labels)
    drones = fig.data[-1]
    assert list(drones.marker.color) == list(seed.setup.colors)
    # the last frame puts the drones where the timed show ends
    last = fig.frames[-1].data[-1]
    np.testing.assert_allclose(
        np.column_stack([last.x, last.y, last.z]), seed_show.positions[-1], atol=1e-3
    )


@pytest.fixture(scope="module")
def hostile_show(hostile):
    from skyform.pipeline import time_plan

    return time_plan(hostile)


def test_viewer_html_offline_and_escaped(hostile, hostile_show, tmp_path):
    out = tmp_path / "show.html"
    rep = _Report(False, ["pair <a-1> / b.2 at 0.5 m < 2 m at t = 3.0 s"])
    write_viewer(hostile, out, show=hostile_show, report=rep, max_frames=8)
    text = out.read_text("utf-8")
    assert [p.name for p in tmp_path.iterdir()] == ["show.html"]
    assert text.startswith("<!DOCTYPE html>")
    # offline: no script loaded from anywhere, plotly.js itself embedded
    assert not re.search(r"<script[^>]*\bsrc\s*=", text)
    assert "<link" not in text
    assert len(text) > 3_000_000 and "Plotly.newPlot" in text and "Plotly.addFrames" in text
    from plotly.offline import get_plotlyjs

    assert get_plotlyjs()[:2000] in text
    # the hostile description appears escaped, never raw
    assert HOSTILE not in text and "<img src=x" not in text
    assert 'alert("pwned")</script>' not in text
    assert html.escape(HOSTILE) in text
    # the verdict and the report's lines are on the page, escaped
    assert 'class="verdict unsafe"' in text and "NOT SAFE" in text
    assert "pair &lt;a-1&gt; / b.2 at 0.5 m &lt; 2 m" in text
    # exactly one plot div, with the drones' names as hover text
    assert text.count('id="skyform-show"') == 1
    assert '"hovertext":["a-1","b.2"]' in text


def test_viewer_never_claims_safe_without_a_check(seed, seed_show):
    fig, notes = build_figure(seed, show=seed_show, max_frames=4)
    page = render_page(seed, fig, notes, report=None)
    assert 'class="verdict unchecked"' in page and "NOT CHECKED" in page
    assert "SAFE<" not in page.replace("NOT SAFE<", "")
    page = render_page(seed, fig, notes, report=_Report(True, ["all checks passed"]))
    assert 'class="verdict safe"' in page and "all checks passed" in page


def test_viewer_bounds_a_big_show():
    r = _grid_result(1500)
    from skyform.flight.smooth import time_synchronous

    show = time_synchronous(r)
    fig, notes = build_figure(r, show=show, max_frames=5, max_drones=300, max_trails=40)
    assert notes["drones_drawn"] == 300 and notes["trails_drawn"] == 40
    assert len(fig.frames) == 5
    assert len(fig.frames[0].data[-1].x) == 300
    assert "300 of 1500" in fig.data[-1].name
    page = render_page(r, fig, notes)
    assert "300 of 1500 drones drawn" in page


# --- the viewer in a real browser --------------------------------------------------------------


def _chromium():
    import shutil

    return shutil.which("chromium")


@pytest.mark.skipif(_chromium() is None, reason="chromium is not installed (CI installs it)")
def test_viewer_renders_in_headless_chromium(hostile, hostile_show, tmp_path):
    out = tmp_path / "show.html"
    write_viewer(
        hostile, out, show=hostile_show, max_frames=10, report=_Report(True, ["all checks passed"])
    )
    shot = tmp_path / "shot.png"
    profile = tmp_path / "profile"
    cmd = [
        _chromium(),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--enable-unsafe-swiftshader",  # WebGL in software, needed for plotly's 3D scene
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile}",
        "--virtual-time-budget=10000",
        "--window-size=1200,900",
        f"--screenshot={shot}",
        out.resolve().as_uri(),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and shot.is_file(), proc.stderr[-2000:]
    px = _pixels(shot)
    assert px.shape == (900, 1200, 3)
    assert _distinct(px) > 200
    scene = px[250:800]  # below the page header: the plotly scene
    assert scene.std() > 8
    # the drones are lit points in their colours; the obstacle is a shaded solid
    assert _count(scene, "#ff3300", tol=40) > 20
    assert _count(scene, "#00ccff", tol=40) > 20
    grey_blue = (np.abs(scene[..., 2].astype(int) - scene[..., 0]) < 60) & (scene.mean(-1) > 90)
    assert np.count_nonzero(grey_blue) > 500
    # the header rendered the verdict badge (green)
    assert _count(px[:250], "#1f6f3a", tol=10) > 200


# --- the commands ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory):
    from skyform import save_result

    d = tmp_path_factory.mktemp("res") / "R"
    save_result(plan(load_scenario("goal-near-obstacle")), d)
    return d


def test_cli_plot_prints_the_pngs(cli, result_dir):
    r = cli("plot", str(result_dir))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.split()
    assert [p.rsplit("/", 1)[-1] for p in lines] == [
        "3d.png",
        "top.png",
        "distance.png",
        "separation.png",
    ]
    for p in lines:
        with Image.open(p) as im:
            assert im.format == "PNG" and im.size[0] >= 600


def test_cli_animate_and_view(cli, result_dir, tmp_path):
    gif = tmp_path / "a.gif"
    r = cli("animate", str(result_dir), "-o", str(gif), "--max-frames", "4", "--no-mp4")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(gif)]
    with Image.open(gif) as im:
        assert im.n_frames == 4
    page = tmp_path / "v.html"
    r = cli("view", str(result_dir), "-o", str(page), "--max-frames", "5")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(page)
    text = page.read_text("utf-8")
    assert "goal-near-obstacle" in text and "Plotly.addFrames" in text


def test_cli_errors_are_one_line(cli, result_dir, tmp_path):
    r = cli("animate", str(result_dir), "-o", str(tmp_path / "a.mp4"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and ".gif" in r.stderr
    r = cli("view", str(tmp_path / "nothing-here"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "no such result folder" in r.stderr
    r = cli("view", str(result_dir), "-o", str(tmp_path / "no" / "such" / "v.html"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "does not exist" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_cli_missing_extra(result_dir, tmp_path):
    code = (
        "import sys; sys.modules['plotly'] = None\n"
        "from skyform.cli.app import main\n"
        f"main(['view', {str(result_dir)!r}, '-o', {str(tmp_path / 'v.html')!r}])\n"
    )
    proc = _python(code)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "skyform[viz]" in proc.stderr
    assert not (tmp_path / "v.html").exists()


def test_viewer_shows_the_safety_check_by_default(seed, seed_show, tmp_path):
    from skyform.safety.check import check_show
    from skyform.scenario.model import Limits

    out = write_viewer(seed, tmp_path / "v.html", show=seed_show, max_frames=4)
    text = out.read_text("utf-8")
    rep = check_show(seed_show, seed.setup.obstacles, Limits.from_scenario(seed.scenario.limits))
    cls = "safe" if rep.safe else "unsafe"
    assert f'class="verdict {cls}"' in text
    assert html.escape(rep.summary_lines()[0]) in text
    # a stricter limit than the plan's closest approach turns the verdict
    sep = next(c for c in rep.checks if c.name == "separation")
    strict = Limits(min_distance=sep.worst + 0.5)
    text = write_viewer(
        seed, tmp_path / "w.html", show=seed_show, max_frames=4, limits=strict
    ).read_text("utf-8")
    assert 'class="verdict unsafe"' in text and "failed separation" in text


# --- end to end --------------------------------------------------------------------------------


def test_run_check_plot_view_seed_triangle(cli, tmp_path):
    r_dir = tmp_path / "R"
    assert cli("run", "seed-triangle", "--out", str(r_dir)).returncode == 0
    r = cli("check", str(r_dir), "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    verdict = json.loads(r.stdout)
    r = cli("plot", str(r_dir))
    assert r.returncode == 0, r.stderr
    pngs = [Path(p) for p in r.stdout.split()]
    assert [p.parent for p in pngs] == [r_dir / "plots"] * 4
    for p in pngs:
        assert _distinct(_pixels(p)) > 50
    page = r_dir / "show.html"
    r = cli("view", str(r_dir), "-o", str(page))
    assert r.returncode == 0, r.stderr
    text = page.read_text("utf-8")
    # the page's verdict is the one `skyform check` gives, on the same timed show
    assert verdict["safe"] is True and 'class="verdict safe"' in text
    assert f"{verdict['flight_duration_s']:.1f} s" in text  # takeoff to landing
    assert "seed-triangle" in text
    assert "obstacle 0: cylinder, radius 3 m, height 20 m" in text
    assert "obstacle 1: cone, radius 6 m, height 25 m" in text


def test_view_of_an_unsafe_show_names_the_pair(tmp_path):
    from flight_helpers import crossing_result
    from skyform.pipeline import time_plan

    r = crossing_result(gap=0.5)
    text = write_viewer(r, tmp_path / "v.html", show=time_plan(r), max_frames=6).read_text("utf-8")
    assert 'class="verdict unsafe"' in text and "failed separation" in text
    details = text[text.index('<pre class="summary">') :]
    details = details[: details.index("</pre>")]
    assert "alpha" in details and "bravo" in details and "t = " in details
