"""The RTH plan: the builder's entries, the independent check, the export (docs/rth.md)."""

from __future__ import annotations

import json
import math
import zipfile

import numpy as np
import pytest

from flight_helpers import constant_velocity_show
from skyform.contingency.rth import RthPlan, merge_entries, plan_rth
from skyform.core.timed import TimedShow
from skyform.io.export import write_skyc
from skyform.safety.rth import check_rth
from skyform.scenario.model import Limits

LIM = Limits()


def _hover(points, seconds: float = 6.0) -> TimedShow:
    """Drones hovering at ``points`` (n, 3) for ``seconds`` (no takeoff: t = 0 in the air)."""
    p = np.asarray(points, dtype=np.float64)
    n = p.shape[0]
    return TimedShow(
        times=np.array([0.0, seconds]),
        positions=np.stack([p, p]),
        names=tuple(f"d{i}" for i in range(n)),
        colors=("#ffffff",) * n,
        duration=seconds,
        velocities=np.zeros((2, n, 3)),
    )


def test_two_hovering_drones_go_straight_down_home_at_once():
    show = _hover([[0, 0, 10], [10, 0, 10]])
    plan = plan_rth(show, None, LIM)
    # at rest above home: no level flight to speak of, the shortest whole duration, no delay,
    # and every second's entry the same, so one entry per drone after merging
    assert plan.entries(0) == [{"time": 0, "action": "goTo", "target": [0.0, 0.0], "duration": 1}]
    assert plan.entries(1) == [{"time": 0, "action": "goTo", "target": [10.0, 0.0], "duration": 1}]
    rep = check_rth(show, plan, None, LIM, search_m=12.0)
    assert rep.safe, rep.failures
    assert rep.worst_distance == pytest.approx(10.0)  # the two columns, 10 m apart
    assert rep.spot_distance == pytest.approx(10.0)  # and their homes


def test_one_drone_has_no_pair_and_no_other_spot_in_json():
    rep = check_rth(_hover([[0, 0, 10]]), plan_rth(_hover([[0, 0, 10]]), None, LIM), None, LIM)
    assert rep.safe, rep.failures
    d = rep.to_dict()
    assert d["worst_distance"] is None and d["spot_distance"] is None
    json.dumps(d, allow_nan=False)  # strict JSON: no Infinity


def _crossing():
    # A at (0, 0) goes home to (10, 10), B at (10, 0) to (0, 10): the level flights cross at
    # (5, 5); every hold, column and flight is otherwise >= 5 sqrt(2) m from the other drone's
    show = _hover([[0, 0, 10], [10, 0, 10]])
    return show, np.array([[10.0, 10.0], [0.0, 10.0]])


def test_crossing_flights_are_separated_in_time_by_hand():
    show, homes = _crossing()
    plan = plan_rth(show, None, LIM, homes, max_delay_s=None)
    e0, e1 = plan.entries(0), plan.entries(1)
    assert len(e0) == len(e1) == 1
    # L = 10 sqrt 2: D = 4 gives 6 L / D^2 = 5.3 m/s^2 > 4; D = 5 gives 3.39 and 1.5 L / D = 4.2
    assert e0[0]["duration"] == e1[0]["duration"] == 5
    # the first flies at once; the second waits until the first's flight [0, 5] s is over
    # (and a 0.01 s gap): 6 s
    assert "preDelay" not in e0[0] and e1[0]["preDelay"] == 6
    rep = check_rth(show, plan, None, LIM, search_m=8.0)
    assert rep.safe, rep.failures
    assert rep.worst_distance == pytest.approx(5 * math.sqrt(2), abs=1e-6)
    assert rep.max_acceleration == pytest.approx(6 * 10 * math.sqrt(2) / 25)


def test_straight_home_without_delays_fails_the_check_and_names_the_pair():
    show, homes = _crossing()
    bad = [
        {"version": 1, "entries": [{"time": 0, "action": "goTo", "target": list(h), "duration": 5}]}
        for h in homes.tolist()
    ]
    rep = check_rth(show, bad, None, LIM)
    assert not rep.safe
    assert set(rep.worst_pair) == {"d0", "d1"}
    assert rep.worst_distance == pytest.approx(0.0, abs=1e-6)  # the flights meet at (5, 5)
    assert rep.worst_phases == ("level flight", "level flight")
    assert any("d0 and d1" in f or "d1 and d0" in f for f in rep.failures)


def test_too_short_a_duration_fails_the_acceleration_check():
    show, homes = _crossing()
    fast = [
        {
            "version": 1,
            "entries": [
                {"time": 0, "action": "goTo", "target": list(h), "duration": 4, "preDelay": 6 * k}
            ],
        }
        for k, h in enumerate(homes.tolist())
    ]
    rep = check_rth(show, fast, None, LIM)
    assert not rep.safe and rep.max_acceleration == pytest.approx(6 * 10 * math.sqrt(2) / 16)


