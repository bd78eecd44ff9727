"""Formation shapes: each yields exactly the points it needs, (k, 3) [m], and optionally one colour
per point, (k, 3) uint8.

``plane`` names the plane a flat shape lies in: ``xz`` (vertical, facing the audience along -Y,
the default), ``yz`` (vertical, facing along -X) or ``xy`` (horizontal). Local coordinates (u, v)
map to (x, z), (y, z) or (x, y) around the shape's centre.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

MAX_IMAGE_SIDE = 160  # [px] an image or rendered text is resampled to at most this side
MAX_IMAGE_BYTES = 20 * 2**20
MAX_FONT_PX = 240  # [px] largest font size text is rendered at


class ShapeError(ValueError):
    """A shape that cannot yield its points: ``key`` is the formation key at fault."""

    def __init__(self, key: str, reason: str):
        self.key, self.reason = key, reason
        super().__init__(reason)


def in_plane(center, u: np.ndarray, v: np.ndarray, plane: str) -> np.ndarray:
    """Points centre + (u, v) in ``plane`` ("xz", "yz" or "xy"), (k, 3)."""
    c = np.asarray(center, dtype=np.float64)
    p = np.repeat(c[None, :], u.shape[0], axis=0)
    a, b = {"xz": (0, 2), "yz": (1, 2), "xy": (0, 1)}[plane]
    p[:, a] += u
    p[:, b] += v
    return p


def grid_points(center, count: int, spacing: float, columns: int, plane: str) -> np.ndarray:
    """``count`` points on a grid of ``columns`` columns, ``spacing`` apart, centred, row by row
    (the last row may be short; it is centred too)."""
    rows = math.ceil(count / columns)
    i = np.arange(count)
    r, c = i // columns, i % columns
    in_row = np.where(r == rows - 1, count - (rows - 1) * columns, columns)
    u = (c - (in_row - 1) / 2) * spacing
    v = ((rows - 1) / 2 - r) * spacing
    return in_plane(center, u.astype(np.float64), v.astype(np.float64), plane)


def ring_points(center, radius: float, count: int, plane: str) -> np.ndarray:
    """``count`` points evenly round a circle, the first at the top (or +Y for ``xy``)."""
    a = 2 * np.pi * np.arange(count) / count
    return in_plane(center, radius * np.sin(a), radius * np.cos(a), plane)


def sphere_points(center, radius: float, count: int) -> np.ndarray:
    """``count`` points spread evenly over a sphere (the Fibonacci lattice)."""
    i = np.arange(count) + 0.5
    z = 1 - 2 * i / count
    r = np.sqrt(np.maximum(0.0, 1 - z * z))
    phi = i * np.pi * (3 - math.sqrt(5))  # the golden angle
    unit = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    return np.asarray(center, dtype=np.float64) + radius * unit


def farthest_points(cand: np.ndarray, count: int) -> np.ndarray:
    """Indices of ``count`` of the candidate points (c, 2), spread evenly: greedy farthest-point
    sampling, starting from the candidate nearest their centroid (deterministic)."""
    c = cand.shape[0]
    first = int(np.argmin(((cand - cand.mean(axis=0)) ** 2).sum(axis=1)))
    chosen = np.empty(count, dtype=np.intp)
    chosen[0] = first
    d = ((cand - cand[first]) ** 2).sum(axis=1)
    for k in range(1, min(count, c)):
        j = int(np.argmax(d))
        chosen[k] = j
        np.minimum(d, ((cand - cand[j]) ** 2).sum(axis=1), out=d)
    return chosen


def _lit_pixels(rgba: np.ndarray, threshold: float):
    """(rows, cols) of the lit pixels and their colours: alpha >= 50 % and the brightest channel
    at least ``threshold`` of full."""
    alpha = rgba[..., 3] >= 128
    bright = rgba[..., :3].max(axis=-1) >= threshold * 255
    r, c = np.nonzero(alpha & bright)
    return r, c, rgba[r, c, :3]


def _resampled(img, max_side: int):
    w, h = img.size
    scale = min(1.0, max_side / max(w, h))
    if scale < 1.0:
        from PIL import Image

        img = img.resize((max(1, round(w * scale)), max(1, round(h * scale))), Image.Resampling.BOX)
    return img


def _pick(r, c, colors, count, width_m, width_px, center, plane, key, what):
    if r.size < count:
        raise ShapeError(
            key, f"{what} has {r.size} lit pixels at this resolution, fewer than the {count} "
            "points asked for (use a larger or bolder picture, or fewer points)"
        )  # fmt: skip
    px = width_m / width_px  # [m per pixel]
    cand = np.stack([c.astype(np.float64), -r.astype(np.float64)], axis=1)
    pick = farthest_points(cand, count)
    cu = (c.min() + c.max()) / 2
    cv = (r.min() + r.max()) / 2
    u = (c[pick] - cu) * px
    v = (cv - r[pick]) * px
    return in_plane(center, u, v, plane), colors[pick].astype(np.uint8)


def image_points(path: Path, center, width: float, count: int, plane: str, threshold: float):
    """``count`` points sampled from the lit pixels of a PNG (or any image pillow reads), scaled
    so that the picture is ``width`` metres wide, with the pixels' colours."""
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError:  # pragma: no cover - pillow is in the viz and test extras
        raise ShapeError(
            "file", "the image shape needs pillow (pip install 'skyform[viz]')"
        ) from None
    try:
        if path.stat().st_size > MAX_IMAGE_BYTES:
            raise ShapeError("file", f"{path.name}: larger than {MAX_IMAGE_BYTES // 2**20} MiB")
        Image.MAX_IMAGE_PIXELS = 50_000_000
        with Image.open(path) as im:
            im.load()
            width_px = im.size[0]
            img = _resampled(im.convert("RGBA"), MAX_IMAGE_SIDE)
    except ShapeError:
        raise
    except (OSError, UnidentifiedImageError, ValueError, Image.DecompressionBombError) as e:
        raise ShapeError("file", f"{path.name}: cannot be read as an image ({e})") from None
    rgba = np.asarray(img)
    r, c, colors = _lit_pixels(rgba, threshold)
    del width_px
    return _pick(r, c, colors, count, width, rgba.shape[1], center, plane, "file", "the image")


