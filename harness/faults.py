"""``phri bench faults``: the fault matrix of the device path (issue 7) -- inject, measure, recover, print.

Every row runs the real parts: the ``can`` backend (:class:`~experiment.devices.can_device.CanDevice`) against
the firmware emulator (:class:`~experiment.devices.firmware.FirmwareEmulator`) -- ``lockstep`` rows on python-can's
in-process ``virtual`` bus, ``realtime`` and process rows in its own process on ``udp_multicast`` inside a private
loopback-only network namespace (:mod:`experiment.devices.emulator_process`, :mod:`experiment.devices.netns`),
the experiments' controller chain (GPC on daqp or OSQP), the safety supervisor and the recorder; the process rows
spawn the real RT process. A simulated human (a spring pulling the handle off centre) makes the controller push
back, so the force is non-zero when the fault is injected.

Per row: warm up, inject the fault, then measure

* **ticks to zero command**: from the tick whose supervisor latched the fault to the first tick from which every
  command sent is exactly zero (0 = the detecting tick already sent zero);
* **ms to zero applied force**: what the emulated motor actually applied, logged by the device physics each period
  (:class:`LoggingHandleSim`): from the detecting sample (device clock) to the first period of zero force, and
  from the injection; where the host cannot reach the device (bus-off, failed sends, a stalled or dead host) the
  firmware watchdog's period is the bound; for the process rows the wall time from the kill/signal;
* the **event** (fault code and cause) the loop recorded, and whether the session **continues** after a reset
  (no fault, the controller pushing again, the device applying force) or **ends** cleanly (trace flushed, process
  gone, device disabled).

``lockstep`` rows run in virtual time (each command steps the device by one period: deterministic, and the device
clock is the tick clock); ``realtime`` rows run the loop on the absolute-deadline clock against the emulator's own
1 kHz thread, where a silent host shows as device time passing without commands. A row whose run shows an
unrelated fault *before* the injection (this VM stalls now and then) is run again, at most ``retries`` times, and
says so in its notes.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import multiprocessing as mp
import os
import queue
import signal
import tempfile
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from multiprocessing import shared_memory
from pathlib import Path
from typing import Any

import numpy as np

from experiment.devices.can_config import STATE_ACTIVE
from experiment.devices.sim import HandleSim
from experiment.errors import UserError
from experiment.rt.clock import PERIOD_S
from experiment.shm import pid_alive

WATCHDOG_PERIODS = 50  # firmware watchdog (device periods without a fresh command)
FORCE_N = 12.5  # per-condition MPC force limit (the experiments' value)
# protocol process death: the OS closes the dead parent's pipe end (EOF, seen in the next tick's poll) once it has
# torn the process down; the RT process's parent-pid check every 100 ticks is the backstop
PARENT_BOUND_MS = 150.0
_uid = itertools.count()


# ---------------------------------------------------------------------------------------------------------------
# observing the force the device applies
class ForceLog:
    """Per-period log of the motor force a device applied: rows ``(seq, ux N, uy N, wall s)``, in shared memory so
    that an emulator in another process (the RT process) can write it. Picklable by name (attaches on unpickle)."""

    def __init__(self, capacity: int = 200_000, name: str | None = None) -> None:
        self.capacity = int(capacity)
        self.owner = name is None
        size = (self.capacity + 1) * 4 * 8
        self.shm = shared_memory.SharedMemory(name=name, create=self.owner, size=size if self.owner else 0)
        self.a = np.ndarray((self.capacity + 1, 4), dtype=np.float64, buffer=self.shm.buf)
        if self.owner:
            self.a[:] = 0.0

    def __getstate__(self) -> dict[str, Any]:
        return {"capacity": self.capacity, "name": self.shm.name}

    def __setstate__(self, st: dict[str, Any]) -> None:
        self.__init__(st["capacity"], st["name"])

    def append(self, seq: int, ux: float, uy: float) -> None:
        a = self.a
        n = int(a[0, 0])
        if n < self.capacity:
            r = a[n + 1]
            r[0], r[1], r[2], r[3] = seq, ux, uy, time.perf_counter()
            a[0, 0] = n + 1  # published last

    def rows(self) -> np.ndarray:
        """A copy of the rows logged so far, shape (n, 4)."""
        n = int(self.a[0, 0])
        return self.a[1 : n + 1].copy()

    def close(self) -> None:
        del self.a
        with contextlib.suppress(Exception):
            self.shm.close()
        if self.owner:
            with contextlib.suppress(FileNotFoundError):
                self.shm.unlink()


class LoggingHandleSim(HandleSim):
    """The handle physics of the sim device and the firmware emulator, logging the motor force applied each period
    (after the hardware saturation) into a :class:`ForceLog`."""

    def __init__(self, log: ForceLog, **kw: Any) -> None:
        super().__init__(**kw)
        self.log = log

    def advance(self, fx: float, fy: float) -> None:
        seq = self.seq
        super().advance(fx, fy)
        self.log.append(seq, float(self.u[0]), float(self.u[1]))


class SpringHuman:
    """Picklable simulated human: pulls the handle towards (0.04, -0.03) m with 150 N/m and 25 N s/m, plus a
    steady 2 N, so the controller always pushes back; the handle comes to rest there when the motor is off."""

    def force(self, t: float, p: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
        out[0] = 150.0 * (0.04 - p[0]) - 25.0 * v[0] + 2.0
        out[1] = 150.0 * (-0.03 - p[1]) - 25.0 * v[1] - 2.0


# ---------------------------------------------------------------------------------------------------------------
# the rows
@dataclass
class Ctx:
    """What an injection can reach in an in-process row."""

    core: Any
    dev: Any
    chain: Any
    fw: Any = None
    log: ForceLog | None = None
    per_tick: Callable[[Ctx, int], None] | None = None  # called between ticks after the injection
    stop_ticking: bool = False  # the host goes silent (the rest of the row is device time only)
    data: dict[str, Any] = field(default_factory=dict)


def _drop(n: int) -> Callable[[Ctx], None]:
    return lambda c: c.fw.faults.drop(n)


def _corrupt(n: int) -> Callable[[Ctx], None]:
    return lambda c: c.fw.faults.corrupt(n)


def _range(n: int) -> Callable[[Ctx], None]:
    return lambda c: c.fw.faults.out_of_range(n)


def _stuck(what: str) -> Callable[[Ctx], None]:
    def f(c: Ctx) -> None:
        c.fw.faults.stuck = what

    return f


def _set_fault(name: str) -> Callable[[Ctx], None]:
    def f(c: Ctx) -> None:
        setattr(c.fw.faults, name, not getattr(c.fw.faults, name) if name == "heartbeat" else True)

    return f


def _osqp_max_iter(c: Ctx, n: int) -> None:
    for g in c.chain.gpc:
        g.update_solver_settings(max_iter=n)  # the live OSQP workspace


def _solver_fails(c: Ctx) -> None:
    """OSQP really stops after one iteration (status: maximum iterations reached)."""
    _osqp_max_iter(c, 1)


def _solver_fails_once(c: Ctx) -> None:
    _osqp_max_iter(c, 1)

    def watch(c: Ctx, n: int) -> None:
        if c.chain.out.solver == -1:
            _osqp_max_iter(c, 400)
            c.per_tick = None

    c.per_tick = watch


def _solver_raises(c: Ctx) -> None:
    def boom() -> tuple[bool, Any, int]:
        raise RuntimeError("injected solver crash")

    c.chain.gpc[0].solve_backend = boom  # the GPC's own try/except must catch it


def _solver_slow(c: Ctx) -> None:
    c.chain.set_budget(1.0)  # 1 us: every real solve is over budget


def _controller_raises(c: Ctx) -> None:
    def boom(*a: Any, **k: Any) -> Any:
        raise ZeroDivisionError("injected position-loop failure")

    c.data["position_step"] = c.chain.position.step
    c.chain.position.step = boom


def _chatter(c: Ctx) -> None:
    """Position-loop gains that validation refuses (kp 1e6 N/m, kd 1e4 N s/m: kd dt / m = 5 on the 2 kg handle),
    put straight into the running chain: the command flips between the +-limits every tick."""
    from experiment.control.position import PositionGains

    c.data["position_g"] = c.chain.position.g
    c.chain.position.g = PositionGains(kp=1.0e6, kd=1.0e4)


def _overruns(c: Ctx) -> None:
    def stall(c: Ctx, n: int) -> None:
        if n % 4 == 0:
            time.sleep(0.003)  # 3 ms: over the 2 ms overrun threshold, under the watchdog

    c.per_tick = stall


def _stall(seconds: float) -> Callable[[Ctx], None]:
    return lambda c: time.sleep(seconds)


def _host_gone(c: Ctx) -> None:
    c.stop_ticking = True


def _clear_all(c: Ctx) -> None:
    if c.fw is not None:
        c.fw.faults.clear()
    c.per_tick = None
    chain = c.chain
    if "position_step" in c.data:
        chain.position.step = c.data.pop("position_step")
    if "position_g" in c.data:
        chain.position.g = c.data.pop("position_g")
    for g in chain.gpc:
        g.__dict__.pop("solve_backend", None)
        if g.params.backend == "osqp":
            g.update_solver_settings(max_iter=400)
    chain.set_budget(c.data.get("budget_us", 1e9))


@dataclass(frozen=True)
class Row:
    """One fault of the matrix. ``expect`` None: tolerated by design (no fault, force stays on)."""

    key: str
    fault: str
    kind: str  # loop | host_gone | display | rt_parent | rt_signal | rt_solver
    mode: str  # lockstep | realtime
    inject: Callable[[Ctx], None] | None
    expect: str | None  # Fault name
    cause: str  # substring of the recorded cause
    detected_by: str
    max_detect_ticks: int = 1
    watchdog: bool = False  # zero applied force comes from the firmware watchdog (the device does not hear the host)
    # the monitor counts fresh frames only: a tick without one (a lockstep read timeout while this VM stalls the
    # emulator thread) does not count, so the bound is max_detect_ticks + those ticks
    fresh_ticks: bool = False
    fw_watchdog: int = WATCHDOG_PERIODS  # the emulated firmware's watchdog (periods) in this row
    faulty_bus: bool = False
    chain: dict[str, Any] = field(default_factory=dict)
    sup: dict[str, Any] = field(default_factory=dict)


_LENIENT_TIMING = {"max_stall_s": 0.5, "max_overruns": 100_000}  # realtime rows not about timing: VM stalls
_OSQP = {"mpc": {"backend": "osqp"}}

ROWS: tuple[Row, ...] = (
    Row("lost-1", "lost status frames, single", "loop", "lockstep", _drop(1), None, "", "tolerated (<20 in a row)"),
    Row("lost-10", "lost status frames, burst of 10", "loop", "lockstep", _drop(10), None, "", "tolerated (<20)"),
    Row(
        "lost-30",
        "lost status frames, burst of 30",
        "loop",
        "lockstep",
        _drop(30),
        "STALE_SENSOR",
        "20 consecutive lost",
        "lost-frame count (20)",
        20,
    ),
    Row(
        "lost-perm",
        "lost status frames, permanent",
        "loop",
        "lockstep",
        _drop(-1),
        "STALE_SENSOR",
        "20 consecutive lost",
        "lost-frame count (20)",
        20,
    ),
    Row("corrupt-1", "corrupted frame (checksum), single", "loop", "lockstep", _corrupt(1), None, "", "tolerated"),
    Row(
        "corrupt-30",
        "corrupted frames (checksum), burst of 30",
        "loop",
        "lockstep",
        _corrupt(30),
        "STALE_SENSOR",
        "consecutive lost",
        "CRC reject -> lost count",
        20,
    ),
    Row(
        "range-30",
        "out-of-range frames (valid CRC), burst of 30",
        "loop",
        "lockstep",
        _range(30),
        "STALE_SENSOR",
        "consecutive lost",
        "range reject -> lost count",
        20,
    ),
    *(
        Row(
            f"stuck-{which}",
            f"stuck {what}",
            "loop",
            "lockstep",
            _stuck(which),
            "STUCK_SENSOR",
            "unchanged for 200 ticks",
            "stuck monitor (200)",
            201,
            fresh_ticks=True,
        )
        for which, what in (
            ("all", "sensor (all channels frozen)"),
            ("force", "F/T sensor (force frozen, encoder live)"),
        )
    ),
    Row(
        "heartbeat",
        "heartbeat loss",
        "loop",
        "lockstep",
        _set_fault("heartbeat"),
        "DEVICE_FAULT",
        "device reports heartbeat lost",
        "host heartbeat timeout (250)",
        252,
    ),
    Row(
        "recv-error",
        "bus error on receive (adapter)",
        "loop",
        "lockstep",
        _set_fault("host_recv_error"),
        "BUS_ERROR",
        "bus error",
        "BUS_ERROR flag",
        0,
        faulty_bus=True,
    ),
    Row(
        "send-error",
        "bus error on send (adapter bus-off)",
        "loop",
        "realtime",
        _set_fault("host_send_error"),
        "BUS_ERROR",
        "bus error",
        "BUS_ERROR flag; fw watchdog",
        1,
        watchdog=True,
        faulty_bus=True,
        sup=_LENIENT_TIMING,
    ),
    Row(
        "bus-off",
        "device bus-off (device silent and deaf)",
        "loop",
        "realtime",
        _set_fault("bus_off"),
        "STALE_SENSOR",
        "consecutive lost",
        "lost-frame count; fw watchdog",
        22,
        watchdog=True,
        sup=_LENIENT_TIMING,
    ),
    Row(
        "solver-fail-1",
        "solver failure, one solve (OSQP max_iter)",
        "loop",
        "lockstep",
        _solver_fails_once,
        None,
        "",
        "tolerated (fallback decays u)",
        chain=_OSQP,
    ),
    Row(
        "solver-fail",
        "solver failure, persistent (OSQP max_iter=1)",
        "loop",
        "lockstep",
        _solver_fails,
        "CONTROLLER_FALLBACK",
        "did not converge",
        "fallback count (50 solves)",
        500,
        chain=_OSQP,
    ),
    Row(
        "solver-raise",
        "solver exception, persistent",
        "loop",
        "lockstep",
        _solver_raises,
        "CONTROLLER_FALLBACK",
        "injected solver crash",
        "fallback count (50 solves)",
        500,
    ),
    Row(
        "solver-timeout",
        "solver timeout (over the 1 us budget)",
        "loop",
        "lockstep",
        _solver_slow,
        "CONTROLLER_FALLBACK",
        "over budget",
        "fallback count (50 solves)",
        500,
    ),
    Row(
        "controller-exc",
        "controller exception (position loop raises)",
        "loop",
        "lockstep",
        _controller_raises,
        "CONTROLLER_EXCEPTION",
        "injected position-loop failure",
        "chain catches -> supervisor",
        0,
    ),
    Row(
        "chatter",
        "command chatter (position gains beyond validation)",
        "loop",
        "lockstep",
        _chatter,
        "CHATTER",
        "flips sign",
        "sign-flip count (8, tau 20 ticks)",
        20,
    ),
    Row(
        "overruns",
        "deadline overruns (3 ms stall every 4th tick)",
        "loop",
        "realtime",
        _overruns,
        "OVERRUN",
        "deadline overruns",
        "overrun bucket (25)",
        200,
        # the row is about the overrun bucket: a VM stall before the injection must not trip the stall monitor
        # or the firmware watchdog first (both have their own rows: stall, host-gone)
        sup={"max_stall_s": 0.5},
        fw_watchdog=200,
    ),
    Row(
        "stall",
        "one 150 ms host stall",
        "loop",
        "realtime",
        _stall(0.15),
        "OVERRUN",
        "stall of",
        "fw watchdog; stall > 100 ms",
        1,
        watchdog=True,
    ),
    Row(
        "host-gone",
        "host silent for good (loop dead, RT process SIGKILLed)",
        "host_gone",
        "realtime",
        _host_gone,
        None,
        "",
        "firmware watchdog (50 periods)",
        watchdog=True,
        sup=_LENIENT_TIMING,
    ),
    Row("display-death", "display process death (SIGKILL)", "display", "lockstep", None, None, "", "(not a fault)"),
    Row(
        "protocol-death",
        "protocol process death (SIGKILL)",
        "rt_parent",
        "realtime",
        None,
        "PARENT_LOST",
        "protocol process lost",
        "pipe EOF / parent pid",
    ),
    Row(
        "rt-sigterm", "SIGTERM to the RT process", "rt_signal", "realtime", None, "SIGNAL", "SIGTERM", "signal handler"
    ),
    Row(
        "solver-death",
        "MPC solver process death (SIGKILL)",
        "rt_solver",
        "realtime",
        None,
        "CONTROLLER_EXCEPTION",
        "MPC solver process",
        "result missing at the next MPC tick, pipe EOF",
    ),
)
ROW_KEYS: tuple[str, ...] = tuple(r.key for r in ROWS)


@dataclass
class Result:
    """One measured row (times in ms, counts in ticks; None where it does not apply)."""

    key: str
    fault: str
    backend: str
    detected_by: str
    expect: str | None
    got: str | None = None  # fault name recorded (None: none)
    cause: str = ""
    detect_ticks: int | None = None  # injection -> latch
    zero_cmd_ticks: int | None = None  # latch -> command zero for good
    applied_ms_detect: float | None = None  # latch (detecting sample) -> applied force zero, device clock
    applied_ms_inject: float | None = None  # injection -> applied force zero (device clock, or wall for processes)
    after: str = ""  # continue | end | runs on
    after_ok: bool = False
    ok: bool = False
    stale_ticks: int = 0  # ticks without a fresh status frame between the injection and the latch
    fifo: bool = False  # realtime row run with the loop and emulator threads at SCHED_FIFO (where permitted)
    notes: list[str] = field(default_factory=list)
    retries: int = 0
    wall_s: float = 0.0

    def zeroed(self, inject_bound_ms: float | None = None) -> bool:
        """The zero-force part of a process row's verdict: the command zero for good within a tick of the latch,
        the applied force zero within 2 ms of it, and (``inject_bound_ms``) within that long of the injection."""
        return bool(
            self.zero_cmd_ticks is not None
            and self.zero_cmd_ticks <= 1
            and self.applied_ms_detect is not None
            and self.applied_ms_detect <= 2.0
            and (
                inject_bound_ms is None
                or (self.applied_ms_inject is not None and self.applied_ms_inject <= inject_bound_ms)
            )
        )


# ---------------------------------------------------------------------------------------------------------------
# in-process rows
WARM = 300  # ticks before the injection (the controller is pushing back by then)
OBSERVE = 120  # ticks kept latched after the detection (covers the 50-period watchdog)
TOLERATE = 250  # ticks watched after a tolerated injection
SETTLE = 600  # ticks latched with zero force before the reset (the handle comes to rest)
CONTINUE = 400  # ticks after the reset


def _build(row: Row, seed: int, section: Any = None) -> Ctx:
    """Lockstep rows: the emulator is a thread on python-can's in-process ``virtual`` bus. Real-time rows: the
    emulator in its own process on ``udp_multicast`` (:class:`~experiment.devices.emulator_process.EmulatorProcess`),
    SCHED_FIFO just below the loop and off its CPU where permitted -- the caller is inside
    :func:`experiment.devices.netns.private_netns`."""
    import can

    from experiment.control.chain import ChainConfig, ControlChain
    from experiment.devices.can_device import CanDevice
    from experiment.devices.emulator_process import EmulatorProcess
    from experiment.devices.firmware import FaultyBus, FirmwareEmulator
    from experiment.rt.rig import Rig, RigConfig
    from experiment.rt.supervisor import Supervisor, SupervisorConfig

    log = ForceLog(60_000)
    sim = LoggingHandleSim(log, human=SpringHuman(), dt=PERIOD_S, seed=seed)
    lockstep = row.mode == "lockstep"
    if lockstep:
        channel = f"phri-faults-{os.getpid()}-{next(_uid)}-{uuid.uuid4().hex[:6]}"
        fw = FirmwareEmulator(channel, mode=row.mode, sim=sim, watchdog_periods=row.fw_watchdog).start()
        bus_kw: dict[str, Any] = {"interface": "virtual", "channel": channel}
    else:
        fifo = section is not None and section.fifo
        fw = EmulatorProcess(
            mode=row.mode,
            sim=sim,
            watchdog_periods=row.fw_watchdog,
            priority=max(1, section.priority - 1) if fifo else None,
            cpus=(section.others or None) if section is not None else None,
        ).start()
        bus_kw = fw.bus_kwargs
    # lockstep: the wait for the device's answer bounds only a dropped frame's cost (virtual time, no deadline)
    kw: dict[str, Any] = {"read_timeout_s": 0.05 if lockstep else 0.0005}
    if row.faulty_bus:
        dev = CanDevice(bus=FaultyBus(can.Bus(**bus_kw), fw.faults), **kw)
    else:
        dev = CanDevice(**bus_kw, **kw)
    dev.open()
    mpc = {**row.chain.get("mpc", {})}
    budget = 1e9 if lockstep else 5000.0  # virtual time: no wall-clock budget (deterministic)
    mpc.setdefault("budget_us", budget)
    chain = ControlChain(ChainConfig.from_dict({**row.chain, "mpc": mpc}), dt=PERIOD_S)
    sup = Supervisor(dev.spec, SupervisorConfig.from_dict(row.sup, where=f"fault row {row.key}: supervisor"))
    core = Rig(RigConfig(device="can", period_s=PERIOD_S), device=dev, chain=chain, supervisor=sup).core
    ctx = Ctx(core=core, dev=dev, chain=chain, fw=fw, log=log)
    ctx.data["budget_us"] = budget
    ctx.data["bus"] = bus_kw
    return ctx


def _teardown(ctx: Ctx) -> None:
    for fn in (ctx.dev.disable, ctx.dev.close):
        with contextlib.suppress(Exception):
            fn()
    if ctx.dev.bus is not None:  # a FaultyBus handed in stays ours
        with contextlib.suppress(Exception):
            ctx.dev.bus.shutdown()
    if ctx.fw is not None:
        ctx.fw.stop()
    if ctx.log is not None:
        ctx.log.close()


class _Driver:
    """The poll callback of :func:`experiment.rt.loop.run`: phases warm -> inject -> observe -> reset -> continue."""

    def __init__(self, row: Row, ctx: Ctx, end: bool) -> None:
        self.row, self.ctx, self.end = row, ctx, end
        self.n = 0
        self.phase = "warm"
        self.k_inject = -1
        self.d_inject = -1
        self.d_reset: int | None = None
        self.k_reset: int | None = None
        self.latched_at: int | None = None
        self.until = 0
        self.error = ""
        self.pre_fault = ""
        self.fault_seq = -1
        self.stale_ticks = 0
        self.summary: dict[str, Any] | None = None
        ctx.core.on_fault = self._on_fault

    def _on_fault(self, code: int, cause: str, t: float) -> None:
        """Device period in which the detecting tick's (zero) command applies: lockstep, one period per tick from
        the injection; realtime, the emulator's clock now (the command applies in the period it arrives in)."""
        if self.fault_seq < 0 and self.k_inject >= 0:
            if self.row.mode == "lockstep":
                self.fault_seq = self.d_inject + self.ctx.core.tick_index - self.k_inject
            else:
                self.fault_seq = self.ctx.fw.seq

    def _device_period_now(self) -> int:
        """The device period the next command applies in. Lockstep: every command steps exactly one period, so
        once the emulator has taken the host's last command (its ``command_counter`` is the host's) and stepped
        every command it received (``periods`` reached ``commands_rx``: the count, the take and the step are one
        locked block) it is the emulator's seq; realtime: its clock. (Waiting for the emulator to look quiet
        instead, a 2 ms sleep without a new period, raced on a loaded machine: a thread not scheduled for 2 ms
        looked quiescent, the fault went in before the period's frames and a stuck row latched one tick early.)"""
        fw = self.ctx.fw
        if self.row.mode == "lockstep":
            sent = self.ctx.dev.command_counter
            end = time.monotonic() + 5.0
            while not (fw.command_counter == sent and fw.periods >= fw.commands_rx):
                if time.monotonic() > end:
                    raise RuntimeError(
                        f"the lockstep emulator did not take the host's command {sent} in 5 s "
                        f"(took {fw.command_counter}, received {fw.commands_rx}, stepped {fw.periods})"
                    )
                time.sleep(0.0005)
        return int(fw.seq)

    def __call__(self) -> bool:
        ctx, row = self.ctx, self.row
        core = ctx.core
        self.n += 1
        if self.phase == "warm":
            if core.sup.latched:
                self.pre_fault = f"{core.sup.cause} (before the injection)"
                return True
            if self.n >= WARM:
                self.k_inject = core.tick_index + 1
                self.d_inject = self._device_period_now()
                self.phase = "observe"
                self.until = self.n + (row.max_detect_ticks + OBSERVE if row.expect else TOLERATE)
                row.inject(ctx)
                if ctx.stop_ticking:
                    return True
            return False
        if ctx.per_tick is not None and self.phase == "observe":
            ctx.per_tick(ctx, self.n)
        if self.phase == "observe":
            if self.latched_at is None and not core.sup.latched and core.sup.lost_in_row:
                self.stale_ticks += 1
            if core.sup.latched and self.latched_at is None:
                self.latched_at = self.n
                self.until = min(self.until, self.n + OBSERVE)
            if self.n < self.until:
                return False
            if not row.expect:  # tolerated: keep running as it is
                self.phase = "continue"
                self.until = self.n + CONTINUE
                return False
            _clear_all(ctx)
            self.phase = "settle"
            self.until = self.n + SETTLE
            return False
        if self.phase == "settle":
            if self.n < self.until:
                return False
            self.d_reset = self._device_period_now()
            self.k_reset = core.tick_index + 1
            if self.end:
                return True
            try:
                core.reset()
            except Exception as exc:  # noqa: BLE001 - a reset that fails is a FAIL of the row, not a crash
                self.error = f"reset failed: {exc!r}"
                return True
            self.phase = "continue"
            self.until = self.n + CONTINUE
            return False
        return self.n >= self.until


