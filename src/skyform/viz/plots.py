"""PNG pictures of a plan: 3D view, top view, distance to goal, minimum separation; and for a
show, one panel per scene (``scenes.png``).

Everything is drawn on matplotlib's Agg canvas (headless, no pyplot). Big shows are bounded: at
most ``max_paths`` drones' paths and ``max_points`` points per curve are drawn, and the figure's
title says so. The separation curve is reduced by block minima, never by skipping frames, so a
dip below the limit cannot disappear from the picture.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from skyform.io.atomic import atomic_path
from skyform.viz.common import (
    agg_figure,
    distance_to_goal,
    drawn,
    frame_stride,
    obstacle_grid,
    obstacles_of,
    path_colors,
    require,
    spread,
)

MAX_EVENTS_DRAWN = 2000
# event colours outside the tab10 cycle the paths use, so a marker is never mistaken for a path
EVENT_STYLE = {
    1: ("X", "#ff00ff", "local minimum, type 1"),
    2: ("D", "#ffb000", "local minimum, type 2"),
}
OBSTACLE_COLOR = "#8a94a6"
FILES = ("3d.png", "top.png", "distance.png", "separation.png")


def default_min_distance() -> float:
    """The safety check's default minimum distance between drones [m]."""
    from skyform.scenario.model import Limits

    return float(Limits().min_distance)


def figures(
    result,
    *,
    min_distance: float | None = None,
    max_paths: int = 300,
    max_points: int = 2000,
) -> dict:
    """The four pictures of ``result`` as matplotlib Figures, keyed by file name (``FILES``).

    See :func:`plot_result` for the parameters.
    """
    require("matplotlib")
    limit = default_min_distance() if min_distance is None else float(min_distance)
    ctx = _Context(result, max_paths, max_points)
    out = {
        "3d.png": _plot_3d(ctx),
        "top.png": _plot_top(ctx),
        "distance.png": _plot_distance(ctx),
        "separation.png": _plot_separation(ctx, limit),
    }
    if getattr(result, "scenes", None):
        out[SCENES_FILE] = _plot_scenes(result)
    return out


SCENES_FILE = "scenes.png"
OFF_COLOR = "#3a4050"  # a drone whose lights are off


