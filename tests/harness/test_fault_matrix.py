"""The fault matrix of issue 7, run for real: CAN backend + firmware emulator (lockstep rows: python-can's virtual
bus; real-time and process rows: its own process on udp_multicast in a private network namespace), the
experiments' controller chain, the supervisor, the recorder, and the spawned RT process for the process rows.

Each row must bring the command to zero in the detecting tick and the force the emulated motor applies to zero
within one period of it (or within the firmware watchdog's period where the device cannot hear the host), record
the fault with its cause, and continue after a reset (or end cleanly). Plus regressions for the two supervisor
bugs the matrix found (a failing solver never faulted; a frozen F/T sensor with a live encoder went unnoticed).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pytest

from experiment.control.chain import ChainConfig, ControlChain
from experiment.devices.base import DeviceSpec, Sample, Status
from experiment.devices.sim import SimDevice
from experiment.errors import UserError
from experiment.rt.recorder import COL, Recorder
from experiment.rt.rig import Rig
from experiment.rt.supervisor import Fault, Supervisor, SupervisorConfig
from harness import faults
from harness.faults import ROW_KEYS, WATCHDOG_PERIODS, format_matrix, run_matrix


@pytest.fixture(scope="module")
def matrix() -> dict[str, faults.Result]:
    res = run_matrix()
    print("\n" + format_matrix(res))
    return {r.key: r for r in res}


@pytest.mark.parametrize("key", ROW_KEYS)
@pytest.mark.slow
def test_row_passes(matrix, key):
    r = matrix[key]
    assert r.ok, format_matrix([r])


@pytest.mark.slow
def test_zero_force_within_one_tick_of_detection(matrix):
    fault_rows = [r for r in matrix.values() if r.expect is not None]
    assert len(fault_rows) >= 15
    heard = {k for k, row in zip(ROW_KEYS, faults.ROWS, strict=True) if not row.watchdog}
    for r in fault_rows:
        assert r.got == r.expect and r.cause, r
        assert r.zero_cmd_ticks == 0, r  # the detecting tick itself sends zero
        if r.key in heard:  # else the device cannot hear the zero: the watchdog test below
            assert r.applied_ms_detect is not None and r.applied_ms_detect <= 2.0, r
    lockstep = [r for r in fault_rows if r.backend == "can/lockstep"]
    assert lockstep and all(r.applied_ms_detect == 0.0 for r in lockstep)  # the very period of the detecting tick


@pytest.mark.slow
def test_detection_latencies_are_the_configured_policies(matrix):
    # deterministic in lockstep: the 20th lost frame, the 200th identical reading, the 50th failed solve (10 ms MPC)
    # (+1: the frames of the period already on the bus when the fault is injected)
    assert matrix["lost-30"].detect_ticks == matrix["lost-perm"].detect_ticks == 20
    assert matrix["corrupt-30"].detect_ticks == matrix["range-30"].detect_ticks == 20
    # the stuck monitor counts fresh frames: a tick whose frame was late (the emulator thread stalled past the
    # lockstep read timeout) is not counted, and the matrix says how many there were
    for k in ("stuck-all", "stuck-force"):
        assert matrix[k].detect_ticks - matrix[k].stale_ticks == 201, matrix[k]
    for k in ("solver-fail", "solver-raise", "solver-timeout"):
        assert 481 <= matrix[k].detect_ticks <= 500, matrix[k]
    assert matrix["controller-exc"].detect_ticks == 0 and matrix["recv-error"].detect_ticks == 0
    assert 150 <= matrix["heartbeat"].detect_ticks <= 252  # a heartbeat every 100 periods, lost after 250
    assert matrix["stall"].detect_ticks == 0  # the first tick after the stall


@pytest.mark.slow
def test_host_cannot_reach_device_watchdog_zeroes_force(matrix):
    for k in ("send-error", "bus-off", "stall", "host-gone"):
        r = matrix[k]
        assert r.applied_ms_inject is not None
        assert WATCHDOG_PERIODS - 2 <= r.applied_ms_inject <= WATCHDOG_PERIODS + 3, r
    assert "= 50 periods" in matrix["host-gone"].cause


@pytest.mark.slow
def test_tolerated_faults_keep_the_session_running(matrix):
    for k in ("lost-1", "lost-10", "corrupt-1", "solver-fail-1", "display-death"):
        r = matrix[k]
        assert r.got is None and r.after == "runs on" and r.after_ok, r


@pytest.mark.slow
def test_sessions_continue_after_reset_or_end_cleanly(matrix):
    for r in matrix.values():
        assert r.after in ("continue", "runs on", "end", "reset refused") and r.after_ok, r
    assert matrix["protocol-death"].after == "end" and matrix["rt-sigterm"].after == "end"
    # a lost MPC solver process is not restarted: the RT process answers, the fault stays latched
    assert matrix["solver-death"].after == "reset refused"
    assert matrix["solver-death"].applied_ms_inject <= faults.SOLVER_BOUND_MS
    assert any("exit 'signal SIGTERM', exit code 0" in n for n in matrix["rt-sigterm"].notes)


@pytest.mark.slow
def test_printed_matrix(matrix):
    text = format_matrix(list(matrix.values()))
    lines = text.splitlines()
    assert lines[0].startswith("| fault | backend | detected by |") and "ms inject->zero applied" in lines[0]
    assert len([ln for ln in lines if ln.startswith("| ") and ln.endswith("PASS |")]) == len(ROW_KEYS)
    assert any(ln.startswith(f"{len(ROW_KEYS)}/{len(ROW_KEYS)} rows passed") for ln in lines[-3:])
    assert lines[-1].startswith("in-process real-time rows at SCHED_FIFO: ")


def test_end_mode_ends_the_condition_cleanly():
    (r,) = run_matrix(["lost-perm"], end=True)
    assert r.ok and r.after == "end" and r.after_ok, format_matrix([r])


def test_frames_lost_during_a_stuck_sensor_are_counted_not_hidden():
    # a frozen F/T sensor whose first 3 status frames after the freeze are also lost: the monitor counts fresh
    # frames only, so it latches 3 ticks later, and the matrix reports those 3 ticks instead of a bare "204"
    import dataclasses

    def stuck_and_drop(c):
        c.fw.faults.stuck = "force"
        c.fw.faults.drop(3)

    base = next(r for r in faults.ROWS if r.key == "stuck-force")
    row = dataclasses.replace(base, inject=stuck_and_drop)
    r = faults.run_loop_row(row, seed=3, end=True)
    assert r.ok and r.got == "STUCK_SENSOR", format_matrix([r])
    assert r.stale_ticks == 3 and r.detect_ticks == 204, r
    assert "3 tick(s) without a fresh frame" in " ".join(r.notes)
    strict = dataclasses.replace(row, fresh_ticks=False)  # without the allowance the same run is late
    assert not faults.verdict(strict, dataclasses.replace(r, notes=[]))


def test_stuck_row_is_deterministic_when_the_emulator_thread_is_slow(monkeypatch):
    """The injection waits until the lockstep emulator has taken the host's last command: an emulator thread that
    does not run for 20 ms around the injection (a loaded CI machine) still gives the 201 ticks of a free one (the
    driver used to take 2 ms without a new period for quiescence, injected before that period's frames, and the
    row latched at 200: a CI failure)."""

    class StallingSim(faults.LoggingHandleSim):
        """The emulator's physics, not scheduled for 20 ms in the periods around the injection."""

        def advance(self, fx: float, fy: float) -> None:
            if faults.WARM - 3 <= self.seq <= faults.WARM + 3:
                time.sleep(0.02)
            super().advance(fx, fy)

    monkeypatch.setattr(faults, "LoggingHandleSim", StallingSim)
    base = next(r for r in faults.ROWS if r.key == "stuck-force")
    r = faults.run_loop_row(base, seed=3, end=True)
    assert r.ok and r.got == "STUCK_SENSOR", format_matrix([r])
    assert r.stale_ticks == 0 and r.detect_ticks == 201, r