def test_adjacent_identical_entries_merge_into_the_first():
    a = {"time": 0, "action": "goTo", "target": [1.0, 2.0], "duration": 5}
    b = {**a, "time": 1}
    c = {**a, "time": 2, "preDelay": 3}
    d = {"time": 3, "action": "land"}
    e = {"time": 4, "action": "land"}
    assert merge_entries([a, b, c, d, e]) == [a, c, d]
    plan = RthPlan(
        times=np.arange(3),
        action=np.ones((3, 1), np.int8),
        target=np.array([[[1.0, 2.0]], [[1.0, 2.0]], [[1.0, 2.5]]]),
        duration=np.full((3, 1), 5),
        pre_delay=np.zeros((3, 1), np.int64),
        post_delay=np.zeros((3, 1), np.int64),
    )
    assert [x["time"] for x in plan.entries(0)] == [0, 2]


def test_export_writes_the_rth_plan_schema(tmp_path):
    show, homes = _crossing()
    plan = plan_rth(show, None, LIM, homes, max_delay_s=None)
    (out,) = write_skyc(show, tmp_path / "s.skyc", LIM, rth_plan=plan)
    doc = json.loads(zipfile.ZipFile(out).read("show.json"))
    got = [d["settings"]["rthPlan"] for d in doc["swarm"]["drones"]]
    assert got == plan.to_json()
    for rp in got:
        assert set(rp) == {"version", "entries"} and rp["version"] == 1
        times = [e["time"] for e in rp["entries"]]
        assert all(isinstance(t, int) for t in times) and times == sorted(set(times))
        for e in rp["entries"]:
            assert e["action"] in ("land", "goTo")
            if e["action"] == "goTo":
                assert set(e) <= {"time", "action", "target", "duration", "preDelay", "postDelay"}
                assert len(e["target"]) == 2 and isinstance(e["duration"], int)


def _line_show(n: int = 6):
    """n drones take off vertically from a line of homes 3 m apart, fly 20 m sideways at 15 m
    and land below their last positions: a small flight ground to ground."""
    from skyform.core.timed import concat
    from skyform.flight.profile import time_frames

    homes = np.column_stack([3.0 * np.arange(n), np.zeros(n), np.zeros(n)])
    up = homes + np.array([0.0, 0.0, 15.0])
    over = up + np.array([0.0, 20.0, 0.0])
    down = over - np.array([0.0, 0.0, 15.0])
    legs = [time_frames(np.stack([a, b]), LIM) for a, b in ((homes, up), (up, over), (over, down))]
    return concat(legs, [1.0, 1.0])


def test_a_small_flight_ground_to_ground_passes_the_check():
    show = _line_show()
    plan = plan_rth(show, None, LIM)
    rep = check_rth(show, plan, None, LIM)
    assert rep.safe, rep.failures
    # before the takeoff and after the landing the drones are on the ground: land
    assert all(plan.entries(i)[-1]["action"] == "land" for i in range(show.n_drones))


@pytest.fixture(scope="module")
def hello_lite():
    """show-hello without its formation flight past the trees (the scene that takes the
    planner a minute): 100 drones, takeoff, ring, ball, text, landing home; timed and checked
    by the pipeline. The plan and its check once for the tests below."""
    import yaml

    from skyform.pipeline import fly
    from skyform.show import plan_show, show_from_data
    from test_show import HELLO

    data = yaml.safe_load(HELLO.read_text())
    data["scenes"] = [s for s in data["scenes"] if s["name"] != "move"]
    flight = fly(plan_show(show_from_data(data)))
    obs = flight.result.setup.obstacles
    plan = plan_rth(flight.show, obs, flight.limits)
    return flight, plan, check_rth(flight.show, plan, obs, flight.limits)


@pytest.mark.slow
def test_hello_plan_covers_the_flight_and_keeps_the_limits(hello_lite):
    flight, plan, rep = hello_lite
    show = flight.show
    assert plan.times[-1] == math.floor(show.duration) + 1
    # what the builder decides alone holds whatever the conflicts: speeds, accelerations,
    # spots apart, nothing below the ground
    assert rep.max_speed <= flight.limits.max_speed_xy + 1e-9
    assert rep.max_acceleration <= flight.limits.max_acceleration + 1e-9
    assert rep.spot_distance >= flight.limits.min_distance and rep.min_z >= 0.0
    # after the landing every drone is on the ground: land
    assert all(plan.entries(i)[-1]["action"] == "land" for i in range(show.n_drones))


@pytest.mark.slow
def test_hello_check_agrees_with_the_builders_own_account(hello_lite):
    _, plan, rep = hello_lite
    unresolved = set(plan.info["unresolved_at"])
    if rep.worst_distance < 2.0:  # a separation failure lies in a second the builder reported
        assert math.floor(rep.worst_trigger) in unresolved, (rep.worst_trigger, unresolved)
    if not unresolved:
        assert rep.worst_distance >= 2.0


@pytest.fixture(scope="module")
def rth_result(tmp_path_factory):
    from cli_helpers import planned_line_of_three

    return planned_line_of_three(tmp_path_factory.mktemp("rth"))


