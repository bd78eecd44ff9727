"""Formations that hold (ours): the follower catch-up (stepper.catch_up_extra, stepper.move).

Hand computations use d = 0.1 m; with catch_up_rate r the extra length u a follower adds to its
step changes by at most delta = r d per iteration (2.5e-4 m for r = 0.0025 in the kernel's
cases; 3e-4 m for the default r = 0.003 in the flights).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyform.apf.planner import Planner
from skyform.apf.stepper import catch_up_extra
from skyform.core.params import Params
from skyform.scenario.load import scenario_from_data

D = 0.1
DELTA = 0.0025 * D  # the kernel's cases
DELTA_DEFAULT = 0.003 * D  # the flights: Params().catch_up_rate = 0.003


def test_catch_up_extra_by_hand():
    # 1 m beyond a plain step: it aims at the braking law sqrt(delta^2 / 4 + 2 delta e) -
    # delta / 2 = sqrt(1.5625e-8 + 5e-4) - 1.25e-4 = 0.0222361 m ...
    want = math.sqrt(DELTA**2 / 4 + 2 * DELTA * 1.0) - DELTA / 2
    assert want == pytest.approx(0.0222361, abs=1e-7)
    # (braking from 4 delta by delta per iteration covers (4 + 3 + 2 + 1) delta = 10 delta)
    assert catch_up_extra(D + 10 * DELTA, 4 * DELTA, D, 2.0, 0.0025) == pytest.approx(4 * DELTA)
    # ... but from rest it may add only delta this iteration
    assert catch_up_extra(D + 1.0, 0.0, D, 2.0, 0.0025) == pytest.approx(DELTA, rel=1e-12)
    # at speed it brakes by at most delta per iteration (0.03 -> 0.02975, not 0.02224)
    assert catch_up_extra(D + 1.0, 0.03, D, 2.0, 0.0025) == pytest.approx(0.03 - DELTA)
    # on its way it reaches the braking law: 0.0221 + delta > want, so it takes want
    assert catch_up_extra(D + 1.0, 0.0221, D, 2.0, 0.0025) == pytest.approx(want, rel=1e-12)
    # never past the slot: 0.01 m beyond a plain step, 0.05 m last iteration -> 0.01
    assert catch_up_extra(D + 0.01, 0.05, D, 2.0, 0.0025) == pytest.approx(0.01)
    # never above (k - 1) d: 100 m behind, already at 0.05 = (1.5 - 1) d
    assert catch_up_extra(D + 100.0, 0.05, D, 1.5, 0.0025) == pytest.approx(0.05)
    # escaping (not free): it only slows down, by delta per iteration, and never starts
    assert catch_up_extra(D + 1.0, 0.03, D, 2.0, 0.0025, False) == pytest.approx(0.03 - DELTA)
    assert catch_up_extra(D + 1.0, 0.0, D, 2.0, 0.0025, False) == 0.0
    # nothing when the slot is within a plain step (or behind)
    assert catch_up_extra(D, 0.02, D, 2.0, 0.0025) == 0.0
    assert catch_up_extra(-1.0, 0.02, D, 2.0, 0.0025) == 0.0


def _behind(**params):
    """A leader flying +x at d per iteration and one follower whose slot is 4 m behind it
    (alpha = beta = 0), starting 5 m behind that slot on the line of flight."""
    return scenario_from_data(
        {
            "leader": {"start": [0, 0, 10], "goal": [60, 0, 10]},
            "followers": [{"l": 4, "alpha_deg": 0, "beta_deg": 0, "start": [-9, 0, 10]}],
            "params": params,
            "stop": {"max_iterations": 2000},
        }
    )


def _fly(scn, iterations):
    pl = Planner(scn)
    err, steps = [], []
    for _ in range(iterations):
        before = pl.p[1].copy()
        pl.step()
        steps.append(float(np.linalg.norm(pl.p[1] - before)))
        err.append(float(np.linalg.norm(pl.p[1] - (pl.p[0] + [-4.0, 0, 0]))))
    return np.array(err), np.array(steps)


def test_a_follower_5_m_behind_catches_up_within_a_bounded_number_of_steps():
    """Straight flight, force along +x: the gap g closes by u per iteration, u rising by at
    most delta = 3e-4 m per iteration and braking by delta at the end. Bang-bang with
    acceleration delta covers 4.5 m (to within 0.5 m) in 2 sqrt(4.5 / delta) = 244.9
    iterations, its peak sqrt(4.5 delta) = 0.037 m below the cap (1.5 - 1) d = 0.05 m; the
    braking law brakes a little early, so allow 270. And no faster than the rate allows: in
    100 iterations at most delta (1 + ... + 100) = 1.515 m closes."""
    err, steps = _fly(_behind(), 270)
    assert err[0] >= 5.0 - DELTA_DEFAULT - 1e-9
    assert err[99] >= 5.0 - DELTA_DEFAULT * 100 * 101 / 2 - 1e-9
    assert err[-1] <= 0.5
    assert steps.max() <= 1.5 * D + 1e-12  # catch_up 1.5 by default
    # the step changes smoothly: by at most delta per iteration, but for the one iteration
    # that lands on the slot (u clipped to what is left, within 2 delta of the last u)
    jumps = np.abs(np.diff(steps))
    assert (jumps > DELTA_DEFAULT + 1e-12).sum() <= 1
    assert jumps.max() <= 2 * DELTA_DEFAULT + 1e-12


@pytest.mark.parametrize(
    "params",
    [{"catch_up": 1.0}, {"paper_only": True}, {"catch_up": 3.0, "paper_only": True}],
    ids=["catch_up_1", "paper_only", "paper_only_catch_up_3"],
)
def test_without_catch_up_or_under_paper_only_it_stays_5_m_behind(params):
    """The paper's step: every follower step is exactly d, straight along +x like the formation
    leader's,
    so the 5 m gap never closes while the formation leader flies."""
    err, steps = _fly(_behind(**params), 300)
    assert np.abs(steps - D).max() <= 1e-12
    assert err.min() >= 5.0 - 1e-9


def test_catch_up_is_on_by_default_and_off_under_paper_only():
    from skyform.apf.kernels import P_CATCHUP, S_CATCHUP, pack_params

    for improved in (True, False):
        p, s = pack_params(Params(), improved, 0.1)
        assert p[P_CATCHUP] == 1.5 and s[S_CATCHUP] == 1
        p, s = pack_params(Params(paper_only=True), improved, 0.1)
        assert p[P_CATCHUP] == 1.0 and s[S_CATCHUP] == 0


def test_a_leader_never_catches_up():
    """The catch-up is for followers: a lone drone 50 m from its goal steps exactly d."""
    scn = scenario_from_data(
        {"drones": [{"start": [0, 0, 10], "goal": [50, 0, 10]}], "params": {"catch_up": 4.0}}
    )
    pl = Planner(scn)
    for _ in range(20):
        before = pl.p[0].copy()
        pl.step()
        assert np.linalg.norm(pl.p[0] - before) == pytest.approx(D, abs=1e-12)


def _two_drones(times, lead, fol, velocities=None):
    from skyform.core.timed import TimedShow

    return TimedShow(
        times=times,
        positions=np.stack([lead, fol], axis=1),
        names=("l", "f"),
        colors=("#ffffff", "#ffffff"),
        duration=float(times[-1]),
        velocities=velocities,
    )


def _leader_follower(obstacles):
    from types import SimpleNamespace

    from skyform.geometry.obstacles import ObstacleArrays

    setup = SimpleNamespace(
        obstacles=ObstacleArrays.of(obstacles),
        leader_of=np.array([-1, 0]),
        offsets=np.array([[0, 0, 0], [-4.0, 0, 0]]),
    )
    return SimpleNamespace(setup=setup, params=Params())


def test_the_flight_after_the_last_obstacle_by_hand():
    """flight_metrics.obstacles_behind: samples t = k / 5 s (k = 0..50, the metric grid) of a
    leader at x = 0.8 k, y = 0 and its follower 4 m behind (2 m more, off its slot, while
    k <= 15). A cylinder at (10, 3), radius 1: paper distance sqrt((X - 10)^2 + 9) - 1 <= rho_obs
    = 3 for |X - 10| <= sqrt(7) = 2.65, so the formation leader is acted on at X = 8 .. 12 (k = 10
    .. 15)
    and the follower, X = 0.8 k - 4 from k = 16, up to X = 12 (k = 20); the flight after the last
    obstacle starts at k = 21 (t = 4.2 s), where the follower is in its slot."""
    from skyform.flight.metrics import formation_error, obstacles_behind
    from skyform.geometry.obstacles import Cylinder

    k = np.arange(51)
    x = 0.8 * k
    lead = np.stack([x, np.zeros_like(x), np.full_like(x, 10.0)], axis=1)
    back = np.where(k <= 15, 6.0, 4.0)  # behind the formation leader
    fol = lead - back[:, None] * np.array([1.0, 0, 0])
    show = _two_drones(k / 5.0, lead, fol)
    res = _leader_follower([Cylinder(x=10.0, y=3.0, radius=1.0, height=30.0)])
    assert obstacles_behind(res, show) == pytest.approx(4.2)
    assert formation_error(res, show, 4.2, 10.0) == (0.0, 0.0)
    rms, mx = formation_error(res, show)  # 2 m at 16 of the 51 samples
    assert mx == pytest.approx(2.0) and rms == pytest.approx(math.sqrt(4 * 16 / 51))
    assert obstacles_behind(_leader_follower([]), show) == 0.0  # no obstacle: the whole show
    # one still acting at the last sample (the formation leader at x = 40): no such flight
    far = _leader_follower([Cylinder(x=40.0, y=3.0, radius=1.0, height=30.0)])
    assert obstacles_behind(far, show) is None


def test_formation_error_is_measured_on_the_curve_not_the_samples():
    """The same flight as dense samples (5 Hz, as timed) and as three knots with their velocities
    (as the export fit stores it) gives the same formation error: a cubic Hermite piece
    reproduces a cubic exactly, and the metric is taken on one 5 Hz grid of the flown curve. The
    follower is off its slot by e(t) = 0.1 t (10 - t) sideways (0 at both ends, 2.5 m at t = 5):
    rms over t = k / 5 is sqrt(mean e^2); over the knots alone it would be sqrt(2.5^2 / 3)."""
    from skyform.flight.metrics import formation_error

    def at(t):
        t = np.asarray(t, dtype=np.float64)
        lead = np.stack([4 * t, np.zeros_like(t), np.full_like(t, 10.0)], axis=1)
        e = 0.1 * t * (10 - t)
        fol = lead + np.stack([np.full_like(t, -4.0), e, np.zeros_like(t)], axis=1)
        vl = np.stack([np.full_like(t, 4.0), np.zeros_like(t), np.zeros_like(t)], axis=1)
        vf = vl + np.stack([np.zeros_like(t), 1.0 - 0.2 * t, np.zeros_like(t)], axis=1)
        return lead, fol, np.stack([vl, vf], axis=1)

    res = _leader_follower([])
    td = np.arange(51) / 5.0
    lead, fol, v = at(td)
    dense = formation_error(res, _two_drones(td, lead, fol, v))
    tk = np.array([0.0, 5.0, 10.0])
    lead, fol, v = at(tk)
    sparse = formation_error(res, _two_drones(tk, lead, fol, v))
    e = 0.1 * td * (10 - td)
    assert dense[0] == pytest.approx(math.sqrt(np.mean(e * e)), abs=1e-12)
    assert sparse[0] == pytest.approx(dense[0], abs=1e-12)
    assert sparse[1] == pytest.approx(2.5, abs=1e-12)
    assert abs(sparse[0] - math.sqrt(2.5**2 / 3)) > 0.1
