"""The RT process end to end (spawned, real pipe, real shared memory, real trace files): SIGINT, e-stop and reset,
protocol-process death, and the command protocol."""

from __future__ import annotations

import dataclasses
import os
import signal
import time

import numpy as np
import pytest

from experiment.rt.process import ConditionSpec, RTConfig, RTError, RTProcess
from experiment.rt.recorder import COL
from experiment.rt.supervisor import Fault
from experiment.storage.timeseries import read_timeseries


class SteadyPush:
    """Picklable simulated human: a steady push (N) the controller must balance."""

    def force(self, t, p, v, out) -> None:
        out[0] = 3.0
        out[1] = -2.0


def check_fail_closed(stem, code: Fault) -> np.ndarray:
    a = read_timeseries(stem).to_numpy()
    f = a[:, COL["fault"]]
    assert (f != 0).any(), "no fault recorded"
    k0 = int(np.argmax(f != 0))
    assert f[k0] == code
    assert np.abs(a[:k0, COL["cmdx"]]).max() > 1.0  # it was balancing the push
    assert (a[k0:, [COL["cmdx"], COL["cmdy"]]] == 0).all()  # zero force from the fault tick on
    return a


@pytest.fixture
def cfg() -> RTConfig:
    return RTConfig(realtime=False, device_kw={"seed": 1}, chain={"mpc": {"budget_us": 1e9}})


def test_sigint_to_rt_process_fails_closed(tmp_path, cfg):
    rt = RTProcess(cfg)
    rt.start()
    try:
        stem = str(tmp_path / "cond-01_a")
        rt.start_condition(ConditionSpec(condition=0, trace=stem, human=SteadyPush(), limits={"force_N": 12.5}))
        rt.wait_running()
        os.kill(rt.pid, signal.SIGINT)
        fault = rt.wait_for("fault", 10)[1]
        assert fault["code"] == Fault.SIGNAL and "SIGINT" in fault["cause"]
        done = rt.wait_done(10)
        assert done["fault"] == Fault.SIGNAL and done["reason"] == "poll"
        ex = rt.wait_for("exit", 10)[1]
        assert ex["reason"] == "signal SIGINT"
        rt.proc.join(10)
        assert rt.proc.exitcode == 0
    finally:
        rt.shutdown()
    a = check_fail_closed(stem, Fault.SIGNAL)
    assert a.shape[0] == done["rows"]  # everything flushed to disk


def test_estop_reset_and_stop_over_the_pipe(tmp_path, cfg):
    with RTProcess(cfg) as rt:
        assert rt.ping() == {"running": False, "fault": 0}
        stem = str(tmp_path / "cond-02_b")
        rt.start_condition(ConditionSpec(condition=1, trace=stem, human=SteadyPush(), limits={"force_N": 12.5}))
        rt.wait_running()
        with pytest.raises(RTError, match="already running"):
            rt.start_condition(ConditionSpec(condition=2))
        rt.estop("button")
        assert rt.wait_for("fault", 10)[1]["code"] == Fault.ESTOP
        time.sleep(0.05)
        snap = rt.state.snapshot()
        assert snap["estop"] == 1.0 and snap["ux"] == 0.0 and snap["uy"] == 0.0
        rt.reset()
        time.sleep(0.2)
        snap = rt.state.snapshot()
        assert snap["fault"] == 0.0 and abs(snap["ux"]) > 1.0  # balancing the push again
        rt.stop()
        done = rt.wait_done(10)
        assert done["reason"] == "poll" and done["fault"] == 0 and done["ticks"] > 0
        assert {"frac_late_0p5ms", "solve_p99_us", "late_max_ms", "overruns"} <= set(done)
        with pytest.raises(RTError, match="refusing to overwrite"):
            rt.start_condition(ConditionSpec(condition=1, trace=stem))
    a = read_timeseries(stem).to_numpy()
    f = a[:, COL["fault"]]
    latched = np.flatnonzero(f == Fault.ESTOP)
    assert latched.size > 0 and (a[latched][:, [COL["cmdx"], COL["cmdy"]]] == 0).all()
    assert np.abs(a[latched[-1] + 50 :, COL["cmdx"]]).min() > 1.0  # pushing again after the reset


def test_protocol_process_death_fails_closed(tmp_path, cfg):
    # the overrun policy off (its own tests are the supervisor's and the fault matrix's): on a loaded host this
    # non-real-time loop filled its overrun bucket before the pipe's EOF arrived and latched OVERRUN first, which
    # says nothing about the parent-death path under test
    cfg = dataclasses.replace(cfg, supervisor={"max_overruns": 10**6, "max_stall_s": 60.0})
    rt = RTProcess(cfg)
    rt.start()
    stem = str(tmp_path / "cond-03_c")
    try:
        rt.start_condition(ConditionSpec(condition=2, trace=stem, human=SteadyPush()))
        rt.wait_running()
        rt.conn.close()  # what the child sees when the protocol process dies: EOF on the pipe
        rt.proc.join(20)
        assert rt.proc.exitcode == 0
    finally:
        rt.proc.join(1)
        if rt.proc.is_alive():
            rt.proc.terminate()
        rt.state.close()
    check_fail_closed(stem, Fault.PARENT_LOST)


def test_virtual_condition_with_duration(tmp_path, cfg):
    with RTProcess(cfg) as rt:
        stem = str(tmp_path / "cond-04_d")
        rt.start_condition(ConditionSpec(condition=3, trace=stem, virtual=True, duration_s=2.0, human=SteadyPush()))
        done = rt.wait_done(30)
        assert done["reason"] == "duration" and done["rows"] == 2000 and done["skipped"] == 0
    df = read_timeseries(stem)
    assert len(df) == 2000 and df["tick"].iloc[-1] == 1999
    assert df.attrs["meta"]["condition"] == 3
