"""Numbers as text made by numpy (skyform.io.text), and the result folder's trajectory.csv."""

import numpy as np
import pytest

from skyform.io import text
from skyform.io.results import write_trajectory_csv


def _line(*cols) -> str:
    return text.to_bytes(text.join_rows(list(cols))).decode()


def test_fixed_by_hand():
    x = np.array([0.0, 1.0, -1.0, 12.5, -0.0004, -0.0006, 999.9996, 1234567.125, 0.001])
    got = _line(text.fixed(x, 3), text.constant(" ", x.size))
    assert got == "0.000 1.000 -1.000 12.500 0.000 -0.001 1000.000 1234567.125 0.001 "


def test_fixed_without_decimals_and_integers_by_hand():
    assert _line(text.fixed([7.4, -7.6, 1000.0], 0), text.constant(";", 3)) == "7;-8;1000;"
    assert _line(text.integers([0, 9, 10, 999, 1000, 123456789]), text.constant(" ", 6)) == (
        "0 9 10 999 1000 123456789 "
    )


def test_fixed_reads_back_within_half_the_last_digit():
    rng = np.random.default_rng(0)
    x = rng.normal(0, 100, 20000) * rng.choice([1e-4, 1.0, 1e3], 20000)
    back = np.array(_line(text.fixed(x, 6), text.constant("\n", x.size)).split(), dtype=float)
    assert np.abs(back - x).max() <= 5e-7 + 1e-9


def test_strings_are_utf8_and_nul_is_refused():
    assert _line(text.strings(["a", "bü", ""]), text.constant("|", 3)) == "a|bü||"
    with pytest.raises(ValueError, match="NUL"):
        text.strings(["a\0b"])
    with pytest.raises(ValueError, match="finite"):
        text.fixed([np.nan], 2)


def test_trajectory_csv_reads_back(tmp_path):
    rng = np.random.default_rng(1)
    traj = rng.normal(0, 40, (7, 5, 3))
    traj[0, 0] = [-0.0, -4e-7, 123456.7891234]
    names = ["a", "b%c", "ü", "d", "e"]
    path = tmp_path / "t.csv"
    write_trajectory_csv(path, traj, names)
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "iteration,drone,name,x,y,z"
    assert lines[1] == "0,0,a,0.000000,0.000000,123456.789123"
    rows = [ln.split(",") for ln in lines[1:]]
    assert len(rows) == 7 * 5
    assert [int(r[0]) for r in rows] == np.repeat(np.arange(7), 5).tolist()
    assert [int(r[1]) for r in rows] == np.tile(np.arange(5), 7).tolist()
    assert [r[2] for r in rows[:5]] == names
    xyz = np.array([[float(v) for v in r[3:]] for r in rows]).reshape(traj.shape)
    assert np.abs(xyz - traj).max() <= 5e-7 + 1e-9
