"""Crash and kill (issue 7): 20 seeded SIGKILLs of headless ``phri run`` sessions, checked after every kill.

The CI version of ``phri bench crash`` (``scripts/long_crash.sh`` runs 200). Each kill hits either the whole
process group (protocol + RT process: the recorder's block in memory is lost) or the protocol process only (the
orphaned RT process must zero the force, flush and exit); after each: completed conditions intact, the interrupted
one readable with at most 1 s (1000 samples) lost, session.json coherent with the files, nothing outside the
session changed, the analysis reads the tree; every session is then resumed to the end and must be complete.
About 90 s on 2 cores.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from experiment.rt.recorder import COL, Recorder
from experiment.storage.timeseries import read_timeseries
from harness.crash import MAX_LOST_SAMPLES, HarnessConfig, Snapshot, check_session, expectation, run_harness


@pytest.mark.slow
def test_twenty_seeded_sigkills_lose_no_session_data(tmp_path: Path) -> None:
    lines: list[str] = []
    report = run_harness(HarnessConfig(kills=20, seed=11, workdir=tmp_path / "crash", keep=True), log=lines.append)
    detail = "\n".join(lines)
    assert report.tried == 20, detail
    assert report.survived == report.tried, detail
    assert not report.final_problems, detail
    assert report.sessions_completed == report.sessions >= 3, detail
    # the kills landed where it matters: most during a condition, both kinds of kill used
    assert report.mid_condition >= 10, detail
    assert {k.target for k in report.kills} == {"group", "protocol", "rt"}, detail
    assert 0 < report.max_lost <= MAX_LOST_SAMPLES, detail
    # the orphaned RT process flushes everything: a protocol-process kill loses nothing
    assert all(k.lost_samples in (None, 0) for k in report.kills if k.target == "protocol"), detail
    assert any(k.resume for k in report.kills), detail  # kills of resumed runs, too


@pytest.mark.slow
def test_checker_catches_a_torn_trace_and_a_lost_rating(tmp_path: Path) -> None:
    """The harness's checks fail on damaged data (so a pass means something): one completed session is run, then
    copies of it are damaged in the ways a bad crash would."""
    report = run_harness(HarnessConfig(kills=1, seed=3, workdir=tmp_path / "w", keep=True, per_session=1))
    assert report.ok, report.as_dict()
    sdir = tmp_path / "w" / "data" / "sourcedata" / "sub-P99" / "ses-exp1"  # the calibration session, complete
    exp = expectation(tmp_path / "w" / "crash_exp1.yaml", "P99")
    assert check_session(sdir, exp, Snapshot(), None, None, final=True).problems == []
    ok = check_session(sdir, exp, Snapshot(), None, None)

    f64 = sdir / "cond-02_2.f64"
    data = f64.read_bytes()
    f64.write_bytes(data[: len(data) - 8 * 27 * 300])  # 300 rows short
    problems = check_session(sdir, exp, ok.snapshot, None, None).problems
    assert any("rows" in p and "condition 2" in p for p in problems), problems
    assert any("rewritten" in p for p in problems), problems
    f64.write_bytes(data)

    ratings = sdir / "ratings.tsv"
    text = ratings.read_text()
    ratings.write_text("".join(text.splitlines(keepends=True)[:-1]))
    problems = check_session(sdir, exp, ok.snapshot, None, None).problems
    assert any("ratings of attempt 1" in p for p in problems), problems
    assert any("not append-only" in p for p in problems), problems
    ratings.write_text(text)

    meta = json.loads((sdir / "session.json").read_text())
    meta["order"] = ["2", "1", "3"]
    (sdir / "session.json").write_text(json.dumps(meta))
    assert any("drawn order" in p for p in check_session(sdir, exp, ok.snapshot, None, None).problems)


def test_recorder_hands_off_a_block_that_spans_one_second_of_ticks(tmp_path: Path) -> None:
    """After a stall the clock skips deadlines: a block must still never hold more than 1 s of the condition."""
    rec = Recorder(tmp_path / "cond-01_a", {"pilot": True}, block_rows=1000)
    ticks = list(range(0, 400)) + list(range(600, 1000))  # 800 rows over ticks 0..999 (200 skipped deadlines)
    for k in ticks:
        rec.row[:] = 0.0
        rec.row[COL["tick"]] = k
        rec.row[COL["t"]] = k * 1e-3
        rec.commit()
    rec.sync()
    df = read_timeseries(tmp_path / "cond-01_a")
    assert len(df) == 800  # handed off at tick 999 although the block holds only 800 rows
    assert np.array_equal(df["tick"].to_numpy(), np.array(ticks, dtype=float))
    rec.row[COL["tick"]] = 1000
    rec.commit()
    rec.sync()
    assert len(read_timeseries(tmp_path / "cond-01_a")) == 801
    rec.close()


@pytest.mark.slow
def test_a_run_that_keeps_faulting_on_its_own_is_retried_a_bounded_number_of_times_and_named(tmp_path: Path) -> None:
    """A supervisor that faults every run (a 1 mm/s velocity limit the participant's first push exceeds): the
    calibration is tried as each bystander (P99, P98, P97), each fault is listed with the cause the session recorded,
    and the harness then stops with the run's last console lines instead of a bare exit code."""
    from harness.crash import CALIBRATION_PIDS, HARNESS_SUPERVISOR

    lines: list[str] = []
    strict = {**HARNESS_SUPERVISOR, "velocity_limit_mps": 0.001}
    cfg = HarnessConfig(kills=1, seed=1, workdir=tmp_path / "crash", keep=True, supervisor=strict)
    with pytest.raises(RuntimeError, match=r"calibration run failed \(exit 1\).*last lines: .*faulted") as err:
        run_harness(cfg, log=lines.append)
    assert len(lines) == len(CALIBRATION_PIDS) - 1, lines
    assert all("faulted on its own" in s and "velocity" in s.lower() for s in lines), lines
    sessions = sorted(p.parent.parent.name for p in (tmp_path / "crash" / "data").rglob("session.json"))
    assert sessions == [f"sub-{p}" for p in sorted(CALIBRATION_PIDS)], (sessions, str(err.value))
