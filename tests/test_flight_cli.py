"""skyform check and skyform export from the command line, end to end."""

import json
import zipfile

import numpy as np

from flight_helpers import crossing_result, hand_result
from skyform import save_result


def test_run_check_export_seed_triangle(cli, tmp_path):
    r_dir = tmp_path / "R"
    r = cli("run", "seed-triangle", "--out", str(r_dir))
    assert r.returncode == 0, r.stderr
    r = cli("check", str(r_dir))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "SAFE" in r.stdout and "separation" in r.stdout and "clearance" in r.stdout
    r = cli("check", str(r_dir), "--json")
    assert r.returncode == 0
    rep = json.loads(r.stdout)
    assert rep["safe"] is True and rep["drones"] == 6 and rep["violations"] == []
    checks = {c["name"]: c for c in rep["checks"]}
    assert checks["separation"]["worst"] >= 2.0 and checks["clearance"]["worst"] >= 0.2
    assert checks["speed_xy"]["worst"] <= 8.0 and checks["acceleration"]["worst"] <= 4.0
    skyc = r_dir / "show.skyc"
    r = cli("export", str(r_dir), "--format", "skyc", "-o", str(skyc))
    assert r.returncode == 0, r.stderr
    with zipfile.ZipFile(skyc) as zf:
        doc = json.loads(zf.read("show.json"))
    drones = doc["swarm"]["drones"]
    assert doc["version"] == 1 and len(drones) == 6
    assert drones[0]["settings"]["name"] == "leader"
    pts = drones[0]["settings"]["trajectory"]["points"]
    # from the ground below the start back to it (the layered return home)
    assert pts[0][1] == [0.0, 0.0, 0.0] and pts[-1][1] == [0.0, 0.0, 0.0]
    assert drones[0]["settings"]["home"] == [0.0, 0.0, 0.0]
    assert pts[-1][0] == rep["flight_duration_s"]
    show_t0, show_t1 = doc["meta"]["segments"]["show"]
    assert show_t0 == rep["show_start_s"] and abs(show_t1 - show_t0 - rep["duration_s"]) < 2e-3
    zpath = r_dir / "show.zip"
    r = cli("export", str(r_dir), "--format", "csv", "-o", str(zpath))
    assert r.returncode == 0, r.stderr
    with zipfile.ZipFile(zpath) as zf:
        assert len(zf.namelist()) == 6 and "leader.csv" in zf.namelist()
        rows = zf.read("leader.csv").decode().splitlines()
    assert rows[0] == "time_s,x_m,y_m,z_m,r,g,b"
    assert rows[1] == "0.000,0.000,0.000,0.000,255,255,255"
    # a re-run replaces the whole result folder, exported files included
    assert cli("run", "seed-triangle", "--out", str(r_dir)).returncode == 0
    assert not skyc.exists()


def test_check_two_drones_half_a_metre_apart(cli, tmp_path):
    save_result(crossing_result(gap=0.5), tmp_path / "R")
    r = cli("check", str(tmp_path / "R"))
    assert r.returncode == 1, r.stdout + r.stderr
    assert "UNSAFE" in r.stdout
    line = next(ln for ln in r.stdout.splitlines() if ln.strip().startswith("separation:"))
    assert "alpha and bravo" in line
    r = cli("check", str(tmp_path / "R"), "--json")
    assert r.returncode == 1
    rep = json.loads(r.stdout)
    (pair,) = [v for v in rep["violations"] if v["check"] == "separation"]
    assert pair["drones"] == ["alpha", "bravo"]
    assert abs(pair["worst"] - 0.5) < 0.01
    # head-on at the same speed: they pass half-way through the show (after the takeoff)
    mid = rep["show_start_s"] + rep["duration_s"] / 2
    assert abs(pair["time_s"] - mid) < 0.05 and pair["start_s"] < mid < pair["end_s"]
    assert abs(float(line.split(" at t = ")[-1].split()[0]) - pair["time_s"]) < 0.006
    # a smaller minimum distance makes the same show safe
    assert cli("check", str(tmp_path / "R"), "--min-distance", "0.4").returncode == 0


def test_export_refuses_an_unsafe_show(cli, tmp_path):
    save_result(crossing_result(gap=0.5), tmp_path / "R")
    out = tmp_path / "show.skyc"
    r = cli("export", str(tmp_path / "R"), "--format", "skyc", "-o", str(out))
    assert r.returncode == 1
    assert "refused" in r.stderr and "separation" in r.stderr and "alpha and bravo" in r.stderr
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["R"]
    r = cli("export", str(tmp_path / "R"), "--format", "skyc", "-o", str(out), "--force")
    assert r.returncode == 0 and "UNSAFE" in r.stdout and out.is_file()


def test_bad_input_is_one_line_and_exit_2(cli, tmp_path):
    r = cli("check", str(tmp_path / "nope"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "no such result folder" in r.stderr
    save_result(crossing_result(gap=3.0), tmp_path / "R")
    r = cli("check", str(tmp_path / "R"), "--min-distance", "-1")
    assert r.returncode == 2 and "--min-distance" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = cli("export", str(tmp_path / "R"), "--format", "skyc", "-o", str(tmp_path / "a.txt"))
    assert r.returncode == 2 and "*.skyc" in r.stderr
    r = cli("export", str(tmp_path / "R"), "--format", "pdf", "-o", str(tmp_path / "a.pdf"))
    assert r.returncode == 2 and "skyc" in r.stderr
    r = cli("export", str(tmp_path / "R"), "--format", "skyc", "-o", str(tmp_path / "no/a.skyc"))
    assert r.returncode == 2 and "does not exist" in r.stderr
    r = cli("export", str(tmp_path / "R"), "-o", str(tmp_path / "a.txt"))  # no --format
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "--format" in r.stderr and ".skyc nor .zip" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R"]


def test_export_takes_the_format_from_the_suffix(cli, tmp_path):
    save_result(crossing_result(gap=3.0), tmp_path / "R")
    r = cli("export", str(tmp_path / "R"), "-o", str(tmp_path / "a.skyc"))
    assert r.returncode == 0, r.stderr
    assert zipfile.ZipFile(tmp_path / "a.skyc").namelist()  # a .skyc is a ZIP archive
    r = cli("export", str(tmp_path / "R"), "-o", str(tmp_path / "a.zip"))
    assert r.returncode == 0, r.stderr
    assert any(n.endswith(".csv") for n in zipfile.ZipFile(tmp_path / "a.zip").namelist())


def test_export_skyc_of_more_than_5000_drones_is_written_in_parts(cli, tmp_path):
    n = 5001
    g = np.stack(np.meshgrid(np.arange(71) * 4.0, np.arange(71) * 4.0), -1).reshape(-1, 2)[:n]
    p = np.column_stack([g, np.full(n, 10.0)])
    save_result(hand_result(np.stack([p, p + np.array([0.0, 0.0, 0.1])])), tmp_path / "R")
    r = cli("export", str(tmp_path / "R"), "--format", "skyc", "-o", str(tmp_path / "big.skyc"))
    assert r.returncode == 0, r.stderr
    assert "as 2 files, one per console" in r.stdout and "5001 drones" in r.stdout
    assert not (tmp_path / "big.skyc").exists()
    counts = []
    for part in ("big-1of2.skyc", "big-2of2.skyc"):
        doc = json.loads(zipfile.ZipFile(tmp_path / part).read("show.json"))
        counts.append(len(doc["swarm"]["drones"]))
    assert counts == [2500, 2501]  # cuts at round(5001 / 2) = 2500 (half to even)
