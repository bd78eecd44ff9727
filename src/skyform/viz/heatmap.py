"""Heat maps of a sweep: one metric over two parameter axes, one panel per method (the ``viz``
extra). It draws the grids it is given (:func:`skyform.analysis.sweep.heatmap` computes them)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from skyform.io.atomic import atomic_path


def draw_heatmap(
    path: Path,
    title: str,
    axes: list[str],
    xs: list,
    ys: list,
    methods: list[str],
    grids: list[np.ndarray],
    label: str,
    unit_scale: bool,
) -> Path:
    """A PNG of one value per cell: x the first axis, y the second, one panel per method.

    Parameters
    ----------
    path : the PNG's file name (written atomically).
    title : the figure's title prefix; ``label`` names the value.
    axes : one or two axis names; ``xs`` and ``ys`` their values (``ys == [None]`` for one axis).
    methods : the panels; ``grids`` one (len(ys), len(xs)) array per method (nan: no value).
    unit_scale : the colour scale is 0..1 (fractions), else the values' own range.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, panels = plt.subplots(
        1,
        len(methods),
        figsize=(max(4.2, 3.0 + 0.8 * len(xs) * len(methods)), max(2.6, 1.6 + 0.55 * len(ys))),
        squeeze=False,
        constrained_layout=True,
    )
    finite = np.concatenate([g[np.isfinite(g)] for g in grids]) if grids else np.empty(0)
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if unit_scale:
        lo, hi = 0.0, 1.0  # fractions: the whole scale, so two sweeps' pictures compare
    elif lo == hi:
        lo, hi = lo - 0.5, hi + 0.5
    im = None
    for ax, m, grid in zip(panels[0], methods, grids, strict=True):
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", vmin=lo, vmax=hi)
        ax.set_xticks(range(len(xs)), [f"{x:g}" if not isinstance(x, bool) else str(x) for x in xs])
        ax.set_xlabel(axes[0])
        if len(axes) > 1:
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
            ax.set_ylabel(axes[1])
        else:
            ax.set_yticks([])
        ax.set_title(m, fontsize=9)
        for (j, i), v in np.ndenumerate(grid):
            if math.isfinite(v):
                txt = f"{v:.2f}" if abs(v) < 100 else f"{v:.0f}"
                shade = (v - lo) / (hi - lo)
                ax.text(i, j, txt, ha="center", va="center", fontsize=7,
                        color="black" if shade > 0.6 else "white")  # fmt: skip
    if im is not None:
        fig.colorbar(im, ax=list(panels[0]), shrink=0.9)
    fig.suptitle(f"{title}: {label}", fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return path
