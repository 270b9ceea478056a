"""The safety supervisor: independent of the optimiser, it has the last word on every force command.

* **Force envelope** (:meth:`Supervisor.limit`): every command is clipped per axis to
  ``min(device maximum, protocol envelope)`` after the controller, whatever the controller returned; a non-finite
  command is a fault. Clips are counted.
* **Monitors** (:meth:`Supervisor.check_sample`, :meth:`check_controller`, :meth:`check_timing`): velocity and
  workspace limits, device fault flags, stale sensor (``STALE`` flag or a sample counter that does not advance)
  counted as *consecutive* lost status frames (libfranka's rule: tolerate a few in a row, fault on
  ``max_lost_frames``), stuck sensor (both force channels bit-identical for ``stuck_ticks`` ticks: a live F/T
  sensor always shows noise, while a resting encoder may legitimately repeat, so position alone is no sign),
  controller fallback for ``max_fallbacks`` consecutive MPC solves or any controller exception, and the deadline
  overrun policy: a tick that starts more than ``overrun_s`` late is an overrun; overruns fill a leaky bucket
  that drains one every ``overrun_decay_s``; more than ``max_overruns`` in the bucket, or a single stall longer
  than ``max_stall_s``, is a fault.
* **Command monitors** (in :meth:`Supervisor.limit`, on the command about to be sent): *sustained saturation*
  (the envelope clipped the command on ``max_saturated_s`` of consecutive ticks: the controller keeps asking for
  more than the protocol allows) is ``SATURATION``; *sign-flip chatter* (a per-axis leaky count of sign flips
  between commands of at least ``chatter_min_N``, time constant ``chatter_tau_ticks``, above ``chatter_max``: the
  +-300 N oscillation of an unstable gain) is ``CHATTER``. Both zero the command of the detecting tick.
* **Latch**: the first fault (or ``estop()``) latches; while latched, :meth:`limit` returns zero force, so the
  command of the tick in which the fault was seen is already zero. Only :meth:`reset` clears it, and the caller
  must reset the controller with it (``LoopCore.reset()`` does both) so that nothing jumps.

Fault codes are :class:`Fault` (stored in the trace column ``fault`` and the shared state).
"""

from __future__ import annotations

import math
from collections.abc import MutableSequence
from dataclasses import dataclass, fields
from enum import IntEnum

import numpy as np

from experiment.devices.base import ST_BUS_ERROR, ST_FAULT, ST_HEARTBEAT, ST_STALE, ST_WATCHDOG, DeviceSpec, Sample
from experiment.errors import UserError


class Fault(IntEnum):
    """Why the supervisor latched (0 = no fault)."""

    NONE = 0
    ESTOP = 1  # e-stop requested (experimenter, protocol process)
    VELOCITY = 2  # |v| above the velocity limit
    WORKSPACE = 3  # position outside the workspace (+ margin)
    STALE_SENSOR = 4  # too many consecutive lost/stale status frames
    STUCK_SENSOR = 5  # sensor values frozen
    DEVICE_FAULT = 6  # the device reports FAULT or WATCHDOG
    BUS_ERROR = 7  # the device reports BUS_ERROR, or reading/commanding it raised
    CONTROLLER_FALLBACK = 8  # the controller fell back for too many consecutive ticks
    CONTROLLER_EXCEPTION = 9  # the controller raised
    NONFINITE = 10  # NaN/inf in a sample or a command
    OVERRUN = 11  # deadline overrun policy
    SIGNAL = 12  # SIGINT / SIGTERM to the real-time process
    PARENT_LOST = 13  # the protocol process died (pipe EOF or parent pid gone)
    LOOP_EXCEPTION = 14  # any other exception in the loop
    TASK_EXCEPTION = 15  # the task raised
    SATURATION = 16  # the envelope clipped the command for max_saturated_s in a row
    CHATTER = 17  # the command flips sign at full strength (unstable gains, chattering controller)


def fault_name(code: int) -> str:
    """The :class:`Fault` name of ``code`` (the number itself for a code this version does not know)."""
    try:
        return Fault(code).name
    except ValueError:
        return str(code)