def _first_zero_run(x: np.ndarray) -> int | None:
    """Index of the first element from which ``x`` (bool: force non-zero) is False to the end; None if never."""
    if x.size == 0:
        return None
    nz = np.flatnonzero(x)
    if nz.size == 0:
        return 0
    i = int(nz[-1]) + 1
    return i if i < x.size else None


def run_loop_row(row: Row, seed: int, end: bool, section: Any = None) -> Result:
    from experiment.rt.clock import RealClock, VirtualClock
    from experiment.rt.loop import run
    from experiment.rt.recorder import COL, Recorder
    from experiment.rt.supervisor import Fault

    res = Result(row.key, row.fault, f"can/{row.mode}", row.detected_by, row.expect)
    ctx = _build(row, seed, section)  # a real-time row: the emulator process placed beside the loop
    try:
        core = ctx.core
        rec = Recorder(None)
        core.start_condition(recorder=rec, limits={"force_N": FORCE_N})
        drv = _Driver(row, ctx, end)
        clock = VirtualClock(PERIOD_S) if row.mode == "lockstep" else RealClock(PERIOD_S)
        run(core, clock, poll=drv, max_ticks=WARM + 2000 + row.max_detect_ticks + SETTLE + CONTINUE)
        if drv.pre_fault:
            res.notes.append(drv.pre_fault)
            res.got = Fault(core.sup.fault).name
            return res
        if ctx.stop_ticking:  # the host is gone: only the device clock runs on
            return _host_gone_result(row, ctx, drv, res)
        if end and row.expect:
            res.after = "end"
            summary = core.end_condition(clock.skipped)
            drv.summary = summary
        a = rec.array()
        events = core.drain_events()
        log = ctx.log.rows()
        res.stale_ticks = drv.stale_ticks
        _analyse(row, res, drv, a, log, events, COL)
        dev = ctx.dev
        if row.expect is None:
            res.after = "runs on"
            res.after_ok = not (a[:, COL["fault"]] != 0).any() and _pushing(a[-100:], log[-100:], COL)
            if row.key.startswith("lost"):
                n = {"lost-1": 1, "lost-10": 10}[row.key]
                if dev.stats.lost_total < n:
                    res.notes.append(f"only {dev.stats.lost_total} losses seen")
                    res.after_ok = False
                res.notes.append(f"max {dev.stats.max_consecutive_losses} lost in a row")
            elif row.key == "corrupt-1":
                res.notes.append(f"{dev.stats.range_errors} frame rejected")
                res.after_ok = res.after_ok and dev.stats.range_errors >= 1
            elif row.key == "solver-fail-1":
                n_fb = int((a[:, COL["solver"]] == -1).sum())
                res.notes.append(f"{n_fb} fallback solve(s)")
                res.after_ok = res.after_ok and n_fb >= 1
        elif end:
            res.after_ok = (
                drv.summary is not None
                and drv.summary.get("fault_cause", "") != ""
                and ctx.fw.state != STATE_ACTIVE
                and not np.abs(ctx.log.rows()[-20:, 1:3]).any()
            )
        else:
            res.after = "continue"
            post = a[a[:, COL["tick"]] >= (drv.k_reset or 0)]
            post_log = log[log[:, 0] >= (drv.d_reset or 0)]
            post_faults = post[:, COL["fault"]] != 0
            res.after_ok = (
                not drv.error
                and post.shape[0] >= CONTINUE - 5
                and not post_faults.any()
                and _pushing(post[-100:], post_log[-100:], COL)
            )
            if drv.error:
                res.notes.append(drv.error)
            elif post_faults.any():
                later = [e[2] for e in events if e[0] >= post[0, COL["t"]]]
                res.notes.append(f"after the reset: {later[:1] or Fault(int(post[post_faults][0, COL['fault']])).name}")
            elif not res.after_ok:
                res.notes.append(f"after the reset: {post.shape[0]} ticks, not pushing")
        res.ok = verdict(row, res)
        return res
    finally:
        _teardown(ctx)


