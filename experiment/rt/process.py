"""The real-time process: owns the device, the controller chain, the supervisor and the recorder.

The protocol process starts it with :class:`RTProcess` (``multiprocessing`` "spawn" context, so nothing of the
parent's threads or pygame state is inherited) and commands it over a duplex :func:`multiprocessing.Pipe`:

=====================  =====================================================================================
parent -> RT           meaning
=====================  =====================================================================================
``("start", spec)``    run a condition (:class:`ConditionSpec`: id, MPC limits, envelope, task, trace path)
``("stop",)``          end the running condition gracefully (zero force, disable, fsync, ``done`` message)
``("estop", cause)``   latch the e-stop: zero force from the next tick on (within one period)
``("reset",)``         leave a latched fault: supervisor, controller and device reset (re-enabled if running)
``("ping",)``          liveness check
``("shutdown",)``      end any condition, close the device and exit
=====================  =====================================================================================

Every command is answered with ``("ok", cmd, payload)`` or ``("error", cmd, message)``. Unsolicited messages:
``("ready", info)`` once at start-up (including the :class:`~experiment.rt.realtime.RealtimeReport`), or instead
``("user_error", message)`` when the configuration is bad (e.g. the CAN bus cannot be opened; raised as a
:class:`~experiment.errors.UserError` by :meth:`RTProcess.start`),
``("fault", {...})`` when the supervisor latches, ``("task_events", [...])`` (the task's events, every 0.1 s),
``("done", summary)`` at the end of a condition (timing statistics, ``reason``), ``("exit", info)`` last.

Fail-closed paths: SIGINT/SIGTERM to the RT process, an exception anywhere, the protocol process dying (pipe EOF
or the parent pid changing) -> the supervisor latches (``SIGNAL``, ``LOOP_EXCEPTION``, ``PARENT_LOST``), the next
tick sends zero force and disables the device, the trace is flushed and fsynced, the event is sent if the pipe is
still there, and the process exits. SIGKILL is covered by the device firmware's watchdog.

The latest state is published in the :class:`~experiment.rt.shared_state.SharedState` block the parent created
(its name is passed in :class:`RTConfig`); between conditions a heartbeat is published every 10 ms. If the
protocol process is gone when the RT process exits, the RT process unlinks that block (the survivor releases it);
when both are gone, the next start does (:func:`experiment.shm.release_stale`).

With ``controller.mpc_delay_ticks: 1`` (and :attr:`RTConfig.mpc_process`) :meth:`RTProcess.start` first starts
the MPC's own process (:mod:`experiment.rt.solver_process`) and hands its end to the RT process, whose chain
solves there (the ``ready`` info's ``solver_pid``); its death latches ``CONTROLLER_EXCEPTION`` (zero force).

The protocol process notices the RT process's death from the pipe: :meth:`RTProcess.messages` records end-of-file
in :attr:`RTProcess.lost` and :meth:`RTProcess.death` says why (with the exit code); ``RTExecutor`` polls it every
20 ms while a condition runs.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import sys
import time
import traceback
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any

from experiment.errors import UserError
from experiment.rt.rig import ConditionSpec, Rig, RigConfig
from experiment.rt.shared_state import INDEX, SharedState
from experiment.rt.supervisor import Fault


@dataclass
class RTConfig:
    """How to build the RT process's objects (picklable)."""

    device: str = "sim"
    device_kw: dict[str, Any] = field(default_factory=dict)
    chain: dict[str, Any] = field(default_factory=dict)  # ChainConfig.from_dict mapping
    supervisor: dict[str, Any] = field(default_factory=dict)  # SupervisorConfig.from_dict mapping
    period_s: float = 0.001
    realtime: bool = True  # SCHED_FIFO, pinning, mlockall (with a reported fallback)
    priority: int = 50
    cpu: int | None = -1
    lock_memory: bool = True
    state_name: str | None = None
    spin_s: float = 50e-6
    # FirmwareEmulator keywords (channel, mode, watchdog_periods, sim, ...) of the emulated device; None on real
    # hardware. Host interface "virtual": the emulator is a thread of the RT process (python-can's virtual bus joins
    # buses inside one process only: tests); any other: RTProcess.start runs it in its own process on udp_multicast
    # in a private network namespace shared with the RT process, and the host's bus settings are the emulator's
    emulator: dict[str, Any] | None = None
    switch_interval_s: float = 2e-4  # GIL hand-over bound when the emulator *thread* shares the process (s)
    mpc_budget_us: float | None = 800.0  # real-time conditions: a slower MPC solve is discarded for the fallback
    # with controller.mpc_delay_ticks 1 the MPC solves in its own process beside the loop (experiment.rt.
    # solver_process); False keeps it in the RT process (the same timing, solved inside the tick)
    mpc_process: bool = True
    # Lab Streaming Layer (experiment.rt.lsl; protocol lsl.enabled): None = off, else the stream metadata
    # {"participant": pseudonym, "protocol_sha256": hash}; the outlets exist from the RT process's start on
    lsl: dict[str, str] | None = None
    # real-time only: the CPU wake-up latency request the RT process holds (us, /dev/cpu_dma_latency; None: none)
    cpu_latency_us: int | None = 0
    # real-time only: idle-class pollers on the RT process's CPUs (experiment.rt.idle_poll); None: only where the
    # kernel has no cpuidle driver (where the latency request changes nothing)
    idle_poll: bool | None = None


