"""The ``can`` backend: the 2-DOF handle over CAN with python-can, frames from ``phri.dbc`` (see docs/can-bus.md).

Configuration is python-can's: ``CanDevice(interface=..., channel=..., bitrate=..., **kw)`` passes only what is
given to ``can.Bus(...)``, so python-can resolves the rest (arguments, then the environment ``CAN_INTERFACE``,
``CAN_CHANNEL``, ``CAN_BITRATE``, then its config file ``~/can.conf``); a lab switches from ``virtual`` to
``socketcan``/``pcan``/``kvaser`` without code changes. ``bus=`` hands in a ready bus instead (e.g. a
:class:`experiment.devices.firmware.FaultyBus`); it is then not shut down by ``close()``.

Per period the device sends a position, a velocity and a force frame carrying the same 12-bit ``Seq`` (classic
CAN), or the same signals in one CAN FD frame ``PHRI_Sample`` (a complete set by itself; the bus must be opened
for CAN FD, e.g. ``fd: true`` on socketcan/PCAN); both forms are taken without configuration. ``read()``
publishes the newest *complete* set. It waits at most ``read_timeout_s`` (s) for one and never raises
because of the bus or a bad frame:

- nothing new in time -> the last sample again with ``Status.STALE``; ``stats.consecutive_losses`` counts the
  periods in a row (libfranka's rule), ``stats.lost_total`` all of them;
- a frame failing its length, checksum or range check -> dropped, ``Status.RANGE``, ``stats.range_errors``;
- ``can.CanError`` on receive (or on a send since the last read) -> ``Status.BUS_ERROR``, ``stats.bus_errors``;
- no heartbeat for ``heartbeat_timeout_periods`` device periods -> ``Status.FAULT`` (``stats.heartbeat_losses``);
- a new sample whose force frame's ``CmdCounter`` is not the Counter of the last command sent -> ``Status.CMD_LATE``
  (``stats.commands_late``): that command arrived after the device's period boundary, so the device held the one
  before for this period (the trace's ``cmd`` of the previous tick is not what the motor applied). Reported, not a
  fault: the device watchdog and the lost-frame rule bound what a late host can do.

``ENABLED``/``FAULT``/``WATCHDOG`` come from the device state in the frames. ``command(fx, fy)`` refuses an
out-of-range or non-finite force with :class:`~experiment.devices.can_config.FrameRangeError` (a ``ValueError``)
before anything is sent -- the safety limiter clips first, so this is a programming error, never bus noise.
"""

from __future__ import annotations

import select
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from experiment.devices import can_config as cc
from experiment.devices.base import (
    ST_BUS_ERROR,
    ST_CMD_LATE,
    ST_ENABLED,
    ST_FAULT,
    ST_HEARTBEAT,
    ST_RANGE,
    ST_STALE,
    ST_WATCHDOG,
    Device,
    DeviceSpec,
    DeviceState,
    Sample,
)
from experiment.errors import UserError

_HALF = cc.SEQ_MOD // 2
_POS, _VEL, _FRC = 1, 2, 4
_MASK = {cc.ID_POSITION: _POS, cc.ID_VELOCITY: _VEL, cc.ID_FORCE: _FRC}


EMULATED_INTERFACES = ("virtual", "udp_multicast")  # python-can interfaces on which the platform emulates the device
# buses whose receive is one datagram per call on a socket of their own (``fileno()``), nothing buffered in Python:
# for them "is anything queued?" is a poll(2) of that socket (~2 us) instead of an empty ``recv(0)`` (~6-15 us)
_POLLABLE = ("UdpMulticastBus", "SocketcanBus")
_PUMP_MAX = 256  # frames taken by one _pump at most


def resolve_bus_config(given: dict[str, Any] | None = None, config_file: str | Path | None = None) -> dict[str, Any]:
    """The bus configuration as python-can resolves it (``can.util.load_config``): the keywords ``given``
    (protocol ``device.can`` with the ``phri run --can-*`` overrides on top), then the environment
    ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE``, then the config file (``config_file``, else python-can's
    defaults ``~/can.conf``, ``~/.canrc``, ``/etc/can.conf``). Interface-specific keywords pass through.
    UserError (one line) for a missing config file, an unknown interface or no interface at all."""
    if config_file is not None and not Path(config_file).is_file():
        raise UserError(f"{config_file}: --can-config: no such file")
    given = dict(given or {})
    try:
        cfg = dict(can.util.load_config(path=config_file, config=given))
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError) as exc:
        named = (
            given.get("interface")
            or can.util.load_environment_config().get("interface")
            or can.util.load_file_config(config_file).get("interface")
        )
        if named:
            raise UserError(f"CAN configuration: {' '.join(str(exc).split())}") from None
        cfg = {}
    if not cfg.get("interface"):
        raise UserError(
            "CAN interface not configured: give --can-interface, CAN_INTERFACE, device.can.interface or a [default] "
            "section in can.conf (docs/can-bus.md)"
        )
    return cfg


