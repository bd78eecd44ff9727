"""The flown curve between timed samples: a cubic spline, and bounds over each of its pieces.

A :class:`~skyform.core.timed.TimedShow` holds positions at sample times. What a drone flies between
two samples is the **C2 cubic spline through the samples with zero velocity at the first and the
last sample** (every show starts and ends hovering). The same piecewise cubic is what the
``.skyc`` export writes as Bézier segments, and what the safety check judges, so the three agree
by construction.

On a piece from sample ``a`` to sample ``b`` (duration ``h``) a drone's curve is the cubic
Hermite polynomial of its positions ``p_a, p_b`` and velocities ``v_a, v_b``; as a Bézier curve its
control points are ``p_a, p_a + v_a h / 3, p_b - v_b h / 3, p_b``. From those this module gives

- the velocity's Bézier control points (the velocity is a quadratic, so its norm is bounded by the
  largest norm of its three control points: the convex-hull property);
- the acceleration at both ends (the acceleration of a cubic is linear in time, so its largest
  norm on the piece is at one of the ends: exact);
- the largest deviation from the straight chord ``p_a -> p_b``, at most ``h^2 / 8 * max |a|``.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable
from scipy.linalg import solve_banded
from scipy.ndimage import gaussian_filter1d

# Columns per banded solve, and numbers per solve at most (bound the temporary memory of the
# spline for big shows: each column is solved alone, so the chunking does not change a result).
_SOLVE_COLUMNS = 60_000
_SOLVE_POINTS = 4_000_000


@register_jitable
def next_index(k: int, spare: float, rate: float, end: int) -> int:
    """The next index a Lipschitz search tests after ``k``: the distance at ``k`` exceeds what
    is needed by ``spare`` >= 0 [m] and changes by at most ``rate`` [m] per index, so no index
    before ``k + 1 + floor(spare / rate)`` can fall short; ``end`` when that is at or beyond it
    (also for ``rate`` <= 0). The quotient is compared before it becomes an integer, so a tiny
    ``rate`` never overflows; a NaN ``spare`` steps by one (nothing is skipped on it)."""
    if spare != spare:
        return k + 1
    if not spare < (end - k) * rate:
        return end
    return k + 1 + int(spare / rate)


CHUNK_POINTS = 1_000_000  # points per chunk when scanning frames (bounds temporary memory)


def spline_velocities(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Velocities at the samples of the clamped C2 cubic spline through them [m/s].

    Parameters
    ----------
    times : (k,) strictly increasing [s]
    positions : (k, n, 3) [m]

    Returns
    -------
    (k, n, 3) float64 [m/s]; zero at the first and the last sample.

    Notes
    -----
    With slopes ``v_i`` and ``h_i = t_{i+1} - t_i``, second-derivative continuity at an interior
    sample is ``v_{i-1}/h_{i-1} + 2 (1/h_{i-1} + 1/h_i) v_i + v_{i+1}/h_i
    = 3 (d_{i-1}/h_{i-1}^2 + d_i/h_i^2)`` with ``d_i = p_{i+1} - p_i``; a tridiagonal system.
    """
    t = np.asarray(times, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    k = t.shape[0]
    v = np.zeros_like(p)
    if k < 3:
        return v
    h = np.diff(t)
    inv = 1.0 / h
    m = k - 2  # unknowns v_1 .. v_{k-2}
    ab = np.zeros((3, m))
    ab[0, 1:] = inv[1:-1]  # super-diagonal: coefficient of v_{i+1} in row i
    ab[1, :] = 2.0 * (inv[:-1] + inv[1:])
    ab[2, :-1] = inv[1:-1]  # sub-diagonal: coefficient of v_{i-1} in row i
    flat = p.reshape(k, -1)
    out = v.reshape(k, -1)
    w0 = (3.0 * inv[:-1] ** 2)[:, None]
    w1 = (3.0 * inv[1:] ** 2)[:, None]
    per = max(16, min(_SOLVE_COLUMNS, _SOLVE_POINTS // k))
    for c0 in range(0, flat.shape[1], per):
        cols = flat[:, c0 : c0 + per]
        d = np.diff(cols, axis=0)
        rhs = w0 * d[:-1] + w1 * d[1:]
        out[1:-1, c0 : c0 + per] = solve_banded(
            (1, 1), ab, rhs, overwrite_b=True, check_finite=False
        )
    return v


@register_jitable
def hermite(pa, pb, va, vb, h, u):
    """Position on the cubic piece at parameter ``u`` in [0, 1] (broadcasting) [m]; plain numpy
    from Python, and callable from compiled code (numba's ``register_jitable``)."""
    u2 = u * u
    u3 = u2 * u
    return (
        (2 * u3 - 3 * u2 + 1) * pa
        + (u3 - 2 * u2 + u) * h * va
        + (-2 * u3 + 3 * u2) * pb
        + (u3 - u2) * h * vb
    )


def hermite_velocity(pa, pb, va, vb, h, u):
    """Velocity on the cubic piece at parameter ``u`` [m/s]."""
    u2 = u * u
    return (
        (6 * u2 - 6 * u) * pa / h
        + (3 * u2 - 4 * u + 1) * va
        + (-6 * u2 + 6 * u) * pb / h
        + (3 * u2 - 2 * u) * vb
    )


def bezier_controls(pa, pb, va, vb, h):
    """The two inner Bézier control points of the piece [m]."""
    return pa + va * (h / 3.0), pb - vb * (h / 3.0)


def velocity_controls(pa, pb, va, vb, h):
    """The three Bézier control points of the (quadratic) velocity on the piece [m/s]."""
    return va, 3.0 * (pb - pa) / h - va - vb, vb


def end_accelerations(pa, pb, va, vb, h):
    """Acceleration at the start and the end of the piece [m/s^2] (exact extremes of |a|)."""
    d = (pb - pa) / (h * h)
    a0 = 6.0 * d - (4.0 * va + 2.0 * vb) / h
    a1 = -6.0 * d + (2.0 * va + 4.0 * vb) / h
    return a0, a1


def norm(a: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis."""
    return np.sqrt(np.einsum("...i,...i->...", a, a))


def segment_bounds(pa, pb, va, vb, h):
    """Bounds of one piece per drone: (speed_xy, speed_z, |a|, z_max, z_min).

    ``speed_xy`` and ``speed_z`` are upper bounds (convex hull of the velocity's control points),
    ``|a|`` is exact (largest of the end accelerations), ``z_max`` / ``z_min`` are bounds from the
    position's control points. Shapes: inputs (..., 3), outputs (...).
    """
    c0, c1, c2 = velocity_controls(pa, pb, va, vb, h)
    sxy = np.maximum(
        np.maximum(np.hypot(c0[..., 0], c0[..., 1]), np.hypot(c1[..., 0], c1[..., 1])),
        np.hypot(c2[..., 0], c2[..., 1]),
    )
    sz = np.maximum(np.maximum(np.abs(c0[..., 2]), np.abs(c1[..., 2])), np.abs(c2[..., 2]))
    a0, a1 = end_accelerations(pa, pb, va, vb, h)
    acc = np.maximum(norm(a0), norm(a1))
    b1, b2 = bezier_controls(pa, pb, va, vb, h)
    zs = np.stack([pa[..., 2], b1[..., 2], b2[..., 2], pb[..., 2]])
    return sxy, sz, acc, zs.max(axis=0), zs.min(axis=0)


def closest_approach(ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """Closest approach to 0 of the straight motions ``ra -> rb`` (relative positions of two
    drones at the two ends of a shared interval; (..., 3) -> (...)): the continuous-time minimum
    distance of a pair moving linearly together."""
    d = rb - ra
    dd = np.einsum("...i,...i->...", d, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dd > 0, -np.einsum("...i,...i->...", ra, d) / np.where(dd > 0, dd, 1.0), 0.0)
    u = np.clip(u, 0.0, 1.0)
    return norm(ra + u[..., None] * d)


def across_bound(ra: np.ndarray, rb: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Lower bound (...) of ``|r(u)|`` over u in [0, 1] for the relative motion
    ``r(u) = c(u) + u (1 - u) (a + u b)``, ``c(u) = (1 - u) ra + u rb`` its chord ((..., 3)
    each), exact across the deviation's main direction ``w = a / |a|`` (``b / |b|`` if a = 0):
    the parts of ``r`` across w are ``c_perp(u) + u^2 (1 - u) b_perp``, so
    ``|r(u)| >= min |c_perp| - 4/27 |b_perp|`` (``max u^2 (1 - u) = 4/27``), ``c_perp`` a linear
    motion (:func:`closest_approach`). A pair whose relative acceleration points across the
    offset between them (one drone above the other, both flying in side by side) keeps its exact
    distance, where ``|c| - max |deviation|`` would lose the deviation. The chord alone when
    a = b = 0."""
    na, nb = norm(a), norm(b)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where((na > 0)[..., None], a / np.where(na > 0, na, 1.0)[..., None],
                     np.where((nb > 0)[..., None], b / np.where(nb > 0, nb, 1.0)[..., None],
                              0.0))  # fmt: skip

    def across(x):
        return x - np.einsum("...i,...i->...", x, w)[..., None] * w

    return closest_approach(across(ra), across(rb)) - 4.0 / 27.0 * norm(across(b))


def hermite_across_bound(pa, pb, va, vb, h) -> np.ndarray:
    """:func:`across_bound` of the cubic Hermite pieces (relative positions ``pa, pb`` and
    velocities ``va, vb`` at the ends, duration ``h``): the Hermite curve minus its chord is
    ``u (1 - u) (a + u b)`` with ``a = pa - pb + h va`` and ``b = 2 (pb - pa) - h (va + vb)``
    (b = 0 for a quadratic piece)."""
    a = pa - pb + h * va
    b = 2.0 * (pb - pa) - h * (va + vb)
    return across_bound(pa, pb, a, b)


# --- 1. smoothing with a re-check ------------------------------------------------------------


def gaussian_frames(raw: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 with odd reflection at both ends, so that a straight
    line stays straight and the first and last frame stay where they are."""
    f = raw.shape[0]
    pad = min(math.ceil(4 * sigma), f - 1)
    head = 2 * raw[0] - raw[pad:0:-1]
    tail = 2 * raw[-1] - raw[-2 : -pad - 2 : -1]
    padded = np.concatenate([head, raw, tail], axis=0)
    del head, tail
    out = gaussian_filter1d(padded, sigma, axis=0, mode="nearest", truncate=4.0)
    del padded
    out = out[pad : pad + f]
    out[0], out[-1] = raw[0], raw[-1]
    return out


def frame_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(F, n) distances |a - b| frame by frame, in chunks (no full-size temporary)."""
    out = np.empty(a.shape[:2])
    per = max(1, CHUNK_POINTS // max(1, a.shape[1]))
    for f0 in range(0, a.shape[0], per):
        out[f0 : f0 + per] = norm(a[f0 : f0 + per] - b[f0 : f0 + per])
    return out