class _RTServer:
    """The RT process's side: command handling around the loop (runs in the child)."""

    def __init__(self, conn: Any, cfg: RTConfig, parent_pid: int, solver: tuple | None = None) -> None:
        self.conn = conn
        self.solver_end = solver  # SolverProcess.handover of the MPC solver process RTProcess.start started
        self.cfg = cfg
        self.parent_pid = parent_pid
        self.signal_name = ""
        self.parent_lost = False
        self.pending_stop = 0  # ticks left before a fail-closed stop (the fault tick must run first)
        self.stop_requested = False
        self.shutdown_requested = False
        self.rig: Rig | None = None
        self.state: SharedState | None = None
        self.emulator: Any = None
        self.solver: Any = None  # experiment.rt.solver_process.SolverProcess when the chain asks for one
        self.lsl: Any = None  # experiment.rt.lsl.LslPublisher when cfg.lsl (made in build)

    # -- messaging -----------------------------------------------------------------------------------------
    def send(self, *msg: Any) -> None:
        if self.lsl is not None and msg and msg[0] in ("fault", "task_events"):
            self._lsl_marker(msg)
        if self.parent_lost:
            return
        try:
            self.conn.send(msg)
        except (OSError, EOFError, BrokenPipeError):
            self.parent_lost = True

    def _lsl_marker(self, msg: tuple) -> None:
        """Faults (e-stop included) and task events as LSL markers; a failing outlet never stops the RT process."""
        t0 = None if self.rig is None else self.rig.core.t0_monotonic_s
        try:
            if msg[0] == "fault":
                self.lsl.fault(msg[1], t0)
            else:
                self.lsl.task_events(msg[1]["events"], t0, msg[1]["condition"])
        except Exception:  # noqa: BLE001
            pass

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.signal_name = signal.Signals(signum).name

    def _on_fault(self, code: int, cause: str, t: float) -> None:
        self.send(
            "fault", {"t": t, "code": int(code), "name": Fault(code).name, "cause": cause, "condition": self.condition}
        )

    @property
    def condition(self) -> int:
        return -1 if self.rig is None else self.rig.condition

    # -- start-up ------------------------------------------------------------------------------------------
    def build(self) -> dict[str, Any]:
        from experiment.rt.realtime import apply_realtime

        cfg = self.cfg
        if cfg.emulator is not None:  # in-process virtual bus only: RTProcess.start runs any other in its own process
            from experiment.devices.firmware import FirmwareEmulator

            self.emulator = FirmwareEmulator(**cfg.emulator).start()
        self.state = SharedState(cfg.state_name) if cfg.state_name else None
        rig_cfg = RigConfig(cfg.device, cfg.device_kw, cfg.chain, cfg.supervisor, cfg.period_s)
        self.rig = Rig(rig_cfg, self.state)
        self.rig.on_fault = self._on_fault
        if self.solver_end is not None:
            from experiment.rt.solver_process import SolverProcess

            self.solver = SolverProcess.over(*self.solver_end)
            self.rig.chain.attach_solver(self.solver)
        if cfg.lsl is not None:  # before SCHED_FIFO: liblsl's own threads stay ordinary threads
            from experiment.rt.lsl import LslPublisher

            meta = cfg.lsl
            self.lsl = LslPublisher(
                str(meta.get("participant", "")), str(meta.get("protocol_sha256", "")), 1 / cfg.period_s
            )
            self.rig.publisher = self.lsl  # the recorder's writer thread pushes each block it has written
        if cfg.realtime:
            rep = apply_realtime(cfg.priority, cfg.cpu, cfg.lock_memory, cpu_latency_us=cfg.cpu_latency_us)
            if self.emulator is not None:
                self._emulator_priority(rep)
            self.rig.chain.warm_up()  # the numerics' first-call set-up (15 ms under mlockall) before any tick
            rep.applied.append("controller warmed up")
        else:
            rep = apply_realtime(None, None, False)
            rep.failed.append("SCHED_FIFO/pinning/mlockall not requested (realtime=False)")
        solver_pid = None if self.solver_end is None else self.solver_end[1]
        return {
            "pid": os.getpid(),
            "device": cfg.device,
            "realtime": rep.as_dict(),
            "realtime_note": str(rep),
            "solver_pid": solver_pid,
        }

    def _emulator_priority(self, rep: Any) -> None:
        """The in-process emulated device (virtual bus) stands in for hardware: run its thread just below the loop
        (SCHED_FIFO), so that it is not preempted by ordinary processes while it holds the GIL the loop needs."""
        from experiment.rt.realtime import place_beside

        thread = self.emulator.thread
        try:
            tid = getattr(thread, "native_id", None)
            others = os.sched_getaffinity(tid) - os.sched_getaffinity(0) if tid is not None else set()
            rep.applied.extend(place_beside(thread, self.cfg.priority, others))  # raises without a thread id
        except (OSError, AttributeError) as exc:
            rep.failed.append(f"emulator thread priority ({exc})")
        sys.setswitchinterval(self.cfg.switch_interval_s)
        rep.applied.append(f"GIL switch interval {self.cfg.switch_interval_s * 1e6:.0f} us")

    # -- the idle loop -------------------------------------------------------------------------------------
    def serve(self) -> str:
        """Handle commands until shutdown; returns the exit reason."""
        while True:
            if self.signal_name:
                return f"signal {self.signal_name}"
            if self.parent_lost or os.getppid() != self.parent_pid:
                self.parent_lost = True
                return "protocol process lost"
            try:
                has = self.conn.poll(0.01)
                msg = self.conn.recv() if has else None
            except (EOFError, OSError):
                self.parent_lost = True
                return "protocol process lost"
            if msg is not None:
                self.handle(msg, running=False)
                if self.shutdown_requested:
                    return "shutdown"
            self._heartbeat()

    def _heartbeat(self) -> None:
        self.rig.device.drain(0.005)
        st = self.state
        if st is None:
            return
        a = st.begin()
        a[INDEX["running"]] = 0.0
        a[INDEX["condition"]] = -1.0
        a[INDEX["fault"]] = self.rig.fault
        a[INDEX["estop"]] = 1.0 if self.rig.fault == Fault.ESTOP else 0.0
        a[INDEX["ux"]] = 0.0
        a[INDEX["uy"]] = 0.0
        a[INDEX["heartbeat"]] = time.monotonic()
        st.end()

    def handle(self, msg: Any, running: bool) -> None:
        cmd = msg[0] if isinstance(msg, tuple) and msg else repr(msg)
        rig = self.rig
        try:
            if cmd == "ping":
                self.send("ok", cmd, {"running": running, "fault": rig.fault})
            elif cmd == "estop":
                cause = msg[1] if len(msg) > 1 else "e-stop"
                rig.estop(str(cause))  # idle: nothing ticks, the rig reports the latch now
                self.send("ok", cmd, {"fault": rig.fault})
            elif cmd == "reset":
                rig.reset()
                self.send("ok", cmd, {"fault": rig.fault})
            elif cmd == "stop":
                self.stop_requested = running
                self.send("ok", cmd, {"running": running})
            elif cmd == "shutdown":
                self.shutdown_requested = True
                self.stop_requested = running
                self.send("ok", cmd, {})
            elif cmd == "start":
                if running:
                    self.send("error", cmd, "a condition is already running")
                else:
                    self.run_condition(msg[1])
            else:
                self.send("error", cmd, f"unknown command {cmd!r}")
        except UserError as exc:
            self.send("error", cmd, str(exc))
        except Exception as exc:  # noqa: BLE001 - a bad command must not kill the process
            self.send("error", cmd, f"{type(exc).__name__}: {exc}")

    # -- one condition -------------------------------------------------------------------------------------
    def run_condition(self, spec: ConditionSpec) -> None:
        from experiment.rt.clock import RealClock, VirtualClock
        from experiment.rt.loop import run_empty
        from experiment.rt.realtime import gc_pause

        rig = self.rig
        cfg = self.cfg
        clock = VirtualClock(cfg.period_s) if spec.virtual else RealClock(cfg.period_s, spin_s=cfg.spin_s)
        rig.chain.set_budget(None if spec.virtual else cfg.mpc_budget_us)  # virtual time stays deterministic
        if spec.empty:
            self.send("ok", "start", {"condition": spec.condition, "empty": True})
            with gc_pause():
                reason, stats = run_empty(clock, spec.duration_s or 1.0, poll=self._poll_empty)
            self.send("done", {**stats.summary(), "reason": reason, "condition": spec.condition, "empty": True})
            return
        if spec.human is not None and not rig.attach_human(spec.human) and self.emulator is not None:
            self.emulator.set_human(spec.human)  # the CAN device's simulated handle is the emulator's
        rig.start(spec)
        self.stop_requested = False
        self.pending_stop = 0
        self.send("ok", "start", {"condition": spec.condition, "trace": spec.trace})
        if self.lsl is not None:
            self.lsl.marker("condition_start", condition=spec.condition, name=spec.name)
        self._ticks = 0
        reason = "exception"
        try:
            with gc_pause():
                reason = rig.run(clock, duration_s=spec.duration_s, poll=self._poll)
        except BaseException as exc:  # an exception in the loop itself: fail closed, then report
            rig.fail_closed(Fault.LOOP_EXCEPTION, f"loop raised {exc!r}")
            self.send("loop_exception", traceback.format_exc())
            reason = "exception"
        finally:
            self._flush_task_events()
            summary = rig.stop(clock.skipped)
            summary["reason"] = reason
            summary["condition"] = spec.condition
            summary["events"] = summary.pop("events")  # last, as the parent reads it
            if self.lsl is not None:
                with contextlib.suppress(Exception):
                    self.lsl.marker("condition_end", condition=spec.condition, name=spec.name, reason=reason)
            self.send("done", summary)

    def _flush_task_events(self) -> None:
        task = self.rig.task
        if task is not None:
            ev = task.drain_events()
            if ev:
                self.send("task_events", {"condition": self.rig.condition, "events": ev})

    def _fail_closed(self, code: int, cause: str) -> None:
        """Latch a fault and stop after the next tick (which sends zero force, disables and flushes)."""
        if self.pending_stop == 0:
            self.rig.trip(code, cause)
            self.pending_stop = 1

    def _poll(self) -> bool:
        """Between ticks: signals, parent liveness, commands, task events. True ends the condition."""
        if self.pending_stop:  # the fault tick has run (zero force sent, device disabled, data flushed)
            return True
        if self.signal_name:
            self._fail_closed(Fault.SIGNAL, f"received {self.signal_name}")
            return False
        self._ticks += 1
        if self._ticks % 100 == 0:
            if os.getppid() != self.parent_pid:
                self.parent_lost = True
            self._flush_task_events()
        try:
            if not self.parent_lost and self.conn.poll():
                self.handle(self.conn.recv(), running=True)
        except (EOFError, OSError):
            self.parent_lost = True
        if self.parent_lost:
            self._fail_closed(Fault.PARENT_LOST, "protocol process lost (pipe closed or parent gone)")
            return False
        return self.stop_requested

    def _poll_empty(self) -> bool:
        if self.signal_name:
            return True
        try:
            if self.conn.poll():
                self.handle(self.conn.recv(), running=True)
        except (EOFError, OSError):
            self.parent_lost = True
            return True
        return self.stop_requested

    def shutdown(self) -> None:
        rig = self.rig
        if rig is None:
            return
        try:
            rig.close()  # zero force, disable, close
        except Exception as exc:  # noqa: BLE001
            self.send("error", "shutdown", f"device close failed: {exc!r}")
        if self.emulator is not None:
            self.emulator.stop()
        if self.solver is not None:
            self.solver.stop()
        if self.state is not None:
            if self.parent_lost:  # the survivor releases the block its dead creator can no longer unlink
                self.state.unlink()
            self.state.close()