def open_bus(kw: dict[str, Any]) -> can.BusABC:
    """``can.Bus(**kw)``; a bus that cannot be opened is a UserError of one line naming interface and channel."""
    try:
        return can.Bus(**kw)
    except (can.CanError, ValueError, OSError, ImportError, TypeError) as exc:
        shown = ", ".join(f"{k}={v!r}" for k, v in kw.items() if k not in ("interface", "channel"))
        detail = " ".join(str(exc).split()) or type(exc).__name__  # one line
        raise UserError(
            f"CAN bus interface {kw.get('interface', '(python-can default)')!r} channel "
            f"{kw.get('channel', '(python-can default)')!r}{' (' + shown + ')' if shown else ''} cannot be "
            f"opened: {detail}"
        ) from None


class DeviceFault(RuntimeError):
    """The device did not confirm a request (enable, reset) in time, or refused it (latched fault)."""


@dataclass
class LinkStats:
    """Counters of the CAN link, as seen by the host."""

    reads: int = 0
    consecutive_losses: int = 0  # reads in a row without a new complete sample
    max_consecutive_losses: int = 0
    lost_total: int = 0  # STALE reads
    seq_gaps: int = 0  # device periods skipped between two published samples (host slower than the device)
    range_errors: int = 0  # frames rejected (length, checksum, range)
    bus_errors: int = 0  # can.CanError on send or receive
    heartbeat_losses: int = 0  # onsets of heartbeat loss
    commands_late: int = 0  # new samples the device produced without our last command (CMD_LATE reads)
    frames_rx: int = 0
    frames_tx: int = 0