def test_unknown_row_is_a_user_error():
    with pytest.raises(UserError, match="fault matrix: unknown row 'nope'"):
        run_matrix(["nope"])


def test_cli_entry_point(tmp_path, capsys):
    p = argparse.ArgumentParser()
    faults.add_arguments(p)
    out = tmp_path / "m.json"
    args = p.parse_args(["--rows", "controller-exc", "recv-error", "--json", str(out)])
    assert faults.run(args) == 0
    printed = capsys.readouterr().out
    assert "controller exception (position loop raises)" in printed and "2/2 rows passed" in printed
    data = json.loads(out.read_text())
    assert [d["key"] for d in data] == ["controller-exc", "recv-error"] and all(d["ok"] for d in data)
    with pytest.raises(UserError, match="--repeat"):
        faults.run(p.parse_args(["--repeat", "0"]))


# -- regressions for what the matrix found -------------------------------------------------------------------------
class Spring:
    def force(self, t, p, v, out) -> None:
        out[0] = 150.0 * (0.04 - p[0]) + 2.0
        out[1] = 150.0 * (-0.03 - p[1]) - 2.0


def test_persistent_solver_failure_faults_despite_the_hold_ticks():
    """MPC every 10 ticks: the hold ticks in between (solver 0) used to clear the fallback count, so a solver that
    never converged (real OSQP, max_iter=1) ran on fallbacks for ever."""
    dev = SimDevice(human=Spring(), seed=3)
    dev.open()
    chain = ControlChain(ChainConfig.from_dict({"mpc": {"budget_us": 1e9, "backend": "osqp"}}), dt=0.001)
    core = Rig(device=dev, chain=chain, supervisor=Supervisor(dev.spec, SupervisorConfig(max_fallbacks=5))).core
    rec = Recorder(None)
    core.start_condition(recorder=rec, limits={"force_N": 12.5})
    for k in range(200):
        core.tick(k * 1e-3, k)
    for g in chain.gpc:
        g.update_solver_settings(max_iter=1)
    for k in range(200, 400):
        core.tick(k * 1e-3, k)
    a = rec.array()
    assert (a[200:, COL["solver"]] != 1).all()  # no solve succeeded after the injection
    k0 = int(np.argmax(a[:, COL["fault"]] != 0))
    assert a[k0, COL["fault"]] == Fault.CONTROLLER_FALLBACK and k0 == 240  # the 5th failed solve
    assert (a[k0:, [COL["cmdx"], COL["cmdy"]]] == 0).all()
    assert "5 consecutive controller fallbacks (axis" in core.drain_events()[0][2]


