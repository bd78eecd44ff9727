"""Assignment of drones to the points of the next formation (the CAPT cost).

The assignment minimises the sum of squared distances between each drone's position and its
point, which is the cost for which synchronised straight-line transitions are provably
collision-free when starts and goals are far enough apart (Turpin, Michael and Kumar, CAPT).

Speed (docs/method.md, "Shows: assignment"): the dense cost matrix is reduced (row minima, then
column minima subtracted; neither changes the optimum) and held as float32 above
:data:`FLOAT32_ABOVE` drones, then solved by lapx's Jonker-Volgenant ``lapjv`` when installed
(its ``lapjvh``,
measured faster, ``benchmarks/assignment.py``) or scipy's ``linear_sum_assignment``.
"""

from __future__ import annotations

import time

import numpy as np

FLOAT32_ABOVE = 2000  # drones; below this the matrix is small and float64 costs nothing


def cost_matrix(
    starts: np.ndarray, goals: np.ndarray, dtype=np.float64, reduce: bool = True
) -> np.ndarray:
    """(n, k) squared distances; ``reduce``: every row and every column has a zero minimum."""
    a = np.asarray(starts, dtype=np.float64)
    b = np.asarray(goals, dtype=np.float64)
    # centre both sets on the same point: |a|^2 + |b|^2 - 2 a.b loses less precision
    c0 = 0.5 * (a.mean(axis=0) + b.mean(axis=0)) if a.size and b.size else np.zeros(3)
    a = a - c0
    b = b - c0
    c = np.empty((a.shape[0], b.shape[0]), dtype=dtype)
    np.matmul(a.astype(dtype), b.T.astype(dtype), out=c)
    c *= -2
    c += (a * a).sum(axis=1).astype(dtype)[:, None]
    c += (b * b).sum(axis=1).astype(dtype)[None, :]
    np.maximum(c, 0, out=c)
    if not reduce:
        return c
    if c.shape[0] <= c.shape[1]:
        c -= c.min(axis=1, keepdims=True)
    if c.shape[1] <= c.shape[0]:
        c -= c.min(axis=0, keepdims=True)
    return c


def _solve_lapx(c: np.ndarray) -> np.ndarray:
    import lap

    # lapjvh: lapx's JV variant, the fastest of lapjv/lapjvc/lapjvs/lapjvh measured on
    # grid -> point cloud instances (benchmarks/assignment.py, docs/method.md)
    rows, cols = lap.lapjvh(c, extend_cost=c.shape[0] != c.shape[1], return_cost=False)
    x = np.full(c.shape[0], -1, dtype=np.intp)
    x[np.asarray(rows, dtype=np.intp)] = np.asarray(cols, dtype=np.intp)
    return x


def _solve_scipy(c: np.ndarray) -> np.ndarray:
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(c)
    x = np.full(c.shape[0], -1, dtype=np.intp)
    x[rows] = cols
    return x


def available_solvers() -> list[str]:
    out = ["scipy"]
    try:
        import lap  # noqa: F401

        out.insert(0, "lapx")
    except ImportError:
        pass
    return out


def assign(
    starts: np.ndarray, goals: np.ndarray, solver: str | None = None, info: dict | None = None
) -> np.ndarray:
    """For each drone, the index of its point in ``goals``, or -1 (more drones than points).

    Minimises sum |starts[i] - goals[x[i]]|^2 over one-to-one assignments; with n drones and
    k <= n points, exactly k drones get a point.

    Parameters
    ----------
    starts : (n, 3) [m]
    goals : (k, 3) [m], k <= n
    solver : "lapx", "scipy" or None (the fastest installed: lapx, else scipy)
    info : dict, optional
        Filled with ``solver`` and ``seconds``.
    """
    n, k = len(starts), len(goals)
    if k > n:
        raise ValueError(f"{k} points for {n} drones")
    t0 = time.perf_counter()
    if k == 0:
        x = np.full(n, -1, dtype=np.intp)
        name = "none"
    else:
        name = solver or available_solvers()[0]
        dtype = np.float32 if n > FLOAT32_ABOVE else np.float64
        # scipy's solver gains much from the reduction (94 -> 11 s at n = 5000); lapjvh does
        # its own column reduction and is faster on the plain matrix (4.3 vs 6.6 s)
        c = cost_matrix(starts, goals, dtype, reduce=name != "lapx")
        if name == "lapx":
            x = _solve_lapx(c)
        elif name == "scipy":
            x = _solve_scipy(c)
        else:
            raise ValueError(f"unknown solver {name!r} (allowed: lapx, scipy)")
        del c
    if info is not None:
        info.update(solver=name, seconds=round(time.perf_counter() - t0, 4))
    return x
