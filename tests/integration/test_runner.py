"""`phri run` end to end, headless: the RT process, the sim device with the simulated participant, scripted answers.

Short Exp 1 variant (three conditions of ~1.5 s) written to tmp files. The RT loop runs without SCHED_FIFO and
with a tolerant overrun policy (PHRI_SIM_SUPERVISOR) because this shared VM cannot keep 1 kHz deadlines for the
tests; everything else is the real path (separate RT process, recorder, session storage).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experiment.rt.recorder import TRACE_COLUMNS
from experiment.rt.supervisor import Fault
from experiment.storage.bids import dataset_description
from experiment.storage.session import EVENT_COLUMNS, PARTICIPANT_COLUMNS, RATING_COLUMNS, read_tsv
from experiment.storage.timeseries import read_timeseries
from tests.paths import ROOT
from tests.phri_cli import ENV, exp1_protocol_text

EXP1_CONDITIONS = '[{id: "1", peak_N: 4}, {id: "2", peak_N: 8}, {id: "3", peak_N: 12}]'


def exp1(pilot: bool, n: int) -> str:
    return exp1_protocol_text(pilot, n, EXP1_CONDITIONS, stop_on=True)


ANSWERS = """\
format: phri-answers/1
default: {exp1_force_rating: {force: 2}}
conditions:
  "3": {exp1_force_rating: {force: 3}}
participants:
  P02: {"2": {exp1_force_rating: {force: 4}}}
