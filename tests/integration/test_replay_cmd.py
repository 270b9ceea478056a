"""`phri replay`: the recorded human force through the recorded and a changed controller; comparison files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from experiment.rt.recorder import COLUMN_NAMES
from experiment.storage.timeseries import read_timeseries
from tests.phri_cli import phri, short_protocol

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One pilot participant of a small Exp 2 variant (3 targets, 1.5 s timeouts)."""
    tmp = tmp_path_factory.mktemp("replay")
    short_protocol(tmp, n_targets=3, timeout_s=1.5, name="exp2.yaml")
    r = phri("pilot", str(tmp / "exp2.yaml"), "--participants", "1", "--seed", "5", "--data", str(tmp / "pilot"))
    assert r.returncode == 0, r.stderr
    return tmp / "pilot" / "sourcedata" / "sub-P01" / "ses-exp2"


def rows(path: Path) -> dict[tuple[str, str], dict[str, str]]:
    with open(path, newline="") as fh:
        return {(r["trace"], r["metric"]): r for r in csv.DictReader(fh)}


def test_replay_with_the_recorded_controller_reproduces_the_first_condition(session_dir: Path, tmp_path: Path) -> None:
    meta = json.loads((session_dir / "session.json").read_text())
    first = next(c for c in meta["conditions"] if c["index"] == 1)["attempts"][0]["stem"]
    out = tmp_path / "same"
    r = phri("replay", str(session_dir / (first + ".f64")), "--out", str(out))
    assert r.returncode == 0, r.stderr
    got = rows(out / "comparison.csv")
    # the same force into the same plant and controller from the same start: the trajectory is reproduced
    # (the replayed force is the sensor reading, the recording's plant saw the noise-free human force)
    rec, rep = float(got[(first, "rms_error_m")]["recorded"]), float(got[(first, "rms_error_m")]["replayed"])
    assert rep == pytest.approx(rec, rel=0.02)
    assert float(got[(first, "peak_force_N")]["difference"]) == 0.0  # the human force is the recorded one
    df = read_timeseries(out / first)
    assert tuple(df.columns) == COLUMN_NAMES and len(df) == len(read_timeseries(session_dir / first))
    assert df.attrs["meta"]["replay_of"].endswith(first) and df.attrs["meta"]["pilot"] is True


def test_replay_with_a_changed_lambda_writes_the_comparison(session_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "lam"
    r = phri("replay", str(session_dir), "--set", "controller.mpc.lam=0.7", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "controller.mpc.lam=0.7" in r.stdout and "time_at_force_bound_s" in r.stdout
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["set"] == ["controller.mpc.lam=0.7"] and len(doc["conditions"]) == 4
    got = rows(out / "comparison.csv")
    assert len(got) == 4 * 9
    changed = 0
    for c in doc["conditions"]:
        stem = Path(c["trace"]).name
        new = read_timeseries(out / stem)
        assert new.attrs["meta"]["controller"]["mpc"]["lam"] == 0.7
        assert read_timeseries(Path(c["trace"])).attrs["meta"]["controller"]["mpc"]["lam"] == 0.3  # source kept
        for m in ("peak_force_N", "rms_error_m", "time_at_force_bound_s"):
            row = got[(stem, m)]
            assert float(row["difference"]) == pytest.approx(float(row["replayed"]) - float(row["recorded"]))
        changed += abs(float(got[(stem, "rms_error_m")]["difference"])) > 1e-5
    assert changed >= 2  # a different lambda changes how the robot holds the handle
    again = phri("replay", str(session_dir), "--set", "controller.mpc.lam=0.7", "--out", str(out))
    assert again.returncode == 2 and "refusing to overwrite" in again.stderr


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ("controller.mpc.lam", "KEY=VALUE"),
        ("device.seed=3", "only controller"),
        ("limits.force_N=-1", "> 0"),
        ("controller.mpc.N=0", "controller rejected"),
        ("controller.bogus=1", "controller rejected"),
    ],
)
def test_replay_rejects_bad_settings(session_dir: Path, tmp_path: Path, setting: str, message: str) -> None:
    r = phri("replay", str(session_dir), "--set", setting, "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x" / "comparison.csv").exists()
