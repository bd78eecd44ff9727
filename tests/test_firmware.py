"""The show's start as the fleet's firmware flies it: the slower takeoff and the ground wait."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyform.core import curve
from skyform.core.timed import Lights, TimedShow
from skyform.flight import firmware as fw
from skyform.scenario.model import Limits


def _climb_then_fly() -> TimedShow:
    """Two drones 3 m apart: a rest-to-rest climb of 10 m in 5 s (takeoff), then a rest-to-rest
    move of 20 m in 6 s (show), smoothstep progress on both, so velocities are exact."""
    t = np.linspace(0.0, 11.0, 111)
    home = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    u1 = np.clip(t / 5.0, 0, 1)
    u2 = np.clip((t - 5.0) / 6.0, 0, 1)
    s1, s2 = 3 * u1**2 - 2 * u1**3, 3 * u2**2 - 2 * u2**3
    ds1 = np.where(t <= 5.0, 6 * u1 * (1 - u1) / 5.0, 0.0)
    ds2 = np.where(t >= 5.0, 6 * u2 * (1 - u2) / 6.0, 0.0)
    pos = (
        home[None]
        + (10.0 * s1)[:, None, None] * [0, 0, 1]
        + (20.0 * s2)[:, None, None]
        * [
            1,
            0,
            0,
        ]
    )
    vel = (10.0 * ds1)[:, None, None] * np.array([0, 0, 1.0]) + (20.0 * ds2)[
        :, None, None
    ] * np.array([1.0, 0, 0])
    vel = np.broadcast_to(vel, pos.shape).copy()
    lights = Lights(np.array([0.0, 5.0, 8.0]), np.zeros((3, 2, 3), np.uint8))
    return TimedShow(
        t,
        pos,
        ("a", "b"),
        ("#ffffff", "#ffffff"),
        11.0,
        velocities=vel,
        lights=lights,
        segments=(("takeoff", 0.0, 5.0), ("show", 5.0, 11.0)),
    )


def test_travel_time_by_hand():
    # 2.5 m at 2 m/s and 4 m/s^2: 0.5 s up to speed (0.5 m), 1.5 m at 2 m/s, 0.5 s down
    assert fw.travel_time(2.5, 2.0, 4.0) == pytest.approx(1.75)
    # no room to cruise: a triangle, 2 sqrt(d / a)
    assert fw.travel_time(0.5, 2.0, 4.0) == pytest.approx(2 * math.sqrt(0.5 / 4.0))
    assert fw.travel_time(0.0, 2.0, 4.0) == 0.0 and fw.travel_time(1.0, 0.0, 4.0) == math.inf


def test_slowdown_brings_the_limits_within_the_firmware_profile():
    assert fw.slowdown(Limits()) == pytest.approx(1.5)  # 3 m/s -> 2 m/s
    assert fw.slowdown(Limits(max_speed_z=1.5)) == 1.0
    assert fw.slowdown(Limits(max_speed_z=1.5, max_acceleration=9.0)) == pytest.approx(1.5)


def test_firmware_start_flies_the_same_curve_later_and_slower():
    show = _climb_then_fly()
    k = fw.slowdown(Limits())
    out = fw.firmware_start(show, Limits())
    w = fw.GROUND_WAIT
    assert out.segments == (("takeoff", 0.0, w + k * 5.0), ("show", w + k * 5.0, w + k * 5 + 6))
    assert out.duration == pytest.approx(w + 5.0 * k + 6.0)
    # independent check: the new curve at the warped time is the old curve, densely
    t = np.linspace(0.0, 11.0, 2201)
    warped = w + np.where(t <= 5.0, k * t, t + (k - 1) * 5.0)
    np.testing.assert_allclose(out.at(warped), show.at(t), atol=1e-9)
    # on the ground, still, until the wait is over
    before = out.at(np.linspace(0.0, w, 51))
    np.testing.assert_allclose(before, np.repeat(show.positions[:1], 51, axis=0), atol=1e-12)
    # the climb is k times slower: the smoothstep's peak of 1.5 x 10 / 5 = 3 m/s becomes 2 m/s
    tt = np.linspace(w, w + 5.0 * k, 20001)
    vz = np.diff(out.at(tt)[:, 0, 2]) / np.diff(tt)
    assert vz.max() == pytest.approx(3.0 / k, rel=1e-3) and vz.max() <= fw.TAKEOFF_SPEED + 1e-6
    # lights move with the show: the first keyframe held through the wait
    assert out.lights is not None
    np.testing.assert_allclose(out.lights.times, [0.0, w, w + 5.0 * k, w + 5.0 * k + 3.0])
    assert out.info["firmware_start"] == {"ground_wait_s": w, "takeoff_slowdown": k}


def test_the_firmware_takeoff_time_comes_out_positive():
    show = _climb_then_fly()
    before = fw.proposed_takeoff_times(show)
    out = fw.firmware_start(show, Limits())
    after = fw.proposed_takeoff_times(out)
    # by hand: smoothstep 10 s^2 (3 - 2 s) = 2.5 at s = 0.3263 (u), t = 5 u
    u = 0.32635182233306964  # root of 3 u^2 - 2 u^3 = 0.25 in (0, 1)
    assert 3 * u**2 - 2 * u**3 == pytest.approx(0.25)
    np.testing.assert_allclose(before, 5.0 * u - 1.75, atol=1e-6)
    np.testing.assert_allclose(after, fw.GROUND_WAIT + 1.5 * 5.0 * u - 1.75, atol=1e-6)
    assert before.max() < 0 < after.min()


def test_climb_times_against_a_dense_evaluation():
    out = fw.firmware_start(_climb_then_fly(), Limits())
    got = fw.climb_times(out)
    t = np.linspace(0.0, out.duration, 200001)
    p = out.positions
    v = out.curve_velocities()
    i = np.clip(np.searchsorted(out.times, t, side="right") - 1, 0, out.n_samples - 2)
    h = (out.times[i + 1] - out.times[i])[:, None, None]
    z = curve.hermite(
        p[i], p[i + 1], v[i], v[i + 1], h, ((t - out.times[i]) / h[:, 0, 0])[:, None, None]
    )[:, :, 2]
    dense = t[np.argmax(z >= 2.5, axis=0)]
    np.testing.assert_allclose(got, dense, atol=out.duration / 200000 + 1e-9)


def test_a_show_without_a_takeoff_is_left_alone():
    show = _climb_then_fly().with_(segments=(("show", 0.0, 11.0),))
    assert fw.firmware_start(show, Limits()) is show


def test_a_takeoff_that_does_not_end_at_rest_is_refused():
    show = _climb_then_fly().with_(segments=(("takeoff", 0.0, 2.0), ("show", 2.0, 11.0)))
    with pytest.raises(ValueError, match="at rest"):
        fw.firmware_start(show, Limits())


def test_no_wait_only_slows_the_takeoff():
    out = fw.firmware_start(_climb_then_fly(), Limits(), wait=0.0)
    assert out.times[0] == 0.0 and out.segments[0] == ("takeoff", 0.0, 7.5)
    with pytest.raises(ValueError, match="ground wait"):
        fw.firmware_start(_climb_then_fly(), Limits(), wait=-1.0)
