"""Timed transitions under the downwash ellipsoid into a wall whose rows stand exactly
``min_vertical_distance`` apart: in the squashed metric its vertical neighbours sit at
``min_distance`` with no margin, so the pair bounds must be exact across the relative
acceleration (core.curve.across_bound), and the levels found in the stacked order."""

from __future__ import annotations

import numpy as np
import pytest

from skyform.core import curve
from skyform.core.downwash import ellipsoid_distance
from skyform.show import straight as st

# 12 drones from their standby points into a wall 4 columns wide, rows 4 m apart: with
# min_vertical_distance 4 m (twice min_distance) the rows are exactly the ellipsoid's limit
WALL_SHOW = {
    "fleet": 12,
    "transition": "timed",
    "spares": "stay",
    "homes": {"grid": {"spacing": 3}},
    "limits": {"min_vertical_distance": 4},
    "scenes": [
        {
            "name": "wall",
            "formation": {
                "shape": "grid",
                "center": [0, 0, 20],
                "spacing": 4,
                "columns": 4,
                "plane": "xz",
            },
            "hold_s": 2,
        }
    ],
}


def test_the_bound_across_the_deviation_by_hand():
    # r(u) = (0, 3 (1 - u), 2) + u (1 - u) (0, -1, 0): y = (u - 1)(u - 3) >= 0, so |r| >= 2,
    # reached at u = 1; the chord minus the largest deviation (|a| / 4) says only 1.75
    ra, rb = np.array([0.0, 3.0, 2.0]), np.array([0.0, 0.0, 2.0])
    a, b = np.array([0.0, -1.0, 0.0]), np.zeros(3)
    assert float(curve.across_bound(ra, rb, a, b)) == 2.0
    assert float(curve.closest_approach(ra, rb)) - 0.25 == pytest.approx(1.75)
    u = np.linspace(0, 1, 100001)[:, None]
    r = (1 - u) * ra + u * rb + u * (1 - u) * (a + u * b)
    assert curve.norm(r).min() == pytest.approx(2.0, abs=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_hermite_bound_is_below_a_dense_evaluation(seed):
    rng = np.random.default_rng(seed)
    m = 400
    pa, pb = rng.normal(0, 3, (m, 3)), rng.normal(0, 3, (m, 3))
    va, vb = rng.normal(0, 4, (m, 3)), rng.normal(0, 4, (m, 3))
    h = 0.7
    bound = curve.hermite_across_bound(pa, pb, va, vb, h)
    u = np.linspace(0, 1, 4001)[:, None, None]
    dense = curve.norm(curve.hermite(pa, pb, va, vb, h, u)).min(axis=0)
    assert (bound <= dense + 1e-12).all()


def test_a_stacked_pair_flying_in_side_by_side_is_no_conflict_only_across():
    # drone 0 decelerates along y to rest under drone 1, 2 m below it (squashed: the ellipsoid's
    # limit exactly); y(t) = 3 (1 - t / T)^2 is one quadratic, so every block is
    T, k = 2.0, 11
    t = np.linspace(0.0, T, k)
    p = np.zeros((k, 2, 3))
    p[:, 0, 1] = 3.0 * (1.0 - t / T) ** 2
    p[:, 1, 2] = 2.0
    ends = (p[0], p[-1])
    dt = T / (k - 1)
    pairs, dist = st.conflicts(p, None, 2.0, 2.0 + st.MARGIN, dt, ends)
    assert pairs.tolist() == [[0, 1]] and dist[0] < 2.0 - 1e-9  # the deviation subtracted
    pairs, _ = st.conflicts(p, None, 2.0, 2.0 + st.MARGIN, dt, ends, perp=True)
    assert pairs.shape[0] == 0
    # and it is a fact: densely, the pair never comes closer than 2 m
    tt = np.linspace(0.0, T, 20001)
    y = 3.0 * (1.0 - tt / T) ** 2
    assert np.sqrt(y**2 + 4.0).min() >= 2.0


def test_a_wall_with_rows_the_vertical_distance_apart_is_timed_and_passes_the_ellipsoid():
    from skyform.safety.check import Limits, check_show
    from skyform.show import plan_show, show_from_data, time_show

    show = show_from_data(WALL_SHOW)
    lim = show.spec.limits
    assert lim.vertical_scale == 0.5
    res = plan_show(show)
    rec = {r["name"]: r for r in res.scenes}["wall"]
    # a timed option (before: no level and every layer refused, so the planner's crawl)
    assert rec["method"] == "layered" and rec["timed_dt"] > 0
    assert rec["bound_s"] <= rec["duration_s"] <= 1.5 * rec["bound_s"]
    timed = time_show(res)
    report = check_show(timed, res.setup.obstacles, Limits.from_scenario(lim))
    assert report.safe, [c.name for c in report.failed()]
    # independently: the flown curve over the wall's transition, densely sampled, every pair
    t0, t1 = timed.segment("scene:wall") or (0.0, timed.duration)
    p = timed.at(np.linspace(t0, t1, 4001))
    i, j = np.triu_indices(show.n, 1)
    d = ellipsoid_distance(p[:, i] - p[:, j], lim.vertical_scale)
    assert d.min() >= lim.min_distance - 1e-9
    assert d.min() <= lim.min_distance + 1e-9  # the rows end exactly at the limit
