"""Tick clocks: absolute deadlines in real time, or virtual time that never sleeps.

Both clocks have the same interface: ``start()`` fixes tick 0, ``wait()`` returns when the next tick may start and
returns its lateness (s) against the absolute deadline ``t0 + k * period``; ``t`` is the nominal time of the tick
(s since start) and ``tick`` its index.

:class:`RealClock` never drifts (deadlines are computed from ``t0``, not from the previous wake-up). It sleeps with
``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` through ctypes where available (the same clock as
``time.perf_counter_ns`` on Linux), otherwise with ``time.sleep``, until ``spin_s`` before the deadline and then
spins. A tick that starts late is counted; if the loop fell behind by one or more whole periods (a scheduler stall)
the missed deadlines are *skipped*, not fired back-to-back: the next tick is the first deadline still in the future
and the skipped ones are counted in ``skipped`` (the tick index still advances by the missed periods so that ``t``
stays wall-clock time since start).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time

#: the loop period of every run, pilot and replay of the studies (s): 1 kHz
PERIOD_S = 0.001
_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_nanosleep():  # noqa: ANN202 - ctypes function or None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
        fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
        fn.restype = ctypes.c_int
        # perf_counter must be CLOCK_MONOTONIC for absolute sleeps to be meaningful
        if time.get_clock_info("perf_counter").implementation != "clock_gettime(CLOCK_MONOTONIC)":
            return None
        return fn
    except (OSError, AttributeError):
        return None


_NANOSLEEP = _load_nanosleep()


class RealClock:
    """Absolute-deadline clock at ``period_s`` (s); ``late_threshold_s`` decides what counts as a late tick."""

    virtual = False

    def __init__(self, period_s: float = 0.001, spin_s: float = 50e-6, late_threshold_s: float = 0.5e-3) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0 s, got {period_s}")
        self.period_ns = int(round(period_s * 1e9))
        self.period_s = self.period_ns * 1e-9
        self.spin_ns = int(spin_s * 1e9)
        self.late_threshold_ns = int(late_threshold_s * 1e9)
        self._ts = _Timespec()
        self._ts_ref = ctypes.byref(self._ts)
        self.t0_ns = 0
        self.deadline_ns = 0
        self.tick = -1
        self.t = 0.0
        self.late_ticks = 0  # ticks that started more than late_threshold_s after their deadline
        self.skipped = 0  # deadlines skipped after a stall

    def start(self) -> None:
        """Tick 0 is due one period from now."""
        self.t0_ns = time.perf_counter_ns() + self.period_ns
        self.deadline_ns = self.t0_ns
        self.tick = -1
        self.late_ticks = 0
        self.skipped = 0

    def _sleep_until(self, target_ns: int) -> None:
        if _NANOSLEEP is not None:
            self._ts.tv_sec = target_ns // 1_000_000_000
            self._ts.tv_nsec = target_ns % 1_000_000_000
            while _NANOSLEEP(_CLOCK_MONOTONIC, _TIMER_ABSTIME, self._ts_ref, None) == 4:  # EINTR: retry
                pass
        else:
            dt = target_ns - time.perf_counter_ns()
            if dt > 0:
                time.sleep(dt * 1e-9)

    def wait(self) -> float:
        """Block until the next deadline; return this tick's lateness (s, >= 0)."""
        now = time.perf_counter_ns()
        deadline = self.deadline_ns
        if now < deadline - self.spin_ns:
            self._sleep_until(deadline - self.spin_ns)
            now = time.perf_counter_ns()
        while now < deadline:
            now = time.perf_counter_ns()
        late = now - deadline
        step = 1
        if late >= self.period_ns:  # stall: skip the missed deadlines instead of bursting to catch up
            missed = late // self.period_ns
            self.skipped += missed
            step += missed
            deadline += missed * self.period_ns
            late = now - deadline
            self.tick += missed
        self.tick += 1
        if late > self.late_threshold_ns or step > 1:
            self.late_ticks += 1
        self.deadline_ns = deadline + self.period_ns
        self.t = (deadline - self.t0_ns) * 1e-9
        # lateness reported against the originally due deadline, so stalls show their full length
        return (now - (deadline - (step - 1) * self.period_ns)) * 1e-9


class VirtualClock:
    """Virtual time: ``wait()`` returns at once with lateness 0; the tick index and ``t`` advance by one period."""

    virtual = True

    def __init__(self, period_s: float = 0.001) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0 s, got {period_s}")
        self.period_s = float(period_s)
        self.tick = -1
        self.t = 0.0
        self.late_ticks = 0
        self.skipped = 0

    def start(self) -> None:
        self.tick = -1
        self.t = 0.0

    def wait(self) -> float:
        self.tick += 1
        self.t = self.tick * self.period_s
        return 0.0
