"""The streaming check: windows of consecutive pieces give the same report as one window, every
interval is judged exactly once, joins of windows included, and the minima agree with an
independent evaluation of the flown curve."""

import numpy as np
import pytest

from flight_helpers import constant_velocity_show
from skyform.core import curve
from skyform.core.timed import TimedShow
from skyform.geometry.obstacles import Cylinder, ObstacleArrays, clearance
from skyform.safety.check import check_show
from skyform.scenario.model import Limits

LIM = Limits(max_speed_xy=30, max_speed_z=30, max_acceleration=40, max_altitude=200)


def _swirl_show(n: int = 14, seconds: float = 12.0, rate: float = 2.0, seed: int = 3):
    """Drones on random smooth paths through a small box: many close passes, some between
    samples, some across several pieces."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(seconds * rate) + 1) / rate
    c = rng.uniform(-12, 12, (n, 3)) + np.array([0.0, 0.0, 30.0])
    a = rng.uniform(3, 8, (n, 3))
    w = rng.uniform(0.2, 0.7, (n, 3))
    ph = rng.uniform(0, 2 * np.pi, (n, 3))
    pos = c + a * np.sin(w * t[:, None, None] + ph)
    vel = a * w * np.cos(w * t[:, None, None] + ph)
    names = tuple(f"d{i:02d}" for i in range(n))
    return TimedShow(t, pos, names, ("#ffffff",) * n, float(t[-1]), velocities=vel)


def _same(a, b):
    assert a.safe == b.safe
    assert [c.to_dict() for c in a.checks] == [c.to_dict() for c in b.checks]
    assert [v.to_dict() for v in a.violations] == [v.to_dict() for v in b.violations]
    assert a.total_violations == b.total_violations


def _dense_pair_min(show: TimedShow, per_piece: int = 400):
    """Independent: the flown curve at ``per_piece`` points per piece, every pair by brute
    force (a small show): (min distance, its pair, the set of pairs ever below 2 m)."""
    t = np.concatenate(
        [
            np.linspace(a, b, per_piece, endpoint=False)
            for a, b in zip(show.times[:-1], show.times[1:], strict=True)
        ]
        + [show.times[-1:]]
    )
    p = show.at(t)
    n = show.n_drones
    iu, ju = np.triu_indices(n, 1)
    d = curve.norm(p[:, iu] - p[:, ju])  # (k, pairs)
    k = int(np.argmin(d.min(axis=0)))
    close = {(show.names[iu[q]], show.names[ju[q]]) for q in np.nonzero(d.min(axis=0) < 2.0)[0]}
    return float(d.min()), (show.names[iu[k]], show.names[ju[k]]), close


@pytest.mark.parametrize("window", [1, 2, 3, 7])
def test_every_window_size_reports_what_one_window_reports(window):
    show = _swirl_show()
    obs = [Cylinder(0, 0, 2, 60), Cylinder(8, -6, 1.5, 45)]
    whole = check_show(show, obs, LIM, window=show.n_samples)
    assert not whole.safe and whole.pairs  # the comparison means something
    _same(check_show(show, obs, LIM, window=window), whole)


def test_streamed_minima_agree_with_an_independent_dense_evaluation():
    show = _swirl_show()
    rep = check_show(show, None, LIM, window=2)
    dense, pair, close = _dense_pair_min(show)
    sep = next(c for c in rep.checks if c.name == "separation")
    # a lower bound of the flown distance, and a tight one (the dense grid is 1/400 of a piece)
    assert sep.worst <= dense + 1e-9
    assert dense - sep.worst < 0.02
    assert set(sep.drones) == set(pair)
    # every pair the dense evaluation finds too close is reported, and nothing far from it
    reported = {v.drones for v in rep.pairs}
    assert close <= reported
    for v in rep.pairs:
        if v.drones not in close:  # only a pair that the bounds could not separate from 2 m
            assert v.worst > 2.0 - 0.05


def test_clearance_across_windows_bounds_the_flown_curve_and_finds_every_drone():
    show = _swirl_show(n=8)
    obs = [Cylinder(0, 0, 2, 60)]
    rep = check_show(show, obs, LIM, window=1)
    t = np.linspace(0, show.duration, 20001)
    c = clearance(show.at(t).reshape(-1, 3), ObstacleArrays.of(obs)).reshape(t.size, -1)
    cl = next(x for x in rep.checks if x.name == "clearance")
    assert cl.worst <= c.min() + 1e-9  # a lower bound of the flown clearance
    too_close = {show.names[i] for i in np.nonzero(c.min(axis=0) < LIM.min_clearance)[0]}
    assert too_close  # the comparison means something
    assert too_close <= {v.drones[0] for v in rep.violations if v.check == "clearance"}
    _same(rep, check_show(show, obs, LIM, window=show.n_samples))


def test_a_violation_straddling_a_window_join_is_one_interval_found_whole():
    # head-on at 4 m/s each, 1 m apart sideways, closest at t = 5.0 s: a sample time, the join
    # of windows of 5 pieces at 1 Hz. The pair is closer than 2 m from 4.78 s to 5.22 s, so
    # the pieces 4-5 s and 5-6 s (one in each window) both violate
    times = np.arange(0.0, 11.0, 1.0)
    show = constant_velocity_show(
        [[-20, 0, 10], [20, 1.0, 10]], [[4, 0, 0], [-4, 0, 0]], times, ["a", "b"]
    )
    whole = check_show(show, None, LIM, window=show.n_samples)
    for window in (5, 1):
        rep = check_show(show, None, LIM, window=window)
        (v,) = rep.pairs
        assert (v.start, v.end) == (4.0, 6.0)  # merged across the join
        assert v.worst == pytest.approx(1.0, abs=1e-9)
        assert v.time == pytest.approx(5.0, abs=1e-9)
        _same(rep, whole)


def test_a_close_pass_inside_the_last_piece_of_a_window_is_found():
    # closest at t = 4.5 s, inside the piece 4-5 s: the last of the first window of 5 pieces,
    # invisible at the samples (4 m apart at 4 s and 5 s)
    times = np.arange(0.0, 11.0, 1.0)
    show = constant_velocity_show(
        [[-18, 0, 10], [18, 0.5, 10]], [[4, 0, 0], [-4, 0, 0]], times, ["a", "b"]
    )
    d = curve.norm(show.positions[:, 0] - show.positions[:, 1])
    assert d.min() >= 2.0
    rep = check_show(show, None, LIM, window=5)
    (v,) = rep.pairs
    assert (v.start, v.end) == (4.0, 5.0)
    assert v.worst == pytest.approx(0.5, abs=1e-9) and v.time == pytest.approx(4.5, abs=1e-9)


def test_a_memory_mapped_show_is_checked_as_it_is(tmp_path):
    show = _swirl_show(n=10)
    path = tmp_path / "p.npy"
    np.save(path, show.positions)
    vpath = tmp_path / "v.npy"
    np.save(vpath, show.velocities)
    mapped = show.with_(
        positions=np.load(path, mmap_mode="r"), velocities=np.load(vpath, mmap_mode="r")
    )
    _same(check_show(mapped, None, LIM, window=3), check_show(show, None, LIM))


def test_window_must_be_positive():
    with pytest.raises(ValueError, match="window"):
        check_show(_swirl_show(n=3), None, LIM, window=0)