def text_points(text: str, center, height: float, count: int, plane: str) -> np.ndarray:
    """``count`` points spread over ``text`` rendered in pillow's default font, the lettering
    ``height`` metres tall (from the top of the tallest letter to the bottom of the lowest)."""
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError:  # pragma: no cover
        raise ShapeError(
            "text", "the text shape needs pillow (pip install 'skyform[viz]')"
        ) from None
    size = 48
    for _ in range(2):  # at 48 px, then larger if that gives fewer than 4 pixels per point
        try:
            font = ImageFont.load_default(size=size)
        except TypeError:  # pillow < 10.1: the fixed bitmap font
            font = ImageFont.load_default()
        probe = ImageDraw.Draw(Image.new("L", (1, 1)))
        left, top, right, bottom = probe.textbbox((0, 0), text, font=font)
        # ints at run time (pillow's stubs say float); Image.new takes ints only
        w, h = max(1, int(right - left)), max(1, int(bottom - top))
        img = Image.new("L", (w + 4, h + 4), 0)
        ImageDraw.Draw(img).text((2 - left, 2 - top), text, fill=255, font=font)
        a = np.asarray(img)
        r, c = np.nonzero(a >= 128)
        if r.size >= 4 * count or r.size == 0:
            break
        size = min(MAX_FONT_PX, math.ceil(size * math.sqrt(4 * count / r.size)))
    if r.size == 0:
        raise ShapeError("text", f"{text!r} renders to no lit pixels (only spaces?)")
    ink_h = r.max() - r.min() + 1
    width_m = height * a.shape[1] / ink_h
    colors = np.full((r.size, 3), 255, dtype=np.uint8)
    pts, _ = _pick(r, c, colors, count, width_m, a.shape[1], center, plane, "text", "the text")
    return pts


def csv_points(path: Path, offset, scale: float, max_rows: int):
    """Points from a CSV file of x, y, z and optional r, g, b columns (a header line is allowed),
    scaled by ``scale`` and shifted by ``offset``. Colours are 0..255."""
    try:
        if path.stat().st_size > 20 * 2**20:
            raise ShapeError("file", f"{path.name}: larger than 20 MiB")
        text = path.read_text("utf-8")
    except ShapeError:
        raise
    except (OSError, UnicodeDecodeError) as e:
        raise ShapeError("file", f"{path.name}: cannot be read ({e})") from None
    rows = [row for row in csv.reader(io.StringIO(text)) if row and any(x.strip() for x in row)]
    if rows:
        try:
            float(rows[0][0])
        except ValueError:
            rows = rows[1:]  # a header
    if not rows:
        raise ShapeError("file", f"{path.name}: no points")
    if len(rows) > max_rows:
        raise ShapeError("file", f"{path.name}: {len(rows)} points, more than {max_rows}")
    width = len(rows[0])
    if width not in (3, 6):
        raise ShapeError("file", f"{path.name}: line 1 has {width} columns, expected x,y,z[,r,g,b]")
    try:
        data = np.array([[float(x) for x in row] for row in rows], dtype=np.float64)
    except ValueError as e:
        raise ShapeError("file", f"{path.name}: not a number ({e})") from None
    except Exception:  # ragged rows
        data = None
    if data is None or data.ndim != 2 or data.shape[1] != width:
        raise ShapeError("file", f"{path.name}: every line needs the same {width} columns")
    if not np.isfinite(data).all():
        raise ShapeError("file", f"{path.name}: a coordinate is not finite")
    pts = np.asarray(offset, dtype=np.float64) + scale * data[:, :3]
    colors = None
    if width == 6:
        rgb = data[:, 3:]
        if (rgb < 0).any() or (rgb > 255).any():
            raise ShapeError("file", f"{path.name}: colours must be 0..255")
        colors = np.round(rgb).astype(np.uint8)
    return pts, colors
