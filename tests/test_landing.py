"""Landing: back home by the layered return, safe by construction, judged by the check."""

from __future__ import annotations

import numpy as np

from flight_helpers import hand_result, line
from skyform.flight.takeoff import landing_layers, return_home_legs
from skyform.geometry.legs import common_leg_conflicts
from skyform.scenario.model import Limits


def _closest(r0, r1):
    d = r1 - r0
    dd = (d * d).sum(axis=1)
    u = np.clip(np.where(dd > 0, -(r0 * d).sum(axis=1) / np.where(dd > 0, dd, 1), 0), 0, 1)
    return np.linalg.norm(r0 + u[:, None] * d, axis=1)


def test_crossing_return_legs_take_two_layers():
    # A ends at (20, 20) with home (0, 0), B ends at (0, 20) with home (20, 0): with one common
    # progress both are at (10, 10) half-way, so they fly 2.1 m apart in height; C flies
    # 20 m or more beside both: it shares the first layer
    last = np.array([[20.0, 20, 10], [0, 20, 10], [40, 20, 10]])
    homes = np.array([[0.0, 0, 0], [20, 0, 0], [40, 0, 0]])
    assert common_leg_conflicts(last[:, :2], homes[:, :2], 2.1).tolist() == [[0, 1]]
    assert landing_layers(last, homes, 2.1).tolist() == [0, 1, 0]


def test_a_stacked_pair_climbs_without_closing_in():
    # two drones 3 m apart in height at the same x, y; both legs home are parallel (one layer
    # would do for the level flight) but climbing to one layer would bring them together: the
    # upper one goes at least 3 m higher than the lower one: ceil(3 / 2.1) = 2 layers higher
    last = np.array([[0.0, 0, 10], [0, 0, 13]])
    homes = np.array([[-10.0, 0, 0], [-10, 3, 0]])
    assert landing_layers(last, homes, 2.1).tolist() == [0, 2]
    legs, info = return_home_legs(last, homes, None, Limits())
    b3 = legs[2][1]
    # every phase is one common progress: each pair's closest approach is exact
    for a, b in legs:
        assert _closest(a[:1] - a[1:], b[:1] - b[1:])[0] >= 2.0
    assert np.allclose(b3, homes) and info["layers"] == 3 and info["layer_base_m"] == 13.0


def test_a_drone_ending_beside_a_solid_returns_over_it_and_the_check_passes():
    from skyform.pipeline import fly

    # a drone that ends (stalled) just past a cylinder of height 20 between it and its home;
    # the level leg at its last altitude would cross the cylinder: the layer goes above it
    p = line([0, 0, 10], [14, 0, 10], 141)
    obstacles = [{"type": "cylinder", "x": 7, "y": 0, "radius": 2, "height": 20}]
    p[:, 1] = np.clip(4.0 - np.abs(p[:, 0] - 7), 0.0, None) * 1.5  # round the cylinder
    res = hand_result(p[:, None], obstacles=obstacles)
    f = fly(res)
    assert f.report.safe, f.report.summary_lines()
    how = f.show.info["ground"]["landing"]
    assert how["to"] == "home" and how["above_obstacles"] and how["layer_base_m"] >= 20.2
    np.testing.assert_allclose(f.show.positions[-1, 0], f.show.positions[0, 0], atol=1e-9)
    assert f.show.positions[-1, 0, 2] == 0.0


def test_without_room_below_the_ceiling_it_lands_below_the_end():
    from skyform.pipeline import fly

    # the show ends at 14 m under a ceiling of 15 m, and the two drones' legs home cross: the
    # second layer would be at 16.1 m, above the ceiling, so they land below where they end
    a = line([0, 0, 14], [20, 20, 14], 301)
    b = np.concatenate([np.repeat([[20.0, 0, 14]], 150, 0), line([20, 0, 14], [0, 20, 14], 151)])
    res = hand_result(np.stack([a, b], axis=1), limits={"max_altitude": 15.0})
    f = fly(res)
    assert f.show.info["ground"]["landing"]["to"] == "below the last positions"
    np.testing.assert_allclose(f.show.positions[-1, :, :2], [[20, 20], [0, 20]], atol=1e-9)
    assert f.report.safe, f.report.summary_lines()
