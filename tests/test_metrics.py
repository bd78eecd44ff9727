"""Oscillation by hand, and the pruned whole-trajectory scans against brute force."""

import itertools
import math

import numpy as np
import pytest
from scipy.spatial import KDTree

from skyform import Cone, Cylinder, clearance
from skyform.apf import metrics as M
from skyform.geometry.obstacles import ObstacleArrays


def test_oscillation_by_hand():
    s3 = math.sqrt(3) / 2
    paths = np.array(
        [
            # back and forth on x: three reversals of 180 degrees
            [[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0]],
            # zig-zag at +-45 degrees: turns of exactly 90 degrees are not reversals
            [[0, 0, 0], [1, 1, 0], [2, 0, 0], [3, 1, 0], [4, 0, 0]],
            # a triangle with a pause (no heading) in the middle: two turns of 120 degrees
            [[0, 0, 0], [1, 0, 0], [1, 0, 0], [0.5, s3, 0], [0, 0, 0]],
            # straight and level
            [[0, 0, 5], [1, 0, 5], [2, 0, 5], [3, 0, 5], [4, 0, 5]],
            # a gentle zig-zag: slopes +-1/2, turns of 2 atan(1/2)
            [[0, 0, 0], [1, 0.5, 0], [2, 0, 0], [3, 0.5, 0], [4, 0, 0]],
        ],
        dtype=float,
    ).transpose(1, 0, 2)  # (frames, drones, 3)
    rev, turn = M.oscillation(paths)
    np.testing.assert_array_equal(rev, [3, 0, 2, 0, 0])
    np.testing.assert_allclose(
        turn, [3 * math.pi, 3 * math.pi / 2, 4 * math.pi / 3, 0, 6 * math.atan(0.5)], atol=1e-12
    )


def test_oscillation_chunks_agree(monkeypatch):
    rng = np.random.default_rng(2)
    traj = np.cumsum(rng.normal(size=(40, 7, 3)), axis=0)
    traj[10:14, 3] = traj[10, 3]  # a pause
    want = M.oscillation(traj)
    monkeypatch.setattr(M, "_CHUNK_POINTS", 50)  # one drone per chunk
    got = M.oscillation(traj)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_allclose(got[1], want[1], rtol=1e-12)


def test_oscillation_against_a_plain_loop():
    rng = np.random.default_rng(4)
    steps = rng.normal(size=(60, 9, 3))
    steps[rng.random((60, 9)) < 0.3] = 0.0  # pauses, some of several steps
    traj = np.concatenate([np.zeros((1, 9, 3)), np.cumsum(steps, axis=0)])
    rev, turn = M.oscillation(traj)
    for i in range(9):
        moves = [s for s in np.diff(traj[:, i], axis=0) if np.linalg.norm(s) > 1e-9]
        r = t = 0
        for a, b in itertools.pairwise(moves):
            cos = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
            r += cos < 0
            t += math.acos(min(1.0, max(-1.0, cos)))
        assert rev[i] == r
        assert turn[i] == pytest.approx(t, abs=1e-9)


OBS = ObstacleArrays.of([Cylinder(0, 0, 2, 6), Cone(9, 3, 3, 9), Cylinder(-8, 6, 1, 20)])


def walk(seed, frames=300, n=30, z=(0, 12)):
    rng = np.random.default_rng(seed)
    start = rng.uniform([-12, -8, z[0]], [14, 12, z[1]], size=(n, 3))
    steps = rng.normal(size=(frames - 1, n, 3))
    steps *= 0.1 / np.linalg.norm(steps, axis=-1, keepdims=True)
    return np.concatenate([start[None], start + np.cumsum(steps, axis=0)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_min_clearance_pruned_equals_brute_force(monkeypatch, seed):
    monkeypatch.setattr(M, "_CHUNK_POINTS", 100)  # force the pruned path
    traj = walk(seed)  # drones wander through the solids too (negative clearance)
    want = float(clearance(traj.reshape(-1, 3), OBS).min())
    assert M.min_clearance(traj, OBS) == pytest.approx(want, abs=1e-12)
    # high above every top, but one drone dips beside the first cylinder on a frame that no
    # sample and no window start lands on
    traj = walk(seed, z=(26, 34))
    traj[137, 5] = [2.3, 0.0, 3.0]
    assert M.min_clearance(traj, OBS) == pytest.approx(0.3, abs=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_min_pair_distance_equals_brute_force(seed):
    traj = walk(seed)
    traj[201, 7] = traj[201, 8] + [0.05, 0.02, 0.0]  # a near miss on one frame only
    want = min(KDTree(f).query(f, k=2)[0][:, 1].min() for f in traj)
    assert M.min_pair_distance(traj) == pytest.approx(want, abs=1e-12)
    assert want == pytest.approx(math.hypot(0.05, 0.02), abs=1e-12)