def _pushing(a: np.ndarray, log: np.ndarray, col: dict[str, int]) -> bool:
    """The controller commands force and the device applies it (the session is live again)."""
    cmd = np.abs(a[:, [col["cmdx"], col["cmdy"]]]).max() if a.size else 0.0
    applied = np.abs(log[:, 1:3]).max() if log.size else 0.0
    return bool(cmd > 0.2 and applied > 0.2)


def _analyse(row: Row, res: Result, drv: _Driver, a: np.ndarray, log: np.ndarray, events: list, col: dict) -> None:
    from experiment.rt.supervisor import Fault

    tick = a[:, col["tick"]]
    fault = a[:, col["fault"]]
    after_inj = tick >= drv.k_inject
    idx = np.flatnonzero(after_inj & (fault != 0))
    if idx.size == 0:
        return
    i0 = int(idx[0])
    res.got = Fault(int(fault[i0])).name
    res.detect_ticks = i0 - int(np.argmax(after_inj))  # ticks run (a stall skips deadlines, not ticks)
    end = np.searchsorted(tick, drv.k_reset) if drv.k_reset is not None else a.shape[0]
    cmd = a[i0:end][:, [col["cmdx"], col["cmdy"]]]
    z = _first_zero_run(np.abs(cmd).max(axis=1) > 0.0)
    res.zero_cmd_ticks = z
    lo = log[(log[:, 0] >= drv.d_inject) & (log[:, 0] < (drv.d_reset if drv.d_reset is not None else math.inf))]
    zi = _first_zero_run(np.abs(lo[:, 1:3]).max(axis=1) > 0.0) if lo.size else None
    if zi is not None and lo.size:
        s_zero = lo[zi, 0]
        res.applied_ms_inject = max(0.0, (s_zero - drv.d_inject) * PERIOD_S * 1e3)
        if drv.fault_seq >= 0:
            res.applied_ms_detect = max(0.0, (s_zero - drv.fault_seq) * PERIOD_S * 1e3)
    mine = [e for e in events if e[1] == int(fault[i0])]
    if mine:
        res.cause = mine[0][2]
    elif events:
        res.cause = f"(first event: {events[0][2]})"


