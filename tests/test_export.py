"""Export: the lights bytecode by hand, the .skyc read back against the timed show to 1 cm,
the CSV ZIP, refusal of unsafe shows, and the drone limit of .skyc."""

import base64
import csv
import io
import json
import zipfile

import numpy as np
import pytest

from flight_helpers import constant_velocity_show, crossing_result
from skyform import export, load_scenario, plan, save_result
from skyform.safety import SafetyLimits
from skyform.timing import TimedShow, time_result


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
    return res, time_result(res)


def _bezier(p0, c, p1, u):
    """Evaluate one segment as Skybrush does: straight, or cubic with two control points."""
    p0, p1 = np.asarray(p0), np.asarray(p1)
    if not c:
        return (1 - u) * p0 + u * p1
    c1, c2 = np.asarray(c[0]), np.asarray(c[1])
    return (1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * c1 + 3 * (1 - u) * u**2 * c2 + u**3 * p1


def test_skyc_reads_back_to_one_centimetre(seed, tmp_path):
    _, show = seed
    path = export.write_skyc(show, tmp_path / "show.skyc", SafetyLimits(), title="seed")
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
        assert tr["landingTime"] == show.duration and tr["takeoffTime"] == 0.0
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
    show = time_result(res)
    path = export.write_skyc(show, tmp_path / "c.skyc", SafetyLimits())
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


def test_too_many_drones_for_skyc(tmp_path):
    n = export.SKYC_MAX_DRONES + 1
    show = constant_velocity_show(
        np.column_stack([np.arange(n) * 3.0, np.zeros(n), np.full(n, 5.0)]),
        np.zeros((n, 3)),
        [0.0, 1.0],
    )
    with pytest.raises(export.ExportError, match="5001 drones is more than the 5000"):
        export.write_skyc(show, tmp_path / "big.skyc", SafetyLimits())
    assert not any(tmp_path.iterdir())


def test_unsafe_show_is_refused_and_nothing_is_written(tmp_path):
    save_result(crossing_result(gap=0.5), tmp_path / "R")
    out = tmp_path / "R" / "show.skyc"
    with pytest.raises(export.UnsafeShowError, match="separation") as e:
        export.export_folder(tmp_path / "R", "skyc", out)
    assert not e.value.report.safe
    assert sorted(p.name for p in (tmp_path / "R").iterdir()) == sorted(
        ["trajectory.csv", "trajectory.npz", "metrics.json", "events.csv", "scenario.yaml"]
    )
    rep = export.export_folder(tmp_path / "R", "skyc", out, force=True)
    assert not rep.safe and out.is_file()


def test_file_name_must_match_the_format(tmp_path):
    with pytest.raises(export.ExportError, match=r"\*\.zip"):
        export.export_folder(tmp_path, "csv", tmp_path / "x.csv")


def test_a_still_show_exports(tmp_path):
    show = TimedShow(np.zeros(1), np.zeros((1, 1, 3)), ("solo",), ("#123456",), 0.0)
    path = export.write_skyc(show, tmp_path / "s.skyc", SafetyLimits())
    doc = json.loads(zipfile.ZipFile(path).read("show.json"))
    assert doc["swarm"]["drones"][0]["settings"]["trajectory"]["points"] == [[0.0, [0, 0, 0], []]]