def rt_main(conn: Any, cfg: RTConfig, parent_pid: int, solver: tuple | None = None) -> None:
    """Entry point of the RT process (``solver``: :attr:`SolverProcess.handover` of its MPC solver, if any)."""
    srv = _RTServer(conn, cfg, parent_pid, solver)
    signal.signal(signal.SIGINT, srv._on_signal)
    signal.signal(signal.SIGTERM, srv._on_signal)
    reason = "exception"
    try:
        try:
            info = srv.build()
        except UserError as exc:  # bad configuration (e.g. a CAN bus that cannot be opened): one line, no traceback
            srv.send("user_error", str(exc))
            reason = "configuration error"
            return
        srv.send("ready", info)
        reason = srv.serve()
        if srv.signal_name or srv.parent_lost:
            reason = f"signal {srv.signal_name}" if srv.signal_name else "protocol process lost"
    except BaseException as exc:  # noqa: BLE001 - report, then fail closed below
        srv.send("crash", f"{type(exc).__name__}: {exc}", traceback.format_exc())
        reason = f"exception {type(exc).__name__}"
    finally:
        srv.shutdown()
        srv.send("exit", {"reason": reason})
        try:
            conn.close()
        except OSError:
            pass


class RTError(RuntimeError):
    """The RT process refused a command, crashed or did not answer."""


