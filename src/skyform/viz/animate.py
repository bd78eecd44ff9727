"""An animated GIF (and an MP4 where ffmpeg is installed) of a show.

Frames come from the timed trajectory (:func:`skyform.flight.smooth.time_synchronous`): evenly
spaced in
time, at most ``max_frames`` of them; when the show is longer than ``max_frames / fps`` seconds
the animation plays faster than real time and its title says by how much. Each frame is drawn
once on matplotlib's Agg canvas and handed to every writer.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from skyform.core.timed import TimedShow
from skyform.geometry.motion import FAR
from skyform.io.atomic import atomic_path
from skyform.viz.common import agg_figure, drawn, obstacle_grid, obstacles_of, require, rgb, spread
from skyform.viz.frames import show_frames

SKY = "#05070d"
OBSTACLE_COLOR = "#6b7890"
MAX_HALOS = 500


def animation_times(duration: float, fps: float, max_frames: int) -> tuple[np.ndarray, float]:
    """Frame times [s] and the speed-up over real time.

    Real time needs ``duration * fps + 1`` frames; at most ``max_frames`` are drawn, evenly
    spaced over [0, duration]. The speed-up is 1 when every real-time frame fits.
    """
    if duration <= 0:
        return np.zeros(1), 1.0
    want = int(np.floor(duration * fps + 1e-9)) + 1
    k = max(2, min(want, int(max_frames)))
    t = np.linspace(0.0, duration, k) if k < want else np.arange(want) / fps
    speed = (t[1] - t[0]) * fps if k < want else 1.0
    return t, float(speed)


def animate_result(
    result,
    out: str | Path,
    *,
    fps: float = 10.0,
    max_frames: int = 150,
    max_drones: int = 3000,
    max_trails: int = 200,
    trail_s: float = 2.0,
    mp4: bool = True,
    show: TimedShow,
    progress: Callable[[int, int], None] | None = None,
    dpi: int = 80,
) -> list[Path]:
    """Write an animated GIF of ``result`` to ``out`` (and ``out`` with ``.mp4`` beside it
    when ``mp4`` and ffmpeg is installed).

    Parameters
    ----------
    result : PlanResult
    out : the GIF's file name (must end in ``.gif``)
    fps : frames per second of the animation
    max_frames : at most this many frames (bounds the time and the file size)
    max_drones : at most this many drones drawn (an even spread by index); the title says so
    max_trails : at most this many drones draw a trail
    trail_s : length of a trail [s of show time]
    show : the timed show (:func:`skyform.pipeline.time_plan` of ``result``)
    progress : called as ``progress(frames_done, frames_total)``

    Returns
    -------
    The files written: the GIF, then the MP4 if one was written.
    """
    require("matplotlib")
    require("PIL")
    from matplotlib import animation
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    out = Path(out)
    if out.suffix.lower() != ".gif":
        raise ValueError(f"{out}: the animation's file name must end in .gif")
    if fps <= 0 or max_frames < 2:
        raise ValueError("fps must be > 0 and max_frames >= 2")
    fr = show_frames(show)
    n = fr.n
    who = drawn(n, max_drones)
    trail_cols = spread(who.idx.size, max_trails)  # columns of the drawn drones with a trail
    t, speed = animation_times(fr.duration, fps, max_frames)
    pos = fr.sample(t, who.idx)
    colors = rgb([result.setup.colors[i] for i in who.idx])

    fig = agg_figure(figsize=(8, 6), facecolor=SKY)
    ax = fig.add_subplot(projection="3d", facecolor=SKY)
    obs = result.setup.obstacles
    moving = obs.moving
    # a moving solid is drawn where it stands at each frame's time (absent: not at all)
    off = np.stack([obs.offsets_at(float(tk)) for tk in t]) if moving.any() else None
    grids: list = []  # (obstacle, its surfaces' grids) of the moving solids
    for j, x, y, r, h, cone in obstacles_of(result):
        if moving[j]:
            grids.append((j, list(obstacle_grid(x, y, r, h, cone, sides=32))))
            continue
        for X, Y, Z in obstacle_grid(x, y, r, h, cone, sides=32):
            ax.plot_surface(X, Y, Z, color=OBSTACLE_COLOR, alpha=0.6, linewidth=0, shade=True)
    solids: list = []
    allp = pos.reshape(-1, 3)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    for j, x, y, r, h, _ in obstacles_of(result):
        if moving[j]:
            continue  # (a moving solid may pass far away; the drones set the view)
        lo = np.minimum(lo, [x - r, y - r, 0.0])
        hi = np.maximum(hi, [x + r, y + r, h])
    lo[2] = min(lo[2], 0.0)
    pad = 0.05 * max(float((hi - lo).max()), 1.0)
    lo, hi = lo - pad, hi + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo), zoom=1.2)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.95)
    ax.view_init(elev=25, azim=-60)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((0.08, 0.1, 0.15, 1.0))
        axis.label.set_color("#9aa4b8")
        axis.set_tick_params(colors="#9aa4b8", labelsize=7)
        axis._axinfo["grid"]["color"] = (0.25, 0.28, 0.35, 0.6)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_zlabel("Z [m]")
    size = float(np.clip(30.0 / np.sqrt(max(who.idx.size, 1)) * 6, 2.0, 30.0))
    lights = []
    if who.idx.size <= MAX_HALOS:  # a faint halo around each light; too costly for a crowd
        lights.append(
            ax.scatter(*pos[0].T, c=colors, s=size * 5, alpha=0.18, depthshade=False, lw=0)
        )
    lights.append(ax.scatter(*pos[0].T, c=colors, s=size, alpha=1.0, depthshade=False, lw=0))
    trail = Line3DCollection([], colors=colors[trail_cols], linewidths=1.0, alpha=0.55)
    ax.add_collection3d(trail, autolim=False)
    note = who.note("drones")
    fast = f", x{speed:.1f} speed" if speed > 1.001 else ""
    title = fig.suptitle("", color="#e6e9f0", fontsize=10)

    def draw(k: int) -> None:
        while solids:
            solids.pop().remove()
        for j, grid in grids:
            assert off is not None
            dx, dy = off[k, j]
            if abs(dx) >= FAR / 2:
                continue
            for X, Y, Z in grid:
                solids.append(ax.plot_surface(X + dx, Y + dy, Z, color=OBSTACLE_COLOR, alpha=0.6,
                                              linewidth=0, shade=True))  # fmt: skip
        p = pos[k]
        for art in lights:
            art._offsets3d = (p[:, 0], p[:, 1], p[:, 2])
        k0 = int(np.searchsorted(t, t[k] - trail_s))
        seg = pos[k0 : k + 1][:, trail_cols]
        trail.set_segments([seg[:, i] for i in range(seg.shape[1])] if k > k0 else [])
        title.set_text(f"{result.scenario.name}: t = {t[k]:.1f} / {fr.duration:.1f} s{fast}{note}")

    # matplotlib's stubs type fps as int; a float is valid (its own Animation.save passes
    # 1000 / interval), and converting would change the GIF's frame duration
    writers: list[tuple[animation.AbstractMovieWriter, Path]] = [
        (animation.PillowWriter(fps=fps), out)  # type: ignore[arg-type]
    ]
    mp4_path = out.with_suffix(".mp4")
    if mp4 and animation.writers.is_available("ffmpeg"):
        ffmpeg = animation.FFMpegWriter(fps=fps, codec="h264")  # type: ignore[arg-type]
        writers.append((ffmpeg, mp4_path))
    with contextlib.ExitStack() as stack:
        targets = [stack.enter_context(atomic_path(p)) for _, p in writers]
        for (w, _), tmp in zip(writers, targets, strict=True):
            stack.enter_context(w.saving(fig, str(tmp), dpi))
        for k in range(t.size):
            draw(k)
            for w, _ in writers:
                w.grab_frame(facecolor=SKY)
            if progress is not None:
                progress(k + 1, t.size)
    return [p for _, p in writers]
