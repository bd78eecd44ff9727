"""Time-indexed shortcutting: shorter paths, never closer than the limits where there was room,
never worse than the plan elsewhere (continuous time), never through a solid."""

from __future__ import annotations

import numpy as np

from flight_helpers import hand_result, line, segment_min, three_passing
from skyform.flight.shortcut import shortcut
from skyform.geometry.obstacles import Cylinder, ObstacleArrays, clearance


def _length(p):
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def test_a_zig_zag_becomes_its_chord():
    # one drone alone jittering 0.3 m sideways along a 20 m line: nothing is in the way, so
    # the whole path becomes the straight line, evenly in frames
    frames = 201
    p = line([0, 0, 10], [20, 0, 10], frames)
    p[1:-1:2, 1] += 0.3
    q, stats = shortcut(p[:, None], [], 2.0, 0.2)
    assert np.allclose(q[:, 0], line([0, 0, 10], [20, 0, 10], frames))
    assert stats["accepted"] >= 1 and _length(p) > 1.5 * _length(q[:, 0])


def test_no_shortcut_through_a_solid_and_clearance_kept():
    # a detour round a cylinder of radius 3 at (10, 0): the chord from start to goal crosses it
    obs = ObstacleArrays.of([Cylinder(10.0, 0.0, 3.0, 30.0)])
    frames = 301
    th = np.linspace(np.pi, 0.0, frames)
    p = np.stack([10 + 5 * np.cos(th), 5 * np.sin(th), np.full(frames, 10.0)], axis=1)
    head, tail = line([0, 0, 10], [5, 0, 10], 51)[:-1], line([15, 0, 10], [20, 0, 10], 51)[1:]
    p = np.concatenate([head, p, tail])
    q, _ = shortcut(p[:, None], obs, 2.0, 0.2)
    c = clearance(q[:, 0], obs)[:, 0]
    piece = np.linalg.norm(np.diff(q[:, 0], axis=0), axis=1)
    # the 1-Lipschitz bound on every piece: at least min_clearance + margin (0.3 m)
    assert (0.5 * (c[:-1] + c[1:] - piece)).min() >= 0.3 - 1e-9
    assert _length(q[:, 0]) < _length(p) - 1.0  # corners were cut (the arc became chords)
    assert np.allclose(q[0], p[0]) and np.allclose(q[-1], p[-1])


def test_pairs_never_closer_than_the_limit_where_there_was_room():
    rng = np.random.default_rng(5)
    frames = 401
    # three drones jittering past each other 2.05-2.6 m apart, one head-on
    base = three_passing(frames)
    raw = base + rng.normal(0, 0.1, base.shape) * [1, 1, 0]
    raw[0], raw[-1] = base[0], base[-1]
    q, stats = shortcut(raw, [], 2.0, 0.2)
    assert stats["accepted"] > 0
    for i, j in ((0, 1), (1, 2), (0, 2)):
        m_raw = segment_min(raw[:-1, i], raw[1:, i], raw[:-1, j], raw[1:, j])
        m_new = segment_min(q[:-1, i], q[1:, i], q[:-1, j], q[1:, j])
        # the guarantee: per segment, min(min_distance + margin, what the plan had)
        assert np.all(m_new >= np.minimum(m_raw, 2.1) - 1e-9)
    assert sum(_length(q[:, i]) for i in range(3)) < 0.8 * sum(_length(raw[:, i]) for i in range(3))


def test_two_chords_valid_alone_but_not_together_only_one_is_taken():
    # A bulges north, B bulges west; each one's chord passes (10, 0) at mid-flight, far from the
    # other's bulge, but the two chords meet there: only one may be taken
    frames = 201
    u = np.linspace(0, 1, frames)
    a = np.stack([20 * u, 6 * np.sin(np.pi * u), np.full(frames, 10.0)], axis=1)
    b = np.stack([10 - 6 * np.sin(np.pi * u), -10 + 20 * u, np.full(frames, 10.0)], axis=1)
    raw = np.stack([a, b], axis=1)
    m_raw = segment_min(a[:-1], a[1:], b[:-1], b[1:]).min()
    assert m_raw > 4.0
    q, stats = shortcut(raw, [], 2.0, 0.2)
    assert stats["conflicts"] >= 1
    m_new = segment_min(q[:-1, 0], q[1:, 0], q[:-1, 1], q[1:, 1]).min()
    assert m_new >= 2.1 - 1e-9
    # the lower-numbered drone took the whole chord; the other kept a detour
    assert np.allclose(q[:, 0], line(a[0], a[-1], frames))
    assert _length(q[:, 1]) > 20.5


def test_a_jittered_straight_show_times_to_its_rest_to_rest_minimum():
    from skyform.flight.retime import time_grouped

    # 80 m along x in 800 frames, zig-zagging 10 m sideways every 10 m (wider than any smoothing
    # corridor): the hand-computed minimum at 8 m/s and 4 m/s^2 is 80 / 8 + 8 / 4 = 12 s. With
    # shortcuts the show flies exactly as the straight line itself does (12.6 s: the fill of the
    # limits and the 5 Hz samples); without, the zig-zag costs far more
    frames = 801
    straight = line([0, 0, 10], [80, 0, 10], frames)
    p = straight.copy()
    p[:, 1] = 10.0 * np.abs(((p[:, 0] / 10.0) % 2.0) - 1.0) - 10.0  # 113 m long
    res = hand_result(p[:, None])
    fast = time_grouped(res)
    assert fast.duration == time_grouped(hand_result(straight[:, None])).duration
    assert 12.0 <= fast.duration <= 1.05 * 12.0
    slow = time_grouped(res, shortcut=False)
    assert slow.duration > 113 / 8 + 2 > 1.25 * fast.duration


def test_a_follower_keeps_its_slot_where_its_leader_cannot_shortcut():
    """A leader goes round a cylinder (radius 3 at (10, 0)) on a half circle of radius 5: its
    chord crosses the solid. Its follower, offset 20 m sideways, flies the same half circle in
    free space. The plain shortcuts straighten the follower (the formation leader's arc only loses
    its
    corners): 3.5 m off its slot at mid-flight. With
    ``leader_of`` the follower's rms distance to its slot over a window may reach only
    max(0.5 m, what it was): it stays within 0.5 m rms; with ``hold_from`` at the last frame
    (nothing held) it is straightened as before."""
    obs = [Cylinder(10.0, 0.0, 3.0, 30.0)]
    frames = 301
    u = np.linspace(0.0, np.pi, frames)
    lead = np.stack([10 - 5 * np.cos(u), 5 * np.sin(u), np.full(frames, 10.0)], axis=1)
    off = np.array([0.0, -20.0, 0.0])
    raw = np.stack([lead, lead + off], axis=1)
    leader_of, offsets = np.array([-1, 0]), np.array([[0.0, 0, 0], off])

    def slot_error(q):
        return np.linalg.norm(q[:, 1] - q[:, 0] - off, axis=1)

    plain, _ = shortcut(raw, obs, 2.0, 0.2)
    assert slot_error(plain).max() > 3.0  # the follower's chord lies inside its slot's arc
    held, stats = shortcut(raw, obs, 2.0, 0.2, leader_of=leader_of, offsets=offsets)
    err = slot_error(held)
    assert np.sqrt(np.mean(err * err)) <= 0.5 + 1e-9 and stats["formation_drops"] > 0
    assert _length(held[:, 1]) < _length(raw[:, 1])  # some shortening where it costs little
    free, _ = shortcut(
        raw, obs, 2.0, 0.2, leader_of=leader_of, offsets=offsets, hold_from=frames - 1
    )
    assert np.array_equal(free, plain)
