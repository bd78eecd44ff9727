"""The interactive viewer: one self-contained HTML file (plotly, its JavaScript embedded).

The page holds the show's name, description and the safety verdict (every string from a file
passes through :func:`html.escape`), then a plotly 3D scene: obstacles as solid meshes, each
drone a lit point in its colour (a bright core and a faint halo), a trail behind it, the
planned paths, and play / pause buttons with a time slider over plotly frames. Frames come from
the timed trajectory and are bounded (``max_frames``), as are the drones drawn (``max_drones``)
and the trails (``max_trails``); the page says when a show was thinned. Nothing is loaded from
the network: the file works offline.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from skyform.core.timed import TimedShow
from skyform.flight.metrics import formation_error_series
from skyform.geometry.motion import FAR
from skyform.io.atomic import atomic_path
from skyform.viz.common import drawn, obstacle_mesh, obstacles_of, require, spread
from skyform.viz.frames import show_frames

SKY = "#05070d"
OBSTACLE_COLOR = "#8793ad"
DIV_ID = "skyform-show"


def viewer_times(duration: float, samples: int, max_frames: int) -> np.ndarray:
    """At most ``max_frames`` frame times evenly spaced over [0, duration] [s]."""
    k = max(2, min(int(samples), int(max_frames)))
    return np.linspace(0.0, max(duration, 0.0), k)


def _trail_lines(pos: np.ndarray, k0: int, k1: int, cols: np.ndarray) -> np.ndarray:
    """(len(cols) * (k1 - k0 + 1), 3) polylines of drones ``cols`` over frames k0..k1, each
    followed by a NaN row that breaks the line before the next drone."""
    seg = pos[k0 : k1 + 1][:, cols]  # (L, c, 3)
    seg = np.concatenate([seg, np.full((1, seg.shape[1], 3), np.nan)], axis=0)
    return seg.transpose(1, 0, 2).reshape(-1, 3)


def _moved(v: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Mesh vertices ``v`` (k, 3) translated by the horizontal offset ``off`` (2,); an absent
    solid (``FAR`` away) as no vertices."""
    if not np.all(np.abs(off) < FAR / 2):
        return np.zeros((0, 3))
    return v + np.array([off[0], off[1], 0.0])


def _xyz(a: np.ndarray) -> dict:
    a = np.asarray(a, dtype=np.float32)
    return {"x": a[:, 0], "y": a[:, 1], "z": a[:, 2]}


def _verdict(report) -> tuple[str, str, list[str]]:
    """(css class, headline, lines) of the safety check."""
    if report is None:
        return "unchecked", "safety: NOT CHECKED", ["the safety check was not run for this page"]
    lines = [str(s) for s in report.summary_lines()]
    if bool(report.safe):
        return "safe", "safety check: SAFE", lines
    return "unsafe", "safety check: NOT SAFE", lines


