"""Every fault injected into the real loop (sim device, real chain) -> zero force in that tick, device disabled,
an event with its cause; the limiter; the e-stop latch and a reset that does not jump."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiment.control.chain import ChainConfig, ControlChain
from experiment.devices.base import DeviceSpec, Status
from experiment.devices.sim import SimDevice
from experiment.errors import UserError
from experiment.rt.loop import LoopCore
from experiment.rt.recorder import Recorder
from experiment.rt.rig import Rig
from experiment.rt.supervisor import Fault, Supervisor, SupervisorConfig


class Push:
    """Steady human push (N)."""

    def __init__(self, fx: float = 4.0, fy: float = -3.0) -> None:
        self.fx, self.fy = fx, fy

    def force(self, t, p, v, out) -> None:
        out[0], out[1] = self.fx, self.fy


class Faulty(SimDevice):
    """Sim device with injectable faults from tick ``at`` on."""

    def __init__(self, mode: str = "", at: int = 10**9, **kw) -> None:
        super().__init__(**kw)
        self.mode, self.at, self.k = mode, at, 0
        self.cmds: list[tuple[float, float]] = []
        self.disabled_at: int | None = None

    def read(self):
        s = super().read()
        if self.k >= self.at:
            if self.mode == "drop":  # status frames lost: the sample repeats, flagged stale, seq frozen
                s.status |= int(Status.STALE)
                s.seq = self.at
            elif self.mode == "stuck":  # the sensor freezes at its last values
                s.f[:] = (1.25, -0.5)
                s.p[:] = (0.001, 0.002)
            elif self.mode == "watchdog":
                s.status |= int(Status.WATCHDOG)
            elif self.mode == "bus":
                s.status |= int(Status.BUS_ERROR)
            elif self.mode == "read_raises":
                raise OSError("bus off")
            elif self.mode == "nan":
                s.f[0] = math.nan
        return s

    def command(self, fx: float, fy: float) -> None:
        self.cmds.append((fx, fy))
        super().command(fx, fy)
        self.k += 1
        if self.mode == "cmd_raises" and self.k > self.at:
            raise OSError("transmit buffer full")

    def disable(self) -> None:
        if self.enabled and self.disabled_at is None:
            self.disabled_at = self.k
        super().disable()


def make(mode: str = "", at: int = 10**9, sup: dict | None = None, human=None) -> tuple[LoopCore, Faulty, Recorder]:
    dev = Faulty(mode, at, human=human or Push(), seed=5)
    dev.open()
    chain = ControlChain(ChainConfig.from_dict({"mpc": {"budget_us": 1e9}}), dt=0.001)
    core = Rig(device=dev, chain=chain, supervisor=Supervisor(dev.spec, SupervisorConfig.from_dict(sup))).core
    rec = Recorder(None)
    core.start_condition(recorder=rec, limits={"force_N": 12.5})
    return core, dev, rec


def run_ticks(core: LoopCore, n: int, start: int = 0, late: float = 0.0) -> None:
    for k in range(start, start + n):
        core.tick(k * 1e-3, k, late)


def assert_failed_closed(core: LoopCore, dev: Faulty, rec: Recorder, code: Fault, first: int, cause: str) -> None:
    """The tick ``first`` that saw the fault sent zero, the device was disabled in it, the event says why."""
    a = rec.array()
    faults = a[:, 25]
    k0 = int(np.argmax(faults != 0))
    assert faults[k0] == code and k0 == first, (Fault(int(faults[k0])).name, k0, first)
    assert np.abs(a[:k0, 19:21]).max() > 0.0  # it was pushing before
    assert (a[k0:, 19:21] == 0.0).all()  # zero force from the fault tick on (recorded command)
    assert all(c == (0.0, 0.0) for c in dev.cmds[k0:])  # and what the device actually got
    assert dev.disabled_at == k0 + 1 and not dev.enabled  # right after tick k0's (zero) command
    ev = core.drain_events()
    assert ev and ev[0][1] == code and cause in ev[0][2], ev
    assert core.sup.latched and core.sup.fault == code


@pytest.mark.parametrize(
    ("mode", "code", "cause", "delay"),
    [
        ("drop", Fault.STALE_SENSOR, "consecutive lost status frames", 19),  # libfranka-like: 20 in a row
        ("stuck", Fault.STUCK_SENSOR, "unchanged", 200),
        ("watchdog", Fault.DEVICE_FAULT, "watchdog", 0),
        ("bus", Fault.BUS_ERROR, "bus error", 0),
        ("read_raises", Fault.BUS_ERROR, "read failed", 0),
        ("nan", Fault.NONFINITE, "non-finite sample", 0),
    ],
)
def test_sensor_and_device_faults_fail_closed(mode, code, cause, delay):
    core, dev, rec = make(mode, at=300)
    run_ticks(core, 700)
    core.recorder.sync()
    assert_failed_closed(core, dev, rec, code, 300 + delay, cause)


def test_command_exception_disables_at_once():
    core, dev, rec = make("cmd_raises", at=300)
    run_ticks(core, 400)
    a = rec.array()
    k0 = int(np.argmax(a[:, 25] != 0))
    assert k0 == 300 and a[k0, 25] == Fault.BUS_ERROR
    assert dev.disabled_at == 301 and not dev.enabled  # disabled in the same tick the send failed
    assert (a[k0 + 1 :, 19:21] == 0).all()
    assert "command failed" in core.drain_events()[0][2]


def test_few_lost_frames_are_tolerated():
    core, dev, rec = make()
    dev.mode, dev.at = "drop", 100
    run_ticks(core, 115)  # 15 in a row < 20
    dev.mode = ""
    run_ticks(core, 200, 115)
    assert not core.sup.latched


def test_solver_exception_in_the_real_chain():
    core, dev, rec = make()
    run_ticks(core, 200)

    def boom(*a, **k):
        raise np.linalg.LinAlgError("injected solver failure")

    core.chain.gpc[1].solve = boom
    run_ticks(core, 100, 200)
    a = rec.array()
    k0 = int(np.argmax(a[:, 25] != 0))
    assert a[k0, 25] == Fault.CONTROLLER_EXCEPTION and k0 == 200  # the next MPC tick (every 10 ticks)
    assert (a[k0:, 19:21] == 0).all() and not dev.enabled
    assert "injected solver failure" in core.drain_events()[0][2]


def test_chain_that_raises_is_caught_by_the_loop():
    core, dev, rec = make()
    run_ticks(core, 50)
    core.chain.step = lambda *a, **k: 1 / 0
    run_ticks(core, 10, 50)
    a = rec.array()
    assert a[50, 25] == Fault.CONTROLLER_EXCEPTION and (a[50:, 19:21] == 0).all()
    assert "ZeroDivisionError" in core.drain_events()[0][2]


def test_persistent_fallback_faults():
    core, dev, rec = make(sup={"max_fallbacks": 3})
    core.chain.out.event = ""
    for k in range(5):
        core.sup.check_controller(-1, "solve over budget", k * 1e-3)
    assert core.sup.fault == Fault.CONTROLLER_FALLBACK and "3 consecutive" in core.sup.cause


def test_overrun_policy_tolerates_n_then_faults():
    core, dev, rec = make(sup={"max_overruns": 5, "overrun_decay_s": 10.0})
    run_ticks(core, 100)
    for k in range(100, 105):  # five 3 ms-late ticks: tolerated
        core.tick(k * 1e-3, k, late=0.003)
    assert not core.sup.latched
    core.tick(0.105, 105, late=0.003)  # the sixth
    assert core.sup.fault == Fault.OVERRUN and dev.cmds[-1] == (0.0, 0.0) and not dev.enabled
    assert "more than 5 deadline overruns" in core.drain_events()[0][2]


def test_overruns_drain_over_time_and_long_stall_faults():
    sup = Supervisor(DeviceSpec("x"), SupervisorConfig(max_overruns=3, overrun_decay_s=0.5))
    for i in range(20):  # one overrun a second never accumulates
        sup.check_timing(0.003, t=float(i))
    assert not sup.latched
    sup.check_timing(0.25, t=30.0)
    assert sup.fault == Fault.OVERRUN and "stall of 250.0 ms" in sup.cause


def test_velocity_and_workspace_limits():
    core, dev, rec = make(human=Push(60.0, 0.0), sup={"velocity_limit_mps": 0.3})
    core.sup.set_envelope(0.0)  # no motor force: the human accelerates the 2 kg handle freely
    run_ticks(core, 400)
    assert core.sup.fault == Fault.VELOCITY
    sup = Supervisor(DeviceSpec("x", workspace_m=(0.1, 0.1)), SupervisorConfig(workspace_margin_m=0.0))
    s = dev.read()
    s.v[:] = 0.0
    s.p[:] = (0.0, 0.12)
    s.status = 1
    sup.check_sample(s)
    assert sup.fault == Fault.WORKSPACE


def test_limiter_clips_to_min_of_device_and_envelope_and_counts():
    sup = Supervisor(DeviceSpec("x", max_force_N=300.0))
    out = np.zeros(2)
    sup.set_envelope(25.0)
    assert sup.limit(np.array([40.0, -10.0]), out) and list(out) == [25.0, -10.0]
    assert not sup.limit(np.array([1.0, -1.0]), out) and list(out) == [1.0, -1.0]
    sup.set_envelope(1000.0)  # the device maximum wins
    assert sup.limit(np.array([-500.0, 0.0]), out) and list(out) == [-300.0, 0.0]
    assert sup.clips == 2
    assert not sup.limit(np.array([math.inf, 0.0]), out) and list(out) == [0.0, 0.0]
    assert sup.fault == Fault.NONFINITE


def test_envelope_clips_controller_output_in_the_loop():
    core, dev, rec = make(human=Push(8.0, -8.0))
    core.sup.set_envelope(5.0)
    run_ticks(core, 300)
    a = rec.array()
    assert np.abs(a[:, 19:21]).max() <= 5.0 and a[:, 24].sum() > 0 and not core.sup.latched
    assert np.abs(a[:, 17:19]).max() > 5.0  # the chain asked for more


def test_estop_latches_zero_force_and_reset_does_not_jump():
    human = Push(6.0, -4.0)
    core, dev, rec = make(human=human)
    run_ticks(core, 500)
    assert np.abs(np.array(dev.cmds[-1])).max() > 1.0
    p_before = dev.read().p.copy()
    core.estop("experimenter button")
    core.tick(0.5, 500)
    assert dev.cmds[-1] == (0.0, 0.0) and not dev.enabled  # the very next tick
    run_ticks(core, 80, 501)  # the human keeps pushing the free handle away, then lets go and it comes to rest
    human.fx = human.fy = 0.0
    run_ticks(core, 2419, 581)
    assert all(c == (0.0, 0.0) for c in dev.cmds[500:]) and not dev.enabled
    with pytest.raises(RuntimeError, match="ESTOP"):
        core.start_condition()
    ev = core.drain_events()
    assert ev[0][1] == Fault.ESTOP and ev[0][2] == "experimenter button"
    p_at_reset = dev.read().p.copy()
    assert np.linalg.norm(p_at_reset - p_before) > 0.02  # several cm from where the controller last was
    core.reset()
    assert not core.sup.latched and dev.enabled
    np.testing.assert_allclose(core.chain.out.p_d, p_at_reset)  # admittance restarts where the handle is
    run_ticks(core, 100, 3000)
    a = rec.array()
    after = a[3000:, 19:21]
    assert (a[3000:, 25] == 0).all()
    # no stale setpoint: no step back toward the pre-e-stop position (the high-gain position loop would send
    # tens of N for a few cm of error); commands stay small and smooth
    assert np.abs(after).max() < 1.0, np.abs(after).max()
    assert np.linalg.norm(a[3000, 15:17] - p_at_reset) < 1e-3


def test_config_errors_name_the_field():
    with pytest.raises(UserError, match=r"supervisor\.velocity_limit_mps: must be a positive number"):
        SupervisorConfig.from_dict({"velocity_limit_mps": -1})
    with pytest.raises(UserError, match=r"protocols/x.yaml: supervisor\.bogus: unknown"):
        SupervisorConfig.from_dict({"bogus": 1}, where="protocols/x.yaml: supervisor")