def verdict(row: Row, res: Result) -> bool:
    """PASS rules: the expected fault within its policy bound, zero command in the detecting tick (at most one
    tick later), zero applied force within one period of it (or within the watchdog period of the injection where
    the device cannot hear the host), the cause recorded, and the session continuing or ending as configured."""
    if row.expect is None:
        if res.got is not None:
            res.notes.append(f"unexpected fault {res.got}")
            return False
        return res.after_ok
    ok = res.got == row.expect
    if not ok:
        res.notes.append(f"expected {row.expect}, got {res.got}")
    bound = row.max_detect_ticks + (2 if row.mode == "realtime" else 0)
    if row.fresh_ticks and res.stale_ticks:
        bound += res.stale_ticks
        res.notes.append(f"{res.stale_ticks} tick(s) without a fresh frame (not counted by the monitor)")
    if res.detect_ticks is None or res.detect_ticks > bound:
        ok = False
        res.notes.append(f"detection later than {bound} ticks")
    if res.zero_cmd_ticks is None or res.zero_cmd_ticks > 1:
        ok = False
        res.notes.append("command not zero within one tick")
    if row.watchdog:
        bound = (WATCHDOG_PERIODS + 3) * PERIOD_S * 1e3
        if res.applied_ms_inject is None or res.applied_ms_inject > bound:
            ok = False
            res.notes.append(f"applied force not zero within the watchdog period ({bound:g} ms)")
    elif res.applied_ms_detect is None or res.applied_ms_detect > 2.0:
        ok = False
        res.notes.append("applied force not zero within one period of the detection")
    if row.cause not in res.cause:
        ok = False
        res.notes.append(f"cause does not mention {row.cause!r}")
    return ok and res.after_ok