def build_figure(
    result,
    *,
    show: TimedShow,
    max_frames: int = 120,
    max_drones: int = 1000,
    max_trails: int = 200,
    trail_s: float = 3.0,
    rth: np.ndarray | None = None,
    rth_label: str = "return to home",
):
    """The plotly Figure of the viewer (see :func:`write_viewer`); returns (figure, notes)."""
    require("plotly")
    import plotly.graph_objects as go

    fr = show_frames(show)
    n = fr.n
    who = drawn(n, max_drones)
    trail_cols = spread(who.idx.size, max_trails)
    t = viewer_times(fr.duration, fr.times.size, max_frames)
    pos = fr.sample(t, who.idx)
    colors = [result.setup.colors[i] for i in who.idx]
    lit = _show_lights(fr.show, t, who.idx)  # a show: the lights per frame, else None
    if lit is not None:
        colors = lit[0]
    names = [html.escape(result.names[i]) for i in who.idx]
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    trail_frames = max(1, round(trail_s / dt)) if dt > 0 else 1

    traces: list = []
    # moving solids (their motions come with the plan's obstacles): drawn where they stand at
    # each frame's time, absent ones not at all
    obs = result.setup.obstacles
    mov = np.nonzero(obs.moving)[0]
    off = np.stack([obs.offsets_at(float(tk))[mov] for tk in t]) if mov.size else None
    mov_traces: list[int] = []
    mov_meshes = []
    for j, x, y, r, h, cone in obstacles_of(result):
        v, f = obstacle_mesh(x, y, r, h, cone)
        kind = getattr(cone, "kind", "cone" if cone else "cylinder")
        if off is not None and j in mov:
            mov_traces.append(len(traces))
            mov_meshes.append((v, f))
            v = _moved(v, off[0, len(mov_meshes) - 1])
            kind += ", moving"
        traces.append(
            go.Mesh3d(
                **_xyz(v),
                i=f[:, 0],
                j=f[:, 1],
                k=f[:, 2],
                color=OBSTACLE_COLOR,
                opacity=1.0,
                flatshading=False,
                lighting={"ambient": 0.45, "diffuse": 0.8, "specular": 0.25, "roughness": 0.6},
                lightposition={"x": 1000, "y": 500, "z": 2000},
                name="obstacles",
                hovertemplate=(
                    f"obstacle {j}: {kind}, radius {r:g} m, height {h:g} m<extra></extra>"
                ),
                showlegend=j == 0,
                legendgroup="obstacles",
            )
        )
    path_cols = trail_cols
    paths = _trail_lines(pos, 0, pos.shape[0] - 1, path_cols)
    traces.append(
        go.Scatter3d(
            **_xyz(paths),
            mode="lines",
            line={"color": "rgba(160,170,190,0.35)", "width": 1},
            name="paths" + ("" if path_cols.size == n else f" ({path_cols.size})"),
            hoverinfo="skip",
        )
    )
    i_trail = len(traces)
    trail_style, trail_values = _trail_style(colors, trail_cols)
    if trail_values is not None:
        trail_style["color"] = trail_values(2)
    traces.append(
        go.Scatter3d(
            **_xyz(_trail_lines(pos, 0, 0, trail_cols)),
            mode="lines",
            line={"width": 3, **trail_style},
            opacity=0.7,
            name="trails",
            hoverinfo="skip",
            showlegend=False,
        )
    )
    size = float(np.clip(60.0 / np.sqrt(max(who.idx.size, 1)), 2.5, 7.0))
    traces.append(
        go.Scatter3d(
            **_xyz(pos[0]),
            mode="markers",
            marker={"size": size * 3.2, "color": colors, "opacity": 0.22, "line": {"width": 0}},
            hoverinfo="skip",
            showlegend=False,
        )
    )
    traces.append(
        go.Scatter3d(
            **_xyz(pos[0]),
            mode="markers",
            marker={"size": size, "color": colors, "opacity": 1.0, "line": {"width": 0}},
            hovertext=names,
            hoverinfo="text",
            name="drones" + ("" if who.all else f" ({who.idx.size} of {n})"),
        )
    )
    moving = [i_trail, i_trail + 1, i_trail + 2, *mov_traces]
    rth_lines = None
    if rth is not None:  # (k, n, 4, 3) at the frame times: one polyline per drawn drone
        if rth.shape[0] != t.size or rth.shape[1] != n:
            raise ValueError(f"rth paths of shape {rth.shape}, expected ({t.size}, {n}, 4, 3)")
        sel = rth[:, who.idx]
        gap = np.full((*sel.shape[:2], 1, 3), np.nan)
        rth_lines = np.concatenate([sel, gap], axis=2).reshape(t.size, -1, 3)
        moving.append(len(traces))
        traces.append(
            go.Scatter3d(
                **_xyz(rth_lines[0]),
                mode="lines",
                line={"color": "rgba(255,220,120,0.55)", "width": 2, "dash": "dash"},
                name=rth_label,
                hoverinfo="skip",
            )
        )
    frames = []
    for k in range(t.size):
        solids = []
        for q, (v, f) in enumerate(mov_meshes):
            assert off is not None
            w = _moved(v, off[k, q])
            ff = f if w.shape[0] else f[:0]
            solids.append(go.Mesh3d(**_xyz(w), i=ff[:, 0], j=ff[:, 1], k=ff[:, 2]))
        p = _xyz(pos[k])
        k0 = max(0, k - trail_frames)
        tr = _xyz(_trail_lines(pos, k0, k, trail_cols))
        if trail_values is not None:
            tr["line"] = {"color": trail_values(k - k0 + 2)}
        halo, core = dict(p), dict(p)
        if lit is not None:  # the lights play: each frame's colours
            halo["marker"] = {"size": size * 3.2, "color": lit[k], "opacity": 0.22}
            core["marker"] = {"size": size, "color": lit[k], "opacity": 1.0}
        data = [go.Scatter3d(**tr), go.Scatter3d(**halo), go.Scatter3d(**core), *solids]
        if rth_lines is not None:
            data.append(go.Scatter3d(**_xyz(rth_lines[k])))
        frames.append(go.Frame(name=str(k), data=data, traces=moving))
    scenes = _scene_bands(fr.show)
    labels = [f"{v:.1f}" + _scene_label(scenes, v) for v in t]
    play_ms = max(40, round(1000 * dt))  # real time, unless frames come faster than 25 a second
    fig = go.Figure(data=traces, frames=frames)
    axis = {
        "backgroundcolor": "#0c111c",
        "gridcolor": "#2a3142",
        "zerolinecolor": "#3a4256",
        "color": "#9aa4b8",
        "showbackground": True,
    }
    fig.update_layout(
        paper_bgcolor=SKY,
        plot_bgcolor=SKY,
        font={"color": "#d8dce6"},
        margin={"l": 0, "r": 0, "t": 10, "b": 0},
        height=720,
        legend={"x": 0.01, "y": 0.98, "bgcolor": "rgba(0,0,0,0.3)"},
        scene={
            "aspectmode": "data",
            "xaxis": {**axis, "title": {"text": "X [m]"}},
            "yaxis": {**axis, "title": {"text": "Y [m]"}},
            "zaxis": {**axis, "title": {"text": "Z [m]"}},
            "camera": {"eye": {"x": 0.75, "y": -2.0, "z": 1.0}},
            "bgcolor": SKY,
        },
        updatemenus=[
            {
                "type": "buttons",
                "direction": "left",
                "x": 0.01,
                "y": 0.02,
                "xanchor": "left",
                "yanchor": "bottom",
                "pad": {"r": 10, "t": 10},
                "bgcolor": "#c8cedb",
                "bordercolor": "#5a6275",
                "font": {"color": "#05070d"},
                "buttons": [
                    {
                        "label": "▶ play",
                        "method": "animate",
                        "args": [
                            None,
                            {
                                "frame": {"duration": play_ms, "redraw": True},
                                "fromcurrent": True,
                                "transition": {"duration": 0},
                            },
                        ],
                    },
                    {
                        "label": "❚❚ pause",
                        "method": "animate",
                        "args": [
                            [None],
                            {
                                "mode": "immediate",
                                "frame": {"duration": 0, "redraw": False},
                                "transition": {"duration": 0},
                            },
                        ],
                    },
                ],
            }
        ],
        sliders=[
            {
                "active": 0,
                "x": 0.18,
                "len": 0.8,
                "y": 0.02,
                "yanchor": "bottom",
                "currentvalue": {
                    "prefix": "t = ",
                    "suffix": "" if scenes else " s",
                    "visible": True,
                    "font": {"color": "#d8dce6", "size": 14},
                },
                "font": {"color": "rgba(0,0,0,0)"},  # no label under every tick
                "bgcolor": "#c8cedb",
                "activebgcolor": "#ffffff",
                "tickcolor": "#5a6275",
                "pad": {"t": 10},
                "steps": [
                    {
                        "label": lab,
                        "method": "animate",
                        "args": [
                            [str(k)],
                            {
                                "mode": "immediate",
                                "frame": {"duration": 0, "redraw": True},
                                "transition": {"duration": 0},
                            },
                        ],
                    }
                    for k, lab in enumerate(labels)
                ],
            }
        ],
    )
    notes = {
        "drones": n,
        "drones_drawn": int(who.idx.size),
        "trails_drawn": int(trail_cols.size),
        "frames": int(t.size),
        "duration": float(fr.duration),
        "scenes": scenes,
    }
    return fig, notes