def test_check_rth_and_export_rth_on_the_command_line(rth_result, tmp_path):
    """Three drones 6 m apart fly side by side: `check --rth` passes and says so in its JSON;
    `export --rth` writes each drone's plan, and the plan it wrote passes the independent check
    read back from the file."""
    from cli_helpers import in_process

    r = in_process("check", str(rth_result), "--rth", "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout)["rth"]
    # 6 m apart all the way home: no two phases come within min_distance (the search), none
    assert rep["safe"] is True and rep["worst_distance"] is None
    assert rep["spot_distance"] == pytest.approx(6.0)
    out = tmp_path / "show.skyc"
    r = in_process("export", str(rth_result), "-o", str(out), "--rth")
    assert r.returncode == 0, r.stderr
    doc = json.loads(zipfile.ZipFile(out).read("show.json"))
    plans = [d["settings"]["rthPlan"] for d in doc["swarm"]["drones"]]
    assert len(plans) == 3 and all(p["entries"] for p in plans)
    from skyform.pipeline import fly

    flight = fly(rth_result)
    again = check_rth(flight.show, plans, flight.result.setup.obstacles, flight.limits)
    assert again.safe


def test_export_refuses_a_failing_rth_plan(rth_result, tmp_path, monkeypatch):
    """A plan whose check fails is refused: exit 1, one line naming the return-to-home plan,
    nothing written; --force writes it."""
    import dataclasses

    import skyform.safety.rth as rth_mod
    from cli_helpers import in_process

    real = rth_mod.check_rth

    def failing(*a, **k):
        return dataclasses.replace(real(*a, **k), safe=False, failures=["planted failure"])

    monkeypatch.setattr(rth_mod, "check_rth", failing)
    out = tmp_path / "show.skyc"
    r = in_process("export", str(rth_result), "-o", str(out), "--rth")
    assert r.returncode == 1
    assert "return-to-home plan fails its check" in r.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == []
    r = in_process("check", str(rth_result), "--rth")
    assert r.returncode == 1 and "return-to-home: NOT SAFE" in r.stdout
    r = in_process("export", str(rth_result), "-o", str(out), "--rth", "--force")
    assert r.returncode == 0 and out.exists()


def test_rth_paths_by_hand():
    """Hovering drones at rest: the stop point is where they are, then above the target at
    that altitude, then the target on the ground."""
    from skyform.contingency.rth import rth_paths

    show, homes = _crossing()
    plan = plan_rth(show, None, LIM, homes, max_delay_s=None)
    paths = rth_paths(show, plan, LIM, np.array([0.5, 3.2]))
    assert paths.shape == (2, 2, 4, 3)
    want0 = [[0, 0, 10], [0, 0, 10], [10, 10, 10], [10, 10, 0]]
    assert np.allclose(paths[0, 0], want0) and np.allclose(paths[1, 0], want0)
    assert np.allclose(paths[1, 1], [[10, 0, 10], [10, 0, 10], [0, 10, 10], [0, 10, 0]])


def test_the_viewer_draws_the_rth_paths_it_is_given(rth_result, tmp_path):
    pytest.importorskip("plotly")
    from skyform.pipeline import view

    out = tmp_path / "v.html"
    path, report = view(rth_result, out, max_frames=8, with_rth=True)
    text = path.read_text()
    assert report.extra["rth"]["safe"] is True
    assert "return to home (plan passes its check)" in text


def test_braking_drones_are_judged_at_their_stop_distance_once_at_rest():
    """A drone brakes from 8 m/s at 4 m/s^2 (2 s, 8 m) towards a point 2.1 m beside a drone at
    rest: their distance falls to 2.1 m when it stops and stays so. Around each sample the
    bound takes half a step times the speeds there off: at most 0.01 s x 0.84 m/s near 1.8 s
    (x = 7.92 m, 2.1015 m apart), nothing at rest; it used to take 0.01 s x 8 m/s (the speed
    at the command) off every sample, 2.02 m, below min_distance + 2 cm."""
    from skyform.safety.rth import braking_distance

    p = np.array([[0.0, 0.0, 10.0], [8.0, 2.1, 10.0]])
    v = np.array([[8.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    d = braking_distance(p, v, np.array([2.0, 0.0]), 4.0, np.array([0]), np.array([1]))
    assert d[0] == pytest.approx(2.10152 - 0.0084, abs=2e-4)
    # a sound bound: never above the true smallest distance of the sampled motions, finely
    tau = np.linspace(0.0, 3.0, 30001)
    x = 8.0 * np.minimum(tau, 2.0) - 2.0 * np.minimum(tau, 2.0) ** 2
    assert d[0] <= np.hypot(8.0 - x, 2.1).min() + 1e-12


def test_a_column_beside_a_solid_is_judged_at_its_true_clearance():
    """A drone hovers at 10 m above its home, 0.3 m from a 20 m cylinder (clearance 0.3 m >=
    0.2 m everywhere on its way down). The check's 1 m samples alone take half a band
    (10 m / 12 / 2 = 0.42 m) off: -0.12 m, a false failure; refined where they fall short (a
    band in 9 parts of 9.3 cm), 0.3 - 0.046 m, which passes and so is not refined further."""
    from skyform.geometry.obstacles import Cylinder, ObstacleArrays

    show = _hover([[0.0, 0.0, 10.0]])
    obs = ObstacleArrays.of([Cylinder(x=1.3, y=0.0, radius=1.0, height=20.0)])
    plan = [{"version": 1, "entries": [{"time": 0, "action": "goTo", "target": [0.0, 0.0],
                                        "duration": 1}]}]  # fmt: skip
    rep = check_rth(show, plan, obs, LIM)
    assert rep.safe, rep.failures
    assert rep.worst_clearance == pytest.approx(0.3 - 0.5 * (10.0 / 12) / 9)


def test_two_fast_drones_side_by_side_are_confirmed_on_finer_slices():
    """Two drones 2.3 m apart fly side by side at 8 m/s and would brake side by side, 2.3 m
    apart all the way. On a 1/20 s slice each is inflated by 8 m/s x 0.025 s = 0.2 m, and the
    sampled braking bound takes 0.01 s times their relative speed (0) plus 4 m/s^2 x 0.02 s
    off, 0.0008 m: 2.3 - 0.0008 - 0.4 = 1.8992 m, short of 2 m. On halves: 2.3 - 0.0008 - 0.2
    = 2.0992 m, which passes (the two speeds, 0.01 s x 16 m/s, would have taken 0.16 m off:
    passing on quarters only)."""
    from skyform.safety.rth import braking_distance, refine_braking

    p0 = np.array([[0.0, 0.0, 10.0], [0.0, 2.3, 10.0]])
    vel = np.array([[8.0, 0.0, 0.0], [8.0, 0.0, 0.0]])
    show = constant_velocity_show(p0, vel, [0.0, 6.0], names=("a", "b"))
    i, j, infl = np.array([0]), np.array([1]), np.array([0.2, 0.2])
    p, v = show.at(2.5)[0], vel
    tb = np.array([2.0, 2.0])
    assert braking_distance(p, v, tb, 4.0, i, j)[0] - 0.4 == pytest.approx(1.8992)
    d = refine_braking(show, show.curve_velocities(), 2.5, 0.05, i, j, infl, 4.0, 2.0)
    assert d[0] == pytest.approx(2.0992)


def test_two_spots_are_judged_at_their_distance_whatever_the_speed_before():
    """Two drones fly at 8 m/s, 20 m apart in height, to spots 2.05 m apart, and descend at
    the same time. Their columns and spots do not move with the trigger, so they are 2.05 m
    apart (it used to take both inflations, 0.2 m each at 8 m/s, off them too: 1.65 m)."""
    p0 = np.array([[0.0, 0.0, 10.0], [0.0, 20.0, 30.0]])
    vel = np.array([[8.0, 0.0, 0.0], [8.0, 0.0, 0.0]])
    show = constant_velocity_show(p0, vel, [0.0, 6.0], names=("a", "b"))
    plan = [
        {"version": 1, "entries": [{"time": 0, "action": "goTo", "target": t, "duration": 20}]}
        for t in ([100.0, 0.0], [100.0, 2.05])
    ]
    rep = check_rth(show, plan, None, LIM, search_m=3.0)
    assert rep.safe, rep.failures
    assert rep.worst_distance == pytest.approx(2.05)
    assert rep.spot_distance == pytest.approx(2.05)


def test_a_plan_among_far_moving_solids_passes_as_without_them():
    """The check judges the phases against a moving solid where it is at the same instant: a
    solid that sails 500 m away changes nothing (before, any moving solid failed the plan)."""
    from skyform.geometry.obstacles import ObstacleArrays
    from skyform.scenario.model import Scenario

    show, homes = _crossing()
    plan = plan_rth(show, None, LIM, homes, max_delay_s=None)
    assert check_rth(show, plan, None, LIM).safe  # the same plan, no solid
    far = (
        Scenario.model_validate(
            {
                "name": "far",
                "drones": [{"start": [0, 0, 10], "goal": [10, 10, 10]}],
                "obstacles": [
                    {
                        "type": "cylinder",
                        "radius": 1,
                        "height": 5,
                        "motion": {"path": [[0, 500, 500], [10, 520, 500]]},
                    }
                ],
            }
        )
        .setup()
        .obstacles
    )
    assert isinstance(far, ObstacleArrays) and far.motions
    rep = check_rth(show, plan, far, LIM)
    assert rep.safe, rep.failures
    assert rep.worst_clearance == math.inf  # nothing came within reach of it


def _entry_at(doc: dict, t: float) -> dict:
    """The entry that applies to a command at ``t``: the last with time <= t."""
    return [e for e in doc["entries"] if e["time"] <= t][-1]


def _resimulate(show, docs, t, smooth: bool, w: float, amax: float, dtau: float):
    """What every drone flies after a command at ``t``, sampled every ``dtau`` s: (k, n, 3).
    Written from the execution model alone (docs/method.md, "Return to home"): brake along
    the velocity at ``amax``, wait preDelay, fly level to above the target over duration
    (constant speed or smoothstep), wait postDelay, descend at ``w`` m/s, stay down."""
    eps = 1e-6
    p = show.at(t)[0]
    if t < show.duration:
        t0, t1 = max(t - eps, 0.0), min(t + eps, show.duration)
        v = (show.at(t1)[0] - show.at(t0)[0]) / (t1 - t0)
    else:
        v = np.zeros_like(p)
    plans = []
    for i in range(show.n_drones):
        sp = float(np.linalg.norm(v[i]))
        tb = sp / amax
        s = p[i] + v[i] * sp / (2 * amax)
        e = _entry_at(docs[i], t)
        if e["action"] == "goTo":
            pre, dur, post = e.get("preDelay", 0), e["duration"], e.get("postDelay", 0)
            g = np.array(e["target"], dtype=float)
        else:
            pre, dur, post, g = 0, 0, 0, s[:2].copy()
        plans.append((sp, tb, s, pre, dur, post, g))
    end = max(tb + pre + dur + post + max(s[2], 0) / w for sp, tb, s, pre, dur, post, g in plans)
    tau = np.arange(0.0, end + 1.0, dtau)
    out = np.empty((tau.size, show.n_drones, 3))
    for i, (sp, tb, s, pre, dur, post, g) in enumerate(plans):
        unit = v[i] / sp if sp > 0 else np.zeros(3)
        tt = np.minimum(tau, tb)
        pos = p[i] + unit * (sp * tt - 0.5 * amax * tt * tt)[:, None]
        top = np.array([g[0], g[1], s[2]])
        if dur > 0:
            sig = np.clip((tau - tb - pre) / dur, 0.0, 1.0)
            u = 3 * sig**2 - 2 * sig**3 if smooth else sig
            fly = tau > tb + pre
            pos[fly] = s + u[fly, None] * (top - s)
        down = tau > tb + pre + dur + post
        z = np.maximum(s[2] - w * (tau - (tb + pre + dur + post)), 0.0)
        pos[down] = np.column_stack([np.full(down.sum(), g[0]), np.full(down.sum(), g[1]),
                                     z[down]])  # fmt: skip
        out[:, i] = pos
    return out


def test_the_check_bounds_a_dense_resimulation_from_below():
    """Three drones in motion (two pass each other 2.5 m apart at 6 m/s, a third crosses
    their way), homes that make their ways cross: the builder's plan, re-simulated from the
    model alone for commands every 0.1 s (not the check's triggers), both progress laws,
    descents at 1 and 3 m/s, every 5 ms. The check's worst distance is a lower bound of every
    distance the re-simulation sees (less its sampling, 16 m/s x 2.5 ms), and a plan the check
    passes keeps min_distance in it."""
    p0 = np.array([[0.0, 0.0, 10.0], [30.0, 2.5, 10.0], [0.0, 10.0, 11.0]])
    vel = np.array([[6.0, 0.0, 0.0], [-6.0, 0.0, 0.0], [0.0, -3.0, 0.0]])
    show = constant_velocity_show(p0, vel, [0.0, 5.0])
    homes = np.array([[20.0, -6.0], [5.0, 6.0], [12.0, -3.0]])
    plan = plan_rth(show, None, LIM, homes, max_delay_s=None)
    rep = check_rth(show, plan, None, LIM, search_m=40.0)
    docs = plan.to_json()
    amax = float(LIM.max_acceleration)
    seen = np.inf
    for t in np.arange(0.013, math.floor(show.duration) + 2, 0.1):
        for smooth in (False, True):
            for w in (1.0, 3.0):
                x = _resimulate(show, docs, float(t), smooth, w, amax, 0.005)
                for i in range(3):
                    for j in range(i + 1, 3):
                        seen = min(seen, float(np.linalg.norm(x[:, i] - x[:, j], axis=1).min()))
    assert rep.worst_distance <= seen + 0.04
    assert seen < 40.0  # the bound was searched that far: the comparison is not vacuous
    if rep.safe:
        assert seen >= LIM.min_distance - 0.04


def test_skipped_triggers_lose_no_conflict():
    """The builder's conflict search skips triggers where the distance at an earlier one,
    less how far the segment ends may move in between, stays clear. On random segments whose
    ends move at most ``step`` per trigger it finds exactly the pairs that a brute-force
    evaluation of every trigger finds (the check's own segment distance)."""
    from skyform.contingency.rth import phase_conflicts
    from skyform.safety.rth import seg_dist

    rng = np.random.default_rng(7)
    n, F, K, need = 24, 2, 40, 2.0
    step = rng.uniform(0.0, 0.3, n)
    a0 = rng.uniform(0.0, 20.0, (n, F, 3))
    b0 = a0 + rng.normal(0.0, 3.0, (n, F, 3))
    da = rng.normal(0.0, 1.0, (n, F, 3))
    db = rng.normal(0.0, 1.0, (n, F, 3))
    da *= (step / np.linalg.norm(da, axis=-1).max(axis=1))[:, None, None]
    db *= (step / np.linalg.norm(db, axis=-1).max(axis=1))[:, None, None]
    k = np.arange(K)[:, None, None, None]
    seg_a, seg_b = a0[None] + k * da[None], b0[None] + k * db[None]
    infl = rng.uniform(0.0, 0.1, n)
    pad = (need / 2 + infl)[:, None, None]
    lo = (np.minimum(seg_a, seg_b).min(axis=0) - pad).reshape(-1, 3)
    hi = (np.maximum(seg_a, seg_b).max(axis=0) + pad).reshape(-1, 3)
    rec = phase_conflicts(lo, hi, seg_a, seg_b, np.ones((n, F), bool), infl,
                          np.zeros((F, F), bool), need, step)  # fmt: skip
    got = {frozenset({(int(r[0]), int(r[1])), (int(r[2]), int(r[3]))}) for r in rec}
    want = set()
    for i in range(n):
        for j in range(i + 1, n):
            for x in range(F):
                for y in range(F):
                    d = min(seg_dist(seg_a[q, i, x], seg_b[q, i, x], seg_a[q, j, y],
                                     seg_b[q, j, y]) for q in range(K))  # fmt: skip
                    if d - infl[i] - infl[j] < need:
                        want.add(frozenset({(i, x), (j, y)}))
    assert len(want) > 5  # the random scene has conflicts to find
    assert got == want


def _dense_convoy():
    """36 drones in three layers 2.1 m apart (4 x 3 each, 2.2 m apart, every other layer
    shifted by half a spacing) flying at 7 m/s diagonally for 1 s, homes 20 m behind them: a
    dense formation in fast motion whose ways home cross the holds of the drones behind.
    The construction before the ranked one left 17 conflicts of its second 0 unresolved
    (-0.175 m, a hold against a level flight)."""
    xs, ys = np.meshgrid(np.arange(3) * 2.2, np.arange(4) * 2.2, indexing="ij")
    lay = np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, 10.0)])
    shift = [np.array([k % 2 * 1.1, k % 2 * 1.1, 2.1 * k]) for k in range(3)]
    p0 = np.concatenate([lay + d for d in shift])
    u = np.array([2.0, 1.0, 0.0]) / math.sqrt(5.0)
    show = constant_velocity_show(p0, np.tile(7.0 * u, (36, 1)), [0.0, 1.0])
    g = np.stack(np.meshgrid(np.arange(6) * 3.0 - 20.0, np.arange(6) * 3.0 - 10.0,
                             indexing="ij"), -1).reshape(-1, 2)  # fmt: skip
    return show, g


def test_a_dense_formation_in_fast_motion_is_resolved_and_passes_the_check():
    show, homes = _dense_convoy()
    plan = plan_rth(show, None, LIM, homes)
    assert plan.info["unresolved"] == 0 and plan.info["unresolved_seconds"] == 0
    assert plan.info["ranked_seconds"] >= 1  # the home targets alone leave conflicts
    rep = check_rth(show, plan, None, LIM)
    assert rep.safe, rep.failures
    # the layers are 2.1 m apart: the check measures pairs down to min_distance, no closer
    assert LIM.min_distance <= rep.worst_distance < 2.1
    assert rep.spot_distance >= LIM.min_distance


@pytest.mark.slow
def test_the_dense_formation_keeps_min_distance_in_a_resimulation():
    """The plan of the dense formation re-simulated from the model alone (commands every
    0.1 s, both progress laws, descents at 1 and 3 m/s, every 5 ms): every two drones keep
    min_distance (less the sampling, 14 m/s x 2.5 ms), and the check's worst distance is a
    lower bound of what the re-simulation sees."""
    show, homes = _dense_convoy()
    plan = plan_rth(show, None, LIM, homes)
    rep = check_rth(show, plan, None, LIM)
    docs = plan.to_json()
    amax = float(LIM.max_acceleration)
    eye = np.eye(show.n_drones, dtype=bool)
    seen = np.inf
    for t in np.arange(0.013, math.floor(show.duration) + 2, 0.1):
        for smooth in (False, True):
            for w in (1.0, 3.0):
                x = _resimulate(show, docs, float(t), smooth, w, amax, 0.005)
                for c in range(0, x.shape[0], 400):
                    q = x[c : c + 400]
                    d2 = ((q[:, :, None] - q[:, None, :]) ** 2).sum(axis=-1)
                    d2[:, eye] = np.inf
                    seen = min(seen, math.sqrt(float(d2.min())))
    assert seen >= LIM.min_distance - 0.04
    assert rep.worst_distance <= seen + 0.04


def test_a_pair_short_at_the_coarse_trigger_is_judged_on_finer_parts():
    """Two drones one above the other, 2.1 m apart, flying side by side at 8 m/s: their
    brakings, holds and level flights stay 2.1 m apart, but the inflation of the check's 1/40 s
    slice (8 m/s x 1/80 s = 0.1 m each) alone would make them 1.9 m; judged on finer parts of
    the slice (the inflation halved with each halving) and on the relative speed of their
    braking (zero here), the builder's plan passes, at a distance between min_distance and
    2.1 m."""
    show = constant_velocity_show([[0.0, 0.0, 10.0], [0.0, 0.0, 12.1]],
                                  [[8.0, 0.0, 0.0], [8.0, 0.0, 0.0]], [0.0, 2.0])  # fmt: skip
    plan = plan_rth(show, None, LIM, np.array([[40.0, 0.0], [40.0, 3.0]]))
    rep = check_rth(show, plan, None, LIM)
    assert rep.safe, rep.failures
    assert LIM.min_distance <= rep.worst_distance < 2.1


def test_the_braking_ends_when_at_rest_whatever_the_delay():
    """A at 8 m/s along y = 0 (for 1 s, then at rest at x = 8) brakes over x in [8 t, 8 t + 8];
    C hovers 3 m beside that segment at x = 4 and flies across it to the other side. C's level
    flight meets A's braking (window [0, 2 s]) but not A's hold point (4 m away): with C's
    preDelay 3 s it flies after the braking, whatever A's preDelay (10 s); with none, it
    crosses A's braking."""
    show = constant_velocity_show([[0.0, 0.0, 10.0], [4.0, 3.0, 10.0]],
                                  [[8.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [0.0, 1.0])  # fmt: skip

    def plan(pre_c: int):
        a = [{"time": 0, "action": "goTo", "target": [12.0, 0.0], "duration": 3,
              "preDelay": 10}]  # fmt: skip
        c = [{"time": 0, "action": "goTo", "target": [4.0, -3.0], "duration": 4}]
        if pre_c:
            c[0]["preDelay"] = pre_c
        return [{"version": 1, "entries": a}, {"version": 1, "entries": c}]

    ok = check_rth(show, plan(3), None, LIM)
    assert ok.safe, ok.failures
    bad = check_rth(show, plan(0), None, LIM)
    assert not bad.safe
    assert set(bad.worst_phases) == {"braking", "level flight"}
    assert bad.worst_distance < 0.1  # the flight crosses the braking segment


def _two_segments(gap0: float, closing: float, k: int):
    """Two drones, one phase each: parallel unit segments ``gap0 - closing * m`` m apart at
    trigger m (m < k), and their boxes over the second."""
    m = np.arange(k, dtype=np.float64)
    a = np.zeros((k, 2, 1, 3))
    a[:, 1, 0, 0] = gap0 - closing * m
    b = a.copy()
    b[..., 2] += 1.0
    lo = np.minimum(a, b).min(axis=0).reshape(-1, 3) - 1.0
    hi = np.maximum(a, b).max(axis=0).reshape(-1, 3) + 1.0
    return lo, hi, a, b


def test_the_lipschitz_skip_is_exact_and_ends_where_an_integer_would_overflow():
    from numba import njit

    from skyform.core.curve import next_index

    @njit
    def compiled(k, spare, rate, end):
        return next_index(k, spare, rate, end)

    assert compiled(0, 8.0, 0.25, 45) == 33  # 8 m of spare at 0.25 m per index
    assert compiled(0, 8.0, 0.25, 33) == 33 and compiled(0, 8.0, 0.25, 20) == 20
    assert compiled(0, 8.0, 1e-20, 40) == 40  # 8e20 indices: past any 64-bit integer
    assert compiled(5, 8.0, 0.0, 40) == 40  # nothing moves: nothing left to test
    assert compiled(5, math.nan, 0.25, 40) == 6  # a NaN skips nothing


def test_the_phase_search_skips_by_its_lipschitz_bound_and_never_overflows():
    from skyform.contingency.rth import phase_conflicts

    present = np.ones((2, 1), dtype=bool)
    skip = np.zeros((1, 1), dtype=bool)
    infl = np.zeros(2)
    # closing 0.25 m per trigger (0.125 m each): the first trigger short of 2 m is the 33rd
    # (10 - 0.25 * 33 = 1.75 m), found in one skip of 8 / 0.25 = 32 triggers
    lo, hi, a, b = _two_segments(10.0, 0.25, 45)
    rec = phase_conflicts(lo, hi, a, b, present, infl, skip, 2.0, np.full(2, 0.125))
    assert rec.shape == (1, 5) and sorted(rec[0, [0, 2]].tolist()) == [0.0, 1.0]
    assert rec[0, 4] == pytest.approx(1.75, abs=1e-12)
    # drones all but at rest (a bound of 1e-20 m per trigger): 8 m / 1e-20 m triggers is past
    # any 64-bit integer. Sixty drones, half of them so still: the compiled search finds exactly
    # the pairs of the same search run by Python (whose integers do not overflow); with the
    # quotient converted unchecked it read out of its arrays (97 pairs for 58 in one run)
    rng = np.random.default_rng(0)
    n, F, k = 60, 3, 40
    base = rng.uniform(0.0, 30.0, (n, F, 3))
    drift = rng.normal(0.0, 0.02, (n, F, 3))
    step = np.where(np.arange(n) % 2 == 0, 1e-20, 0.05)
    drift *= (step > 1e-10)[:, None, None]
    a = base[None] + np.arange(k)[:, None, None, None] * drift[None]
    b = a + rng.normal(0.0, 1.0, (n, F, 3))[None]
    lo = np.minimum(a, b).min(axis=0).reshape(-1, 3) - 1.5
    hi = np.maximum(a, b).max(axis=0).reshape(-1, 3) + 1.5
    args = (lo, hi, a, b, np.ones((n, F), bool), np.zeros(n), np.zeros((F, F), bool), 2.0, step)
    got, want = phase_conflicts(*args), phase_conflicts.py_func(*args)

    def rows(r):
        return sorted(map(tuple, np.round(r, 9).tolist()))

    assert len(want) == 58 and rows(got) == rows(want)


# --- a moving solid (docs/method.md, "Return to home", "Moving solids") ---------------------


def _mast(moving: bool = True):
    """A mast (radius 1.5 m, 25 m high) sailing north along x = -10 at 1 m/s, from y = -30 at
    t = 0; ``moving=False``: standing where its path begins."""
    from skyform.geometry.motion import Motion
    from skyform.geometry.obstacles import Cylinder, ObstacleArrays

    mast = Cylinder(-10.0, -30.0, 1.5, 25.0)
    if not moving:
        return ObstacleArrays.of([mast])
    return ObstacleArrays.of([mast], (Motion(np.array([0.0, 60.0]), np.array([[0, 0], [0, 60]])),))


def _dense_mast_clearance(show, plan, t_cmd, dtau: float = 0.01) -> float:
    """The smallest true clearance of every drone from the mast at the same instant, for RTH
    commands at the times ``t_cmd``, both progress laws, descents at 1 and 3 m/s, every
    ``dtau`` s (:func:`_resimulate`); the mast's position computed here (x = -10, y = -30 + t,
    held after t = 60), its clearance by hand (the side, the top)."""
    docs = plan.to_json()
    amax = float(LIM.max_acceleration)
    seen = np.inf
    for t in t_cmd:
        for smooth in (False, True):
            for w in (1.0, 3.0):
                x = _resimulate(show, docs, float(t), smooth, w, amax, dtau)
                tau = float(t) + dtau * np.arange(x.shape[0])
                yc = -30.0 + np.minimum(tau, 60.0)
                rho = np.hypot(x[..., 0] + 10.0, x[..., 1] - yc[:, None])
                dr, dz = rho - 1.5, x[..., 2] - 25.0
                c = np.where((dr > 0) | (dz > 0),
                             np.hypot(np.maximum(dr, 0), np.maximum(dz, 0)),
                             np.maximum(dr, dz))  # fmt: skip
                seen = min(seen, float(c.min()))
    return seen


@pytest.fixture(scope="module")
def mast_case():
    """One drone hovering at (0, 0, 10) for 40 s, its home at (-20, 0): its way home crosses
    the mast's course, which the mast crosses at t = 30 s."""
    show = _hover([[0.0, 0.0, 10.0]], seconds=40.0)
    return show, np.array([[-20.0, 0.0]])


def test_a_plan_as_if_the_mast_stood_still_flies_through_it(mast_case):
    """Planned against the mast standing where its path begins, every entry flies home across
    the course: the check against the moving mast fails it, by the mast's radius (the level
    flight passes through its axis), and the dense re-simulation finds the same collision."""
    show, homes = mast_case
    plan = plan_rth(show, _mast(moving=False), LIM, homes)
    assert (plan.target[:, 0] == homes[0]).all()
    rep = check_rth(show, plan, _mast(), LIM)
    assert not rep.safe
    assert any("moving" in f and "clearance" in f for f in rep.failures), rep.failures
    assert rep.worst_clearance == pytest.approx(-1.5, abs=0.01)  # through the axis
    seen = _dense_mast_clearance(show, plan, np.arange(24.0, 30.0, 0.1))  # at x = -10 at T + 3
    assert rep.worst_clearance <= seen + 1e-3  # a lower bound of what flies
    assert seen == pytest.approx(-1.5, abs=0.05)  # and what flies is that close


def test_the_plan_against_the_moving_mast_keeps_clear_of_it(mast_case):
    """The builder sees the mast swept over each second's return flights: while it crosses the
    way home the drone lands where it is (a spot below itself, off the course for ever), before
    and after it flies home. The check passes it, and the dense re-simulation from the model
    alone, commands every 0.25 s while the mast is near, keeps min_clearance and is never
    below the check's bound."""
    show, homes = mast_case
    plan = plan_rth(show, _mast(), LIM, homes)
    home = (np.abs(plan.target[:, 0] - homes[0]).max(axis=1) < 1e-9) & (plan.action[:, 0] == 1)
    assert home[:10].all() and home[36:].all()  # far from the crossing: home
    assert not home[26:31].any()  # the mast crosses the way home then
    rep = check_rth(show, plan, _mast(), LIM)
    assert rep.safe, rep.failures
    # before t = 18 s the mast stays > 10 m from every way the drone may fly
    seen = _dense_mast_clearance(show, plan, np.arange(18.013, 41.0, 0.25))
    assert seen >= LIM.min_clearance - 1e-3
    assert rep.worst_clearance <= seen + 1e-3
