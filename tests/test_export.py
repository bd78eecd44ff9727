"""Export: the lights bytecode by hand, the .skyc read back against the timed show to 1 cm,
the CSV ZIP, refusal of unsafe shows, and the drone limit of .skyc."""

import base64
import csv
import io
import itertools
import json
import zipfile

import numpy as np
import pytest

from flight_helpers import constant_velocity_show, crossing_result
from skyform import load_scenario, pipeline, plan, save_result
from skyform.core.timed import TimedShow
from skyform.flight import firmware
from skyform.flight.smooth import time_synchronous
from skyform.io import export
from skyform.scenario.model import Limits


@pytest.mark.parametrize(
    ("value", "expected"),
    [(0, "00"), (1, "01"), (127, "7f"), (128, "8001"), (500, "f403"), (624485, "e58e26")],
)
def test_leb128_by_hand(value, expected):
    assert export.leb128(value).hex() == expected


def test_lights_program_by_hand():
    # SET_COLOR=4, r, g, b, 10 s = 500 ticks of 20 ms = LEB128 f4 03, END=0
    assert export.lights_program("#ff8000", 10.0) == bytes([4, 0xFF, 0x80, 0x00, 0xF4, 0x03, 0])
    # 0.03 s is 1.5 ticks: rounded up, so the colour lasts the whole show
    assert export.lights_program("#000000", 0.03) == bytes([4, 0, 0, 0, 2, 0])
    assert export.lights_program("#ffffff", 0.0) == bytes([4, 255, 255, 255, 0, 0])


@pytest.fixture(scope="module")
def seed():
    res = plan(load_scenario("seed-triangle"))
    return res, time_synchronous(res)