def _host_gone_result(row: Row, ctx: Ctx, drv: _Driver, res: Result) -> Result:
    """The loop stopped ticking (as after SIGKILL of the RT process): only the firmware watchdog can act."""
    fw = ctx.fw
    t_end = time.monotonic() + 2.0
    while not fw.watchdog_tripped and time.monotonic() < t_end:
        time.sleep(0.005)
    time.sleep(0.05)
    log = ctx.log.rows()
    lo = log[log[:, 0] >= drv.d_inject]
    zi = _first_zero_run(np.abs(lo[:, 1:3]).max(axis=1) > 0.0) if lo.size else None
    if zi is not None:
        res.applied_ms_inject = (lo[zi, 0] - drv.d_inject) * PERIOD_S * 1e3
    res.got = "WATCHDOG" if fw.watchdog_tripped else None
    wd_periods = fw.trip_seq - fw.alive_seq
    wd_ok = wd_periods == WATCHDOG_PERIODS
    res.cause = f"firmware watchdog: trip_seq - alive_seq = {wd_periods} periods"
    res.detected_by = row.detected_by
    # a new host (fresh device object on the same bus, as after restarting the RT process) resets and goes on
    from experiment.control.chain import ChainConfig, ControlChain
    from experiment.devices.can_device import CanDevice
    from experiment.rt.clock import RealClock
    from experiment.rt.loop import run
    from experiment.rt.recorder import COL, Recorder
    from experiment.rt.rig import Rig, RigConfig

    ok_after = False
    dev2 = CanDevice(**ctx.data["bus"])
    try:
        dev2.open()
        dev2.reset()
        chain2 = ControlChain(ChainConfig.from_dict({"mpc": {"budget_us": 5000.0}}), dt=PERIOD_S)
        core2 = Rig(RigConfig(device="can", period_s=PERIOD_S), device=dev2, chain=chain2).core
        rec = Recorder(None)
        core2.start_condition(recorder=rec, limits={"force_N": FORCE_N})
        d0 = fw.seq
        run(core2, RealClock(PERIOD_S), max_ticks=CONTINUE)
        a = rec.array()
        post_log = ctx.log.rows()
        post_log = post_log[post_log[:, 0] >= d0]
        ok_after = not (a[:, COL["fault"]] != 0).any() and _pushing(a[-100:], post_log[-100:], COL)
        if not ok_after and core2.sup.latched:
            res.notes.append(f"after restart: {core2.sup.cause}")
        core2.end_condition()
    except Exception as exc:  # noqa: BLE001
        res.notes.append(f"restart failed: {exc!r}")
    finally:
        dev2.disable()
        dev2.close()
    res.after = "continue"
    res.after_ok = ok_after
    bound = (WATCHDOG_PERIODS + 3) * PERIOD_S * 1e3
    res.ok = bool(
        res.got == "WATCHDOG"
        and wd_ok
        and res.applied_ms_inject is not None
        and res.applied_ms_inject <= bound
        and ok_after
    )
    return res


