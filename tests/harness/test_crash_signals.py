"""SIGINT and SIGTERM during a condition (issue 7): clean shutdown, zero force as the last recorded command, the data
flushed, status "aborted" with the reason, and ``--resume`` continues.

Two targets: the protocol process alone (``kill PID``), and the whole process group as a terminal's Ctrl-C or a
service manager does (the RT process gets the signal too and fails closed on its own).
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from experiment.rt.supervisor import Fault
from experiment.storage.session import EVENT_COLUMNS, read_tsv
from experiment.storage.timeseries import read_timeseries
from harness.crash import HarnessConfig, PhriProcess, child_env, phri_run_argv, write_inputs

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)


def start(tmp_path: Path, pid: str = "P01") -> tuple[PhriProcess, Path]:
    inp = write_inputs(tmp_path, HarnessConfig())
    proc = PhriProcess(phri_run_argv(inp, pid, False), child_env(), inp.logs / f"{pid}.log", 120)
    return proc, inp.data / "sourcedata" / f"sub-{pid}" / "ses-exp1"


def wait_running(proc: PhriProcess, sdir: Path, timeout: float = 60.0) -> None:
    """Until condition 1 runs and its RT loop has ticked past 0.2 s (shared state)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        st = proc.shared_state()
        if st is not None and st["running"] == 1.0 and st["condition"] == 1.0 and st["tick"] > 200:
            return
        assert proc.proc.poll() is None, "phri run ended before the signal"
        time.sleep(0.01)
    raise AssertionError("condition 1 did not start in time")


@pytest.mark.parametrize("target", ["protocol", "group"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_a_condition_aborts_cleanly(tmp_path: Path, sig: signal.Signals, target: str) -> None:
    proc, sdir = start(tmp_path)
    try:
        wait_running(proc, sdir)
        tick_at_signal = proc.shared_state()["tick"]
        if target == "group":
            os.killpg(proc.pid, sig)
        else:
            os.kill(proc.pid, sig)
        rc = proc.proc.wait(60)
        assert proc.wait_all() == []  # the RT process ended too
    finally:
        if proc.proc.poll() is None:
            proc.kill("group")
        proc.cleanup()
    meta = json.loads((sdir / "session.json").read_text())
    c1 = meta["conditions"][0]
    att = c1["attempts"][0]
    # safety and data, whatever the status: zero force on the last recorded tick, nothing recorded before the
    # signal lost, no condition left running, the other conditions untouched
    df = read_timeseries(sdir / att["stem"])
    assert len(df) and df["tick"].iloc[-1] >= tick_at_signal
    assert df["cmdx"].iloc[-1] == 0.0 and df["cmdy"].iloc[-1] == 0.0
    assert int(df["fault"].iloc[-1]) in (Fault.ESTOP, Fault.SIGNAL)
    assert [c["status"] for c in meta["conditions"][1:]] == ["pending", "pending"]
    assert c1["status"] != "running"
    kinds = [e["type"] for e in read_tsv(sdir / "events.tsv", EVENT_COLUMNS)]
    assert kinds[-1] == "session_end" and "fault" in kinds
    # the contract: aborted with the signal as the reason, exit 128 + signum, one line on stderr
    assert rc == 128 + sig, "\n".join(proc.lines[-20:])
    assert meta["status"] == "aborted" and sig.name in meta["reason"], meta["reason"]
    assert c1["status"] == "aborted" and sig.name in att["reason"]
    assert len(df) == att["timing"]["rows"]  # everything the loop recorded is on disk
    assert att["summary"]["final_command_N"] == 0.0
    assert not any("Traceback" in ln for ln in proc.lines)


def test_sigterm_then_resume_completes_the_session(tmp_path: Path) -> None:
    proc, sdir = start(tmp_path, "P02")
    try:
        wait_running(proc, sdir)
        os.kill(proc.pid, signal.SIGTERM)
        assert proc.proc.wait(60) == 128 + signal.SIGTERM
        proc.wait_all()
    finally:
        if proc.proc.poll() is None:
            proc.kill("group")
        proc.cleanup()
    aborted = (sdir / "cond-01_1.f64").read_bytes()
    inp = write_inputs(tmp_path, HarnessConfig())
    again = PhriProcess(phri_run_argv(inp, "P02", True), child_env(), inp.logs / "P02-resume.log", 120)
    assert again.proc.wait(120) == 0, "\n".join(again.lines[-20:])
    again.wait_all()
    meta = json.loads((sdir / "session.json").read_text())
    assert meta["status"] == "completed" and meta["order"] == ["1", "2", "3"]
    c1 = meta["conditions"][0]
    assert [a["status"] for a in c1["attempts"]] == ["aborted", "completed"] and c1["completed_attempt"] == 2
    assert (sdir / "cond-01_1.f64").read_bytes() == aborted  # the aborted attempt is kept as recorded
    assert len(read_timeseries(sdir / "cond-01_1-r2")) == c1["attempts"][1]["timing"]["rows"]