class RTProcess:
    """Parent-side handle of the RT process; creates the shared state block and the pipe.

    Typical use (the protocol process)::

        with RTProcess(RTConfig(device="can", device_kw={...})) as rt:
            rt.start_condition(ConditionSpec(condition=0, trace=".../cond-01_a", limits={"force_N": 12.5}, ...))
            summary = rt.wait_done(timeout=600)
    """

    def __init__(self, config: RTConfig | None = None, context: str = "spawn") -> None:
        self.cfg = config or RTConfig()
        self.ctx = mp.get_context(context)
        self.state: SharedState | None = None
        self.proc: Any = None
        self.conn: Any = None
        self.inbox: deque = deque()  # unsolicited messages (fault, task_events, done, exit, ...)
        self.info: dict[str, Any] = {}
        self.lost: str | None = None  # why the pipe ended (EOF / reset), set by messages(); None while it is open
        self.emulator: Any = None  # the emulated device's own process, when RTConfig.emulator asks for one
        self.solver: Any = None  # the MPC solver's own process, when the chain asks for one (RTConfig.mpc_process)
        self.idle_poller: Any = None  # experiment.rt.idle_poll.IdlePoller, when RTConfig.idle_poll asks for one

    def start(self, timeout: float = 60.0) -> dict[str, Any]:
        """Spawn the process and wait for its ``ready`` message (returns its info).

        With an emulated device on a bus other than ``virtual``, first a private loopback-only network namespace
        (:func:`experiment.devices.netns.private_netns`; a user error saying how when there is none), then in it
        the emulator's own process (:class:`~experiment.devices.emulator_process.EmulatorProcess`, SCHED_FIFO just
        below the loop and off its CPU when real-time) and the RT process; this process stays outside."""
        self.state = SharedState(create=True)
        over: dict[str, Any] = {"state_name": self.state.name}
        emu = self.cfg.emulator
        with contextlib.ExitStack() as scope:
            scope.callback(self._cleanup_if_not_started)
            notes: list[str] = []
            if emu is not None and self.cfg.device_kw.get("interface") != "virtual":
                from experiment.devices.netns import private_netns

                notes.append(scope.enter_context(private_netns()))
                self.emulator = self._spawn_emulator(emu)
                notes.append(f"emulated device: its own process {self.emulator.pid} on udp_multicast")
                notes.extend(self.emulator.info.get("sched", []))
                bus = {k: v for k, v in self.cfg.device_kw.items() if k not in ("interface", "channel", "bitrate")}
                over |= {"emulator": None, "device_kw": {**bus, **self.emulator.bus_kwargs}}
            cfg = RTConfig(**{**asdict(self.cfg), **over})
            self.solver = self._spawn_solver()
            solver_end = None
            if self.solver is not None:
                notes.append(f"MPC solver: its own process {self.solver.pid}")
                notes.extend(f"solver {a}" for a in self.solver.info.get("applied", []))
                solver_end = self.solver.handover
            parent_conn, child_conn = self.ctx.Pipe(duplex=True)
            self.proc = self.ctx.Process(
                target=rt_main, args=(child_conn, cfg, os.getpid(), solver_end), name="phri-rt", daemon=True
            )
            self.proc.start()
            notes.extend(self._start_idle_poller())
        child_conn.close()  # so that the child's death is EOF here, and ours is EOF there
        if self.solver is not None:  # the RT process holds the solver's pipe now: its death ends the solver
            with contextlib.suppress(OSError):
                self.solver.release().close()
        self.conn = parent_conn
        try:
            msg = self._recv(timeout)
        except RTError:
            self.shutdown()
            raise
        if msg[0] == "user_error":
            self.shutdown()
            raise UserError(msg[1])
        if msg[0] != "ready":
            self.shutdown()
            raise RTError(f"RT process failed to start: {msg[1:]}")
        self.info = msg[1]
        if notes:
            self.info["realtime"]["applied"].extend(notes)
            self.info["realtime_note"] += "; " + "; ".join(notes)
        return self.info

    def _start_idle_poller(self) -> list[str]:
        """Idle-class pollers on the CPUs of the RT process and its helpers (:mod:`experiment.rt.idle_poll`),
        watching the RT process; real-time only."""
        from experiment.rt.idle_poll import IdlePoller, wanted

        if not (self.cfg.realtime and wanted(self.cfg.idle_poll)):
            return []
        self.idle_poller = IdlePoller(os.sched_getaffinity(0), self.proc.pid).start()
        why = "forced on" if self.cfg.idle_poll else "no cpuidle driver"  # auto: wanted() found none
        cpus = ",".join(map(str, self.idle_poller.cpus))
        return [f"idle pollers on CPU {cpus} (SCHED_IDLE, processes {self.idle_poller.pids}; {why})"]

    def _cleanup_if_not_started(self) -> None:
        """Start-up failed before the RT process was spawned (no namespace, emulator did not start): release."""
        if self.proc is not None:
            return
        if self.solver is not None:
            self.solver.stop()
            self.solver = None
        if self.emulator is not None:
            self.emulator.stop()
            self.emulator = None
        if self.state is not None:
            self.state.close()
            self.state = None

    def _beside_loop(self) -> tuple[int | None, set[int] | None]:
        """SCHED_FIFO priority and CPUs of a process beside the loop (the emulated device, the MPC solver): one
        below the loop, on the CPUs it is not pinned to; (None, None) when not real-time."""
        cfg = self.cfg
        if not cfg.realtime:
            return None, None
        allowed = sorted(os.sched_getaffinity(0))
        loop_cpu = allowed[-1] if cfg.cpu == -1 else cfg.cpu
        cpus = (set(allowed) - {loop_cpu}) or None if cfg.cpu is not None else None
        return max(1, cfg.priority - 1), cpus

    def _spawn_solver(self) -> Any:
        """The MPC's own process when the chain solves a tick ahead of applying (``mpc_delay_ticks: 1``) and
        ``RTConfig.mpc_process``. Real-time: SCHED_FIFO one below the loop, off its CPU: on a rig that CPU is the
        solver's; beside the emulated device (the same priority: neither preempts the other) it was measured
        (10 s ``can`` runs, timeit 14.6-23.4 usec): 0 fallbacks and 8 of 1000 results later than the next tick,
        solve p99 213 us; one priority lower (preempted by the emulator) 51 late, p99 421 us; on the loop's CPU
        below the loop 8 late and 1 fallback, p99 229 us."""
        from experiment.control.chain import ChainConfig
        from experiment.rt.solver_process import SolverLost, SolverProcess

        cfg = self.cfg
        chain = ChainConfig.from_dict(cfg.chain)
        if not (cfg.mpc_process and chain.mpc_enabled and chain.mpc_delay_ticks == 1):
            return None
        prio, cpus = self._beside_loop()
        try:
            return SolverProcess(chain, cfg.period_s, priority=prio, cpus=cpus).start()
        except SolverLost as exc:
            raise UserError(str(exc)) from exc

    def _spawn_emulator(self, emu: dict[str, Any]) -> Any:
        from experiment.devices.emulator_process import EmulatorProcess

        prio, cpus = self._beside_loop()
        kw = {k: v for k, v in emu.items() if k not in ("interface", "channel")}
        return EmulatorProcess(priority=prio, cpus=cpus, **kw).start()

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def _recv(self, timeout: float) -> tuple:
        if not self.conn.poll(timeout):
            raise RTError(f"RT process did not answer within {timeout} s")
        try:
            return self.conn.recv()
        except EOFError as exc:
            raise RTError("RT process ended (pipe closed)") from exc

    def request(self, *msg: Any, timeout: float = 10.0) -> Any:
        """Send a command and wait for its ``ok``/``error`` reply (other messages go to ``inbox``)."""
        self.conn.send(msg)
        deadline = time.monotonic() + timeout
        while True:
            reply = self._recv(max(0.0, deadline - time.monotonic()))
            if reply[0] in ("ok", "error") and reply[1] == msg[0]:
                if reply[0] == "error":
                    raise RTError(f"{msg[0]}: {reply[2]}")
                return reply[2]
            self.inbox.append(reply)
            if reply[0] in ("crash", "exit"):
                raise RTError(f"RT process ended while waiting for {msg[0]!r}: {reply[1:]}")

    def post(self, *msg: Any) -> None:
        """Send a command without waiting for its reply (the reply arrives with :meth:`messages`)."""
        self.conn.send(msg)

    def start_condition(self, spec: ConditionSpec, timeout: float = 30.0) -> Any:
        if self.emulator is not None and spec.human is not None:  # the human pushes the emulated handle
            self.emulator.set_human(spec.human)
        return self.request("start", spec, timeout=timeout)

    def stop(self, timeout: float = 10.0) -> Any:
        return self.request("stop", timeout=timeout)

    def estop(self, cause: str = "e-stop", timeout: float = 10.0) -> Any:
        return self.request("estop", cause, timeout=timeout)

    def reset(self, timeout: float = 10.0) -> Any:
        return self.request("reset", timeout=timeout)

    def ping(self, timeout: float = 10.0) -> Any:
        return self.request("ping", timeout=timeout)

    def messages(self, timeout: float = 0.0) -> list[tuple]:
        """Collect the unsolicited messages that arrived (waiting up to ``timeout`` s for the first)."""
        out = list(self.inbox)
        self.inbox.clear()
        if self.lost is not None:
            return out
        try:
            if not out and self.conn.poll(timeout):
                out.append(self.conn.recv())
            while self.conn.poll():
                out.append(self.conn.recv())
        except (EOFError, OSError) as exc:  # EOF, or ECONNRESET when the RT process exited with a command unread
            self.lost = f"pipe closed ({type(exc).__name__})"
        return out

    def death(self) -> str | None:
        """Why the RT process is gone (pipe EOF seen by :meth:`messages`, or the process no longer alive), with its
        exit code; None while it runs. A poll of the pipe alone cannot tell: ``poll()`` is true at end-of-file."""
        if self.proc is None:
            return "not started"
        if self.lost is None and self.proc.is_alive():
            return None
        self.proc.join(0.05)
        code = self.proc.exitcode
        if code is None:
            how = "still exiting"
        elif code < 0:
            name = signal.Signals(-code).name if -code in signal.valid_signals() else "?"
            how = f"killed by signal {-code} ({name})"
        else:
            how = f"exit code {code}"
        return f"{self.lost or 'process ended'}, {how}"

    def wait_running(self, ticks: int = 200, timeout: float = 20.0) -> None:
        """Wait until the shared state shows a running condition past ``ticks``; RTError after ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            s = self.state.snapshot() if self.state is not None else None
            if s and s["running"] == 1.0 and s["tick"] >= ticks:
                return
            time.sleep(0.01)
        raise RTError(f"condition did not start running within {timeout:g} s")

    def wait_for(self, kind: str, timeout: float = 60.0) -> tuple:
        """Wait for the next message of ``kind`` (e.g. ``"done"``, ``"fault"``); others stay in ``inbox``."""
        for i, m in enumerate(self.inbox):
            if m[0] == kind:
                del self.inbox[i]
                return m
        deadline = time.monotonic() + timeout
        while True:
            m = self._recv(max(0.0, deadline - time.monotonic()))
            if m[0] == kind:
                return m
            self.inbox.append(m)
            if m[0] == "exit" and kind != "exit":
                raise RTError(f"RT process exited while waiting for {kind!r}: {m[1]}")

    def wait_done(self, timeout: float = 600.0) -> dict[str, Any]:
        """The ``done`` summary of the running condition."""
        return self.wait_for("done", timeout)[1]

    def shutdown(self, timeout: float = 10.0) -> None:
        """Ask the process to end (it stops any condition first); kill it if it does not."""
        if self.proc is None:
            return
        try:
            if self.proc.is_alive():
                self.request("shutdown", timeout=timeout)
        except (RTError, OSError, EOFError, BrokenPipeError):
            pass
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(timeout)
        try:
            while self.conn.poll():
                self.inbox.append(self.conn.recv())
        except (EOFError, OSError):
            pass
        self.conn.close()
        if self.state is not None:
            self.state.close()
            self.state = None
        self.proc = None
        if self.emulator is not None:  # after the RT process: it disabled the device on its way out
            self.emulator.stop()
            self.emulator = None
        if self.solver is not None:  # its pipe end was the RT process's: it has ended with it
            self.solver.stop()
            self.solver = None
        if self.idle_poller is not None:
            self.idle_poller.stop()
            self.idle_poller = None

    def __enter__(self) -> RTProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()
