"""Straight legs with one common progress: the pairs that come closer than a threshold, exactly."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import KDTree

from skyform.core.curve import closest_approach


def progress_slices(a: np.ndarray, b: np.ndarray, thr: float):
    """The candidate slices of straight motions ``a -> b`` with one common progress: the legs
    ``b - a``, the longest leg's length D and the progress values at which to look, K + 1 evenly
    spaced with K = ceil(D / thr) (within 1 / (2K) of one a pair moves by at most D / K
    relative to it)."""
    d = b - a
    longest = float(np.linalg.norm(d, axis=1).max())
    k = max(1, math.ceil(longest / max(thr, 1e-9)))
    return d, longest, np.linspace(0.0, 1.0, k + 1)


def common_leg_conflicts(a: np.ndarray, b: np.ndarray, thr: float) -> np.ndarray:
    """(p, 2) pairs i < j whose straight motions ``a -> b`` (n, k) flown with one common
    progress ``sigma(t)`` (every drone at ``a + sigma (b - a)``) come closer than ``thr``.

    With a common sigma the pair's relative position is linear in sigma, so its closest approach
    is exact. Candidates: a k-d tree of the positions at K + 1 evenly spaced sigma values with
    radius ``thr + D / K`` (D the longest leg: within 1 / (2K) of a sample a pair moves by at most
    D / K relative to it); never an n x n matrix."""
    n = a.shape[0]
    if n < 2:
        return np.empty((0, 2), dtype=np.intp)
    d, longest, sigmas = progress_slices(a, b, thr)
    k = sigmas.size - 1
    found = []
    for sg in sigmas:
        pr = KDTree(a + sg * d).query_pairs(thr + longest / k, output_type="ndarray")
        pr = pr.reshape(-1, 2)
        if pr.size:
            # each tree's candidates are judged at once (exact) and only conflicts are kept:
            # the same pairs as judging the union, without holding every candidate of every tree
            i, j = pr[:, 0], pr[:, 1]
            pr = pr[closest_approach(a[i] - a[j], b[i] - b[j]) < thr]
        if pr.size:
            # one key per pair (i n + j: sorted like the rows), deduplicated at the end
            found.append(pr[:, 0].astype(np.int64) * n + pr[:, 1])
    if not found:
        return np.empty((0, 2), dtype=np.intp)
    key = np.unique(np.concatenate(found))
    return np.stack([key // n, key % n], axis=1).astype(np.intp)