_DEVICE_FAULT_FLAGS = ST_FAULT | ST_WATCHDOG


@dataclass
class SupervisorConfig:
    """Limits and tolerances; SI units. ``None`` for a limit means "the device's own"."""

    force_envelope_N: float | None = None  # protocol envelope per axis (N); clipped to the device maximum
    velocity_limit_mps: float = 1.5  # per axis (m/s)
    workspace_margin_m: float = 0.01  # beyond the device workspace half-range (m)
    max_lost_frames: int = 20  # consecutive stale/lost status frames tolerated
    stuck_ticks: int | None = 200  # identical force readings (both axes) in a row = stuck sensor (None: off)
    max_fallbacks: int = 50  # consecutive MPC solves that fell back, tolerated (hold ticks do not count)
    overrun_s: float = 0.002  # a tick starting later than this is an overrun (s)
    max_overruns: int = 25  # overruns tolerated in the leaky bucket
    overrun_decay_s: float = 0.5  # one overrun drains from the bucket every this many seconds
    max_stall_s: float = 0.1  # a single stall longer than this faults at once (s)
    max_saturated_s: float = 2.0  # consecutive clipped commands tolerated (s of ticks)
    chatter_min_N: float = 2.0  # a sign flip counts when both commands are at least this large (N)
    chatter_tau_ticks: float = 20.0  # time constant of the leaky flip count (ticks)
    chatter_max: float = 8.0  # leaky flip count that faults (a flip every tick reaches it in ~10 ticks)

    @classmethod
    def from_dict(cls, d: dict | None, where: str = "supervisor") -> SupervisorConfig:
        """Build from a mapping; unknown keys and bad values raise UserError naming ``where``."""
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        for k in d:
            if k not in known:
                raise UserError(f"{where}.{k}: unknown supervisor setting (known: {', '.join(sorted(known))})")
        cfg = cls(**d)
        for f in fields(cls):
            v = getattr(cfg, f.name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise UserError(f"{where}.{f.name}: must be a positive number, got {v!r}")
        return cfg


class Supervisor:
    """Independent limiter and monitors for one device; see the module docstring."""

    def __init__(self, spec: DeviceSpec, config: SupervisorConfig | None = None) -> None:
        self.spec = spec
        self.cfg = config or SupervisorConfig()
        self.fault = int(Fault.NONE)
        self.cause = ""
        self.fault_t = 0.0
        self.events: list[tuple[float, int, str]] = []  # (t, code, cause) of every trip, drained by the loop
        self.clips = 0
        self.set_envelope(self.cfg.force_envelope_N)
        self._sat_ticks = max(1, round(self.cfg.max_saturated_s / float(spec.period_s)))
        self._decay = math.exp(-1.0 / self.cfg.chatter_tau_ticks)
        self._prev_u = [0.0, 0.0]
        self._flips = [0.0, 0.0]
        self._reset_monitors()

    # -- configuration ---------------------------------------------------------------------------------------
    def set_envelope(self, force_N: float | None) -> None:
        """Protocol force envelope per axis (N); the effective limit is ``min(device max, force_N)``."""
        dev = float(self.spec.max_force_N)
        self.limit_N = dev if force_N is None else min(dev, float(force_N))
        if not self.limit_N >= 0:
            raise ValueError(f"force envelope must be >= 0 N, got {force_N}")

    def _reset_monitors(self) -> None:
        self._last_seq = None
        self._lost = 0
        self._stuck = 0
        self._last_vals = [math.nan] * 4  # force x, y and position x, y of the last fresh frame
        self._fallbacks = 0
        self._bucket = 0.0
        self._bucket_t = None
        self._sat = 0
        self._prev_u[0] = self._prev_u[1] = 0.0
        self._flips[0] = self._flips[1] = 0.0

    # -- latch -----------------------------------------------------------------------------------------------
    @property
    def latched(self) -> bool:
        return self.fault != Fault.NONE

    @property
    def lost_in_row(self) -> int:
        """Consecutive ticks without a fresh status frame so far (0 after a fresh one)."""
        return self._lost

    def trip(self, code: Fault | int, cause: str, t: float = 0.0) -> None:
        """Latch ``code`` (the first fault wins; later ones are still logged as events)."""
        self.events.append((float(t), int(code), cause))
        if self.fault == Fault.NONE:
            self.fault = int(code)
            self.cause = cause
            self.fault_t = float(t)

    def estop(self, t: float = 0.0, cause: str = "e-stop") -> None:
        self.trip(Fault.ESTOP, cause, t)

    def reset(self) -> None:
        """Clear the latch and the monitors' histories (the caller resets the controller)."""
        self.fault = int(Fault.NONE)
        self.cause = ""
        self._reset_monitors()

    def drain_events(self) -> list[tuple[float, int, str]]:
        ev, self.events = self.events, []
        return ev

    # -- limiter ---------------------------------------------------------------------------------------------
    def limit(self, u: np.ndarray, out: MutableSequence[float], t: float = 0.0) -> bool:
        """Write the command to send into ``out`` (N; two items, e.g. the loop's list of two floats): ``u`` clipped
        to the envelope, or zero while latched.

        Returns True when the command was changed (counted in ``clips``).
        """
        if self.fault:  # latched (Fault.NONE is 0)
            out[0] = 0.0
            out[1] = 0.0
            return False
        lim = self.limit_N
        clipped = False
        x0, x1 = float(u[0]), float(u[1])
        if not (math.isfinite(x0) and math.isfinite(x1)):
            i = 0 if not math.isfinite(x0) else 1
            self.trip(Fault.NONFINITE, f"non-finite command u[{i}]={(x0, x1)[i]}", t)
            out[0] = 0.0
            out[1] = 0.0
            return False
        if x0 > lim or x0 < -lim:
            x0 = lim if x0 > 0 else -lim
            clipped = True
        if x1 > lim or x1 < -lim:
            x1 = lim if x1 > 0 else -lim
            clipped = True
        out[0] = x0
        out[1] = x1
        if clipped:
            self.clips += 1
            self._sat += 1
            if self._sat >= self._sat_ticks:
                return self._zero(out, Fault.SATURATION, f"command clipped to {lim:g} N for {self._sat} ticks", t)
        elif self._sat:
            self._sat = 0
        # sign-flip chatter: leaky count per axis of flips between commands of at least chatter_min_N
        cfg, prev, flips, decay = self.cfg, self._prev_u, self._flips, self._decay
        mn = cfg.chatter_min_N
        nmn = -mn
        p0, p1 = prev[0], prev[1]
        c0 = flips[0] * decay + (1.0 if (x0 >= mn and p0 <= nmn) or (x0 <= nmn and p0 >= mn) else 0.0)
        c1 = flips[1] * decay + (1.0 if (x1 >= mn and p1 <= nmn) or (x1 <= nmn and p1 >= mn) else 0.0)
        flips[0] = c0
        flips[1] = c1
        prev[0] = x0
        prev[1] = x1
        cmax = cfg.chatter_max
        if c0 > cmax or c1 > cmax:
            axis = "x" if c0 > cmax else "y"
            return self._zero(out, Fault.CHATTER, f"command on axis {axis} flips sign at >= {mn:g} N (chatter)", t)
        return clipped

    def _zero(self, out: MutableSequence[float], code: Fault, cause: str, t: float) -> bool:
        """Latch ``code`` and send zero force in this very tick."""
        self.trip(code, cause, t)
        out[0] = 0.0
        out[1] = 0.0
        return False

    # -- monitors --------------------------------------------------------------------------------------------
    def check_sample(self, s: Sample, t: float = 0.0) -> int:
        """Check one device sample; returns the latched fault code (0 if none)."""
        st = int(s.status)
        if st & _DEVICE_FAULT_FLAGS:
            if st & ST_WATCHDOG:
                what = "watchdog"
            elif st & ST_HEARTBEAT:
                what = "heartbeat lost"
            else:
                what = "fault"
            self.trip(Fault.DEVICE_FAULT, f"device reports {what} (status={st})", t)
        elif st & ST_BUS_ERROR:
            self.trip(Fault.BUS_ERROR, f"device reports a bus error (status={st})", t)
        cfg = self.cfg
        # lost / stale frames: consecutive count, reset by any fresh frame
        seq = s.seq
        if st & ST_STALE or (self._last_seq is not None and seq == self._last_seq):
            self._lost += 1
            if self._lost >= cfg.max_lost_frames:
                self.trip(Fault.STALE_SENSOR, f"{self._lost} consecutive lost status frames", t)
        else:
            self._lost = 0
        self._last_seq = seq
        # the 2-element arrays as plain floats (tolist: cheaper than one numpy item read per value)
        p0, p1 = s.p.tolist()
        v0, v1 = s.v.tolist()
        f0, f1 = s.f.tolist()
        if not (math.isfinite(p0 + p1 + v0 + v1 + f0 + f1)):
            self.trip(Fault.NONFINITE, "non-finite sample", t)
            return self.fault
        # stuck sensor: both force channels bit-identical to the previous fresh frame (a frozen F/T sensor with a
        # live encoder is as dangerous as a frozen device: the controller would act on a phantom human force)
        if self._lost == 0 and cfg.stuck_ticks is not None:
            lv = self._last_vals
            if lv[0] == f0 and lv[1] == f1:
                self._stuck += 1
                if self._stuck >= cfg.stuck_ticks:
                    self.trip(Fault.STUCK_SENSOR, f"sensor values unchanged for {self._stuck} ticks", t)
            else:
                self._stuck = 0
            lv[0] = f0
            lv[1] = f1
            lv[2] = p0
            lv[3] = p1
        vl = cfg.velocity_limit_mps
        if abs(v0) > vl or abs(v1) > vl:
            self.trip(Fault.VELOCITY, f"velocity ({v0:.3f}, {v1:.3f}) m/s beyond {vl} m/s", t)
        ws, margin = self.spec.workspace_m, cfg.workspace_margin_m
        if abs(p0) > ws[0] + margin or abs(p1) > ws[1] + margin:
            self.trip(Fault.WORKSPACE, f"position ({p0:.4f}, {p1:.4f}) m outside the workspace", t)
        return self.fault

    def check_controller(self, solver: int, event: str = "", t: float = 0.0) -> int:
        """Count consecutive MPC solves that fell back (``solver == -1``); too many latch a fault. Only a successful
        solve (``solver > 0``) clears the count: the multi-rate MPC's hold ticks in between (``solver == 0``) leave
        it, otherwise a solver that always fails would never be caught."""
        if solver == -1:
            if event.startswith("controller exception"):  # the chain caught its own exception
                self.trip(Fault.CONTROLLER_EXCEPTION, event, t)
            self._fallbacks += 1
            if self._fallbacks >= self.cfg.max_fallbacks:
                self.trip(Fault.CONTROLLER_FALLBACK, f"{self._fallbacks} consecutive controller fallbacks ({event})", t)
        elif solver > 0:
            self._fallbacks = 0
        return self.fault

    def check_timing(self, late_s: float, t: float = 0.0) -> int:
        """Apply the deadline overrun policy to this tick's lateness (s)."""
        cfg = self.cfg
        if self._bucket_t is None:
            self._bucket_t = t
        elif self._bucket > 0.0:
            self._bucket = max(0.0, self._bucket - (t - self._bucket_t) / cfg.overrun_decay_s)
        self._bucket_t = t
        if late_s > cfg.overrun_s:
            self._bucket += 1.0
            if late_s > cfg.max_stall_s:
                self.trip(Fault.OVERRUN, f"stall of {late_s * 1e3:.1f} ms (limit {cfg.max_stall_s * 1e3:.0f} ms)", t)
            elif self._bucket > cfg.max_overruns:
                self.trip(Fault.OVERRUN, f"more than {cfg.max_overruns} deadline overruns", t)
        return self.fault