OFF_COLOR = "#2a2f3a"  # a drone with its lights off, still visible against the sky


def _show_lights(show, t: np.ndarray, idx: np.ndarray):
    """Per frame the drawn drones' colours as css strings, or None (not a show)."""
    if getattr(show, "lights", None) is None:
        return None
    from skyform.show.timed import colors_at

    rgb = colors_at(show, t)[:, idx]  # (k, d, 3) uint8
    off = (rgb == 0).all(axis=-1)
    r, g, b = (rgb[..., c].astype(str) for c in range(3))
    css = np.char.add(np.char.add(np.char.add("rgb(", r), ","), np.char.add(g, ","))
    css = np.char.add(css, np.char.add(b, ")"))
    css[off] = OFF_COLOR
    return [list(row) for row in css]


def _scene_bands(show) -> list[dict]:
    """A show's scenes on the timeline: name, start, end [s] and the colour most drones show at
    the scene's end (the lights off are not counted)."""
    segs = [s for s in getattr(show, "segments", ()) if s[0].startswith("scene:")]
    if not segs or getattr(show, "lights", None) is None:
        return []
    from skyform.show.timed import colors_at

    out = []
    for name, a, b in segs:
        rgb = colors_at(show, [b - 1e-6])[0]
        on = rgb[(rgb != 0).any(axis=1)]
        if on.size:
            vals, counts = np.unique(on, axis=0, return_counts=True)
            c = vals[int(np.argmax(counts))]
            color = "#{:02x}{:02x}{:02x}".format(*(int(x) for x in c))
        else:
            color = OFF_COLOR
        out.append({"name": name.removeprefix("scene:"), "start": a, "end": b, "color": color})
    return out


