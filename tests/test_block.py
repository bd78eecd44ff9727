"""The block flight (skyform.flight.block): a formation flown as one body, only the drones near a
solid stepping aside. Facts checked against hand-computed positions and independent
recomputations (exact clearance, gaps at every frame, the continuous-time show check)."""

from types import SimpleNamespace

import numpy as np
import pytest

from skyform.core.params import Params
from skyform.flight.block import (
    CLEAR_MARGIN,
    PAIR_MARGIN,
    as_block,
    block_frames,
    time_block,
)
from skyform.flight.retime import time_grouped
from skyform.geometry.obstacles import Cylinder, ObstacleArrays, clearance
from skyform.safety.check import check_show
from skyform.scenario.model import Limits

LIM = Limits()
T = np.array([60.0, 0.0, 0.0])


def _line(n=10, z=20.0, x=0.0):
    ys = np.arange(n) * 3.2 - 14.4
    return np.stack([np.full(n, x), ys, np.full(n, z)], axis=1)


def _one_cylinder():
    # centre 30 m ahead, 0.5 m left of the line's middle; radius 2.5 m
    return ObstacleArrays.of([Cylinder(30.0, 0.5, 2.5, 50.0)])


def test_far_drones_fly_straight_and_near_ones_step_aside_by_hand():
    s = _line()
    q = block_frames(s, s + T, _one_cylinder(), LIM)
    assert not isinstance(q, str)
    u = np.linspace(0.0, 1.0, q.shape[0])
    straight = s[None] + u[:, None, None] * T[None]
    np.testing.assert_array_equal(q[0], s)
    np.testing.assert_array_equal(q[-1], s + T)
    # by hand: the requirement is 2.5 + min_clearance 0.2 + CLEAR_MARGIN 0.2 = 2.9 m from the
    # axis, so alongside it the drone at 1.6 m goes to 0.5 + 2.9 = 3.4 m, the one at -1.6 m to
    # 0.5 - 2.9 = -2.4 m, the one at 4.8 m to 3.4 + 2.2 = 5.6 m (the gap D = 2 + 0.2); the one
    # at -4.8 m keeps 2.4 m from -2.4 and does not move, nor does anyone farther out
    ys = s[:, 1]
    re = 2.5 + LIM.min_clearance + CLEAR_MARGIN
    d = LIM.min_distance + PAIR_MARGIN
    assert re == pytest.approx(2.9) and d == pytest.approx(2.2)
    mid = int(np.argmin(np.abs(q[:, 0, 0] - 30.0)))
    got = dict(zip(np.round(ys, 1), q[mid, :, 1], strict=True))
    assert got[1.6] == pytest.approx(0.5 + re)
    assert got[-1.6] == pytest.approx(0.5 - re)
    assert got[4.8] == pytest.approx(0.5 + re + d)
    far = np.abs(ys - 0.5) > 5.0
    far[np.isclose(ys, 4.8)] = False
    np.testing.assert_allclose(q[:, far], straight[:, far], atol=1e-12)
    # the along position and the height of every drone are the rigid ones
    np.testing.assert_allclose(q[..., 0], straight[..., 0], atol=1e-12)
    np.testing.assert_allclose(q[..., 2], straight[..., 2], atol=1e-12)


def test_every_frame_keeps_the_gaps_and_the_clearance_exactly():
    s = np.concatenate([_line(z=20.0), _line(z=23.2), _line(z=20.0, x=-3.2)])
    obs = _one_cylinder()
    q = block_frames(s, s + T, obs, LIM)
    assert not isinstance(q, str)
    # an independent recomputation: the exact clearance of every frame
    c = clearance(q.reshape(-1, 3), obs).min()
    assert c >= LIM.min_clearance + CLEAR_MARGIN - 1e-9
    # within each line the drones keep their order and D across, at every frame
    for k in range(3):
        y = q[:, 10 * k : 10 * k + 10, 1]
        assert np.diff(y, axis=1).min() >= LIM.min_distance + PAIR_MARGIN - 1e-9


def test_the_timed_block_passes_the_continuous_time_check():
    s = np.concatenate([_line(z=20.0), _line(z=23.2), _line(z=20.0, x=-3.2)])
    obs = _one_cylinder()
    n = s.shape[0]
    setup = SimpleNamespace(
        starts=s, goals=s + T, obstacles=obs, names=tuple(f"d{i}" for i in range(n)),
        colors=("#ffffff",) * n, leader_of=np.r_[-1, np.zeros(n - 1, np.intp)],
    )  # fmt: skip
    res = SimpleNamespace(setup=setup, trajectory=s[None], params=Params())
    out = time_block(res, LIM)
    assert not isinstance(out, str)
    show, _ = out
    rep = check_show(show, obs, LIM)
    assert rep.safe and rep.total_violations == 0
    np.testing.assert_allclose(show.positions[0], s, atol=1e-9)
    np.testing.assert_allclose(show.positions[-1], s + T, atol=1e-9)
    assert show.info["method"] == "block"
    # a drone that does not step aside stays on its straight line in the timed show too
    far = int(np.argmin(s[:10, 1]))
    rel = show.positions[:, far] - s[far]
    np.testing.assert_allclose(rel[:, 1:], 0.0, atol=1e-9)
    # the same result through time_grouped, above its drone count
    via = time_grouped(res, LIM, max_drones=5, block=True)
    assert via.info["method"] == "block"
    assert via.duration == show.duration


def test_what_is_not_a_block_says_why():
    s = _line()
    obs = _one_cylinder()
    g = s + T
    g[3] += [0.0, 0.0, 1.0]  # one drone climbs: not one translation
    assert isinstance(block_frames(s, g, obs, LIM), str)
    assert isinstance(block_frames(s, s + np.array([0.0, 0.0, 30.0]), obs, LIM), str)  # vertical
    tight = s.copy()
    tight[1, 1] = tight[0, 1] + 2.1  # closer than D across
    assert isinstance(as_block(tight, tight + T, LIM.min_distance), str)
    near = ObstacleArrays.of([Cylinder(3.0, -1.6, 2.5, 50.0)])  # 0.5 m ahead of a drone
    assert isinstance(block_frames(s, s + T, near, LIM), str)