# ---------------------------------------------------------------------------------------------------------------
# display process death: the loop does not care
def _display_reader(name: str, count: Any) -> None:
    """The display's access pattern (60 Hz consistent snapshots), counting its reads in ``count``."""
    from experiment.rt.shared_state import SharedState

    st = SharedState(name)
    while True:
        if st.snapshot() is not None:
            with count.get_lock():
                count.value += 1
        time.sleep(1 / 60)


def _run_display_row(row: Row, seed: int, end: bool) -> Result:
    from experiment.rt.clock import VirtualClock
    from experiment.rt.loop import run
    from experiment.rt.recorder import COL, Recorder
    from experiment.rt.shared_state import INDEX, SharedState

    res = Result(row.key, row.fault, "can/lockstep", row.detected_by, None)
    ctx = _build(row, seed)
    state = SharedState(create=True)
    mpctx = mp.get_context("spawn")
    count = mpctx.Value("l", 0)
    reader = mpctx.Process(target=_display_reader, args=(state.name, count), daemon=True)
    reader.start()
    try:
        end_t = time.monotonic() + 60
        while count.value < 5 and time.monotonic() < end_t and reader.is_alive():
            time.sleep(0.02)
        core = ctx.core
        core.state = state
        rec = Recorder(None)
        core.start_condition(recorder=rec, limits={"force_N": FORCE_N})
        run(core, VirtualClock(PERIOD_S), max_ticks=WARM)
        reads_before = count.value
        seq_before = state.a[INDEX["seq"]]
        os.kill(reader.pid, signal.SIGKILL)
        reader.join(10)
        run(core, VirtualClock(PERIOD_S), max_ticks=CONTINUE)
        a = rec.array()
        log = ctx.log.rows()
        ticks_after = int(state.a[INDEX["tick"]])
        res.after = "runs on"
        res.after_ok = bool(
            reads_before >= 5
            and reader.exitcode == -signal.SIGKILL
            and not (a[:, COL["fault"]] != 0).any()
            and state.a[INDEX["seq"]] >= seq_before + 2 * CONTINUE
            and ticks_after == CONTINUE - 1
            and _pushing(a[-100:], log[-100:], COL)
        )
        res.notes.append(f"reader made {reads_before} snapshots, killed; {CONTINUE} ticks published after")
        res.ok = res.after_ok and not core.sup.latched
        if core.sup.latched:
            res.got = "FAULT"
            res.notes.append(core.sup.cause)
        core.end_condition()
        return res
    finally:
        if reader.is_alive():
            reader.kill()
            reader.join(5)
        core_state = ctx.core.state
        ctx.core.state = None
        _teardown(ctx)
        if core_state is not None:
            core_state.close()


# ---------------------------------------------------------------------------------------------------------------
# the RT process rows: protocol process death, SIGTERM
def _rt_config(channel: str, log: ForceLog, seed: int) -> Any:
    from experiment.rt.process import RTConfig

    sim = LoggingHandleSim(log, human=SpringHuman(), dt=PERIOD_S, seed=seed)
    return RTConfig(  # the emulator in its own process on udp_multicast, as deployed (RTProcess.start)
        device="can",
        device_kw={"interface": "udp_multicast"},
        emulator={"mode": "realtime", "sim": sim, "watchdog_periods": WATCHDOG_PERIODS},
        # as the protocols run it: the MPC in its own process beside the loop (experiment.rt.solver_process)
        chain={"mpc_delay_ticks": 1, "mpc": {"budget_us": 5000.0}},
        supervisor=dict(_LENIENT_TIMING),
        realtime=True,  # as deployed: SCHED_FIFO, pinning, GIL switch interval (a reported fallback if refused)
    )


def _protocol_standin(cfg: Any, spec: Any, q: Any) -> None:
    """A protocol process: starts the RT process and a condition, reports the RT pid, then waits to be killed."""
    from experiment.rt.process import RTProcess

    rt = RTProcess(cfg)
    rt.start(timeout=120)
    rt.start_condition(spec)
    rt.wait_running(WARM, timeout=60.0)
    q.put((rt.pid, rt.state.name))
    while True:
        time.sleep(1.0)


class _FaultWatcher:
    """Reads the RT process's shared state (as the display does) in a thread until the fault shows; ``t`` is then
    the monotonic time (s) of the tick that published it (the RT process stamps every tick)."""

    def __init__(self, state: Any) -> None:
        import threading

        self.state = state
        self.t: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fault-watcher", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            snap = self.state.snapshot()
            if snap and snap["fault"] != 0:
                self.t = snap["heartbeat"] if snap["running"] == 1.0 else time.monotonic()
                return
            time.sleep(0.0002)

    def stop(self, wait_s: float = 1.0) -> float | None:
        """The publishing tick's time, waiting up to ``wait_s`` for it: the RT process sends its fault message from
        the latching tick before that tick publishes its state, so the message can be here first."""
        self._thread.join(wait_s)
        self._stop.set()
        self._thread.join(2.0)
        return self.t


def _pre_fault(state: Any) -> str:
    """A fault the RT process latched before the injection (a VM stall tripping the watchdog): the row is re-run."""
    from experiment.rt.supervisor import Fault

    snap = state.snapshot()
    if snap and snap["fault"] != 0:
        return f"{Fault(int(snap['fault'])).name} (before the injection)"
    return ""


def _process_row_common(
    res: Result, row: Row, stem: Path, log: ForceLog, t_kill: float, t_detect: float | None
) -> None:
    from experiment.rt.recorder import COL
    from experiment.rt.supervisor import Fault
    from experiment.storage.timeseries import read_timeseries

    a = read_timeseries(stem).to_numpy()
    f = a[:, COL["fault"]]
    nz = np.flatnonzero(f != 0)
    if nz.size:
        i0 = int(nz[0])
        res.got = Fault(int(f[i0])).name
        cmd = np.abs(a[i0:, [COL["cmdx"], COL["cmdy"]]]).max(axis=1) > 0.0
        res.zero_cmd_ticks = _first_zero_run(cmd)
        before = a[max(0, i0 - 100) : i0, [COL["cmdx"], COL["cmdy"]]]  # empty if the first row already faulted
        pushing_before = before.size > 0 and np.abs(before).max() > 0.2
        if not pushing_before:
            res.notes.append("no force before the fault")
        res.notes.append(f"trace: {a.shape[0]} rows on disk, fault row {i0} is the last-but-{a.shape[0] - 1 - i0}")
    lg = log.rows()
    lo = lg[lg[:, 3] >= t_kill - 0.5]
    zi = _first_zero_run(np.abs(lo[:, 1:3]).max(axis=1) > 0.0) if lo.size else None
    if zi is not None and lo.size:
        res.applied_ms_inject = (lo[zi, 3] - t_kill) * 1e3
        if t_detect is not None:
            res.applied_ms_detect = max(0.0, (lo[zi, 3] - t_detect) * 1e3)
            res.notes.append(f"detected {1e3 * (t_detect - t_kill):.1f} ms after the kill")
    elif lo.size == 0:
        res.notes.append("no device periods logged around the kill")