def _plot_scenes(result):
    """A show: one panel per scene, the drones where the scene's formation is formed (the end
    of its transition), in the scene's lights (drones with lights off small and grey)."""
    recs = [r for r in result.scenes if r["kind"] in ("formation", "fly_to")]
    k = len(recs)
    cols = min(k, 4)
    rows = -(-k // cols)
    fig = agg_figure(figsize=(4.2 * cols, 4.0 * rows + 0.6), layout="constrained")
    traj = result.trajectory
    obst = list(obstacles_of(result))
    for j, r in enumerate(recs):
        ax = fig.add_subplot(rows, cols, j + 1, projection="3d")
        p = traj[r["frames"][1]]
        colors = np.array(r["colors"])
        off = colors == "#000000"
        if (~off).any():
            ax.scatter(*p[~off].T, s=6, c=list(colors[~off]), depthshade=False)
        if off.any():
            ax.scatter(*p[off].T, s=2, c=OFF_COLOR, depthshade=False)
        for _, x, y, rad, h, cone in obst:
            for X, Y, Z in obstacle_grid(x, y, rad, h, cone):
                ax.plot_surface(X, Y, Z, color=OBSTACLE_COLOR, alpha=0.5, linewidth=0)
        lit = int((~off).sum())
        ax.set_title(
            f"{j + 1}. {r['name']} ({r['kind']}): {lit} lit\n{r['transition']}", fontsize=9
        )
        ax.set_facecolor("#0c111c")
        ax.set_box_aspect(None, zoom=0.9)
        ax.tick_params(labelsize=6)
    s = result.scenario
    fig.suptitle(f"{s.name}: {result.trajectory.shape[1]} drones, {k} scenes")
    return fig


def plot_result(
    result,
    out_dir: str | Path,
    *,
    min_distance: float | None = None,
    max_paths: int = 300,
    max_points: int = 2000,
    dpi: int = 110,
) -> list[Path]:
    """Write the four PNG pictures of ``result`` into ``out_dir`` (created if missing).

    Parameters
    ----------
    result : PlanResult
    out_dir : folder for ``3d.png``, ``top.png``, ``distance.png``, ``separation.png``
    min_distance : the separation limit drawn on ``separation.png`` [m]; default the safety
        check's default (2 m)
    max_paths : at most this many drones' paths are drawn (an even spread by index)
    max_points : at most this many points per drawn curve (a constant stride over iterations)
    dpi : resolution [dots per inch]

    Returns
    -------
    The paths written, in the order of ``FILES``.
    """
    figs = figures(result, min_distance=min_distance, max_paths=max_paths, max_points=max_points)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in [*FILES, *([SCENES_FILE] if SCENES_FILE in figs else [])]:
        path = out_dir / name
        with atomic_path(path) as tmp:
            figs[name].savefig(tmp, format="png", dpi=dpi)
        paths.append(path)
    return paths


class _Context:
    """The subsampled data every picture draws from."""

    def __init__(self, result, max_paths: int, max_points: int):
        self.result = result
        traj = result.trajectory
        frames, n, _ = traj.shape
        self.n, self.frames = n, frames
        self.drawn = drawn(n, max_paths)
        self.frame_idx = frame_stride(frames, max_points)
        idx = self.drawn.idx
        self.paths = traj[self.frame_idx][:, idx]  # (k, d, 3)
        self.colors = path_colors([result.setup.colors[i] for i in idx], idx)
        self.names = [result.names[i] for i in idx]
        ev = list(result.events)
        self.n_events = len(ev)
        self.events = [ev[i] for i in spread(len(ev), MAX_EVENTS_DRAWN)]
        s = result.scenario
        self.title = f"{s.name} ({result.method.value}): {n} drones, {frames - 1} iterations"

    def event_note(self) -> str:
        if self.n_events == 0:
            return "no local-minimum events"
        shown = len(self.events)
        more = "" if shown == self.n_events else f", {shown} drawn"
        return f"{self.n_events} local-minimum events{more}"

    def events_by_type(self):
        for t, (marker, color, label) in EVENT_STYLE.items():
            sel = [e for e in self.events if e.type == t]
            if sel:
                pos = np.array([e.position for e in sel], dtype=np.float64)
                yield sel, pos, marker, color, f"{label} ({len(sel)})"
        other = [e for e in self.events if e.type not in EVENT_STYLE]
        if other:
            pos = np.array([e.position for e in other], dtype=np.float64)
            yield other, pos, "o", "#000000", f"local minimum ({len(other)})"


def _bounds(ctx: _Context):
    """Axis limits covering the drawn paths and every obstacle [m]."""
    p = ctx.paths.reshape(-1, 3)
    lo, hi = p.min(axis=0), p.max(axis=0)
    for _, x, y, r, h, _ in obstacles_of(ctx.result):
        lo = np.minimum(lo, [x - r, y - r, 0.0])
        hi = np.maximum(hi, [x + r, y + r, h])
    lo[2] = min(lo[2], 0.0)
    pad = 0.05 * max(float((hi - lo).max()), 1.0)
    return lo - pad, hi + pad


def _plot_3d(ctx: _Context):
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    fig = agg_figure(figsize=(10, 7.5))
    ax = fig.add_subplot(projection="3d")
    # Fixed drawing order (solids, then paths, then markers) instead of matplotlib's per-artist
    # depth sort, which hides whole paths and event markers behind a translucent solid.
    ax.computed_zorder = False
    for _, x, y, r, h, cone in obstacles_of(ctx.result):
        for X, Y, Z in obstacle_grid(x, y, r, h, cone):
            ax.plot_surface(
                X, Y, Z, color=OBSTACLE_COLOR, alpha=0.45, linewidth=0, shade=True, zorder=1
            )
    segs = [ctx.paths[:, i] for i in range(ctx.paths.shape[1])]
    ax.add_collection3d(Line3DCollection(segs, colors=ctx.colors, linewidths=1.2, zorder=2))
    kw = {"depthshade": False, "zorder": 3}
    ax.scatter(*ctx.paths[0].T, c=ctx.colors, marker="o", s=18, label="start", **kw)
    ax.scatter(*ctx.paths[-1].T, c=ctx.colors, marker="*", s=40, label="end", **kw)
    for _, pos, marker, color, label in ctx.events_by_type():
        ax.scatter(*pos.T, marker=marker, c=color, s=60, label=label, edgecolors="k", **kw)
    lo, hi = _bounds(ctx)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo), zoom=1.1)  # true proportions: a circle stays round
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_zlabel("Z [m]")
    ax.view_init(elev=28, azim=-60)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"{ctx.title}\n3D paths{ctx.drawn.note()}; {ctx.event_note()}", fontsize=10)
    fig.tight_layout()
    return fig