class CanDevice(Device):
    """The handle over CAN. ``read_timeout_s`` (s): longest wait in ``read()``; ``enable_timeout_s`` (s): longest
    wait for the device to confirm a request; ``heartbeat_timeout_periods``: device periods without a heartbeat
    before the link is declared faulty (250: two and a half of the device's 100-period heartbeats, one lost
    heartbeat frame is tolerated)."""

    def __init__(
        self,
        interface: str | None = None,
        channel: str | int | None = None,
        bitrate: int | None = None,
        *,
        bus: can.BusABC | None = None,
        spec: DeviceSpec | None = None,
        read_timeout_s: float = 0.0005,
        enable_timeout_s: float = 0.2,
        heartbeat_timeout_periods: int = 250,
        **bus_kwargs: object,
    ) -> None:
        if not read_timeout_s >= 0:
            raise ValueError(f"read_timeout_s must be >= 0 s, got {read_timeout_s}")
        self.spec = spec or DeviceSpec(name="can")
        self.read_timeout_s = float(read_timeout_s)
        self.enable_timeout_s = float(enable_timeout_s)
        self.heartbeat_timeout_periods = int(heartbeat_timeout_periods)
        given = {"interface": interface, "channel": channel, "bitrate": bitrate}
        self._bus_args = {k: v for k, v in given.items() if v is not None} | bus_kwargs
        self._own_bus = bus is None
        self.bus: can.BusABC | None = bus
        self.codec = cc.FrameCodec()
        self.stats = LinkStats()
        self._sample = Sample()
        self._counter = 0
        self._req_counter = 0
        self._pending = 0  # Status flags raised outside read() (a send's bus error, after_tick), for the next read
        self._queued: select.poll | None = None  # poll of the bus's socket where that answers "anything queued?"
        self._opened = False
        # device state as last reported (any frame carrying it, in arrival order)
        self.device_state = cc.STATE_INACTIVE
        self.device_watchdog = False
        self.device_faults: dict[str, float] = {}
        self._answered = -1  # ReqCounter of the last fault/state frame
        # sample assembly: the newest partial set and the newest complete set
        self._asm_seq = -1
        self._asm_mask = 0
        self._asm = np.zeros(6)  # px py vx vy fx fy
        self._asm_state = (0, 0)
        self._asm_cmd = 0  # CmdCounter of the force frame of the newest partial set
        self._ready_seq = -1
        self._ready = np.zeros(6)
        self._ready_cmd = 0  # CmdCounter of the newest complete set: the command the device took for that sample
        self._sent: int | None = None  # Counter of the last force command sent (None before the first)
        self._pub_seq = -1
        self._hb_seq = -1  # device seq of the last heartbeat
        self._hb_lost = False
        self._hb_grace = False  # drain(): the next sample published restarts the heartbeat timeout

    # ---------------------------------------------------------------- lifecycle
    @property
    def state(self) -> DeviceState:
        """From the device's own last reported state (ACTIVE, ERROR, else INACTIVE) while open."""
        if not self._opened:
            return DeviceState.UNCONFIGURED
        if self.device_state == cc.STATE_ERROR or self._hb_lost:
            return DeviceState.ERROR
        return DeviceState.ACTIVE if self.device_state == cc.STATE_ACTIVE else DeviceState.INACTIVE

    def drain(self, max_s: float = 5.0) -> None:
        """Take every frame queued (for at most ``max_s`` s), then read a fresh sample: of the samples only the
        newest counts, but a heartbeat or a state frame among them is the device's word on its state. The host
        drains when it starts listening again (a condition's start, the idle ticks between conditions): the periods
        it did not listen do not count as the device's silence, so the heartbeat timeout restarts at the sample this
        read publishes (a socket that overflowed while nobody read it has lost the newest heartbeats, not the
        device)."""
        if self.bus is None:
            return
        end = time.monotonic() + max_s
        try:
            while time.monotonic() < end:
                n = self.stats.frames_rx
                self._pending |= self._pump(0.0)
                if self.stats.frames_rx - n < _PUMP_MAX:
                    break
            self._hb_grace = True
            self.read()
        except Exception:  # noqa: BLE001 - a bus failure here is seen again by the supervisor when ticking
            return

    def open(self) -> None:
        """Open the bus (python-can configuration resolution) and ask the device for its state."""
        if self._opened:
            return
        if self.bus is None:
            self.bus = open_bus(self._bus_args)
        if type(self.bus).__name__ in _POLLABLE:
            self._queued = select.poll()
            self._queued.register(self.bus.fileno(), select.POLLIN)
        self._opened = True
        self._request(cc.REQ_NOP)

    def enable(self) -> None:
        """Ask the device to enable; raises DeviceFault unless it confirms ACTIVE within ``enable_timeout_s``."""
        self._require_open()
        state = self._request_confirmed(cc.REQ_ENABLE)
        if state != cc.STATE_ACTIVE:
            raise DeviceFault(f"CAN device did not enable (state {self._state_name(state)}); reset() a latched fault")

    def disable(self) -> None:
        """Zero force, then the disable request; never raises, safe to call repeatedly (also before open)."""
        if not self._opened or self.bus is None:
            return
        self._send_command(0.0, 0.0)
        self._request(cc.REQ_DISABLE)

    def close(self) -> None:
        """Shut down the bus if this device opened it (idempotent)."""
        if self.bus is not None and self._own_bus:
            self.bus.shutdown()
            self.bus = None
        self._queued = None
        self._opened = False

    def reset(self) -> None:
        """Clear a latched device fault (does not enable); raises DeviceFault if the device does not answer."""
        self._require_open()
        state = self._request_confirmed(cc.REQ_RESET)
        if state == cc.STATE_ERROR:
            raise DeviceFault("CAN device stayed in ERROR after reset")
        self._hb_lost = False
        self._hb_seq = self._pub_seq
        self.stats.consecutive_losses = 0

    # ---------------------------------------------------------------- per tick
    def command(self, fx: float, fy: float) -> None:
        """Send the motor force (N) for the next period; FrameRangeError if outside the DBC's +-300 N."""
        self._require_open()
        self._send_command(fx, fy)

    def read(self) -> Sample:
        """The newest complete sample, waiting at most ``read_timeout_s``; see the module doc for the flags."""
        self._require_open()
        st = self.stats
        st.reads += 1
        flags = 0
        if self._pending:
            flags |= self._pending
            self._pending = 0
        deadline = time.perf_counter() + self.read_timeout_s
        flags |= self._pump(0.0, until_ready=False)  # drain what is queued (newest wins)
        wait0 = time.perf_counter_ns()
        while self._ready_seq <= self._pub_seq and not flags & ST_BUS_ERROR:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            flags |= self._pump(remaining, until_ready=True)
        self.wait_ns = time.perf_counter_ns() - wait0
        s = self._sample
        if self._ready_seq > self._pub_seq:
            if self._pub_seq >= 0 and self._ready_seq > self._pub_seq + 1:
                st.seq_gaps += self._ready_seq - self._pub_seq - 1
            self._pub_seq = self._ready_seq
            r = self._ready
            s.p[0], s.p[1], s.v[0], s.v[1], s.f[0], s.f[1] = r
            s.seq = self._ready_seq
            s.t = self._ready_seq * self.spec.period_s
            st.consecutive_losses = 0
            if self._sent is not None and self._ready_cmd != self._sent:
                flags |= ST_CMD_LATE  # produced without our last command: it missed the period boundary
                st.commands_late += 1
            if self._hb_seq < 0 or self._hb_grace:
                self._hb_seq = max(self._hb_seq, self._pub_seq)  # grace from the first sample (after a drain) on
                self._hb_grace = False
        else:
            flags |= ST_STALE
            st.lost_total += 1
            st.consecutive_losses += 1
            st.max_consecutive_losses = max(st.max_consecutive_losses, st.consecutive_losses)
        if self._hb_seq >= 0 and self._pub_seq - self._hb_seq > self.heartbeat_timeout_periods:
            if not self._hb_lost:
                st.heartbeat_losses += 1
            self._hb_lost = True
        if self.device_state == cc.STATE_ACTIVE:
            flags |= ST_ENABLED
        if self.device_state == cc.STATE_ERROR or self._hb_lost:
            flags |= ST_FAULT
        if self._hb_lost:
            flags |= ST_HEARTBEAT
        if self.device_watchdog:
            flags |= ST_WATCHDOG
        s.status = flags
        return s

    def after_tick(self) -> None:
        """Take the frames queued since the read (the echo of the command just sent on ``udp_multicast``, a
        heartbeat, a state frame), so the next ``read()`` finds only the period's sample; their RANGE/BUS_ERROR
        flags go to that read."""
        if self._opened and self.bus is not None:
            self._pending |= self._pump(0.0)

    def commands_late(self) -> int:
        return self.stats.commands_late

    @property
    def heartbeat_ok(self) -> bool:
        return not self._hb_lost

    # ---------------------------------------------------------------- internals
    def _require_open(self) -> None:
        if not self._opened or self.bus is None:
            raise RuntimeError("open() the CAN device first")

    @staticmethod
    def _state_name(state: int) -> str:
        return {cc.STATE_INACTIVE: "INACTIVE", cc.STATE_ACTIVE: "ACTIVE", cc.STATE_ERROR: "ERROR"}.get(state, "none")

    @property
    def command_counter(self) -> int | None:
        """The ``Counter`` of the last force command sent (None before the first)."""
        return self._sent

    def _send_command(self, fx: float, fy: float) -> None:
        """Encode (FrameRangeError before anything is sent) and send a force command with the next Counter; a sent
        one is what the next sample's ``CmdCounter`` should echo."""
        self._counter = (self._counter + 1) & 0xFF
        values = {"Fx": float(fx), "Fy": float(fy), "Counter": self._counter}
        if self._send(cc.ID_FORCE_CMD, self.codec.encode(cc.ID_FORCE_CMD, values)):
            self._sent = self._counter

    def _send(self, frame_id: int, data: bytes) -> bool:
        bus = self.bus
        if bus is None:
            return False
        try:
            bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
        except can.CanError:
            self.stats.bus_errors += 1
            self._pending |= ST_BUS_ERROR
            return False
        self.stats.frames_tx += 1
        return True

    def _request(self, req: int) -> bool:
        self._req_counter = (self._req_counter + 1) & 0xFF
        data = self.codec.encode(cc.ID_REQUEST, {"Request": req, "Counter": self._req_counter})
        return self._send(cc.ID_REQUEST, data)

    def _request_confirmed(self, req: int) -> int:
        """Send a request and return the state of the device's answer (DeviceFault if none in time)."""
        if not self._request(req):
            raise DeviceFault("CAN bus error while sending a request to the device")
        deadline = time.perf_counter() + self.enable_timeout_s
        while self._answered != self._req_counter:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                raise DeviceFault(f"CAN device did not answer within {self.enable_timeout_s:g} s")
            if self._pump(remaining, until_answer=True) & ST_BUS_ERROR:
                raise DeviceFault("CAN bus error while waiting for the device")
        return self.device_state

    def _pump(self, timeout: float, until_ready: bool = False, until_answer: bool = False) -> int:
        """Process received frames; with timeout 0 drain what is queued, else wait up to ``timeout`` (s) and
        return once a newer complete sample (``until_ready``) or the answer to the last request (``until_answer``)
        is in.
        Returns the Status flags raised while doing so (RANGE, BUS_ERROR)."""
        bus = self.bus
        flags = 0
        deadline = time.perf_counter() + timeout
        queued = self._queued
        for _ in range(_PUMP_MAX):  # bounded: never spin on a flooding bus
            remaining = max(deadline - time.perf_counter(), 0.0)
            if remaining == 0.0 and queued is not None and not queued.poll(0):
                break  # nothing queued: done without python-can's empty receive
            try:
                msg = bus.recv(timeout=remaining)
            except can.CanError:
                self.stats.bus_errors += 1
                return flags | ST_BUS_ERROR
            if msg is None:
                break
            self.stats.frames_rx += 1
            if not self._on_frame(msg):
                self.stats.range_errors += 1
                flags |= ST_RANGE
            if until_ready and self._ready_seq > self._pub_seq:
                break
            if until_answer and self._answered == self._req_counter:
                break
        return flags

    def _unroll(self, raw: int) -> int | None:
        """Full device seq of a 12-bit Seq, or None if older than the newest one seen."""
        ref = max(self._asm_seq, self._pub_seq)
        if ref < 0:
            return raw
        delta = (raw - ref) % cc.SEQ_MOD
        if delta == 0:
            return ref
        if delta >= _HALF:
            return None
        return ref + delta

    def _at_seq(self, raw: int) -> int | None:
        """The full seq of a sample frame's 12-bit Seq (None: older than the newest seen, ignore the frame); a newer
        one starts a new (partial) set."""
        seq = self._unroll(raw)
        if seq is not None and seq > self._asm_seq:
            self._asm_seq, self._asm_mask = seq, 0
        return seq

    def _on_frame(self, msg: can.Message) -> bool:
        """Take one frame into the state; False if it was rejected (bad length, checksum, range)."""
        fid = msg.arbitration_id
        if fid in cc.HOST_IDS or msg.is_error_frame or msg.is_remote_frame or fid not in self.codec.by_id:
            return True  # sent by the host (echoed) or not ours: ignore
        try:
            v = self.codec.decode(fid, msg.data)
        except cc.FrameError:
            return False
        if fid == cc.ID_SAMPLE:
            seq = self._at_seq(int(v["Seq"]))
            if seq is None:
                return True
            self.device_state, self.device_watchdog = int(v["State"]), bool(v["Watchdog"])
            if seq > self._ready_seq:  # a complete set by itself
                r = self._ready
                r[0], r[1], r[2], r[3], r[4], r[5] = v["Px"], v["Py"], v["Vx"], v["Vy"], v["Fx"], v["Fy"]
                self._ready_seq = seq
                self._ready_cmd = int(v["CmdCounter"])
        elif fid in _MASK:
            seq = self._at_seq(int(v["Seq"]))
            if seq is None:
                return True
            a = self._asm
            if fid == cc.ID_POSITION:
                a[0], a[1] = v["Px"], v["Py"]
            elif fid == cc.ID_VELOCITY:
                a[2], a[3] = v["Vx"], v["Vy"]
            else:
                a[4], a[5] = v["Fx"], v["Fy"]
                self._asm_state = (int(v["State"]), int(v["Watchdog"]))
                self._asm_cmd = int(v["CmdCounter"])
                self.device_state, self.device_watchdog = self._asm_state[0], bool(self._asm_state[1])
            self._asm_mask |= _MASK[fid]
            if self._asm_mask == _POS | _VEL | _FRC and seq > self._ready_seq:
                self._ready_seq = seq
                self._ready[:] = a
                self._ready_cmd = self._asm_cmd
        elif fid in (cc.ID_FAULT, cc.ID_HEARTBEAT):
            self.device_state = int(v["State"])
            self.device_watchdog = bool(v["FaultWatchdog"])
            self.device_faults = v
            if fid == cc.ID_FAULT:
                self._answered = int(v["ReqCounter"])
            else:
                up = int(v["Uptime"])
                ref = max(self._asm_seq, self._pub_seq)
                if ref >= 0 and up - ref >= _HALF:  # lost track of the 12-bit Seq: re-base on the full counter
                    self._asm_seq, self._asm_mask = up - 1, 0
                self._hb_seq = up
                self._hb_lost = False
        return True
