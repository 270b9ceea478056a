"""`phri replay --grid`: one row per grid point, serial == Dask, nothing overwritten, bad grids refused."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tests.phri_cli import phri, short_protocol

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)


@pytest.fixture(scope="module")
def trace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first condition's trace of one pilot participant of a tiny Exp 2 variant (2 targets, 1 s timeouts)."""
    tmp = tmp_path_factory.mktemp("grid")
    short_protocol(tmp, name="exp2.yaml")
    r = phri("pilot", str(tmp / "exp2.yaml"), "--participants", "1", "--seed", "5", "--data", str(tmp / "pilot"))
    assert r.returncode == 0, r.stderr
    sdir = tmp / "pilot" / "sourcedata" / "sub-P01" / "ses-exp2"
    meta = json.loads((sdir / "session.json").read_text())
    return sdir / next(c for c in meta["conditions"] if c["index"] == 1)["attempts"][0]["stem"]


GRID = ["--grid", "controller.mpc.lam=0.3,0.7", "--grid", "controller.mpc.N=20,30"]


def read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_grid_writes_one_row_per_point_and_dask_equals_serial(trace: Path, tmp_path: Path) -> None:
    a = phri("replay", str(trace), *GRID, "--out", str(tmp_path / "serial"))
    assert a.returncode == 0, a.stderr
    b = phri("replay", str(trace), *GRID, "--jobs", "2", "--out", str(tmp_path / "jobs2"))
    assert b.returncode == 0, b.stderr
    rows = read(tmp_path / "serial" / "grid.csv")
    assert [(r["point"], r["controller.mpc.lam"], r["controller.mpc.N"]) for r in rows] == [
        ("1", "0.3", "20"),
        ("2", "0.3", "30"),
        ("3", "0.7", "20"),
        ("4", "0.7", "30"),
    ]
    assert {"peak_force_N", "peak_force_N_diff", "rms_error_m", "misses"} <= set(rows[0])
    # the controller matters: a different lambda gives a different trajectory
    assert rows[0]["rms_error_m"] != rows[2]["rms_error_m"]
    assert rows == read(tmp_path / "jobs2" / "grid.csv")
    assert read(tmp_path / "serial" / "grid_conditions.csv") == read(tmp_path / "jobs2" / "grid_conditions.csv")
    doc = json.loads((tmp_path / "serial" / "grid.json").read_text())
    assert [p["set"] for p in doc["points"]][1] == ["controller.mpc.lam=0.3", "controller.mpc.N=30"]
    for k in range(1, 5):
        replayed = tmp_path / "serial" / f"point-0{k}" / (trace.name + ".json")
        assert json.loads(replayed.read_text())["replay_set"] == doc["points"][k - 1]["set"]
    assert (tmp_path / "serial" / "grid.png").stat().st_size > 0
    again = phri("replay", str(trace), *GRID, "--out", str(tmp_path / "serial"))
    assert again.returncode == 2 and "refusing to overwrite" in again.stderr


@pytest.mark.parametrize(
    "grid, needle",
    [
        (["--grid", "controller.mpc.lam"], "KEY=V1,V2"),
        (["--grid", "controller.mpc.lam=0.3,,0.5"], "KEY=V1,V2"),
        (["--grid", "controller.mpc.lam=0.3,0.3"], "repeated"),
        (["--grid", "controller.mpc.lam=0.3", "--grid", "controller.mpc.lam=0.5"], "twice"),
        (["--grid", "device.x=1,2"], "only controller"),
        (["--grid", "controller.mpc.N=0,30"], "controller rejected"),
        (["--grid", "controller.mpc.lam=0.3,0.5", "--set", "controller.lambda=0.4"], "same key"),
    ],
)
def test_bad_grids_are_one_line_exit_2(trace: Path, tmp_path: Path, grid: list[str], needle: str) -> None:
    r = phri("replay", str(trace), *grid, "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "out").exists()
