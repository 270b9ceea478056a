"""The device firmware emulator: the other end of the CAN bus, running the same :class:`HandleSim` as the sim device.

It owns its own ``can.Bus`` on the same channel as the host (python-can's ``virtual`` interface joins buses only
inside one process, so it runs as a thread there). Each period it applies the latest force command, advances the
physics by one period, samples the sensors and sends the sample: ``sample_frame="classic"`` the three classic
status frames (position, velocity, F/T force with the device state and the ``CmdCounter`` of the command taken),
``"fd"`` the same signals in one CAN FD frame (``PHRI_Sample``, 20 bytes, bit-rate switch); every
``heartbeat_periods`` periods (100: 100 ms, a usual CANopen heartbeat producer time) a heartbeat with the full
sample counter. The fast supervision of the link is the sample itself (every period); each heartbeat costs the
host one more receive in the tick that finds it (``phri bench codec``: 17-31 us hot on ``udp_multicast``), so it
is not sent every 10 ms.

State machine: ``INACTIVE`` (motors off) -ENABLE-> ``ACTIVE`` (commanded forces applied) -DISABLE-> ``INACTIVE``;
the watchdog (no *fresh* command frame -- valid checksum and range, rolling counter changed -- for
``watchdog_periods`` periods while ``ACTIVE``) moves to ``ERROR``: forces off, a fault frame with ``FaultWatchdog``,
latched until a RESET request (which goes to ``INACTIVE``; ENABLE is needed again). Every request is answered with
a fault/state frame.

Clocking:

- ``mode="realtime"``: a thread steps at the device period against absolute deadlines (``t0 + k * period``; a
  late thread catches up the missed periods, a stall of more than ``max_catchup`` periods is skipped and counted).
  A command is applied in the period in which it arrived, by its bus timestamp, so a stalled emulator thread does
  not trip its own watchdog. ``phase_lead_s`` (default 0.3 ms; None: free-running) phase-locks the device period to
  the host, as a CANopen SYNC consumer does: each fresh command moves the period boundary by a tenth of its phase
  error (at most 50 us) until fresh commands arrive ``phase_lead_s`` before it; after a slip (a host tick delayed
  past the next boundary takes the next sample early, and then waits for every sample) it is back in ~12 periods
  (docs/can-bus.md). The device clock keeps its rate; only its phase moves. When
  the host's cycle (a sample's arrival to its command's) plus the device's own period work leave room in the
  period, the status frames reach the host before its next tick and ``read()`` does not wait (the loop's stage
  ``read_wait``); when they fill it, the host waits in ``read()`` instead. A command that misses its boundary (a
  tick that ran long: on a slow VM mostly the MPC ticks, docs/realtime.md) is taken one period later (the host sees
  ``CMD_LATE``). The bus is drained
  ``_PREDRAIN_S`` (0.3 ms) before each boundary as well as at it, so the echoes of the device's own frames
  (``udp_multicast`` loops them back) are off the boundary's critical path; ``spin_s`` (s, default 0) spins the
  last part of the wait for a boundary instead of sleeping (a sleep wakes up to ~0.1 ms late on a VM): only for
  an emulator that owns its process and CPU (:class:`~experiment.devices.emulator_process.EmulatorProcess` uses
  0.1 ms), never for a thread that shares the host's GIL.
- ``mode="lockstep"``: every received force-command frame steps exactly one period (deterministic; for
  virtual-time runs and tests). A rejected command frame still steps (with the previous force held) and counts
  as a missed period for the watchdog. Because there is no device clock, a wall-clock guard
  ``lockstep_timeout_s`` also trips the watchdog when no command arrives at all while ``ACTIVE``.
  Each request is also answered with the current period's status frames (re-sent, not re-sampled), so the host
  can read the first sample before its first command.

Fault injection (:class:`FaultInjector`, ``emulator.faults``) for the tests and the fault matrix: drop a period's
sample frames (single, burst, permanent), corrupt checksums and out-of-range values with a valid checksum (the
position frame, or the FD sample frame), a stuck sensor,
heartbeat off, bus-off (neither answers nor listens), and host-side bus errors through :class:`FaultyBus`.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from multiprocessing import shared_memory
from typing import Any, Literal

import can
import numpy as np

from experiment.devices import can_config as cc
from experiment.devices.base import Human, Sample
from experiment.devices.sim import HandleSim
from experiment.shm import open_block, unlink_block

Mode = Literal["realtime", "lockstep"]
_PHASE_GAIN = 0.1  # phase lock: fraction of the phase error corrected per fresh command
_PHASE_STEP_S = 50e-6  # phase lock: largest shift of the device period per command (s)
_PREDRAIN_S = 0.3e-3  # realtime: the bus is also drained this long before each period boundary (s)
Stuck = Literal["force", "position", "all"]


def phase_shift(err_s: float) -> float:
    """The phase lock's move of the device period boundary for one fresh command (s; positive: earlier):
    ``_PHASE_GAIN`` of its phase error ``err_s`` (how much more than ``phase_lead_s`` before the boundary the
    command arrived; negative: less), at most ``_PHASE_STEP_S`` either way."""
    return max(-_PHASE_STEP_S, min(_PHASE_STEP_S, _PHASE_GAIN * err_s))


_STUCK: tuple[Stuck | None, ...] = (None, "force", "position", "all")
# slots of the FaultInjector array: counted faults as (requested by the setter, consumed by the emulator, permanent)
_COUNTED = {"drop_periods": 0, "corrupt_periods": 3, "range_periods": 6}
_FLAGS = {"stuck": 9, "heartbeat": 10, "bus_off": 11, "host_send_error": 12, "host_recv_error": 13}
_N_SLOTS = 14


class FaultInjector:
    """Switches flipped by tests (any thread, or another process with ``shared=True``) and consumed by the
    emulator; ``clear()`` restores normal.

    The switches live in a small int64 array -- in shared memory with ``shared=True`` (picklable by name, so an
    emulator in its own process, :mod:`experiment.devices.emulator_process`, and the test see the same switches).
    A counted fault is two counters, requested (written only by the setter) and consumed (written only by the
    emulator), so no lock is needed across processes."""

    def __init__(self, shared: bool = False, name: str | None = None) -> None:
        self._shm: shared_memory.SharedMemory | None = None
        self._owner = False
        if shared or name is not None:
            self._owner = name is None
            self._shm = open_block(name, 8 * _N_SLOTS)
            self._a = np.ndarray((_N_SLOTS,), dtype=np.int64, buffer=self._shm.buf)
        else:
            self._a = np.zeros(_N_SLOTS, dtype=np.int64)
        if name is None:
            self.clear()

    def __getstate__(self) -> dict[str, object]:
        if self._shm is None:
            raise TypeError("a FaultInjector crosses processes only when created with shared=True")
        return {"name": self._shm.name}

    def __setstate__(self, st: dict[str, object]) -> None:
        self.__init__(name=str(st["name"]))

    @property
    def block_name(self) -> str | None:
        """Name of the shared block (``phri_<creator pid>_*``, :mod:`experiment.shm`), None for a local injector."""
        return None if self._shm is None else self._shm.name

    def close(self) -> None:
        """Release the shared block (the creator also unlinks it); a local injector has nothing to release."""
        if self._shm is None:
            return
        self._a = np.zeros(_N_SLOTS, dtype=np.int64)
        shm, self._shm = self._shm, None
        shm.close()
        if self._owner:
            unlink_block(shm.name)

    def clear(self) -> None:
        a = self._a
        for i in _COUNTED.values():
            a[i] = max(int(a[i]), int(a[i + 1]))  # nothing pending
            a[i + 2] = 0
        a[9] = 0  # stuck: none
        a[10] = 1  # heartbeat on
        a[11] = a[12] = a[13] = 0

    def _set_counted(self, name: str, n: int) -> None:
        a, i = self._a, _COUNTED[name]
        if n < 0:
            a[i + 2] = 1
        else:
            a[i + 2] = 0
            a[i] = max(int(a[i]), int(a[i + 1])) + int(n)

    def _pending(self, name: str) -> int:
        a, i = self._a, _COUNTED[name]
        return -1 if a[i + 2] else max(0, int(a[i]) - int(a[i + 1]))

    # counted faults: the periods still to go (-1 = permanently); drop()/corrupt()/out_of_range() set them
    drop_periods = property(lambda self: self._pending("drop_periods"), lambda self, n: self.drop(n))
    corrupt_periods = property(lambda self: self._pending("corrupt_periods"), lambda self, n: self.corrupt(n))
    range_periods = property(lambda self: self._pending("range_periods"), lambda self, n: self.out_of_range(n))

    @property
    def stuck(self) -> Stuck | None:
        """The sensor repeats the value frozen when this was set ("force", "position", "all"; None = off)."""
        return _STUCK[int(self._a[9])]

    @stuck.setter
    def stuck(self, what: Stuck | None) -> None:
        self._a[9] = _STUCK.index(what)

    def _flag(i: int, doc: str) -> property:  # noqa: N805 - a property factory used in the class body
        return property(lambda self: bool(self._a[i]), lambda self, v: self._a.__setitem__(i, int(bool(v))), doc=doc)

    heartbeat = _flag(10, "False: no heartbeat frames")
    bus_off = _flag(11, "True: the device neither sends nor processes received frames")
    host_send_error = _flag(12, "FaultyBus.send raises can.CanOperationError")
    host_recv_error = _flag(13, "FaultyBus.recv raises can.CanOperationError")
    del _flag

    def drop(self, n: int = 1) -> None:
        """Drop the sample frames (three classic or one FD) of the next ``n`` periods (``n=-1``: permanently, until
        ``clear()``)."""
        self._set_counted("drop_periods", n)

    def corrupt(self, n: int = 1) -> None:
        """Send the next ``n`` periods' position frame (or FD sample frame) with a wrong checksum."""
        self._set_counted("corrupt_periods", n)

    def out_of_range(self, n: int = 1) -> None:
        """Send the next ``n`` periods' position frame (or FD sample frame) with Px beyond the DBC range (checksum
        valid)."""
        self._set_counted("range_periods", n)

    def take(self, name: str) -> bool:
        """Consume one period of a counted fault (the emulator's side); True if it applies to this period."""
        a, i = self._a, _COUNTED[name]
        if a[i + 2]:
            return True
        if a[i] > a[i + 1]:
            a[i + 1] += 1
            return True
        return False


