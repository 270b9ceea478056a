"""``phri identify`` reads only counted data (issue 10, finding 4): the completed attempt of a completed session,
a re-run attempt (``-r2``) included; an interrupted attempt never feeds or blocks it; a live session is refused.
Built from real ``phri run`` sessions killed with SIGKILL and resumed."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from analysis.identify import find_trace, identify
from experiment.errors import UserError
from experiment.storage.bids import read_motion
from experiment.storage.timeseries import read_timeseries
from harness.crash import HarnessConfig, PhriProcess, child_env, phri_run_argv, write_inputs

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)


def run_until(inp, pid: str, condition: float, resume: bool = False) -> PhriProcess:
    proc = PhriProcess(phri_run_argv(inp, pid, resume), child_env(), inp.logs / f"{pid}.log", 120)
    end = time.monotonic() + 90
    while time.monotonic() < end:
        st = proc.shared_state()
        if st is not None and st["running"] == 1.0 and st["condition"] == condition and st["tick"] > 300:
            return proc
        assert proc.proc.poll() is None, "\n".join(proc.lines[-10:])
        time.sleep(0.01)
    raise AssertionError("condition not reached")


def record(sdir: Path) -> dict:
    """The Study session record find_trace reads (as analysis.load builds it)."""
    return {
        "path": str(sdir),
        "participant": sdir.parent.name[4:],
        "session": json.loads((sdir / "session.json").read_text()),
    }


def test_identify_reads_the_rerun_attempt_and_refuses_a_live_session(tmp_path: Path) -> None:
    inp = write_inputs(tmp_path, HarnessConfig())
    p1 = inp.data / "sourcedata" / "sub-P01" / "ses-exp1"
    proc = run_until(inp, "P01", 2.0)
    proc.kill("group")
    proc.wait_all()
    proc.cleanup()
    # crashed mid-condition 2: session.json says running, nobody holds it; nothing counted yet, nothing blocks
    assert json.loads((p1 / "session.json").read_text())["status"] == "running"
    assert (p1 / "cond-02_2.json").exists()
    assert [find_trace(record(p1), c) for c in "123"] == [None, None, None]
    again = PhriProcess(phri_run_argv(inp, "P01", True), child_env(), inp.logs / "P01.log", 120)
    assert again.proc.wait(120) == 0, "\n".join(again.lines[-10:])
    again.wait_all()
    meta = json.loads((p1 / "session.json").read_text())
    c2 = next(c for c in meta["conditions"] if c["id"] == "2")
    assert c2["completed_attempt"] == 2 and c2["attempts"][0]["status"] == "interrupted"
    motion = find_trace(record(p1), "2")  # the BIDS run of the counted attempt: cond-02_2-r2, not the partial one
    assert motion is not None and json.loads(motion.with_name(motion.name.replace(".tsv", ".json")).read_text())[
        "PhriSourceTrace"
    ].endswith("cond-02_2-r2")
    rows = len(read_motion(motion))
    assert rows == len(read_timeseries(p1 / "cond-02_2-r2")) == c2["attempts"][1]["timing"]["rows"]
    assert rows > len(read_timeseries(p1 / "cond-02_2"))
    # an interrupted attempt shorter than 2 rows (a kill right at the start) must not refuse the tree
    (p1 / "cond-02_2.f64").write_bytes(b"")
    res = identify(inp.data, include_simulated=True)
    m = res["metrics"].set_index(["participant", "condition"])
    assert m.loc[("P01", "2"), "samples"] == rows
    # a session still running in another process is refused, naming it
    live = run_until(inp, "P02", 1.0)
    try:
        with pytest.raises(UserError, match="still running"):
            identify(inp.data, include_simulated=True)
    finally:
        live.kill("group")
        live.wait_all()
        live.cleanup()
    identify(inp.data, include_simulated=True)  # crashed, not live: not counted, not blocking
