"""The 1 kHz loop: one tick (:class:`LoopCore`) and the runner that paces it in real or virtual time.

One tick, in this fixed order (every intermediate signal goes to the trace, see
:data:`experiment.rt.recorder.TRACE_COLUMNS`):

1. **read device** -> sample (position m, velocity m/s, measured force N, status); supervisor checks timing
   (deadline overrun policy) and the sample (device flags, lost/stale frames, stuck sensor, velocity, workspace);
2. **task** (optional) -> reference ``r`` (m) and, in Exp 1, the disturbance force that replaces ``u_safe``;
3. **controller chain** ``chain.step(p, v, f, r, u_override)``: estimate human force -> MPC -> admittance ->
   position loop; the supervisor counts fallbacks, an exception is a fault;
4. **independent limiter**: ``u_c`` clipped to ``min(device max, protocol envelope)``, or zero while a fault is
   latched (so the tick that sees a fault already sends zero force);
5. **write device** ``command(cmdx, cmdy)``;
6. **record** one row into the preallocated recorder block;
7. **publish** the latest state into shared memory (seqlock, never waits for a reader).

On the first tick of a fault the device is disabled, the recorder's partial block is flushed to the writer and
the cause is kept in ``events``. Nothing is kept per tick: the only objects a tick creates are the 2-element lists
of its ``tolist()`` reads (two plain floats for less than one numpy item read), freed at once and recycled by
CPython's list free list (verified by ``tests/unit/test_rt_loop.py`` with ``gc.get_count``: no net growth).

:func:`run` paces a core with a :class:`~experiment.rt.clock.RealClock` (absolute deadlines, late ticks skipped
without bursts) or a :class:`~experiment.rt.clock.VirtualClock` (no sleeping, deterministic).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from experiment.devices.base import Device, Sample
from experiment.rt.recorder import COL, Recorder
from experiment.rt.shared_state import INDEX, SharedState
from experiment.rt.supervisor import Fault, Supervisor
from experiment.tasks.base import Task

# the trace columns (experiment.rt.recorder.TRACE_COLUMNS) and shared-state fields (experiment.rt.shared_state.FIELDS)
# the tick writes, as module-level ints looked up once here
R_T, R_TICK, R_LATE, R_PX, R_PY, R_VX, R_VY, R_FX, R_FY = (
    COL[n] for n in ("t", "tick", "late", "px", "py", "vx", "vy", "fx", "fy")
)
R_FHX, R_FHY, R_RX, R_RY, R_USX, R_USY, R_PDX, R_PDY = (
    COL[n] for n in ("fhx", "fhy", "rx", "ry", "usx", "usy", "pdx", "pdy")
)
R_UCX, R_UCY, R_CMDX, R_CMDY, R_SOLVER, R_SLACK = (COL[n] for n in ("ucx", "ucy", "cmdx", "cmdy", "solver", "slack"))
R_SOLVE_US, R_CLIP, R_FAULT, R_STATUS = (COL[n] for n in ("solve_us", "clip", "fault", "status"))
R_DEV_T = COL["dev_t"]
S_T, S_TICK, S_PX, S_PY, S_VX, S_VY, S_FX, S_FY = (INDEX[n] for n in ("t", "tick", "px", "py", "vx", "vy", "fx", "fy"))
S_UX, S_UY, S_STATUS, S_FAULT, S_ESTOP, S_RUNNING = (
    INDEX[n] for n in ("ux", "uy", "status", "fault", "estop", "running")
)
S_CONDITION, S_LATE, S_HEARTBEAT = (INDEX[n] for n in ("condition", "late", "heartbeat"))


STAGES = (
    "read",
    "read_wait",
    "supervisor",
    "task",
    "chain",
    "mpc",
    "limiter",
    "write",
    "record",
    "publish",
    "after",
)
"""The stages of one tick timed by :meth:`LoopCore.tick`: device read + decode without its wait, the read's wait for
the period's sample (:attr:`~experiment.devices.base.Device.wait_ns`: 0 on sim and replay), supervisor checks
(timing, sample), task, controller chain without the MPC solve, MPC solve, independent limiter (with the
supervisor's controller check), device encode + write (and the first tick of a fault's disable/flush), record,
publish: their sum is the tick body (busy). Then ``after``, the device's work off the critical path
(:meth:`~experiment.devices.base.Device.after_tick`: the CAN device takes the echo of its command), not in busy."""
BODY_STAGES = STAGES[: STAGES.index("after")]
"""The stages of the tick body (busy): all of :data:`STAGES` up to the device's ``after``."""