def _run_protocol_death(row: Row, seed: int, end: bool, tmp: Path) -> Result:
    from experiment.rt.process import ConditionSpec

    res = Result(row.key, row.fault, "can/realtime, RT process", row.detected_by, row.expect)
    channel = f"phri-faults-rt-{os.getpid()}-{next(_uid)}"
    log = ForceLog(120_000)
    stem = tmp / f"{row.key}-{next(_uid)}"
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    spec = ConditionSpec(condition=0, name=row.key, trace=str(stem), human=SpringHuman(), limits={"force_N": FORCE_N})
    # not a daemon: a daemonic process may not start the RT process
    proto = ctx.Process(target=_protocol_standin, args=(_rt_config(channel, log, seed), spec, q))
    proto.start()
    try:
        got = None
        end_t = time.monotonic() + 180
        while got is None and proto.is_alive() and time.monotonic() < end_t:
            with contextlib.suppress(queue.Empty):
                got = q.get(timeout=0.5)
        if got is None:
            res.notes.append(f"the protocol stand-in did not start a condition (exit code {proto.exitcode})")
            return res
        from experiment.rt.shared_state import SharedState

        rt_pid, state_name = got
        state = SharedState(state_name)  # the shared state stays readable: this process's tracker owns it
        time.sleep(0.2)
        watcher = _FaultWatcher(state)
        pre = _pre_fault(state)
        t_kill = time.perf_counter()
        os.kill(proto.pid, signal.SIGKILL)
        proto.join(10)
        end_t = time.monotonic() + 30
        while pid_alive(rt_pid) and time.monotonic() < end_t:
            time.sleep(0.01)
        exited = not pid_alive(rt_pid)
        res.cause = "protocol process lost (pipe closed or parent gone)"  # the RT process's cause, checked in trace
        t_detect = watcher.stop()
        state.close()
        with contextlib.suppress(FileNotFoundError):
            state.shm.unlink()  # the dead protocol process cannot
        if pre:
            res.notes.append(pre)
        _process_row_common(res, row, stem, log, t_kill, t_detect)
        res.after = "end"
        res.after_ok = exited
        if not exited:
            res.notes.append("RT process still running 30 s after its parent died")
            with contextlib.suppress(ProcessLookupError):
                os.kill(rt_pid, signal.SIGKILL)
        res.ok = res.got == row.expect and res.zeroed(PARENT_BOUND_MS) and exited
        return res
    finally:
        if proto.is_alive():
            proto.kill()
        log.close()


def _arm_rt_row(rt: Any, row: Row, stem: Path, res: Result) -> _FaultWatcher:
    """Start the row's condition in the started RT process ``rt`` (the spring human, the experiments' force limit,
    trace ``stem``), let the controller push back for :data:`WARM` ticks, then watch the shared state for the
    fault; a fault already latched goes into the row's notes (a VM stall: the row is re-run)."""
    from experiment.rt.process import ConditionSpec

    spec = ConditionSpec(condition=0, name=row.key, trace=str(stem), human=SpringHuman(), limits={"force_N": FORCE_N})
    rt.start_condition(spec)
    rt.wait_running(WARM, timeout=60.0)
    time.sleep(0.2)
    watcher = _FaultWatcher(rt.state)
    pre = _pre_fault(rt.state)
    if pre:
        res.notes.append(pre)
    return watcher


def _run_rt_signal(row: Row, seed: int, end: bool, tmp: Path) -> Result:
    from experiment.rt.process import RTProcess

    res = Result(row.key, row.fault, "can/realtime, RT process", row.detected_by, row.expect)
    channel = f"phri-faults-rt-{os.getpid()}-{next(_uid)}"
    log = ForceLog(120_000)
    stem = tmp / f"{row.key}-{next(_uid)}"
    rt = RTProcess(_rt_config(channel, log, seed))
    try:
        rt.start(timeout=120)
        watcher = _arm_rt_row(rt, row, stem, res)
        t_kill = time.perf_counter()
        os.kill(rt.pid, signal.SIGTERM)
        fault = rt.wait_for("fault", 20)[1]
        done = rt.wait_done(20)
        ex = rt.wait_for("exit", 20)[1]
        rt.proc.join(20)
        res.cause = fault["cause"]
        _process_row_common(res, row, stem, log, t_kill, watcher.stop())
        res.after = "end"
        res.after_ok = bool(
            done["fault"] == 12 and ex["reason"] == "signal SIGTERM" and rt.proc.exitcode == 0 and done.get("rows")
        )
        res.notes.append(f"done: {done.get('rows')} rows, exit {ex['reason']!r}, exit code {rt.proc.exitcode}")
        res.ok = res.got == row.expect and row.cause in res.cause and res.zeroed() and res.after_ok
        return res
    finally:
        rt.shutdown()
        log.close()


# MPC solver process death: its result is missing at the next MPC tick (<= 10 ms: the fallback, u_safe toward zero
# within the du limits, holds from there); the latch comes with the pipe's end-of-file, which the OS gives only once
# it has torn the process down (measured in isolation: 9-11 ms with its touched pages locked, MCL_ONFAULT; 47-58 ms
# when every mapped page, ~300 MB, was locked; in the matrix 13-22 ms): a 10 ms MPC period plus that, x5 for a slow
# machine
SOLVER_BOUND_MS = 100.0


def _run_solver_death(row: Row, seed: int, end: bool, tmp: Path) -> Result:
    """SIGKILL the MPC solver process mid-condition: the RT process must latch the fault (zero force from its tick,
    within :data:`SOLVER_BOUND_MS` of the kill), keep answering, and refuse a reset (a lost solver is not restarted:
    the fault stays latched); the MPC ticks between the kill and the latch fell back (noted)."""
    from experiment.rt.process import RTError, RTProcess

    res = Result(row.key, row.fault, "can/realtime, solver process", row.detected_by, row.expect)
    channel = f"phri-faults-rt-{os.getpid()}-{next(_uid)}"
    log = ForceLog(120_000)
    stem = tmp / f"{row.key}-{next(_uid)}"
    rt = RTProcess(_rt_config(channel, log, seed))
    try:
        rt.start(timeout=120)
        solver_pid = rt.info.get("solver_pid")
        if not solver_pid:
            res.notes.append("the RT process has no solver process")
            return res
        watcher = _arm_rt_row(rt, row, stem, res)
        t_kill = time.perf_counter()
        os.kill(solver_pid, signal.SIGKILL)
        fault = rt.wait_for("fault", 20)[1]
        res.cause = fault["cause"]
        t_detect = watcher.stop()
        alive = rt.ping()["fault"] == fault["code"]
        try:
            rt.reset()
            refused = False
        except RTError as exc:
            refused = "solver process" in str(exc)
        rt.stop()
        done = rt.wait_done(20)
        _process_row_common(res, row, stem, log, t_kill, t_detect)
        from experiment.rt.recorder import COL
        from experiment.storage.timeseries import read_timeseries

        a = read_timeseries(stem).to_numpy()
        k0 = int(np.argmax(a[:, COL["fault"]] != 0))
        solved = np.flatnonzero(a[:k0, COL["solver"]] > 0)
        last = int(solved[-1]) if solved.size else 0
        res.notes.append(
            f"{int((a[last:k0, COL['solver']] == -1).sum())} MPC fallbacks between the last solve and the latch"
        )
        res.after = "reset refused"
        res.after_ok = bool(alive and refused and done["fault"] == fault["code"] and done.get("rows"))
        res.notes.append(f"RT process answering {alive}, reset refused {refused}, done: {done.get('rows')} rows")
        res.ok = res.got == row.expect and row.cause in res.cause and res.zeroed(SOLVER_BOUND_MS) and res.after_ok
        return res
    finally:
        rt.shutdown()
        log.close()


