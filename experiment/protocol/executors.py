"""Executors: what runs one condition for the session walker (:class:`~experiment.protocol.runner.SessionRunner`).

:class:`RTExecutor` (``phri run``) hands the condition to the real-time process and relays its messages;
:class:`VirtualExecutor` (``phri pilot``) runs the same :class:`~experiment.rt.rig.Rig` in this process in virtual
time. Both report a :class:`ConditionRun`; :class:`Sink` carries the callbacks into the session while it runs.
:func:`device_settings` turns the protocol's device block into the RT process's device settings.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from experiment.errors import UserError
from experiment.protocol.console import ESTOP_KEYS, Console
from experiment.protocol.ordering import ConditionDraw
from experiment.rt.clock import PERIOD_S, VirtualClock
from experiment.rt.process import RTError, RTProcess
from experiment.rt.rig import ConditionSpec, Rig, RigConfig
from experiment.rt.supervisor import fault_name

Event = tuple[float, float, str, dict[str, Any]]


@dataclass
class ConditionRun:
    """What an executor reports for one condition."""

    summary: dict[str, Any]  # the RT "done" summary (timing statistics, reason, fault, rows, ...)
    onset_s: float  # session time at which the condition's t = 0 was (s)
    events: list[Event] = field(default_factory=list)  # task events (condition time)
    stop_cause: str | None = None  # why we stopped it (signal, e-stop key), None if it ended by itself


class Sink:
    """Callbacks of an executor into the runner while a condition runs."""

    def __init__(self, runner: Any, cid: str) -> None:
        self.runner, self.cid = runner, cid
        self.onset = 0.0
        self.events: list[Event] = []
        self.faults: set[tuple[int, str]] = set()

    def started(self, onset_s: float) -> None:
        self.onset = onset_s

    def task_events(self, events: list[Event]) -> None:
        s = self.runner.session
        for onset, dur, kind, details in events:
            self.events.append((onset, dur, kind, details))
            s.event(kind, onset_s=self.onset + onset, duration_s=dur, condition_id=self.cid, details=details)

    def fault(self, t: float, code: int, name: str, cause: str) -> None:
        """One events.tsv row per latched fault. The RT process reports a latch twice (live, with the tick it was
        handled on, and in the condition's summary, with the time it tripped); a latch stays until a reset, so
        within one condition attempt (code, cause) identifies it."""
        if (code, cause) in self.faults:
            return
        self.faults.add((code, cause))
        self.runner.session.event(
            "fault", onset_s=self.onset + t, condition_id=self.cid, details={"code": code, "name": name, "cause": cause}
        )

    def poll(self) -> str | None:
        """A reason to stop the condition now (signal, e-stop key) or None."""
        return self.runner.stop_request()


class VirtualExecutor:
    """``phri pilot``: the same objects as the RT process (sim device, chain, supervisor, recorder, task), in
    this process, in virtual time (no sleeping). One instance per participant, like one RT process."""

    def __init__(self, device_kw: dict[str, Any], chain: dict[str, Any], progress: Callable[[float], None] | None):
        self.rig = Rig(RigConfig(device="sim", device_kw=device_kw, chain=chain, period_s=PERIOD_S))
        self.device = self.rig.device
        self.progress = progress
        self.sim_s = 0.0  # simulated time spent in conditions (s)

    def run_condition(self, spec: ConditionSpec, sink: Sink, onset_s: float) -> ConditionRun:
        rig = self.rig
        rig.on_fault = lambda code, cause, t: sink.fault(t, code, fault_name(code), cause)
        task = rig.start(spec)
        sink.started(onset_s)
        clock = VirtualClock(PERIOD_S)
        state = {"stop": None, "last": 0}

        def poll() -> bool:
            ev = task.drain_events() if task is not None else []
            if ev:
                sink.task_events(ev)
            if self.progress is not None:
                self.progress((clock.tick - state["last"]) * PERIOD_S)
                state["last"] = clock.tick
            if state["stop"] is not None:
                return True  # the e-stop tick (zero force) has run
            why = sink.poll()
            if why is not None:
                state["stop"] = why
                rig.estop(why)
            return False

        try:
            reason = rig.run(clock, duration_s=spec.duration_s, poll=poll, poll_every=100)
        finally:
            if task is not None:
                ev = task.drain_events()
                if ev:
                    sink.task_events(ev)
            summary = rig.stop(clock.skipped)
        if self.progress is not None:
            self.progress((clock.tick - state["last"]) * PERIOD_S)
        summary["reason"] = "stopped" if state["stop"] else reason
        summary["events"] = summary.pop("events")
        self.sim_s += summary["ticks"] * PERIOD_S
        return ConditionRun(summary, onset_s, sink.events, state["stop"])

    def close(self) -> None:
        self.device.close()


DISPLAY_ESTOP_KEYS = ("e", "space", "escape")  # pygame key names of ESTOP_KEYS (the display forwards keys)


class RTExecutor:
    """``phri run``: the RT process (experiment.rt.process) runs each condition; this side relays its
    messages into the session, draws the status line and turns a signal or the e-stop key into an e-stop."""

    def __init__(self, config: Any, console: Console, display: Any = None) -> None:
        self.rt = RTProcess(config)
        self.info = self.rt.start()
        self.console = console
        self.display = display

    @property
    def state(self) -> Any:
        return self.rt.state

    def run_condition(self, spec: ConditionSpec, sink: Sink, label: str, clock: Callable[[], float]) -> ConditionRun:
        if self.display is not None:
            self.display.take_keys()  # keys pressed before the condition started must not stop it
        self.rt.start_condition(spec)
        sink.started(clock())
        stop_cause: str | None = None
        done: dict[str, Any] | None = None
        stop_sent_at = math.inf
        nfaults = 0
        with self.console.keys() as key:
            while done is None:
                for m in self.rt.messages(timeout=0.02):
                    kind = m[0]
                    if kind == "task_events":
                        sink.task_events(m[1]["events"])
                    elif kind == "fault":
                        f = m[1]
                        nfaults += 1
                        sink.fault(f["t"], f["code"], f["name"], f["cause"])
                    elif kind == "done":
                        done = m[1]
                    elif kind == "loop_exception":
                        sink.runner.session.event("loop_exception", condition_id=sink.cid, details={"tb": m[1][-500:]})
                    elif kind in ("crash", "exit") and done is None:
                        raise RTError(f"RT process ended during condition {sink.cid}: {m[1:]}")
                    # an "exit" after "done": it reported the condition, then ended (its own SIGINT/SIGTERM, e.g. a
                    # Ctrl-C to the whole process group); the signal is handled below
                if done is not None:
                    break
                k = key()
                why = sink.poll() or (f"e-stop key {k!r} pressed by the experimenter" if k in ESTOP_KEYS else None)
                if why is None and self.display is not None:  # the participant window forwards its keys
                    pressed = [d for d in self.display.take_keys() if d in DISPLAY_ESTOP_KEYS]
                    if pressed:
                        why = f"e-stop key {pressed[0]!r} pressed on the participant display"
                if why is not None and stop_cause is None:
                    stop_cause = why
                    stop_sent_at = time.monotonic()
                    try:
                        self.rt.post("estop", why)  # replies arrive with the other messages
                        self.rt.post("stop")
                    except (OSError, BrokenPipeError):
                        pass
                died = self.rt.death()  # pipe EOF or the process gone: noticed within one 20 ms poll
                if died is not None:
                    sink.runner.session.event("rt_process_lost", condition_id=sink.cid, details={"cause": died})
                    raise RTError(f"RT process died during condition {sink.cid} ({died})")
                if time.monotonic() - stop_sent_at > 10.0:
                    raise RTError(f"RT process did not stop condition {sink.cid} within 10 s")
                if self.display is not None and not self.display.alive() and self.display.events:
                    for e in self.display.events:
                        sink.runner.session.event("display_died", condition_id=sink.cid, details=e)
                    self.display.events.clear()
                self.console.status(label, self.rt.state.snapshot(retries=5) if self.rt.state else None, nfaults)
        if stop_cause is None and sink.poll() is not None:  # signalled while the RT process ended the condition
            stop_cause = sink.poll()
        for e in done.get("events", []):
            sink.fault(e["t"], e["code"], fault_name(e["code"]), e["cause"])
        if stop_cause is not None:
            done["reason"] = "stopped"
        self.console.status(label, self.rt.state.snapshot(retries=5) if self.rt.state else None, nfaults, force=True)
        self.console.say("")
        return ConditionRun(done, sink.onset, sink.events, stop_cause)

    def close(self) -> None:
        self.rt.shutdown()


def device_settings(
    protocol: Any,
    backend: str,
    cd0: ConditionDraw,
    human: Any = None,
    can_given: dict[str, Any] | None = None,
    can_config: Any = None,
) -> dict[str, Any]:
    """``RTConfig`` device name and keywords for ``backend`` (sim | can) from the protocol's device block.

    ``can``: the bus settings are resolved the python-can way
    (:func:`experiment.devices.can_device.resolve_bus_config`: protocol ``device.can`` overridden by ``can_given``
    -- the ``phri run --can-*`` options -- then the environment, then ``can_config`` or python-can's config file).
    On an emulated interface the firmware emulator is started too: ``virtual`` (python-can's in-process bus) as a
    thread of the RT process, ``udp_multicast`` in its own process (docs/can-bus.md); its human is set per
    condition. ``can`` in the result is the resolved configuration (recorded in session.json).
    """
    d = protocol.device
    if backend == "sim":
        kw = {
            "seed": int(cd0.device_seed),
            "force_noise_N": d.sim.force_noise_N,
            "pos_noise_m": d.sim.pos_noise_m,
            "vel_noise_mps": d.sim.vel_noise_mps,
        }
        return {"device": "sim", "device_kw": kw, "emulator": None}
    if backend == "can":
        from experiment.devices.can_device import EMULATED_INTERFACES, resolve_bus_config

        given = {**d.can.given(), **{k: v for k, v in (can_given or {}).items() if v is not None}}
        kw = resolve_bus_config(given, can_config)
        emu = None
        if kw["interface"] in EMULATED_INTERFACES:
            if kw["interface"] == "virtual" and kw.get("channel") is None:
                kw["channel"] = "phri-emulated"
            emu = {"mode": "realtime", "seed": int(cd0.device_seed)}
            if kw["interface"] == "virtual":
                emu["channel"] = kw["channel"]
        return {"device": "can", "device_kw": kw, "emulator": emu, "can": dict(kw)}
    raise UserError(f"--device: unknown backend {backend!r} (sim or can)")