def _bezier(p0, c, p1, u):
    """Evaluate one segment as Skybrush does: straight, or cubic with two control points."""
    p0, p1 = np.asarray(p0), np.asarray(p1)
    if not c:
        return (1 - u) * p0 + u * p1
    c1, c2 = np.asarray(c[0]), np.asarray(c[1])
    return (1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * c1 + 3 * (1 - u) * u**2 * c2 + u**3 * p1


def test_skyc_reads_back_to_one_centimetre(seed, tmp_path):
    _, show = seed
    (path,) = export.write_skyc(show, tmp_path / "show.skyc", Limits(), title="seed")
    with zipfile.ZipFile(path) as zf:
        assert zf.namelist() == ["show.json"]
        doc = json.loads(zf.read("show.json"))
    assert doc["version"] == 1
    assert doc["settings"]["validation"]["minDistance"] == 2.0
    assert doc["settings"]["validation"]["maxVelocityXY"] == 8.0
    assert doc["meta"]["segments"]["show"] == [0.0, show.duration]
    assert doc["settings"]["cues"]["items"][0]["time"] == 0.0
    drones = doc["swarm"]["drones"]
    assert [d["settings"]["name"] for d in drones] == list(show.names)
    mid_t = 0.5 * (show.times[:-1] + show.times[1:])
    truth_mid = show.at(mid_t)
    for i, d in enumerate(drones):
        s = d["settings"]
        assert d["type"] == "generic"
        np.testing.assert_allclose(s["home"], show.positions[0, i], atol=1e-3)
        tr = s["trajectory"]
        pts = tr["points"]
        # in the air from start to end: no final descent, so the landing time is the end
        assert tr["landingTime"] == round(show.duration, 3) and tr["takeoffTime"] == 0.0
        t = np.array([p[0] for p in pts])
        np.testing.assert_allclose(t, show.times, atol=1e-9)
        assert np.all(np.diff(t) > 0) and pts[0][2] == []
        assert all(len(p[2]) in (0, 2) for p in pts)
        xyz = np.array([p[1] for p in pts])
        assert np.abs(xyz - show.positions[:, i]).max() < 0.01
        # the segment between samples is the flown curve too
        mid = np.array(
            [_bezier(pts[k][1], pts[k + 1][2], pts[k + 1][1], 0.5) for k in range(len(pts) - 1)]
        )
        assert np.abs(mid - truth_mid[:, i]).max() < 0.01
        lights = base64.b64decode(s["lights"]["data"])
        assert lights == export.lights_program(show.colors[i], show.duration)


def test_colours_come_from_the_scenario(tmp_path):
    from flight_helpers import hand_result, line

    res = hand_result(
        np.stack([line([0, 0, 5], [100, 0, 5], 1001), line([0, 5, 5], [100, 5, 5], 1001)], axis=1),
        colors=["#ff0000", "#00ff7f"],
    )
    show = time_synchronous(res)
    (path,) = export.write_skyc(show, tmp_path / "c.skyc", Limits())
    doc = json.loads(zipfile.ZipFile(path).read("show.json"))
    data = [base64.b64decode(d["settings"]["lights"]["data"]) for d in doc["swarm"]["drones"]]
    assert [b[1:4] for b in data] == [bytes([255, 0, 0]), bytes([0, 255, 127])]
    # cruising straight at constant speed is a straight segment: no control points
    straight = export.bezier_pieces(show)[2]
    pts = doc["swarm"]["drones"][0]["settings"]["trajectory"]["points"]
    assert straight[:, 0].sum() > 10
    assert [p[2] == [] for p in pts[1:]] == straight[:, 0].tolist()
    z = export.write_csv_zip(show, tmp_path / "c.zip")
    with zipfile.ZipFile(z) as zf:
        assert zf.namelist() == ["d0001.csv", "d0002.csv"]
        rows = list(csv.reader(io.StringIO(zf.read("d0002.csv").decode())))
    assert rows[0] == ["time_s", "x_m", "y_m", "z_m", "r", "g", "b"]
    assert len(rows) == show.n_samples + 1
    assert rows[1] == ["0.000", "0.000", "5.000", "5.000", "0", "255", "127"]
    last = [float(v) for v in rows[-1][:4]]
    assert last == pytest.approx([show.duration, 100.0, 5.0, 5.0], abs=1e-3)


def test_csv_names_that_clash_get_numbers():
    assert export.csv_member_names(["a", "A", "b"]) == ["00001_a.csv", "00002_A.csv", "00003_b.csv"]
    assert export.csv_member_names(["a", "b"]) == ["a.csv", "b.csv"]


def test_a_show_larger_than_a_console_takes_is_written_in_parts(tmp_path):
    n = 11
    show = constant_velocity_show(
        np.column_stack([np.arange(n) * 3.0, np.zeros(n), np.full(n, 5.0)]),
        np.zeros((n, 3)),
        [0.0, 1.0],
    )
    assert export.skyc_paths(tmp_path / "big.skyc", n, per_file=11) == [tmp_path / "big.skyc"]
    paths = export.write_skyc(show, tmp_path / "big.skyc", Limits(), per_file=4)
    assert [p.name for p in paths] == ["big-1of3.skyc", "big-2of3.skyc", "big-3of3.skyc"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [p.name for p in paths]  # no temps
    names = []
    for p in paths:
        doc = json.loads(zipfile.ZipFile(p).read("show.json"))
        assert doc["meta"]["segments"]["show"] == [0.0, 1.0]
        names.append([d["settings"]["name"] for d in doc["swarm"]["drones"]])
    assert [len(x) for x in names] == [4, 3, 4]  # cuts at round(11 k / 3)
    assert list(itertools.chain(*names)) == list(show.names)  # every drone once, in order


def test_parts_are_renamed_only_when_all_are_complete(tmp_path, monkeypatch):
    n = 6
    show = constant_velocity_show(
        np.column_stack([np.arange(n) * 3.0, np.zeros(n), np.full(n, 5.0)]),
        np.zeros((n, 3)),
        [0.0, 1.0],
    )
    real = export.drone_lights

    def fail_on_the_last(sh, i):
        if i == n - 1:
            raise RuntimeError("disk full")
        return real(sh, i)

    monkeypatch.setattr(export, "drone_lights", fail_on_the_last)
    with pytest.raises(RuntimeError, match="disk full"):
        export.write_skyc(show, tmp_path / "big.skyc", Limits(), per_file=3)
    assert not any(tmp_path.iterdir())


def test_ground_times_by_hand():
    # one drone: on the ground until t = 1, climbs to 5 m by t = 3, flies level to x = 10 by
    # t = 5, hovers until 6, descends to the ground by t = 8, waits until 9
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    x = np.array([0, 0, 0, 0, 5, 10, 10, 10, 10, 10.0])
    z = np.array([0, 0, 2.5, 5, 5, 5, 5, 2.5, 0, 0.0])
    pos = np.stack([x, np.zeros_like(x), z], axis=1)[:, None, :]
    show = TimedShow(t, pos, ("a",), ("#ffffff",), 9.0, velocities=np.zeros_like(pos))
    takeoff, landing = export.ground_times(show)
    assert takeoff.tolist() == [1.0] and landing.tolist() == [6.0]


def test_unsafe_show_is_refused_and_nothing_is_written(tmp_path):
    save_result(crossing_result(gap=0.5), tmp_path / "R")
    out = tmp_path / "R" / "show.skyc"
    with pytest.raises(export.UnsafeShowError, match="separation") as e:
        pipeline.export(tmp_path / "R", "skyc", out)
    assert not e.value.report.safe
    assert sorted(p.name for p in (tmp_path / "R").iterdir()) == sorted(
        ["trajectory.csv", "trajectory.npz", "metrics.json", "events.csv", "scenario.yaml"]
    )
    rep = pipeline.export(tmp_path / "R", "skyc", out, force=True)
    assert not rep.safe and out.is_file()


def test_file_name_must_match_the_format(tmp_path):
    with pytest.raises(export.ExportError, match=r"\*\.zip"):
        pipeline.export(tmp_path, "csv", tmp_path / "x.csv")


def test_a_still_show_exports(tmp_path):
    show = TimedShow(np.zeros(1), np.zeros((1, 1, 3)), ("solo",), ("#123456",), 0.0)
    (path,) = export.write_skyc(show, tmp_path / "s.skyc", Limits())
    doc = json.loads(zipfile.ZipFile(path).read("show.json"))
    assert doc["swarm"]["drones"][0]["settings"]["trajectory"]["points"] == [[0.0, [0, 0, 0], []]]


def test_size_estimate_by_hand():
    # one drone: hover 0-1 s (3 bytes), a straight climb 1-2 s (x, y constant: 3 + 2 = 5),
    # then a cubic in x and z (3 + 2 x 3 + 2 x 3 = 15); header 9 bytes
    t = np.array([0.0, 1.0, 2.0, 3.0])
    p = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 3], [4, 0, 5]], dtype=float)[:, None]
    v = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 3], [0, 0, 0]], dtype=float)[:, None]
    show = TimedShow(t, p, ("a",), ("#ffffff",), 3.0, velocities=v)
    # the climb 1-2 s has v = 0 then 3 m/s: not straight, a cubic in z only (3 + 6)
    assert export.trajectory_sizes(show).tolist() == [9 + 3 + 9 + 15]
    # a hover longer than 65.535 s needs two segments
    long = TimedShow(np.array([0.0, 100.0]), np.zeros((2, 1, 3)), ("a",), ("#fff000",), 100.0)
    assert export.trajectory_sizes(long).tolist() == [9 + 2 * 3]