"""


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    (tmp_path / "exp1.yaml").write_text(exp1(False, 2))
    (tmp_path / "exp1_long.yaml").write_text(exp1(False, 4))
    (tmp_path / "exp1_pilot.yaml").write_text(exp1(True, 2))
    (tmp_path / "answers.yaml").write_text(ANSWERS)
    return {
        "protocol": tmp_path / "exp1.yaml",
        "long": tmp_path / "exp1_long.yaml",
        "pilot": tmp_path / "exp1_pilot.yaml",
        "answers": tmp_path / "answers.yaml",
        "data": tmp_path / "data",
    }


def phri_args(files: dict[str, Path], pid: str, protocol: str = "protocol", *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "experiment",
        "run",
        str(files[protocol]),
        "--participant",
        pid,
        "--data",
        str(files["data"]),
        "--no-display",
        "--answers",
        str(files["answers"]),
        "--simulate-participant",
        *extra,
    ]


def phri(files: dict[str, Path], pid: str, *extra: str, protocol: str = "protocol") -> subprocess.CompletedProcess:
    return subprocess.run(
        phri_args(files, pid, protocol, *extra),
        env=ENV,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
    )


def session(files: dict[str, Path], pid: str) -> dict:
    return json.loads((files["data"] / "sourcedata" / f"sub-{pid}" / "ses-exp1" / "session.json").read_text())


def snapshot(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file() and p.name != ".lock"}


def wait_for(pred, timeout: float = 60.0, every: float = 0.02) -> None:  # noqa: ANN001
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if pred():
                return
        except (FileNotFoundError, json.JSONDecodeError, KeyError, IndexError):
            pass
        time.sleep(every)
    raise AssertionError("condition not reached in time")


def test_scripted_run_writes_the_documented_tree_and_refuses_to_overwrite(files: dict[str, Path]) -> None:
    r = phri(files, "P01")
    assert r.returncode == 0, r.stderr
    data = files["data"]
    assert json.loads((data / "dataset_description.json").read_text())["PhriTree"]["pilot"] is False
    assert [row["participant_id"] for row in read_tsv(data / "participants.tsv", PARTICIPANT_COLUMNS)] == ["sub-P01"]
    sdir = data / "sourcedata" / "sub-P01" / "ses-exp1"
    meta = session(files, "P01")
    assert meta["status"] == "completed" and meta["pilot"] is False
    assert meta["order"] == ["1", "2", "3"] and meta["draws"]["order"] == ["1", "2", "3"]
    assert meta["protocol"] == files["protocol"].read_text()
    for k, c in enumerate(sorted(meta["conditions"], key=lambda c: c["index"]), start=1):
        assert c["status"] == "completed" and c["completed_attempt"] == 1
        att = c["attempts"][0]
        assert att["stem"] == f"cond-0{k}_{k}"
        assert att["timing"]["ticks"] > 1000 and att["timing"]["fault"] == 0
        df = read_timeseries(sdir / att["stem"])
        assert len(df) == att["timing"]["rows"] == att["timing"]["ticks"]
        assert df.attrs["meta"]["pilot"] is False and df.attrs["meta"]["condition"] == str(k)
        # Exp 1: the recorded disturbance u_safe peaks at the condition's level (4, 8, 12 N)
        us = np.hypot(df["usx"], df["usy"]).max()
        assert us == pytest.approx(4.0 * k, rel=0.02)
        assert att["summary"]["peak_force_N"] > 1.0  # the simulated human resisted (sensor noise alone ~0.2 N)
        assert att["summary"]["pulses"] == 2
    events = read_tsv(sdir / "events.tsv", EVENT_COLUMNS)
    kinds = [e["type"] for e in events]
    assert kinds[0] == "session_start" and kinds[-1] == "session_end"
    assert kinds.count("pulse") == 6 and kinds.count("condition_start") == 3
    pulses = [e for e in events if e["type"] == "pulse"]
    starts = {e["condition"]: float(e["onset_s"]) for e in events if e["type"] == "condition_start"}
    for e in pulses:  # pulse onsets in session time: after their condition started, first at ~0.3 s
        assert float(e["onset_s"]) >= starts[e["condition"]]
    ratings = read_tsv(sdir / "ratings.tsv", RATING_COLUMNS)
    assert [(r["condition"], r["item"], r["value"]) for r in ratings] == [
        ("1", "force", "2"),
        ("2", "force", "2"),
        ("3", "force", "3"),
    ]
    assert all(r["pilot"] == "0" for r in ratings) and json.loads(ratings[0]["shown"])["medium"] == "scripted"

    before = snapshot(data)
    again = phri(files, "P01")
    assert again.returncode == 2
    lines = again.stderr.strip().splitlines()
    assert len(lines) == 1 and "session exists" in lines[0] and "--resume" in lines[0]
    assert snapshot(data) == before  # nothing changed


def test_stop_rule_too_high_ends_the_experiment(files: dict[str, Path]) -> None:
    r = phri(files, "P02")
    assert r.returncode == 0, r.stderr
    meta = session(files, "P02")
    status = {c["id"]: c["status"] for c in meta["conditions"]}
    assert meta["status"] == "completed" and "stop rule" in meta["reason"]
    assert status == {"1": "completed", "2": "completed", "3": "skipped"}
    assert not (files["data"] / "sourcedata" / "sub-P02" / "ses-exp1" / "cond-03_3.f64").exists()


def test_run_refuses_pilot_protocol_and_pilot_tree(files: dict[str, Path]) -> None:
    r = phri(files, "P01", protocol="pilot")
    assert r.returncode == 2 and "pilot" in r.stderr and "phri pilot" in r.stderr
    assert not files["data"].exists()
    files["data"].mkdir()
    (files["data"] / "dataset_description.json").write_text(json.dumps(dataset_description(True, "2024")))
    r = phri(files, "P01")
    assert r.returncode == 2 and "pilot" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_resume_after_sigkill_continues_at_the_interrupted_condition(files: dict[str, Path]) -> None:
    proc = subprocess.Popen(
        phri_args(files, "P03", "long"), env=ENV, cwd=ROOT, stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    sdir = files["data"] / "sourcedata" / "sub-P03" / "ses-exp1"
    try:
        wait_for(lambda: session(files, "P03")["conditions"][1]["status"] == "running")
        wait_for(lambda: (sdir / "cond-02_2.f64").stat().st_size > 0)  # at least one block is on disk
        on_disk_at_kill = (sdir / "cond-02_2.f64").stat().st_size // (8 * len(TRACE_COLUMNS))
        proc.kill()
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    meta = session(files, "P03")
    assert meta["status"] == "running"
    assert [c["status"] for c in meta["conditions"]] == ["completed", "running", "pending"]
    time.sleep(0.5)  # the orphaned RT process notices the lost parent, zeroes the force and flushes
    first = read_timeseries(sdir / "cond-02_2")
    assert len(first) >= max(on_disk_at_kill, 1)  # nothing already on disk is lost; the orphan flushes the rest
    kept = (sdir / "cond-02_2.f64").read_bytes()
    c1 = (sdir / "cond-01_1.f64").read_bytes()

    r = phri(files, "P03", "--resume", protocol="long")
    assert r.returncode == 0, r.stderr
    meta = session(files, "P03")
    assert meta["status"] == "completed" and meta["order"] == ["1", "2", "3"]
    c = {x["id"]: x for x in meta["conditions"]}
    assert [a["status"] for a in c["2"]["attempts"]] == ["interrupted", "completed"]
    assert c["2"]["completed_attempt"] == 2 and len(c["1"]["attempts"]) == 1 and len(c["3"]["attempts"]) == 1
    assert (sdir / "cond-02_2.f64").read_bytes() == kept  # the interrupted attempt is never overwritten
    assert (sdir / "cond-01_1.f64").read_bytes() == c1
    second = read_timeseries(sdir / "cond-02_2-r2")
    assert len(second) == c["2"]["attempts"][1]["timing"]["rows"]
    ratings = read_tsv(sdir / "ratings.tsv", RATING_COLUMNS)
    assert [(r["condition"], r["attempt"]) for r in ratings] == [("1", "1"), ("2", "2"), ("3", "1")]
    kinds = [e["type"] for e in read_tsv(sdir / "events.tsv", EVENT_COLUMNS)]
    assert "session_resume" in kinds


def test_sigint_aborts_with_zero_force_and_flushed_data(files: dict[str, Path]) -> None:
    proc = subprocess.Popen(
        phri_args(files, "P04", "long"), env=ENV, cwd=ROOT, stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    sdir = files["data"] / "sourcedata" / "sub-P04" / "ses-exp1"
    try:
        wait_for(lambda: session(files, "P04")["conditions"][0]["status"] == "running")
        wait_for(lambda: any(e["type"] == "pulse" for e in read_tsv(sdir / "events.tsv", EVENT_COLUMNS)))
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    meta = session(files, "P04")
    assert meta["status"] == "aborted" and "SIGINT" in meta["reason"]
    c1 = meta["conditions"][0]
    assert c1["status"] == "aborted" and "SIGINT" in c1["attempts"][0]["reason"]
    df = read_timeseries(sdir / "cond-01_1")
    assert len(df) == c1["attempts"][0]["timing"]["rows"]  # everything recorded is on disk
    assert df["cmdx"].iloc[-1] == 0.0 and df["cmdy"].iloc[-1] == 0.0  # zero force at the end
    assert df["fault"].iloc[-1] == Fault.ESTOP  # the e-stop latched
    assert c1["attempts"][0]["summary"]["final_command_N"] == 0.0
    kinds = [e["type"] for e in read_tsv(sdir / "events.tsv", EVENT_COLUMNS)]
    assert kinds[-1] == "session_end" and "fault" in kinds


@pytest.mark.parametrize("driver", ["dummy", None])
def test_run_uses_the_display_process_when_a_display_is_available(files: dict[str, Path], driver) -> None:
    """With a display (SDL's dummy driver here) `phri run` starts the participant display process; without one it
    falls back to the terminal. Either way the session completes."""
    proto = files["protocol"].with_name("exp1_display.yaml")
    # 2/4/6 N pulses: a calibrated participant's over-reaction to 12 N can pass the 1.5 m/s velocity limit in real
    # time (seen: 1.508 m/s on a loaded CI machine), ending the session this test needs completed
    text = exp1(False, 1).replace("display: {enabled: false}", "display: {enabled: true}")
    gentle = '[{id: "1", peak_N: 2}, {id: "2", peak_N: 4}, {id: "3", peak_N: 6}]'
    proto.write_text(text.replace(EXP1_CONDITIONS, gentle))
    assert "peak_N: 6" in proto.read_text()
    files["display"] = proto
    args = [a for a in phri_args(files, "P05", "display") if a != "--no-display"]
    env = {**ENV, **({"SDL_VIDEODRIVER": driver} if driver else {})}
    r = subprocess.run(args, env=env, cwd=ROOT, capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    meta = session(files, "P05")
    assert meta["status"] == "completed"
    assert meta["display"] is (driver is not None)