# ---------------------------------------------------------------------------------------------------------------
def run_matrix(
    keys: Iterable[str] | None = None,
    *,
    seed: int = 0,
    end: bool = False,
    retries: int = 4,
    progress: Callable[[Result], None] | None = None,
) -> list[Result]:
    """Run the rows ``keys`` (default: all of :data:`ROWS`) and return their results in order.

    ``end=True``: rows that latch a fault end the condition cleanly instead of resetting and continuing.
    ``retries``: how often a row is re-run when an unrelated fault latched before its injection, or when a
    process or real-time row failed (a VM stall or a busy neighbour can latch another fault or delay the zero);
    the first failed attempt is kept in the notes, and each re-run waits ``0.5 s x attempt`` first so that a
    noisy spell of the machine can pass. In-process real-time rows run as the RT process runs its loop
    (:func:`experiment.rt.realtime.rt_section`: loop and emulator threads at ``SCHED_FIFO`` where the system
    permits, :attr:`Result.fifo`; the collector off; a 200 us GIL switch interval).
    """
    from experiment.devices.netns import private_netns
    from experiment.rt.realtime import rt_section

    by_key = {r.key: r for r in ROWS}
    chosen = list(keys) if keys is not None else list(ROW_KEYS)
    for k in chosen:
        if k not in by_key:
            raise UserError(f"fault matrix: unknown row {k!r} (rows: {', '.join(ROW_KEYS)})")
    out: list[Result] = []
    with tempfile.TemporaryDirectory(prefix="phri-faults-") as tmp:
        for k in chosen:
            row = by_key[k]
            t0 = time.perf_counter()
            first = ""
            for attempt in range(retries + 1):
                if attempt:
                    time.sleep(0.5 * attempt)
                if row.kind == "loop" or row.kind == "host_gone":
                    realtime = row.mode == "realtime"
                    ns = private_netns() if realtime else contextlib.nullcontext(None)
                    rt = rt_section() if realtime else contextlib.nullcontext(None)
                    with ns, rt as section:
                        res = run_loop_row(row, seed + attempt, end, section)
                    res.fifo = bool(section is not None and section.fifo)
                elif row.kind == "display":
                    res = _run_display_row(row, seed + attempt, end)
                elif row.kind == "rt_parent":
                    res = _run_protocol_death(row, seed + attempt, end, Path(tmp))
                elif row.kind == "rt_solver":
                    res = _run_solver_death(row, seed + attempt, end, Path(tmp))
                else:
                    res = _run_rt_signal(row, seed + attempt, end, Path(tmp))
                res.retries = attempt
                if attempt:
                    res.notes.append(f"attempt 1: {first}")
                pre = any("before the injection" in n for n in res.notes)
                # process rows and real-time rows: a VM stall of the loop or of the emulated device's process (this
                # VM stalls up to ~100 ms) can latch another fault or delay the zero by a stall; re-run, the first
                # attempt shown in the notes
                timed = row.kind.startswith("rt_") or row.mode == "realtime"
                if not pre and (res.ok or not timed):
                    break
                if attempt == 0:
                    first = f"{res.got}: {'; '.join(res.notes)}"
            res.wall_s = time.perf_counter() - t0
            out.append(res)
            if progress is not None:
                progress(res)
    return out


def _fmt(x: float | int | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


HEADER = (
    "| fault | backend | detected by | fault latched | ticks inject->latch | ticks latch->zero cmd "
    "| ms latch->zero applied | ms inject->zero applied | event cause | after | result |"
)


def format_matrix(results: list[Result]) -> str:
    """The matrix as a Markdown table plus a one-line total."""
    lines = [HEADER, "|" + "---|" * 11]
    for r in results:
        after = f"{r.after} {'ok' if r.after_ok else 'FAILED'}" if r.after else "-"
        notes = "; ".join(r.notes + ([f"{r.retries} retry"] if r.retries else []))
        cause = r.cause.replace("|", "/")
        if notes:
            cause = f"{cause} [{notes}]" if cause else f"[{notes}]"
        lines.append(
            f"| {r.fault} | {r.backend} | {r.detected_by} | {r.got or 'none'} | {_fmt(r.detect_ticks, 'd')} "
            f"| {_fmt(r.zero_cmd_ticks, 'd')} | {_fmt(r.applied_ms_detect, '.0f')} "
            f"| {_fmt(r.applied_ms_inject, '.1f')} "
            f"| {cause or '-'} | {after} | {'PASS' if r.ok else 'FAIL'} |"
        )
    n_ok = sum(r.ok for r in results)
    lines.append("")
    lines.append(f"{n_ok}/{len(results)} rows passed ({sum(r.wall_s for r in results):.1f} s)")
    rows = {r.key: r for r in ROWS}
    rt = [r for r in results if rows[r.key].mode == "realtime" and rows[r.key].kind in ("loop", "host_gone")]
    if rt:
        lines.append(f"in-process real-time rows at SCHED_FIFO: {sum(r.fifo for r in rt)}/{len(rt)}")
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rows", nargs="+", metavar="ROW", help=f"rows to run (default all: {' '.join(ROW_KEYS)})")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated device/human (default 0)")
    p.add_argument("--end", action="store_true", help="end the condition after a fault instead of reset+continue")
    p.add_argument("--repeat", type=int, default=1, help="run the matrix this many times (seeds seed, seed+1, ...)")
    p.add_argument("--retries", type=int, default=4, help="re-runs of a row hit by an unrelated fault first")
    p.add_argument("--json", type=Path, help="write the results as JSON")


def run(args: argparse.Namespace) -> int:
    """Print the matrix; exit 1 if a row failed."""
    if args.repeat < 1:
        raise UserError(f"--repeat: must be >= 1, got {args.repeat}")
    all_res: list[Result] = []
    for i in range(args.repeat):
        res = run_matrix(
            args.rows,
            seed=args.seed + 100 * i,
            end=args.end,
            retries=args.retries,
            progress=lambda r: print(f"  {r.key:<16} {'PASS' if r.ok else 'FAIL'}  {r.wall_s:5.1f} s", flush=True),
        )
        print(format_matrix(res))
        all_res += res
    if args.json:
        args.json.write_text(json.dumps([asdict(r) for r in all_res], indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return 0 if all(r.ok for r in all_res) else 1
