"""The MPC solver in its own process (experiment.rt.solver_process): the same numbers as solving in the tick with
the same timing, a late result is a fallback, its death a zero command and a latched fault, in the RT process too."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from experiment.control.chain import ChainConfig, ControlChain
from experiment.control.gpc import FALLBACK
from experiment.rt.process import ConditionSpec, RTConfig, RTProcess
from experiment.rt.recorder import COL
from experiment.rt.solver_process import SolverLost, SolverProcess, next_due
from experiment.rt.supervisor import Fault
from experiment.shm import proc_stat
from experiment.storage.timeseries import read_timeseries

DELAYED = {"mpc_delay_ticks": 1}


def drive(chains, ticks, seed=1, events=None, preview=False, pace_s=0.0):
    """Step every chain with the same inputs (a crude closed loop on the first chain's command; ``preview``: a
    moving reference over the horizon; ``pace_s`` > 0: one tick per ``pace_s`` of wall time, as a loop ticks);
    returns the commands (ticks, len(chains), 2)."""
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    p, v, r = np.zeros(2), np.zeros(2), np.array([0.03, -0.02])
    out = np.zeros((ticks, len(chains), 2))
    for k in range(ticks):
        if events and k in events:
            for c in chains:
                events[k](c, p, v)
        f = rng.normal(0.0, 3.0, 2)
        rp = None
        if preview:
            j = np.arange(1, chains[0].horizon + 1)
            rp = np.vstack([0.03 * np.sin(0.002 * (k + 10 * j)), -0.02 * np.cos(0.002 * (k + 10 * j))])
        for j, c in enumerate(chains):
            out[k, j] = c.step(p, v, f, r, r_preview=rp).u_c
        p = p + 0.001 * v
        v = v + 0.001 * (out[k, 0] + f) / 5.0
        if pace_s > 0:
            time.sleep(max(0.0, t0 + (k + 1) * pace_s - time.perf_counter()))
    return out


@pytest.fixture
def solver():
    sp = SolverProcess(ChainConfig.from_dict(DELAYED), 0.001).start()
    yield sp
    sp.stop()


@pytest.mark.parametrize(
    ("bound", "preview", "pace_s"),
    [("axis", False, 0.0), ("norm", False, 0.0), ("axis", True, 0.0), ("axis", True, 0.001), ("norm", False, 0.001)],
)
def test_the_solver_process_computes_what_the_tick_computes(bound, preview, pace_s):
    """Back to back, and paced at 1 kHz as the loop ticks: then the shadow chain solves ahead of every request
    (warm ahead) and the results are still bit for bit those of the tick."""
    cfg = ChainConfig.from_dict({**DELAYED, "force_bound": bound})
    local, beside = ControlChain(cfg), ControlChain(cfg)
    with SolverProcess(cfg, 0.001) as sp:
        beside.attach_solver(sp)

        def new_limits(c, p, v):
            c.set_limits(force_N=5.0, velocity_mps=0.3)
            c.reset(p, v)

        u = drive([local, beside], 2000, events={1000: new_limits}, preview=preview, pace_s=pace_s)
        warmed = sp.warm_solves
    assert np.abs(u[:, 0]).max() > 1.0  # the controller acted
    assert np.array_equal(u[:, 0], u[:, 1])  # bit for bit, limits and reset forwarded in order
    assert local.solves == beside.solves == 200 and beside.fallbacks == 0
    if pace_s:
        assert 100 <= warmed <= 200, warmed  # the shadow warmed for (most of) the 200 requests, each counted once
    else:
        assert warmed <= 5, warmed  # requests 1 ms apart: none is ever due to be warmed for


def test_the_warm_ahead_schedule_counts_from_when_a_request_was_due():
    due = next_due(None, 5.0, 0.01, 0.001)  # the first request: the schedule starts where it was found
    assert due == pytest.approx(5.01)
    assert next_due(due, due + 0.0008, 0.01, 0.001) == pytest.approx(5.02)  # found 0.8 ms late: kept
    assert next_due(due, due - 0.0002, 0.01, 0.001) == pytest.approx(5.0198)  # found early: moved there
    assert next_due(due, due + 0.003, 0.01, 0.001) == pytest.approx(5.023)  # 3 ticks late (skipped): anew


def spin_until(t: float) -> None:
    while time.perf_counter() < t:
        pass


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs 2 CPUs: the solver's and this test's")
def test_a_request_found_late_leaves_the_next_one_warmed_for():
    """Every other request is found 0.8 ms late (the solver's CPU held: it is stopped just before the request is
    written and for 0.8 ms after), as the emulated device or an interrupt holds it on a rig. The next request is
    still warmed for, because the schedule counts from when a request was due: counted from when it was found, the
    first shadow solve for the next one came 0.4 ms after it, and only about half the requests were warmed for."""
    cfg = ChainConfig.from_dict(DELAYED)
    period, n, z = 0.01, 60, np.zeros(2)
    mine = os.sched_getaffinity(0)
    cpu, other = sorted(mine)[:2]
    os.sched_setaffinity(0, {cpu})  # the test spins: on a CPU of its own, not the solver's
    try:
        with SolverProcess(cfg, 0.001, cpus={other}) as sp:
            t0 = time.perf_counter() + 0.05
            for k in range(n):
                at = t0 + k * period
                time.sleep(max(0.0, at - time.perf_counter() - 0.002))
                late = k % 2 == 0 and k > 0
                if late:
                    spin_until(at - 5e-5)  # after the shadow's solves ahead of it: only the finding is late
                    os.kill(sp.pid, signal.SIGSTOP)
                    while proc_stat(sp.pid)[0] != "T":  # until it is stopped
                        pass
                spin_until(at)
                sp.submit(k + 1, z, z, z, z, np.array([0.01, 0.0]))
                if late:
                    spin_until(at + 8e-4)
                    os.kill(sp.pid, signal.SIGCONT)
                assert sp.collect(k + 1, wait=True) is not None
            warmed = sp.warm_solves
    finally:
        os.sched_setaffinity(0, mine)
    assert warmed >= 0.85 * (n - 1), warmed  # the first request has none before it


def test_attaching_needs_the_delayed_timing(solver):
    with pytest.raises(ValueError, match="mpc_delay_ticks: 1"):
        ControlChain(ChainConfig()).attach_solver(solver)


def test_a_late_result_is_applied_when_it_is_back_and_a_missing_one_is_a_fallback(solver):
    cfg = ChainConfig.from_dict(DELAYED)
    c = ControlChain(cfg)
    c.attach_solver(solver)
    c.set_budget(800.0)  # real time: the tick does not wait
    c.out.u_safe[:] = 4.0
    p, v, f, r = np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)
    os.kill(solver.pid, signal.SIGSTOP)
    try:
        c.step(p, v, f, r)  # tick 0, an MPC tick: handed over
        out = c.step(p, v, f, r)  # tick 1: nothing back, u_safe held
        assert out.solver == 0 and out.u_safe.tolist() == [4.0, 4.0] and c.fallbacks == 0
    finally:
        os.kill(solver.pid, signal.SIGCONT)
    time.sleep(0.3)  # the solve (< 1 ms) is back now
    out = c.step(p, v, f, r)  # tick 2: back, applied now
    assert out.solver > 0 and out.u_safe[0] != 4.0 and c.late_results == 1 and c.fallbacks == 0
    for _ in range(7):
        c.step(p, v, f, r)
    os.kill(solver.pid, signal.SIGSTOP)
    try:
        c.step(p, v, f, r)  # tick 10: handed over
        held = c.out.u_safe.tolist()
        for _ in range(9):
            assert c.step(p, v, f, r).solver == 0  # ticks 11-19: held
        out = c.step(p, v, f, r)  # tick 20, the next MPC tick: the fallback, then the next solve handed over
        assert out.solver == FALLBACK and "late" in out.event and c.fallbacks == 1
        expect = [h + max(min(-h, cfg.mpc.du_max), cfg.mpc.du_min) for h in held]  # toward zero within du limits
        assert out.u_safe.tolist() == expect
    finally:
        os.kill(solver.pid, signal.SIGCONT)
    time.sleep(0.2)  # both answers (tick 10's, stale now, and tick 20's) are queued
    out = c.step(p, v, f, r)
    assert out.solver > 0 and c.fallbacks == 1 and c.solves == 3  # tick 20's result; tick 10's skipped


def test_a_dead_solver_process_is_a_zero_command_and_stays_lost(solver):
    c = ControlChain(ChainConfig.from_dict(DELAYED))
    c.attach_solver(solver)
    drive([c], 30)
    os.kill(solver.pid, signal.SIGKILL)
    solver.proc.join(5)
    lost = []  # (event, command) of the ticks that failed (the chain reuses its output object)
    for _ in range(20):
        o = c.step(np.zeros(2), np.zeros(2), np.ones(2), np.zeros(2))
        if o.event.startswith("controller exception"):
            lost.append((o.event, o.u_c.tolist(), o.solver))
    assert lost and "SolverLost" in lost[0][0] and "solver process" in lost[0][0]
    assert lost[0][1:] == ([0.0, 0.0], FALLBACK)
    with pytest.raises(SolverLost):
        c.reset()


class SteadyPush:
    """Picklable simulated human: a steady push (N)."""

    def force(self, t, p, v, out) -> None:
        out[0] = 3.0
        out[1] = -2.0


def test_rt_process_solves_beside_the_loop_and_fails_closed_when_the_solver_dies(tmp_path):
    cfg = RTConfig(realtime=False, device_kw={"seed": 1}, chain={**DELAYED, "mpc": {"budget_us": 1e9}})
    with RTProcess(cfg) as rt:
        pid = rt.info["solver_pid"]
        assert pid and pid != rt.pid and "MPC solver: its own process" in rt.info["realtime_note"]
        stem = str(tmp_path / "cond-01_a")
        rt.start_condition(ConditionSpec(condition=0, trace=stem, human=SteadyPush(), limits={"force_N": 12.5}))
        rt.wait_running(ticks=500)
        os.kill(pid, signal.SIGKILL)
        fault = rt.wait_for("fault", 10)[1]
        assert fault["code"] == Fault.CONTROLLER_EXCEPTION and "solver process" in fault["cause"]
        rt.stop()
        assert rt.wait_done(10)["fault"] == Fault.CONTROLLER_EXCEPTION
    a = read_timeseries(stem).to_numpy()
    f = a[:, COL["fault"]]
    k0 = int(np.argmax(f != 0))
    assert f[k0] == Fault.CONTROLLER_EXCEPTION
    assert np.abs(a[:k0, COL["cmdx"]]).max() > 1.0 and (a[:k0, COL["solver"]] > 0).any()
    assert (a[k0:, [COL["cmdx"], COL["cmdy"]]] == 0).all()  # zero force from the fault tick on