def test_keyframe_lights_by_hand():
    # red held 1 s (50 ticks = 32 hex), fade to blue over 2 s (100 = 64), hold to 4 s, END
    prog = export.keyframe_program(
        np.array([1.0, 3.0]), np.array([[255, 0, 0], [0, 0, 255]], np.uint8), 4.0
    )
    assert prog.hex() == "04ff0000" + "32" + "080000ff" + "64" + "040000ff" + "32" + "00"


def test_a_twenty_minute_show_fits_skybrush_size_limit():
    from flight_helpers import hand_result
    from skyform.pipeline import TimingOptions, fly

    # over 20 minutes on circles of 10 m at 1 m/s: 13,500 iterations of 0.1 m (the smoothing
    # may cut the circles a little inside)
    frames = 13_501
    ang = np.arange(frames) * 0.1 / 10.0
    path = np.stack([10 * np.cos(ang), 10 * np.sin(ang), 10 + 2 * np.sin(ang / 7)], axis=1)
    lim = {"max_speed_xy": 1.0, "max_speed_z": 1.0, "max_acceleration": 1.0}
    res = hand_result(path[:, None], limits=lim)
    f = fly(
        res, timing=TimingOptions(shortcut=False)
    )  # every planned point in order (shortcuts fly straight)
    assert f.report.safe
    assert f.report.extra["flight"]["duration_s"] >= 1200.0
    size = int(export.check_sizes(f.show).max())
    assert size < export.SKYBRUSH_MAX_TRAJECTORY_BYTES
    # unfitted, one cubic every 0.2 s would not fit: the test can fail
    unfitted = fly(res, timing=TimingOptions(fit_tolerance_m=None, shortcut=False))
    assert export.trajectory_sizes(unfitted.show).max() > export.SKYBRUSH_MAX_TRAJECTORY_BYTES
    with pytest.raises(export.TooLargeError, match=r"drone d0001: trajectory of [\d,]+ bytes"):
        export.check_sizes(unfitted.show)
    # the fit stays within its tolerance of the timed curve
    from skyform.flight.fit import deviation

    assert deviation(f.show, unfitted.show) <= 0.05 + 1e-9