def _scene_label(scenes: list[dict], t: float) -> str:
    for s in scenes:
        if s["start"] <= t < s["end"] or (t == s["end"] and s is scenes[-1]):
            return f" s · {s['name']}"
    return " s" if scenes else ""


def _timeline_html(scenes: list[dict], duration: float) -> str:
    """A strip under the plot: one coloured band per scene, labelled, at its place in time."""
    if not scenes or duration <= 0:
        return ""
    parts = []
    for s in scenes:
        left = 100 * s["start"] / duration
        width = max(0.3, 100 * (s["end"] - s["start"]) / duration)
        name = html.escape(s["name"])
        parts.append(
            f'<div class="band" style="left:{left:.3f}%;width:{width:.3f}%;'
            f'background:{s["color"]}" title="{name}: {s["start"]:.1f}-{s["end"]:.1f} s">'
            f"<span>{name}</span></div>"
        )
    return '<div id="timeline" class="timeline">' + "".join(parts) + "</div>"


def _trail_style(colors: list[str], cols: np.ndarray):
    """Line style of the trails and a function giving the per-vertex colour values of a trail
    polyline of ``L`` points per drone: each drone's colour through a stepped colour scale, or
    one colour when all are alike (or too many differ to make a scale)."""
    sel = [colors[c] for c in cols]
    uniq = sorted(set(sel))
    if len(uniq) == 1 or len(uniq) > 64:
        one = uniq[0] if len(uniq) == 1 else "#d8dce6"
        return {"color": one}, None
    code = np.array([uniq.index(c) for c in sel], dtype=np.float32)
    top = len(uniq) - 1
    scale = []
    for i, c in enumerate(uniq):  # flat steps of width 1 around each integer code
        lo, hi = max(i - 0.5, 0) / top, min(i + 0.5, top) / top
        scale += [[lo, c], [hi, c]]

    def values(points_per_drone: int) -> np.ndarray:
        return np.repeat(code, points_per_drone)

    style = {"colorscale": scale, "cmin": 0, "cmax": top, "color": values(2)}
    return style, values


PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="skyform">
<title>{title}</title>
<style>
  html, body {{ margin: 0; background: {sky}; color: #d8dce6;
    font-family: system-ui, -apple-system, "Segoe UI", sans-serif; }}
  header {{ padding: 12px 20px 4px 20px; }}
  h1 {{ margin: 0 0 4px 0; font-size: 20px; }}
  .desc {{ margin: 0 0 8px 0; color: #aab2c3; max-width: 70em; white-space: pre-wrap; }}
  .meta {{ margin: 0 0 6px 0; color: #8d96a8; font-size: 13px; }}
  .verdict {{ display: inline-block; padding: 3px 10px; border-radius: 4px; font-weight: 700; }}
  .verdict.safe {{ background: #1f6f3a; color: #ffffff; }}
  .verdict.unsafe {{ background: #a32020; color: #ffffff; }}
  .verdict.unchecked {{ background: #7a5b00; color: #ffffff; }}
  details {{ margin: 6px 0; }}
  pre.summary {{ margin: 4px 0 0 0; font-size: 12px; color: #c5cbd8; white-space: pre-wrap; }}
  main {{ padding: 0 8px 8px 8px; }}
  .timeline {{ position: relative; height: 26px; margin: 4px 20px 14px 20px;
    background: #0c111c; border-radius: 3px; }}
  .band {{ position: absolute; top: 0; height: 26px; border-radius: 3px; overflow: hidden;
    box-shadow: inset 0 0 0 1px rgba(0,0,0,0.4); }}
  .band span {{ display: block; padding: 4px 6px; font-size: 12px; color: #05070d;
    font-weight: 600; white-space: nowrap; text-shadow: 0 0 3px rgba(255,255,255,0.6); }}
</style>
</head>
<body>
<header>
<h1>{name}</h1>
<p class="desc">{description}</p>
<p class="meta">{meta}</p>
<div id="safety" class="verdict {verdict_class}">{verdict}</div>
<details {open}><summary>safety check details</summary>
<pre class="summary">{summary}</pre>
</details>
{formation}
</header>
<main>
{plot}
{timeline}
</main>
</body>
</html>
"""


def render_page(result, fig, notes: dict, report=None) -> str:
    """The viewer's HTML text: the page around the plotly figure, JavaScript embedded."""
    s = result.scenario
    cls, headline, lines = _verdict(report)
    bits = [f"{notes['drones']} drones", f"method {result.method.value}"]
    bits.append(f"duration {notes['duration']:.1f} s")
    bits.append(f"{notes['frames']} frames")
    if notes["drones_drawn"] < notes["drones"]:
        bits.append(f"{notes['drones_drawn']} of {notes['drones']} drones drawn")
    if notes["trails_drawn"] < notes["drones_drawn"]:
        bits.append(f"{notes['trails_drawn']} trails drawn")
    plot = fig.to_html(
        full_html=False,
        include_plotlyjs=True,
        include_mathjax=False,
        auto_play=False,
        div_id=DIV_ID,
        config={"displaylogo": False, "responsive": True},
    )
    return PAGE.format(
        title=html.escape(f"{s.name} - skyform viewer"),
        sky=SKY,
        name=html.escape(s.name),
        description=html.escape(" ".join(s.description.split())),
        meta=html.escape(" · ".join(bits)),
        verdict_class=cls,
        verdict=html.escape(headline),
        open="open" if cls != "safe" else "",
        summary=html.escape("\n".join(lines)),
        plot=plot,
        timeline=_timeline_html(notes.get("scenes") or [], notes["duration"]),
        formation=notes.get("formation_svg", ""),
    )


def safety_report(result, show, limits=None, progress=None):
    """The safety check of ``show`` (``result``'s timed trajectory) against ``limits``
    (default: :meth:`skyform.safety.check.Limits.from_scenario` of the scenario's limits, as
    ``skyform check`` uses)."""
    from skyform.safety.check import check_show
    from skyform.scenario.model import Limits

    lim = limits if limits is not None else Limits.from_scenario(result.scenario.limits)
    return check_show(show, result.setup.obstacles, lim, progress=progress)


def write_viewer(
    result,
    out: str | Path,
    *,
    show: TimedShow,
    report=None,
    check: bool = True,
    limits=None,
    max_frames: int = 120,
    max_drones: int = 1000,
    max_trails: int = 200,
    rth: np.ndarray | None = None,
    rth_label: str = "return to home",
) -> Path:
    """Write the interactive viewer of ``result`` to the HTML file ``out``.

    Parameters
    ----------
    result : PlanResult
    out : file name of the page
    show : the timed show (:func:`skyform.pipeline.time_plan` of ``result``)
    report : the safety report shown on the page; default :func:`safety_report` of ``show``
        (when ``check``)
    check : run the safety check when no ``report`` is given; if False the page says
        "NOT CHECKED" (it never says safe without a check)
    limits : :class:`skyform.safety.check.Limits` for that check
    max_frames, max_drones, max_trails : bounds on what the page animates and draws
    rth : (k, n, 4, 3) what return to home would fly from each frame's time (k the frames of
        :func:`viewer_times`; the points of :func:`skyform.contingency.rth.rth_paths`), drawn
        as one dashed polyline per drawn drone and labelled ``rth_label``; None: not drawn

    Returns
    -------
    ``out`` as a Path.
    """
    require("plotly")
    out = Path(out)
    frames = show_frames(show)
    if report is None and check:
        report = safety_report(result, frames.show, limits)
    fig, notes = build_figure(
        result,
        show=frames.show,
        max_frames=max_frames,
        max_drones=max_drones,
        max_trails=max_trails,
        rth=rth,
        rth_label=rth_label,
    )

    notes["formation_svg"] = formation_error_svg(result, frames.show)
    text = render_page(result, fig, notes, report)
    with atomic_path(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return out


def formation_error_svg(result, show: TimedShow, width: int = 640, height: int = 120) -> str:
    """An inline SVG of the largest follower distance to its slot over the flight (the
    viewer's formation panel); "" without followers. Only numbers go into it."""
    series = formation_error_series(result, show)
    if series is None or show.n_samples < 2:
        return ""
    t, err = series
    top = max(float(err.max()), 0.5)
    pad = 30
    x = pad + (width - 2 * pad) * t / max(float(t[-1]), 1e-9)
    y = height - pad + (2 * pad - height) * err / top
    pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(x.tolist(), y.tolist(), strict=True))
    rms = float(np.sqrt(np.mean(err * err)))
    spans = ""
    for name, t0, t1 in show.segments:
        if name in ("takeoff", "landing"):
            x0 = pad + (width - 2 * pad) * t0 / t[-1]
            x1 = pad + (width - 2 * pad) * t1 / t[-1]
            spans += (
                f'<rect x="{x0:.1f}" y="{pad / 2:.1f}" width="{max(x1 - x0, 0):.1f}" '
                f'height="{height - 1.5 * pad:.1f}" fill="#ffffff" opacity="0.06"/>'
            )
    return (
        f'<figure class="formation" id="formation-error"><figcaption>formation error: largest '
        f"follower distance to its slot, max {float(err.max()):.2f} m, rms {rms:.2f} m "
        f"(0 to {top:.2f} m over {float(t[-1]):.1f} s)</figcaption>"
        f'<svg width="{width}" height="{height}" viewBox="0 0 {width} {height}" '
        f'role="img" aria-label="formation error over time">{spans}'
        f'<line x1="{pad}" y1="{height - pad}" x2="{width - pad}" y2="{height - pad}" '
        f'stroke="#8793ad"/><polyline fill="none" stroke="#f2c14e" stroke-width="1.5" '
        f'points="{pts}"/></svg></figure>'
    )
