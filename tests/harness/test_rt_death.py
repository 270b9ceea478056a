"""RT-process death (issue 10, finding 1): a SIGKILL of the RT process alone is noticed by the protocol process within
100 ms, the session ends ``faulted`` with the cause (an ``rt_process_lost`` event), the shared-state block is released
by the survivor, and ``--resume`` completes. Also: blocks left by a group kill are released by the next start."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from experiment.rt.process import ConditionSpec, RTConfig, RTProcess
from experiment.rt.shared_state import SHM_DIR, SharedState, creator_pid, release_stale
from experiment.storage.session import EVENT_COLUMNS, read_tsv
from harness.crash import HarnessConfig, PhriProcess, child_env, phri_run_argv, write_inputs


class SteadyPush:
    def force(self, t, p, v, out) -> None:
        out[0] = 3.0
        out[1] = -2.0


def test_sigkill_of_the_rt_process_is_noticed_within_100_ms(tmp_path: Path) -> None:
    rt = RTProcess(RTConfig(realtime=False, device_kw={"seed": 1}, chain={"mpc": {"budget_us": 1e9}}))
    rt.start()
    try:
        rt.start_condition(ConditionSpec(condition=0, trace=str(tmp_path / "cond-01_a"), human=SteadyPush()))
        rt.wait_running()
        rt.messages()
        assert rt.death() is None
        os.kill(rt.pid, signal.SIGKILL)
        t0 = time.monotonic()
        while True:  # what RTExecutor.run_condition does every 20 ms
            rt.messages(timeout=0.02)
            died = rt.death()
            if died is not None or time.monotonic() - t0 > 5:
                break
        noticed = time.monotonic() - t0
        assert died is not None and "SIGKILL" in died, died
        assert noticed < 0.1, noticed
        name = rt.state.name
    finally:
        rt.shutdown()
    assert not (SHM_DIR / name).exists()  # released by the survivor


def test_release_stale_removes_only_blocks_of_dead_creators() -> None:
    dead = os.fork()
    if dead == 0:
        os._exit(0)
    os.waitpid(dead, 0)
    stale = SHM_DIR / f"phri_{dead}_deadbeef"
    stale.write_bytes(b"\0" * 184)
    mine = SharedState(create=True)
    try:
        assert creator_pid(mine.name) == os.getpid()
        assert not stale.exists()  # the new block's creation released it
        stale.write_bytes(b"\0" * 184)
        assert release_stale() == [stale.name]
        assert (SHM_DIR / mine.name).exists()  # alive creator: kept
    finally:
        mine.close()
        stale.unlink(missing_ok=True)


KILLED_CREATOR = """
import multiprocessing as mp, os, signal, sys
from experiment.devices.firmware import FaultInjector
from experiment.rt.shared_state import SHM_DIR, SharedState


def creator(q):
    st, faults = SharedState(create=True), FaultInjector(shared=True)
    q.put([st.name, faults.block_name])
    signal.pause()


if __name__ == "__main__":
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    child = ctx.Process(target=creator, args=(q,))
    child.start()
    names = q.get(timeout=60)
    reader = SharedState(names[0])  # an attach, as the display and the RT process make
    os.kill(child.pid, signal.SIGKILL)
    child.join()
    reader.close()
    SharedState(create=True).close()  # the next start releases the dead creator's blocks
    print(sum((SHM_DIR / n).exists() for n in names))
"""


def test_blocks_of_a_killed_creator_are_released_once_without_tracker_warnings(tmp_path: Path) -> None:
    """A spawned creator SIGKILLed, its blocks attached to and then released by the next start: gone, and no
    "leaked shared_memory" warning from multiprocessing's resource tracker at the end (``phri bench faults``)."""
    import subprocess
    import sys

    script = tmp_path / "killed_creator.py"
    script.write_text(KILLED_CREATOR)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "0"  # both blocks released
    assert "resource_tracker" not in out.stderr and "leaked" not in out.stderr, out.stderr


@pytest.mark.slow
def test_phri_run_faults_when_its_rt_process_is_killed_and_resumes(tmp_path: Path) -> None:
    inp = write_inputs(tmp_path, HarnessConfig())
    sdir = inp.data / "sourcedata" / "sub-P01" / "ses-exp1"
    proc = PhriProcess(phri_run_argv(inp, "P01", False), child_env(), inp.logs / "P01.log", 120)
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end:
            st = proc.shared_state()
            if st is not None and st["running"] == 1.0 and st["tick"] > 200:
                break
            assert proc.proc.poll() is None, "\n".join(proc.lines)
            time.sleep(0.01)
        block = proc.shm_path
        os.kill(proc.rt_pid, signal.SIGKILL)
        t0 = time.monotonic()
        rc = proc.proc.wait(20)  # used to spin forever
        took = time.monotonic() - t0
    finally:
        if proc.proc.poll() is None:
            proc.kill("group")
        proc.wait_all()
        proc.cleanup()
    assert rc == 1, "\n".join(proc.lines[-20:])
    assert took < 5.0, took
    meta = json.loads((sdir / "session.json").read_text())
    assert meta["status"] == "faulted" and "RT process died" in meta["reason"], meta["reason"]
    assert "SIGKILL" in meta["reason"]
    assert meta["conditions"][0]["status"] == "faulted"
    ev = [e for e in read_tsv(sdir / "events.tsv", EVENT_COLUMNS) if e["type"] == "rt_process_lost"]
    assert len(ev) == 1 and "SIGKILL" in json.loads(ev[0]["details"])["cause"]
    assert block is not None and not block.exists()  # the protocol process released the block
    assert not any("Traceback" in ln for ln in proc.lines)
    again = PhriProcess(phri_run_argv(inp, "P01", True), child_env(), inp.logs / "P01.log", 120)
    assert again.proc.wait(120) == 0, "\n".join(again.lines[-20:])
    again.wait_all()
    meta = json.loads((sdir / "session.json").read_text())
    assert meta["status"] == "completed"
    assert [c["status"] for c in meta["conditions"]] == ["completed"] * 3


def test_an_overrun_fault_is_explained_to_the_experimenter() -> None:
    from experiment.protocol.runner import fault_advice
    from experiment.rt.supervisor import Fault

    text = fault_advice(Fault.OVERRUN)
    assert text is not None and len(text.splitlines()) <= 5
    assert "force went to zero" in text and "phri bench loop" in text and "--resume" in text
    assert fault_advice(Fault.VELOCITY) is None