def _plot_top(ctx: _Context):
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Polygon

    lo, hi = _bounds(ctx)
    aspect = (hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-9)
    fig = agg_figure(figsize=(10, float(np.clip(9 * aspect + 1.4, 4.0, 10.0))))
    ax = fig.add_subplot()
    obs = ctx.result.setup.obstacles
    for j in np.nonzero(obs.moving)[0].tolist():  # a moving solid: its track, dashed
        mo = obs.motions[j]
        if mo is not None and mo.times.size > 1:
            xy = mo.xy + np.array([obs.x[j], obs.y[j]])
            ax.plot(xy[:, 0], xy[:, 1], ls="--", color="#4a5366", lw=1.2, zorder=1)
            ax.annotate("", xy[-1], xy[-2], arrowprops={"arrowstyle": "->", "color": "#4a5366"})
            ax.annotate(f"t = {mo.times[-1]:g} s", xy[-1], fontsize=7, color="#4a5366")
    for j, x, y, r, h, cone in obstacles_of(ctx.result):
        kind = getattr(cone, "kind", "cone" if cone else "cylinder")
        label = kind
        if obs.moving[j]:
            mo = obs.motions[j]
            t0 = f"{mo.times[0]:g}" if mo is not None and mo.times.size else "0"
            label += f", moving (here at t = {t0} s)"
        if kind == "prism":  # its polygon, not its bounding circle
            ax.add_patch(Polygon(cone.shape.vertices, facecolor=OBSTACLE_COLOR, alpha=0.6,
                                 edgecolor="#4a5366", zorder=1))  # fmt: skip
            ax.annotate(
                f"{j}: {label}, h {h:g} m", (x, y + r), ha="center", va="bottom", fontsize=8
            )
            continue
        ax.add_patch(
            Circle(
                (x, y),
                r,
                facecolor=OBSTACLE_COLOR,
                alpha=0.35 if cone else 0.6,
                edgecolor="#4a5366",
                hatch="//" if cone else None,
                zorder=1,
            )
        )
        if cone:
            ax.plot([x], [y], marker="^", color="#4a5366", zorder=2)
        ax.annotate(f"{j}: {label}, h {h:g} m", (x, y + r), ha="center", va="bottom", fontsize=8)
    ax.add_collection(
        LineCollection(
            [ctx.paths[:, i, :2] for i in range(ctx.paths.shape[1])],
            colors=ctx.colors,
            linewidths=1.2,
            zorder=3,
        )
    )
    ax.scatter(*ctx.paths[0, :, :2].T, c=ctx.colors, marker="o", s=18, label="start", zorder=4)
    ax.scatter(*ctx.paths[-1, :, :2].T, c=ctx.colors, marker="*", s=40, label="end", zorder=4)
    for _, pos, marker, color, label in ctx.events_by_type():
        ax.scatter(*pos[:, :2].T, marker=marker, c=color, s=60, label=label, zorder=5)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(
        f"{ctx.title}\ntop view (obstacles at their base radius){ctx.drawn.note()}; "
        f"{ctx.event_note()}",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def _plot_distance(ctx: _Context):
    from matplotlib.collections import LineCollection

    r = ctx.result
    ev_drones = np.array(sorted({e.drone for e in ctx.events}), dtype=np.intp)
    idx = np.union1d(ctx.drawn.idx, ev_drones)
    d_all = distance_to_goal(r, idx)  # (frames, len(idx))
    col = {int(i): k for k, i in enumerate(idx)}
    it = ctx.frame_idx
    fig = agg_figure(figsize=(10, 5.5))
    ax = fig.add_subplot()
    k_drawn = [col[int(i)] for i in ctx.drawn.idx]
    curves = [np.column_stack([it, d_all[it, k]]) for k in k_drawn]
    ax.add_collection(LineCollection(curves, colors=ctx.colors, linewidths=1.1))
    if ctx.drawn.idx.size <= 10:
        for c, name in zip(ctx.colors, ctx.names, strict=True):
            ax.plot([], [], color=c, label=name)
    for sel, _, marker, color, label in ctx.events_by_type():
        xs = np.array([e.iteration for e in sel])
        ys = np.array([d_all[min(e.iteration, ctx.frames - 1), col[e.drone]] for e in sel])
        ax.scatter(xs, ys, marker=marker, c=color, s=50, label=label, zorder=5)
    tol = r.scenario.stop.goal_tolerance
    ax.axhline(tol, color="#555555", ls=":", lw=1, label=f"goal tolerance {tol:g} m")
    ax.set_xlim(0, max(ctx.frames - 1, 1))
    # symlog: linear below the goal tolerance, logarithmic above, so that a follower a metre off
    # its slot is as visible as a leader 80 m from its goal
    ax.set_yscale("symlog", linthresh=tol)
    ax.set_ylim(0, max(float(d_all[it].max()) * 1.5, 2 * tol))
    ax.set_xlabel("iteration")
    ax.set_ylabel("distance to current goal [m] (symlog)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0)
    arrived = int(np.count_nonzero(r.reached))
    ax.set_title(
        f"{ctx.title}\ndistance to goal per drone{ctx.drawn.note('drones')}; "
        f"{arrived}/{ctx.n} arrived; {ctx.event_note()}",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def block_min(series: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Reduce ``series`` to at most ``k`` points by the minimum of consecutive blocks.

    Returns (x, y): x the index of each block's minimum, y the minimum, so the smallest value
    of the series is always among the points drawn.
    """
    n = series.size
    if n <= k:
        return np.arange(n), series
    size = int(np.ceil(n / k))
    pad = (-n) % size
    s = np.concatenate([series, np.full(pad, np.inf)]).reshape(-1, size)
    arg = np.argmin(s, axis=1)
    x = np.arange(s.shape[0]) * size + arg
    return x, s[np.arange(s.shape[0]), arg]


def _plot_separation(ctx: _Context, limit: float):
    from skyform.apf.metrics import separation_series

    fig = agg_figure(figsize=(10, 5.5))
    ax = fig.add_subplot()
    if ctx.n < 2:
        ax.text(0.5, 0.5, "one drone: no separation to show", ha="center", transform=ax.transAxes)
        ax.set_title(f"{ctx.title}\nminimum separation", fontsize=10)
        return fig
    sep = separation_series(ctx.result)
    x, y = block_min(sep, max(2, 2 * len(ctx.frame_idx)))
    ax.plot(x, y, color="#1f77b4", lw=1.3, label="smallest distance between two drones")
    ax.axhline(limit, color="#d62728", ls="--", lw=1.3, label=f"limit {limit:g} m")
    below = y < limit
    if below.any():
        ax.fill_between(x, y, limit, where=below, color="#d62728", alpha=0.3, label="below limit")
    k = int(np.argmin(sep))
    ax.scatter([k], [sep[k]], color="#000000", zorder=5, s=25)
    ax.annotate(
        f"min {sep[k]:.3g} m at iteration {k}",
        (k, sep[k]),
        textcoords="offset points",
        xytext=(8, 8),
        fontsize=8,
    )
    top = float(np.percentile(y, 95)) if y.size else limit
    ax.set_ylim(0, max(top, limit, float(sep[k])) * 1.25)
    ax.set_xlim(0, max(ctx.frames - 1, 1))
    ax.set_xlabel("iteration")
    ax.set_ylabel("minimum separation [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    n_below = int(np.count_nonzero(sep < limit))
    verdict = f"below the limit at {n_below} iterations" if n_below else "never below the limit"
    ax.set_title(
        f"{ctx.title}\nminimum separation over the plan's iterations (all drones): {verdict}",
        fontsize=10,
    )
    fig.tight_layout()
    return fig