def _z_at(points, t):
    """Altitude of a .skyc trajectory at time t (evaluating its segments as Skybrush does)."""
    for (t0, p0, _), (t1, p1, c) in itertools.pairwise(points):
        if t0 <= t <= t1:
            return float(_bezier(p0, c, p1, (t - t0) / (t1 - t0))[2])
    return float(points[-1][1][2])


def test_exported_skyc_flies_from_the_ground_to_the_ground(tmp_path):
    from flight_helpers import hand_result, line

    # three drones in a row at 10-14 m, 3 m apart, flying 40 m; and two stacked above each
    # other (homes below them would clash: they get takeoff grid homes)
    frames = 401
    a = line([0, 0, 10], [40, 0, 10], frames)
    b = line([0, 3, 12], [40, 3, 12], frames)
    c = line([0, 6, 14], [40, 6, 14], frames)
    d = line([0, 20, 10], [40, 20, 10], frames)
    e = line([0, 20, 13], [40, 20, 13], frames)
    res = hand_result(np.stack([a, b, c, d, e], axis=1))
    save_result(res, tmp_path / "R")
    out = tmp_path / "show.skyc"
    rep = pipeline.export(tmp_path / "R", "skyc", out)
    assert rep.safe
    doc = json.loads(zipfile.ZipFile(out).read("show.json"))
    seg = doc["meta"]["segments"]
    assert seg["takeoff"][0] == 0.0 and seg["takeoff"][1] < seg["show"][0]
    assert seg["show"][1] < seg["landing"][0] <= seg["landing"][1]
    homes = []
    for drone in doc["swarm"]["drones"]:
        s = drone["settings"]
        tr = s["trajectory"]
        pts = tr["points"]
        times = [p[0] for p in pts]
        assert all(t1 > t0 for t0, t1 in itertools.pairwise(times))
        assert all(len(p[2]) <= 2 for p in pts) and pts[0][2] == []
        # first and last points on the ground at the home
        assert pts[0][1] == s["home"] and s["home"][2] == 0.0
        assert pts[-1][1] == s["home"] and times[-1] == seg["landing"][1]
        homes.append(s["home"])
        # a wait on the ground, then the climb: no faster than the firmware's own takeoff
        # (2.5 m at 2 m/s, 4 m/s^2: 1.75 s rest to rest, 1.5 s at the least when not stopping)
        t_off = tr["takeoffTime"]
        assert t_off == firmware.GROUND_WAIT and _z_at(pts, t_off) == 0.0
        ts = np.linspace(0.0, t_off + 4.0, 4001)
        z = np.array([_z_at(pts, t) for t in ts])
        assert np.all(z[ts <= t_off] == 0.0) and z[ts > t_off][0] > 0.0
        reach = ts[np.argmax(z >= 2.5)]
        assert reach >= t_off + 1.5 and np.all(np.diff(z[(ts > t_off) & (ts <= reach)]) > 0)
        # libskybrush's takeoff time (the first time 2.5 m up, less its 1.75 s takeoff) >= 0
        assert reach - 1.75 >= 0.0
        # the landing time is the start of the final descent: level flight ends above home
        t_land = tr["landingTime"]
        assert seg["landing"][0] < t_land < seg["landing"][1]
        before = [p for p in pts if p[0] <= t_land]
        assert before[-1][0] == t_land and before[-1][1][:2] == s["home"][:2]
        assert before[-1][1][2] > 2.5 and _z_at(pts, t_land - 0.5) >= before[-1][1][2] - 1e-9
    homes = np.array(homes)
    assert np.linalg.norm(homes[:3, :2] - np.array([[0, 0], [0, 3], [0, 6]]), axis=1).max() == 0
    # the stacked pair: at least one of them on the takeoff grid, homes 2 m apart at least
    assert np.linalg.norm(homes[3, :2] - homes[4, :2]) >= 2.0
    assert doc["settings"]["validation"]["minDistance"] == 2.0