def test_a_good_solve_clears_the_fallback_count():
    sup = Supervisor(DeviceSpec("x"), SupervisorConfig(max_fallbacks=3))
    for solver in (-1, 0, 0, -1, 0, 1, 0, -1, 0, -1, 0):
        sup.check_controller(solver, "solver did not converge")
    assert not sup.latched
    sup.check_controller(-1, "solver did not converge")
    assert sup.fault == Fault.CONTROLLER_FALLBACK


def test_frozen_force_sensor_with_live_encoder_is_stuck():
    sup = Supervisor(DeviceSpec("x"), SupervisorConfig(stuck_ticks=50))
    s = Sample()
    s.status = int(Status.ENABLED)
    rng = np.random.default_rng(0)
    for k in range(60):
        s.seq = k
        s.p[:] = 0.01 + 1e-6 * rng.standard_normal(2)  # the encoder is live
        s.f[:] = (3.25, -1.5)  # the F/T sensor repeats itself
        sup.check_sample(s, k * 1e-3)
    assert sup.fault == Fault.STUCK_SENSOR and "unchanged for 50 ticks" in sup.cause


def test_resting_encoder_with_live_force_sensor_is_not_stuck():
    sup = Supervisor(DeviceSpec("x"), SupervisorConfig(stuck_ticks=50))
    s = Sample()
    s.status = int(Status.ENABLED)
    rng = np.random.default_rng(1)
    for k in range(500):
        s.seq = k
        s.p[:] = (0.02, -0.01)  # a real encoder at rest repeats exactly
        s.f[:] = 0.05 * rng.standard_normal(2)
        sup.check_sample(s, k * 1e-3)
    assert not sup.latched