class FaultyBus(can.BusABC):
    """A real bus wrapped so that ``faults.host_send_error`` / ``host_recv_error`` make send/recv raise
    ``can.CanOperationError`` (what an adapter reports on bus-off or a lost USB link). Give it to
    ``CanDevice(bus=...)``."""

    def __init__(self, bus: can.BusABC, faults: FaultInjector) -> None:
        self.inner = bus
        self.faults = faults
        super().__init__(channel=getattr(bus, "channel_info", "faulty"))
        self.channel_info = f"faulty({bus.channel_info})"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.faults.host_send_error:
            raise can.CanOperationError("injected bus error on send (bus-off)")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.faults.host_recv_error:
            raise can.CanOperationError("injected bus error on receive")
        return self.inner.recv(timeout), True

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


class FirmwareEmulator:
    """The device end of the bus; ``start()`` runs it in a thread, ``stop()`` ends it (also a context manager).

    ``sim`` is the handle physics (default: a :class:`HandleSim` with ``human`` and ``seed``);
    ``period_s`` (s) the device period; ``watchdog_periods`` the number of periods without a fresh command
    after which forces go off; ``sample_frame`` how the sample goes out ("classic": three classic CAN frames,
    "fd": one CAN FD frame; the bus must then carry CAN FD: ``udp_multicast`` does by default, ``virtual`` always);
    ``bus_kwargs`` go to ``can.Bus`` (default the ``virtual`` interface).
    """

    def __init__(
        self,
        channel: str,
        interface: str = "virtual",
        *,
        mode: Mode = "lockstep",
        sim: HandleSim | None = None,
        human: Human | None = None,
        seed: int = 0,
        period_s: float = 0.001,
        max_force_N: float = 300.0,
        watchdog_periods: int = 50,
        heartbeat_periods: int = 100,
        lockstep_timeout_s: float = 1.0,
        max_catchup: int = 50,
        faults: FaultInjector | None = None,
        phase_lead_s: float | None = 0.3e-3,
        spin_s: float = 0.0,
        sample_frame: cc.SampleFrame = "classic",
        **bus_kwargs: object,
    ) -> None:
        if mode not in ("realtime", "lockstep"):
            raise ValueError(f"mode must be 'realtime' or 'lockstep', got {mode!r}")
        if sample_frame not in cc.SAMPLE_FRAMES:
            raise ValueError(f"sample_frame must be one of {cc.SAMPLE_FRAMES}, got {sample_frame!r}")
        self.sample_frame: cc.SampleFrame = sample_frame
        if watchdog_periods < 1 or heartbeat_periods < 1:
            raise ValueError("watchdog_periods and heartbeat_periods must be >= 1")
        self.mode: Mode = mode
        self.period_s = period_s
        self.sim = sim or HandleSim(human=human, dt=period_s, max_force_N=max_force_N, seed=seed)
        self.watchdog_periods = watchdog_periods
        self.heartbeat_periods = heartbeat_periods
        self.lockstep_timeout_s = lockstep_timeout_s
        self.max_catchup = max_catchup
        self.phase_lead_s = phase_lead_s
        self.spin_s = float(spin_s)
        self.faults = faults if faults is not None else FaultInjector()
        self.on_step: Callable[[FirmwareEmulator], None] | None = None  # called at the end of every period
        self.codec = cc.FrameCodec()
        self._bus_args = {"interface": interface, "channel": channel, **bus_kwargs}
        self.bus: can.BusABC | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()  # guards the state machine between the thread and the accessors
        # device state
        self.state = cc.STATE_INACTIVE
        self.watchdog_tripped = False
        self.cmd_rejected = False  # info bit: a command frame was rejected since the last state frame
        self.saturated = False  # info bit: a measured value was clamped to its frame range
        self.cmd = np.zeros(2)  # last fresh commanded force (N)
        self.applied = np.zeros(2)  # motor force applied over the last period (N)
        self.missed = 0  # periods without a fresh command while ACTIVE
        self._last_counter: int | None = None
        self._req_counter = 0  # counter of the last request answered (echoed in the fault/state frame)
        self._last_cmd_wall = time.monotonic()
        self._sample = Sample()
        self._frozen = Sample()
        self._frozen_for: Stuck | None = None
        self.last_cmd_seq = -1  # device seq at which the last fresh command was taken
        self.alive_seq = -1  # device seq of the last fresh command or enable while ACTIVE (the watchdog's origin)
        self.trip_seq = -1  # device seq at which the watchdog last tripped (trip_seq - alive_seq = watchdog_periods)
        # statistics
        self.periods = 0
        self.commands_rx = 0
        self.commands_rejected = 0
        self.frames_tx = 0
        self.send_errors = 0
        self.overruns = 0  # realtime: stalls longer than max_catchup periods (skipped)
        self.late_periods = 0  # realtime: periods stepped after their deadline + one period

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> FirmwareEmulator:
        """Open the bus, sample period 0, and start the thread."""
        if self._thread is not None:
            raise RuntimeError("emulator already started")
        self.bus = can.Bus(**self._bus_args)
        self.sim.sample(self._sample)
        self._stop.clear()
        target = self._run_realtime if self.mode == "realtime" else self._run_lockstep
        self._thread = threading.Thread(target=target, name=f"firmware-{self._bus_args['channel']}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the bus (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None

    def __enter__(self) -> FirmwareEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def thread(self) -> threading.Thread | None:
        """The emulator's thread while it runs (to place it beside the loop), else None."""
        return self._thread

    @property
    def channel(self) -> Any:
        """The python-can channel the emulator listens on."""
        return self._bus_args["channel"]

    @property
    def seq(self) -> int:
        """Device sample counter of the current period."""
        return self.sim.seq

    @property
    def command_counter(self) -> int | None:
        """The ``Counter`` of the last fresh force command taken (None before the first): the force frame's
        ``CmdCounter``."""
        return self._last_counter

    def set_human(self, human: Human | None) -> None:
        """Attach the simulated human to the handle physics from the next period on."""
        with self._lock:
            self.sim.human = human

    # ---------------------------------------------------------------- threads
    def _run_lockstep(self) -> None:
        bus = self.bus
        assert bus is not None
        while not self._stop.is_set():
            try:
                msg = bus.recv(timeout=0.02)
            except can.CanError:
                continue
            with self._lock:
                if msg is not None and not self.faults.bus_off:
                    if msg.arbitration_id == cc.ID_FORCE_CMD:
                        self._on_command(msg)
                        self._step()
                    else:
                        self._on_frame(msg)
                if self.state == cc.STATE_ACTIVE and time.monotonic() - self._last_cmd_wall > self.lockstep_timeout_s:
                    self._trip()

    def _run_realtime(self) -> None:
        bus = self.bus
        assert bus is not None
        dt = self.period_s
        pending: deque[can.Message] = deque()
        t0 = time.perf_counter()
        wall_offset = time.time() - t0  # python-can timestamps are time.time()
        lead_target = self.phase_lead_s
        spin_s = self.spin_s
        k = 0

        def drain() -> None:
            while True:
                try:
                    msg = bus.recv(timeout=0.0)
                except can.CanError:
                    return
                if msg is None:
                    return
                if msg.arbitration_id in cc.HOST_IDS:  # our own frames come back on udp_multicast: dropped
                    pending.append(msg)

        while not self._stop.is_set():
            k += 1
            deadline = t0 + k * dt
            delay = deadline - _PREDRAIN_S - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
                drain()  # the echoes of this period's frames, off the period boundary's critical path
            delay = deadline - time.perf_counter()
            if delay > 0:
                if delay > spin_s:
                    time.sleep(delay - spin_s)
                while time.perf_counter() < deadline:  # spin_s > 0: a sleep alone wakes up to ~0.1 ms late
                    pass
            else:
                late = int(-delay / dt)
                if late > self.max_catchup:
                    self.overruns += 1
                    k += late  # skip the stalled periods (the device clock keeps running)
                    deadline = t0 + k * dt
                elif late >= 1:
                    self.late_periods += 1
            drain()
            cutoff = deadline + wall_offset
            with self._lock:
                while pending and pending[0].timestamp <= cutoff:
                    msg = pending.popleft()
                    if self.faults.bus_off:
                        continue
                    if msg.arbitration_id == cc.ID_FORCE_CMD:
                        if self._on_command(msg) and lead_target is not None:
                            # phase lock: move the device period so fresh commands arrive lead_target before it
                            t0 -= phase_shift(deadline - (msg.timestamp - wall_offset) - lead_target)
                    else:
                        self._on_frame(msg)
                self._step()

    # ---------------------------------------------------------------- protocol
    def _on_command(self, msg: can.Message) -> bool:
        """Decode a force command; True if it is fresh (valid, counter changed) and was taken."""
        self.commands_rx += 1
        try:
            v = self.codec.decode(cc.ID_FORCE_CMD, msg.data)
        except cc.FrameError:
            self.commands_rejected += 1
            self.cmd_rejected = True
            return False
        counter = int(v["Counter"])
        if counter == self._last_counter:
            return False
        self._last_counter = counter
        self.cmd[0], self.cmd[1] = v["Fx"], v["Fy"]
        self._last_cmd_wall = time.monotonic()
        self.last_cmd_seq = self.sim.seq
        if self.state == cc.STATE_ACTIVE:
            self.alive_seq = self.sim.seq
        return True

    def _on_frame(self, msg: can.Message) -> None:
        if msg.arbitration_id != cc.ID_REQUEST:
            return
        try:
            r = self.codec.decode(cc.ID_REQUEST, msg.data)
        except cc.FrameError:
            self.cmd_rejected = True
            self._send_state()
            return
        req = int(r["Request"])
        self._req_counter = int(r["Counter"])
        if req == cc.REQ_ENABLE and self.state == cc.STATE_INACTIVE:
            self.state = cc.STATE_ACTIVE
            self.missed = 0
            self.alive_seq = self.sim.seq
            self.cmd[:] = 0.0
            self._last_cmd_wall = time.monotonic()
        elif req == cc.REQ_DISABLE and self.state == cc.STATE_ACTIVE:
            self.state = cc.STATE_INACTIVE
            self.cmd[:] = 0.0
        elif req == cc.REQ_RESET and self.state == cc.STATE_ERROR:
            self.state = cc.STATE_INACTIVE
            self.watchdog_tripped = False
            self.cmd[:] = 0.0
            self.missed = 0
        self._send_state()
        if self.mode == "lockstep":
            self._send_status(resend=True)

    def _trip(self) -> None:
        self.state = cc.STATE_ERROR
        self.watchdog_tripped = True
        self.trip_seq = self.sim.seq
        self.cmd[:] = 0.0
        self._send_state()

    def _step(self) -> None:
        """One device period: watchdog, apply force, advance the physics, sample, send."""
        if self.state == cc.STATE_ACTIVE:
            self.missed = self.sim.seq - self.alive_seq  # periods since the last fresh command (or enable)
            if self.missed >= self.watchdog_periods:
                self._trip()
        if self.state == cc.STATE_ACTIVE:
            self.applied[:] = self.cmd
        else:
            self.applied[:] = 0.0
        self.sim.advance(float(self.applied[0]), float(self.applied[1]))
        self.sim.sample(self._sample)
        if not self.faults.bus_off:
            self._send_status()
            if self.faults.heartbeat and self.sim.seq % self.heartbeat_periods == 0:
                self._send_heartbeat()
        self.periods += 1  # last: once it moves, this period's frames are on the bus
        if self.on_step is not None:
            self.on_step(self)

    # ---------------------------------------------------------------- frames
    def _send(self, frame_id: int, data: bytes, fd: bool = False) -> None:
        bus = self.bus
        if bus is None:
            return
        try:
            bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_fd=fd, bitrate_switch=fd))
            self.frames_tx += 1
        except can.CanError:
            self.send_errors += 1

    def _clamp(self, x: float, lo: float, hi: float) -> float:
        if x < lo:
            self.saturated = True
            return lo
        if x > hi:
            self.saturated = True
            return hi
        return x

    def _measured(self) -> Sample:
        """This period's sample, with the stuck-sensor fault applied."""
        s = self._sample
        stuck = self.faults.stuck
        if stuck is None:
            self._frozen_for = None
            return s
        if self._frozen_for != stuck:  # freeze now
            self._frozen_for = stuck
            self._frozen.p[:], self._frozen.v[:], self._frozen.f[:] = s.p, s.v, s.f
        out = self._frozen
        out.t, out.seq = s.t, s.seq
        if stuck == "force":
            out.p[:], out.v[:] = s.p, s.v
        elif stuck == "position":
            out.f[:] = s.f
        return out

    def _send_status(self, resend: bool = False) -> None:
        """This period's sample: the position, velocity and force frames, or the one FD sample frame. ``resend``
        (lockstep answer to a request): the same period again; only a permanent drop applies, counted faults are
        left for the next period. Corrupt and out-of-range faults act on the frame carrying the position."""
        f = self.faults
        if resend:
            if f.drop_periods < 0:
                return
        elif f.take("drop_periods"):
            return
        s = self._measured()
        c = self._clamp
        v = {
            "Px": c(s.p[0], -0.2, 0.2),
            "Py": c(s.p[1], -0.2, 0.2),
            "Vx": c(s.v[0], -4.0, 4.0),
            "Vy": c(s.v[1], -4.0, 4.0),
            "Fx": c(s.f[0], -300.0, 300.0),
            "Fy": c(s.f[1], -300.0, 300.0),
            "Seq": s.seq % cc.SEQ_MOD,
            "State": self.state,
            "Watchdog": int(self.watchdog_tripped),
            "CmdCounter": self._last_counter or 0,  # the command taken at this period's start
        }
        fd = self.sample_frame == "fd"
        pos_id = cc.ID_SAMPLE if fd else cc.ID_POSITION
        if not resend and f.take("range_periods"):
            raw = self.codec.compiled[pos_id].raw(v)
            pos = self.codec.encode_raw(pos_id, raw | {"Px": (1 << 21) - 1})  # Px 0.2097 m > 0.2 m
        else:
            pos = self.codec.encode(pos_id, v)
        if not resend and f.take("corrupt_periods"):
            pos = pos[:-1] + bytes([pos[-1] ^ 0x5A])
        if fd:
            self._send(cc.ID_SAMPLE, pos, fd=True)
            return
        self._send(cc.ID_POSITION, pos)
        self._send(cc.ID_VELOCITY, self.codec.encode(cc.ID_VELOCITY, v))
        self._send(cc.ID_FORCE, self.codec.encode(cc.ID_FORCE, v))

    def _flags(self) -> dict[str, float]:
        return {
            "State": self.state,
            "FaultWatchdog": int(self.watchdog_tripped),
            "FaultCmdRejected": int(self.cmd_rejected),
            "FaultSaturated": int(self.saturated),
        }

    def _send_state(self) -> None:
        if self.faults.bus_off:
            return
        v = self._flags()
        v["Seq"] = self.sim.seq % cc.SEQ_MOD
        v["ReqCounter"] = self._req_counter
        self._send(cc.ID_FAULT, self.codec.encode(cc.ID_FAULT, v))
        self.cmd_rejected = False

    def _send_heartbeat(self) -> None:
        v = self._flags()
        v["Uptime"] = self.sim.seq & 0xFFFFFFFF
        self._send(cc.ID_HEARTBEAT, self.codec.encode(cc.ID_HEARTBEAT, v))
        self.saturated = False