class TimingStats:
    """Per-condition timing: lateness (s), solve time (us), busy time per tick (us) and the cost of each tick
    stage (:data:`STAGES`), as fixed histograms.

    Percentiles come from 1 us bins (solve, busy), 10 us bins (lateness) and 0.1 us bins (stages, up to 5 ms),
    so adding a tick allocates nothing. Skipped deadlines (stalls) count as late ticks in the fractions:
    ``frac_late_*`` is over deadlines. Stage ``mpc``: percentiles over the ticks that solved, ``mean_us`` over
    all ticks (the solve amortised per tick); every other stage over all ticks.
    """

    N_US = 20000  # solve / busy histogram: 0..20 ms in 1 us bins
    N_LATE = 20000  # lateness histogram: 0..200 ms in 10 us bins
    N_STAGE = 50000  # per-stage histogram: 0..5 ms in 0.1 us bins

    def __init__(self, period_s: float = 0.001) -> None:
        self.period_s = period_s
        # plain lists: an item increment on a list costs a fraction of one on a numpy array
        self.solve_h: list[int] = [0] * self.N_US
        self.busy_h: list[int] = [0] * self.N_US
        self.busy_mpc_h: list[int] = [0] * self.N_US  # the ticks that applied an MPC solve (solve_us > 0)
        self.span_h: list[int] = [0] * self.N_US  # tick body + after (timed ticks only: add_stages)
        self.late_h: list[int] = [0] * self.N_LATE
        self.stage_h: list[int] = [0] * (len(STAGES) * self.N_STAGE)
        self.stage_ns: list[int] = [0] * len(STAGES)
        self.reset()

    def add_stages(self, t: list[int], solve_ns: int, wait_ns: int = 0) -> None:
        """One tick into the histograms of :data:`STAGES`: ``t`` the 11 boundaries :meth:`LoopCore.tick` takes
        (perf_counter_ns: start, then the ends of read, supervisor, task, chain (twice: ``t[4] == t[5]``), limiter,
        write, record, publish, after); the read's span includes its wait ``wait_ns``, the chain's the solve
        ``solve_ns``."""
        h, tot, nb = self.stage_h, self.stage_ns, self.N_STAGE
        for k in range(11):
            if k == 0:
                d = t[1] - t[0] - wait_ns
            elif k == 1:
                d = wait_ns
            elif k == 4:
                d = t[4] - t[3] - solve_ns
            elif k == 5:
                if solve_ns <= 0:
                    continue
                d = solve_ns
            else:
                d = t[k] - t[k - 1]
            tot[k] += d
            i = d // 100
            h[k * nb + (i if i < nb else nb - 1)] += 1
        i = (t[10] - t[0]) // 1000
        self.span_h[i if i < self.N_US else self.N_US - 1] += 1

    def _stage_summary(self) -> dict[str, dict[str, float]]:
        h = np.asarray(self.stage_h, dtype=np.int64).reshape(len(STAGES), self.N_STAGE)
        out = {}
        for k, name in enumerate(STAGES):
            out[name] = {
                "p50_us": self._pct(h[k], 0.5, 0.1),
                "p99_us": self._pct(h[k], 0.99, 0.1),
                "mean_us": self.stage_ns[k] / self.ticks * 1e-3 if self.ticks else 0.0,
            }
        return out

    def reset(self) -> None:
        self.stage_h[:] = [0] * len(self.stage_h)
        self.stage_ns[:] = [0] * len(STAGES)
        self.solve_h[:] = [0] * self.N_US
        self.busy_h[:] = [0] * self.N_US
        self.busy_mpc_h[:] = [0] * self.N_US
        self.span_h[:] = [0] * self.N_US
        self.late_h[:] = [0] * self.N_LATE
        self.ticks = 0
        self.solves = 0
        self.late_0p5 = 0
        self.late_1 = 0
        self.overruns = 0
        self.late_max = 0.0
        self.solve_max = 0.0
        self.busy_max = 0.0
        self.skipped = 0
        self.cpu0 = time.thread_time_ns()
        self.wall0 = time.perf_counter_ns()

    def add(self, late_s: float, solve_us: float, busy_us: float) -> None:
        self.ticks += 1
        if late_s > 0.5e-3:
            self.late_0p5 += 1
            if late_s > 1e-3:
                self.late_1 += 1
                if late_s > 2 * self.period_s:
                    self.overruns += 1
        if late_s > self.late_max:
            self.late_max = late_s
        i = int(late_s * 1e5)
        n = self.N_LATE
        self.late_h[i if i < n else n - 1] += 1
        n = self.N_US
        if solve_us > 0.0:
            self.solves += 1
            i = int(solve_us)
            self.solve_h[i if i < n else n - 1] += 1
            if solve_us > self.solve_max:
                self.solve_max = solve_us
        i = int(busy_us)
        i = i if i < n else n - 1
        self.busy_h[i] += 1
        if solve_us > 0.0:
            self.busy_mpc_h[i] += 1
        if busy_us > self.busy_max:
            self.busy_max = busy_us

    @staticmethod
    def _pct(h: np.ndarray | list[int], q: float, scale: float) -> float:
        h = np.asarray(h, dtype=np.int64)
        n = int(h.sum())
        if n == 0:
            return 0.0
        k = int(np.searchsorted(np.cumsum(h), math.ceil(q * n)))
        return (k + 1) * scale  # upper edge of the bin: never under-reports

    def summary(self) -> dict[str, float | int]:
        """The per-condition timing statistics stored with the session (times in s / us as named)."""
        deadlines = self.ticks + self.skipped
        wall_s = (time.perf_counter_ns() - self.wall0) * 1e-9
        cpu_s = (time.thread_time_ns() - self.cpu0) * 1e-9
        frac = (lambda n: (n + self.skipped) / deadlines) if deadlines else (lambda n: 0.0)
        return {
            "period_s": self.period_s,
            "ticks": self.ticks,
            "skipped": self.skipped,
            "frac_late_0p5ms": frac(self.late_0p5),
            "frac_late_1ms": frac(self.late_1),
            # the same over the ticks that ran (a stall counts once, as the one late tick that follows it)
            "frac_ticks_late_0p5ms": self.late_0p5 / self.ticks if self.ticks else 0.0,
            "overruns": self.overruns,
            "late_p50_ms": self._pct(self.late_h, 0.5, 1e-2),
            "late_p99_ms": self._pct(self.late_h, 0.99, 1e-2),
            "late_max_ms": self.late_max * 1e3,
            "solves": self.solves,
            "solve_p50_us": self._pct(self.solve_h, 0.5, 1.0),
            "solve_p99_us": self._pct(self.solve_h, 0.99, 1.0),
            "solve_max_us": self.solve_max,
            "busy_p50_us": self._pct(self.busy_h, 0.5, 1.0),
            "busy_p99_us": self._pct(self.busy_h, 0.99, 1.0),
            "busy_max_us": self.busy_max,
            # the same p99 over the ticks that applied an MPC solve (in its own process: the tick that takes the
            # result back) and over the others
            "busy_p99_us_mpc_ticks": self._pct(self.busy_mpc_h, 0.99, 1.0),
            "busy_p99_us_other_ticks": self._pct(np.subtract(self.busy_h, self.busy_mpc_h), 0.99, 1.0),
            "span_p99_us": self._pct(self.span_h, 0.99, 1.0),  # tick body + the device's after_tick
            "cpu_per_tick_us": cpu_s / self.ticks * 1e6 if self.ticks else 0.0,
            "wall_s": wall_s,
            "stages": self._stage_summary(),
        }


