"""The Rig: one object that assembles device, control chain, supervisor and recorder and runs one condition.

Every way of running a condition goes through it: the real-time process (:mod:`experiment.rt.process`), ``phri
pilot`` (:mod:`experiment.protocol.executors`), ``phri replay`` (:mod:`experiment.protocol.replay`) and the fault
matrix (``harness/faults.py``); nothing else builds a :class:`~experiment.rt.loop.LoopCore`. A condition's life::

    rig = Rig(RigConfig(device="sim", chain={...}, supervisor={...}))
    rig.start(ConditionSpec(condition=0, trace=".../cond-01_a", limits={"force_N": 12.5}, task={...}))
    reason = rig.run(VirtualClock(rig.period_s), duration_s=60.0)   # or a RealClock; poll=... between ticks
    summary = rig.stop()                                             # timing statistics, fault, rows, events
    rig.close()

``estop(cause)`` latches the e-stop (zero force from the next tick, or reported at once while idle), ``reset()``
leaves a latched fault, ``attach_human(human)`` lets a simulated participant hold the handle. The supervisor is
always built from :attr:`RigConfig.supervisor` (a :class:`~experiment.rt.supervisor.SupervisorConfig` mapping;
empty = its defaults), the chain from :attr:`RigConfig.chain` (a ``ChainConfig.from_dict`` mapping), at
:attr:`RigConfig.period_s` (s).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiment.control.chain import ChainConfig, ControlChain
from experiment.devices import Device, open_device
from experiment.errors import UserError
from experiment.rt.clock import PERIOD_S
from experiment.rt.loop import LoopCore, run
from experiment.rt.recorder import Recorder
from experiment.rt.shared_state import SharedState
from experiment.rt.supervisor import Supervisor, SupervisorConfig
from experiment.tasks.base import Task, make_task


@dataclass
class ConditionSpec:
    """One condition (picklable: the protocol process sends it to the RT process). Times in s, forces in N.

    ``task``: None (hold the centre), a mapping ``{"experiment": "exp1"|"exp2", "params": {...}, "seed": int}``
    (built with :func:`experiment.tasks.base.make_task`), a picklable zero-argument factory, or a task object.
    ``human``: for the ``sim``/``replay`` backends, a picklable simulated human to attach for this condition.
    ``trace``: the trace stem (``.../cond-01_a``) or None for no recording; never overwritten.
    """

    condition: int = -1
    name: str = ""
    trace: str | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    limits: dict[str, float | None] = field(default_factory=dict)  # ControlChain.set_limits keywords
    envelope_N: float | None = None  # supervisor force envelope per axis
    task: Any = None
    human: Any = None
    duration_s: float | None = None  # end the condition after this long (None: when the task is done / stop)
    virtual: bool = False  # run in virtual time (no sleeping)
    empty: bool = False  # benchmark baseline: the clock only, no device/chain/recorder work


def build_task(spec: Any) -> Task | None:
    """A task object from a :class:`ConditionSpec` ``task`` field (see there)."""
    if spec is None:
        return None
    if isinstance(spec, dict):
        return make_task(spec["experiment"], spec.get("params", {}), spec.get("seed"), spec.get("where", ""))
    if hasattr(spec, "step") and hasattr(spec, "reset"):
        return spec
    if callable(spec):
        return spec()
    raise UserError(f"condition task: cannot build a task from {type(spec).__name__}")


@dataclass
class RigConfig:
    """What a Rig is built from (picklable). ``device``/``device_kw``: :func:`experiment.devices.open_device`;
    ``chain``: ``ChainConfig.from_dict`` mapping; ``supervisor``: ``SupervisorConfig.from_dict`` mapping; period (s)."""

    device: str = "sim"
    device_kw: dict[str, Any] = field(default_factory=dict)
    chain: dict[str, Any] = field(default_factory=dict)
    supervisor: dict[str, Any] = field(default_factory=dict)
    period_s: float = PERIOD_S


class Rig:
    """Device, chain, supervisor, recorder and loop of one condition at a time (see the module docstring).

    ``device``, ``chain`` and ``supervisor`` may be given ready-made (the fault matrix wraps its own); otherwise
    they are built from ``config``. ``state``: the shared-state block the loop publishes to (RT process) or None.
    """

    def __init__(
        self,
        config: RigConfig | None = None,
        state: SharedState | None = None,
        device: Device | None = None,
        chain: Any = None,
        supervisor: Supervisor | None = None,
    ) -> None:
        cfg = config or RigConfig()
        self.config = cfg
        self.period_s = float(cfg.period_s)
        if chain is None:  # before the device opens: a slow build (11-232 ms measured under load) must not eat into
            # the device's command watchdog (the emulated firmware's is 50 ms), nor leave a device open if it raises
            chain = ControlChain(ChainConfig.from_dict(cfg.chain), dt=self.period_s)
        dev = device if device is not None else open_device(cfg.device, **cfg.device_kw)
        if supervisor is None:
            supervisor = Supervisor(dev.spec, SupervisorConfig.from_dict(cfg.supervisor))
        self.core = LoopCore(dev, chain, supervisor, state, self.period_s)
        self.publisher: Any = None  # an LSL publisher (experiment.rt.lsl) each condition's recorder pushes to

    # -- what callers read -----------------------------------------------------------------------------------
    @property
    def device(self) -> Device:
        return self.core.device

    @property
    def chain(self) -> Any:
        return self.core.chain

    @property
    def supervisor(self) -> Supervisor:
        return self.core.sup

    @property
    def task(self) -> Task | None:
        """The running condition's task (None between conditions or without one)."""
        return self.core.task

    @property
    def fault(self) -> int:
        """The latched fault code (0 = none), see :class:`experiment.rt.supervisor.Fault`."""
        return self.core.sup.fault

    @property
    def condition(self) -> int:
        return self.core.condition

    @property
    def running(self) -> bool:
        return self.core.running

    @property
    def t(self) -> float:
        """Loop time of the last tick (s since the condition started)."""
        return self.core.t

    @property
    def on_fault(self) -> Callable[[int, str, float], None] | None:
        """Called as ``on_fault(code, cause, t)`` on the first tick of a latched fault."""
        return self.core.on_fault

    @on_fault.setter
    def on_fault(self, fn: Callable[[int, str, float], None] | None) -> None:
        self.core.on_fault = fn

    # -- one condition ---------------------------------------------------------------------------------------
    def attach_human(self, human: Any) -> bool:
        """A simulated participant holds the handle from now on; False if the device has no simulated handle."""
        return self.device.attach_human(human)

    def start(self, spec: ConditionSpec, recorder: Recorder | None = None, sync: bool = False) -> Task | None:
        """Arm ``spec``: its task built, its human attached, its recorder opened (``spec.trace``, or ``recorder``
        when given), queued device frames drained (``sync``: the device read once, so the controller starts at the
        handle's position), the loop armed. Returns the task. A recorder is closed again if arming fails."""
        task = build_task(spec.task)
        if spec.human is not None:
            self.attach_human(spec.human)
        if recorder is None and spec.trace:
            meta = {"condition": spec.condition, "name": spec.name, **spec.meta}
            recorder = Recorder(Path(spec.trace), meta, rate_hz=1.0 / self.period_s, publisher=self.publisher)
        self.device.drain()
        if sync:
            self.core.sync()
        try:
            self.core.start_condition(task, recorder, spec.condition, spec.limits, spec.envelope_N)
        except Exception:
            if recorder is not None:
                recorder.close()
            raise
        return task

    def run(
        self,
        clock: Any,
        max_ticks: int | None = None,
        duration_s: float | None = None,
        poll: Callable[[], bool] | None = None,
        poll_every: int = 1,
    ) -> str:
        """Tick the armed condition with ``clock`` until a stop; returns the reason (see
        :func:`experiment.rt.loop.run`: ``done``, ``ticks``, ``duration``, ``poll``)."""
        return run(self.core, clock, max_ticks=max_ticks, duration_s=duration_s, poll=poll, poll_every=poll_every)

    def stop(self, skipped: int | None = None) -> dict[str, Any]:
        """End the condition: zero force, device disabled, trace fsynced; returns the timing statistics with the
        fault, the recorder's rows and ``events`` (the loop's fault events as ``{"t", "code", "cause"}``)."""
        summary = self.core.end_condition(self.core.stats.skipped if skipped is None else skipped)
        summary["events"] = [{"t": t, "code": c, "cause": s} for t, c, s in self.core.drain_events()]
        return summary

    # -- safety ----------------------------------------------------------------------------------------------
    def estop(self, cause: str = "e-stop") -> None:
        """Latch the e-stop: zero force from the next tick; while idle it is reported at once."""
        self.core.estop(cause)
        if not self.core.running:
            self.core.report_latch()

    def trip(self, code: int, cause: str) -> None:
        """Latch fault ``code`` (the next tick sends zero force, disables and reports it)."""
        self.core.trip(code, cause)

    def fail_closed(self, code: int, cause: str) -> None:
        """The loop itself failed: latch ``code``, zero force and disable now, report once."""
        self.core.fail_closed(code, cause)

    def reset(self) -> None:
        """Leave a latched fault (supervisor, controller, device; re-enabled if a condition runs)."""
        self.core.reset()

    def close(self) -> None:
        """Zero force, disable and close the device (the device's close error is raised)."""
        self.core.safe_stop()
        self.device.close()