class LoopCore:
    """One tick of the loop over a device, a controller chain and the supervisor (see the module docstring).

    ``chain`` is any object with ``reset()``, ``set_limits(...)``, ``step(p, v, f, r, u_override)`` and ``out``
    (``fh, u_safe, p_d, u_c`` arrays (2,), ``solver``, ``slack``, ``solve_us``, ``event``), i.e.
    :class:`experiment.control.chain.ControlChain`. ``state`` is an optional :class:`SharedState` to publish to.
    """

    def __init__(
        self,
        device: Device,
        chain: Any,
        supervisor: Supervisor | None = None,
        state: SharedState | None = None,
        period_s: float | None = None,
    ) -> None:
        self.device = device
        self.chain = chain
        self.sup = supervisor or Supervisor(device.spec)
        self.state = state
        self.period_s = float(period_s or device.spec.period_s)
        self.stats = TimingStats(self.period_s)
        self.t0_monotonic_s: float | None = None  # set by run(): t = 0 on CLOCK_MONOTONIC (the LSL clock)
        self.task: Task | None = None
        self.recorder: Recorder | None = None
        self.condition = -1
        self.running = False
        self.r = [0.0, 0.0]  # reference (m), filled by the task (plain floats)
        self.u_ovr = [0.0, 0.0]  # task's override force (N)
        self.cmd = [0.0, 0.0]  # command sent (N; plain floats, written by the supervisor's limiter)
        self.events: list[tuple[float, int, str]] = []  # (t, fault code, cause), drained by the owner
        self.on_fault: Callable[[int, str, float], None] | None = None
        self._fault_seen = False
        self._sample: Sample | None = None
        self.t = 0.0
        self.tick_index = 0
        self._ts = [0] * 11  # the stage boundaries of one tick (TimingStats.add_stages)
        self._late0 = 0  # device.commands_late() at the start of the condition
        self._mpc_late0 = 0  # the chain's late_results (solver process) at the start of the condition
        self.time_stages = True  # per-stage histograms; run() turns them off in virtual time (nothing to budget)

    # -- condition lifecycle ---------------------------------------------------------------------------------
    def start_condition(
        self,
        task: Task | None = None,
        recorder: Recorder | None = None,
        condition: int = -1,
        limits: dict | None = None,
        envelope_N: float | None = None,
    ) -> None:
        """Arm for a condition: controller reset and limits set, task reset, device enabled, stats cleared."""
        if self.sup.latched:
            raise RuntimeError(f"fault latched ({Fault(self.sup.fault).name}: {self.sup.cause}); reset() first")
        self.task = task
        self.recorder = recorder
        self.condition = condition
        self.sup.set_envelope(envelope_N if envelope_N is not None else self.sup.cfg.force_envelope_N)
        self.chain.set_limits(**(limits or {}))
        s = self._sample
        self.chain.reset(None if s is None else s.p, None if s is None else s.v)
        self.sup.reset()
        self.r[0] = self.r[1] = 0.0
        self.u_ovr[0] = self.u_ovr[1] = 0.0
        if task is not None:
            task.reset(0.0)
        self.stats.reset()
        self.sup.clips = 0
        self._late0 = self.device.commands_late()
        self._mpc_late0 = getattr(self.chain, "late_results", 0)
        self._fault_seen = False
        self.device.enable()
        self.running = True

    def end_condition(self, skipped: int = 0) -> dict:
        """Zero force, disable the device, close (fsync) the recorder; returns the timing statistics."""
        self.safe_stop()
        self.running = False
        self.stats.skipped = skipped
        summary = self.stats.summary()
        summary["clips"] = self.sup.clips
        summary["commands_late"] = self.device.commands_late() - self._late0  # CMD_LATE samples (CAN)
        summary["mpc_late"] = getattr(self.chain, "late_results", 0) - self._mpc_late0  # applied after tick + 1
        summary["fault"] = self.sup.fault
        summary["fault_cause"] = self.sup.cause
        summary["t0_monotonic_s"] = self.t0_monotonic_s
        if self.recorder is not None:
            summary["rows"] = self.recorder.rows
            summary["overflow_blocks"] = self.recorder.overflow_blocks
            rec, self.recorder = self.recorder, None
            try:
                rec.close()
            except Exception as exc:  # noqa: BLE001 - e.g. disk full: reported, never blocks the end of the condition
                summary["recorder_error"] = f"{type(exc).__name__}: {exc}"
                self.events.append((self.t, int(Fault.LOOP_EXCEPTION), f"recorder: {exc}"))
        self.task = None
        self.condition = -1
        return summary

    def safe_stop(self) -> None:
        """Zero force, then disable the device; any device error is kept in ``events``, never raised."""
        for fn in (lambda: self.device.command(0.0, 0.0), self.device.disable):
            try:
                fn()
            except Exception as exc:  # noqa: BLE001 - stopping must continue whatever the device does
                self.events.append((self.t, int(Fault.BUS_ERROR), f"while stopping: {exc!r}"))

    def sync(self) -> None:
        """Read the device once outside a tick: the next :meth:`start_condition` resets the controller at this
        sample (replay: where the recording started)."""
        self._sample = self.device.read()

    def trip(self, code: int, cause: str) -> None:
        """Latch fault ``code`` at the current loop time; the next tick sends zero force and handles it."""
        self.sup.trip(code, cause, self.t)

    def fail_closed(self, code: int, cause: str) -> None:
        """Outside a tick (the loop itself raised): latch ``code``, zero force and disable now, and do the first-
        tick-of-a-fault work (flush, events, ``on_fault``) unless a tick already did."""
        self.sup.trip(code, cause, self.t)
        self.safe_stop()
        if not self._fault_seen:
            self._handle_fault()

    def report_latch(self) -> None:
        """Idle (no condition ticking): report a fault latched between conditions (an e-stop) now, once: events
        kept and ``on_fault`` called; the device is already disabled and nothing records."""
        if self._fault_seen or not self.sup.fault:
            return
        self._fault_seen = True
        self.events.extend(self.sup.drain_events())
        if self.on_fault is not None:
            self.on_fault(self.sup.fault, self.sup.cause, self.t)

    def estop(self, cause: str = "e-stop") -> None:
        """Latch the e-stop; the next tick (or the current one, if in progress) sends zero force."""
        self.sup.estop(self.t, cause)

    def reset(self) -> None:
        """Leave a latched fault: supervisor, controller (previous u, warm start, admittance) and device reset,
        then the device is re-enabled if a condition is running."""
        s = self._sample
        self.chain.reset(None if s is None else s.p, None if s is None else s.v)  # first: a lost solver raises
        self.sup.reset()  # here, and the fault stays latched
        self.device.reset()
        self._fault_seen = False
        if self.running:
            self.device.enable()

    def drain_events(self) -> list[tuple[float, int, str]]:
        ev, self.events = self.events, []
        return ev

    # -- the tick --------------------------------------------------------------------------------------------
    def tick(self, t: float, tick: int, late: float = 0.0) -> int:
        """Run one tick at nominal time ``t`` (s since condition start) with lateness ``late`` (s).

        Returns the latched fault code (0 = none). Never raises for device, task or controller failures.
        """
        pc = time.perf_counter_ns
        timed = self.time_stages  # stage boundaries only when they are kept (not in virtual time)
        ts = self._ts  # stage boundaries (preallocated: nothing is allocated per tick)
        ts[0] = t_start = pc()
        sup = self.sup
        self.t = t
        self.tick_index = tick
        dev = self.device
        try:
            s = dev.read()
            self._sample = s
            wait_ns = dev.wait_ns
        except Exception as exc:  # noqa: BLE001
            sup.trip(Fault.BUS_ERROR, f"device read failed: {exc!r}", t)
            s = self._sample
            wait_ns = 0
        if timed:
            ts[1] = pc()
        sup.check_timing(late, t)
        if s is not None:
            sup.check_sample(s, t)
        if timed:
            ts[2] = pc()
        task = self.task
        use_ovr = False
        r = self.r
        if task is not None and s is not None:
            try:
                use_ovr = True if task.step(t, s.p, s.v, r, self.u_ovr) else False
            except Exception as exc:  # noqa: BLE001
                sup.trip(Fault.TASK_EXCEPTION, f"task raised {exc!r}", t)
        if timed:
            ts[3] = pc()
        chain = self.chain
        out = chain.out
        if s is not None:
            try:
                chain.step(s.p, s.v, s.f, r, self.u_ovr if use_ovr else None)
                if timed:
                    ts[4] = ts[5] = pc()
                sup.check_controller(out.solver, out.event, t)
            except Exception as exc:  # noqa: BLE001
                sup.trip(Fault.CONTROLLER_EXCEPTION, f"controller raised {exc!r}", t)
                if timed:
                    ts[4] = ts[5] = pc()
        elif timed:
            ts[4] = ts[5] = pc()
        cmd = self.cmd
        clip = sup.limit(out.u_c, cmd, t)
        if timed:
            ts[6] = pc()
        cmdx, cmdy = cmd
        try:
            dev.command(cmdx, cmdy)
        except Exception as exc:  # noqa: BLE001
            sup.trip(Fault.BUS_ERROR, f"device command failed: {exc!r}", t)
        if sup.fault and not self._fault_seen:
            self._handle_fault()
        if timed:
            ts[7] = pc()
        # record: through the memoryview of the recorder's row (an item write costs half of numpy's); the 2-element
        # arrays are read with tolist() (two plain floats for less than one numpy item read each)
        rec = self.recorder
        if rec is not None:
            row = rec.row_view
            row[R_T] = t
            row[R_TICK] = tick
            row[R_LATE] = late
            if s is not None:
                row[R_PX], row[R_PY] = s.p.tolist()
                row[R_VX], row[R_VY] = s.v.tolist()
                row[R_FX], row[R_FY] = s.f.tolist()
                row[R_STATUS] = s.status
                row[R_DEV_T] = s.t
            row[R_FHX], row[R_FHY] = out.fh.tolist()
            row[R_RX] = r[0]
            row[R_RY] = r[1]
            row[R_USX], row[R_USY] = out.u_safe.tolist()
            row[R_PDX], row[R_PDY] = out.p_d.tolist()
            row[R_UCX], row[R_UCY] = out.u_c.tolist()
            row[R_CMDX] = cmdx
            row[R_CMDY] = cmdy
            row[R_SOLVER] = out.solver
            row[R_SLACK] = out.slack
            row[R_SOLVE_US] = out.solve_us
            row[R_CLIP] = 1.0 if clip else 0.0
            row[R_FAULT] = sup.fault
            rec.commit()
        if timed:
            ts[8] = pc()
        # publish
        st = self.state
        if st is not None:
            a = st.begin()
            a[S_T] = t
            a[S_TICK] = tick
            if s is not None:
                a[S_PX] = s.p[0]
                a[S_PY] = s.p[1]
                a[S_VX] = s.v[0]
                a[S_VY] = s.v[1]
                a[S_FX] = s.f[0]
                a[S_FY] = s.f[1]
                a[S_STATUS] = s.status
            a[S_UX] = cmdx
            a[S_UY] = cmdy
            a[S_FAULT] = sup.fault
            a[S_ESTOP] = 1.0 if sup.fault == Fault.ESTOP else 0.0
            a[S_RUNNING] = 1.0 if self.running else 0.0
            a[S_CONDITION] = self.condition
            a[S_LATE] = self.stats.late_0p5
            a[S_HEARTBEAT] = time.monotonic()
            if task is not None:
                task.publish(a, INDEX)
            st.end()
        ts[9] = t_end = pc()
        try:
            dev.after_tick()
        except Exception as exc:  # noqa: BLE001
            sup.trip(Fault.BUS_ERROR, f"device after_tick failed: {exc!r}", t)
        if timed:
            ts[10] = pc()
        stats = self.stats
        solve_us = out.solve_us if out.solver else 0.0
        stats.add(late, solve_us, (t_end - t_start) * 1e-3)
        if timed:
            stats.add_stages(ts, int(solve_us * 1e3) if chain.remote is None else 0, wait_ns)  # beside: not in the tick
        return sup.fault

    def _handle_fault(self) -> None:
        """First tick of a latched fault: device disabled, data flushed, event kept (force already zero)."""
        self._fault_seen = True
        sup = self.sup
        try:
            self.device.disable()
        except Exception as exc:  # noqa: BLE001
            self.events.append((self.t, int(Fault.BUS_ERROR), f"disable failed: {exc!r}"))
        if self.recorder is not None:
            self.recorder.flush()
        self.events.extend(sup.drain_events())
        if self.on_fault is not None:
            self.on_fault(sup.fault, sup.cause, self.t)


def run(
    core: LoopCore,
    clock: Any,
    max_ticks: int | None = None,
    duration_s: float | None = None,
    poll: Callable[[], bool] | None = None,
    poll_every: int = 1,
    stop_on_fault: bool = False,
) -> str:
    """Pace ``core`` with ``clock`` until a stop; returns the reason: ``"done"`` (task finished), ``"ticks"``,
    ``"duration"``, ``"poll"`` (``poll()`` returned True), or ``"fault"`` (only with ``stop_on_fault``).

    ``poll`` is called every ``poll_every`` ticks between ticks (the RT process reads its command pipe there).
    ``clock.skipped`` is copied into the core's statistics.
    """
    core.time_stages = not getattr(clock, "virtual", False)
    clock.start()
    # t = 0 of this condition on CLOCK_MONOTONIC (= the LSL clock, pylsl.local_clock); None in virtual time
    core.t0_monotonic_s = None if getattr(clock, "virtual", False) else clock.t0_ns * 1e-9
    if core.recorder is not None:
        core.recorder.t0_monotonic_s = core.t0_monotonic_s
    n = 0
    end_tick = None
    if duration_s is not None:
        end_tick = int(round(duration_s / clock.period_s))
    reason = ""
    while True:
        late = clock.wait()
        if end_tick is not None and clock.tick >= end_tick:
            reason = "duration"
            break
        fault = core.tick(clock.t, clock.tick, late)
        n += 1
        core.stats.skipped = clock.skipped
        task = core.task
        if task is not None and task.done:
            reason = "done"
            break
        if fault and stop_on_fault:
            reason = "fault"
            break
        if max_ticks is not None and n >= max_ticks:
            reason = "ticks"
            break
        if poll is not None and n % poll_every == 0 and poll():
            reason = "poll"
            break
    return reason


def run_empty(clock: Any, duration_s: float, poll: Callable[[], bool] | None = None) -> tuple[str, TimingStats]:
    """The benchmark baseline: the same clock and statistics with an empty tick; returns (reason, stats)."""
    stats = TimingStats(clock.period_s)
    end_tick = int(round(duration_s / clock.period_s))
    clock.start()
    while True:
        late = clock.wait()
        if clock.tick >= end_tick:
            return "duration", stats
        t0 = time.perf_counter_ns()
        stats.skipped = clock.skipped
        stats.add(late, 0.0, (time.perf_counter_ns() - t0) * 1e-3)
        if poll is not None and poll():
            return "poll", stats
