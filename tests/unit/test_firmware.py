"""The firmware emulator: watchdog (realtime and lockstep), latch and reset, bus-off, device clock."""

from __future__ import annotations

import itertools
import math
import time
import uuid

import can
import numpy as np
import pytest

from experiment.devices import can_config as cc
from experiment.devices.base import Status
from experiment.devices.can_device import CanDevice, DeviceFault
from experiment.devices.firmware import FirmwareEmulator, phase_shift

_counter = itertools.count()


@pytest.fixture
def channel() -> str:
    return f"fw-{next(_counter)}-{uuid.uuid4().hex[:8]}"


def enable(host: can.BusABC, codec: cc.FrameCodec, fw: FirmwareEmulator) -> None:
    """Send one enable request from ``host`` and wait until the firmware is active."""
    host.send(
        can.Message(
            arbitration_id=cc.ID_REQUEST,
            data=codec.encode(cc.ID_REQUEST, {"Request": cc.REQ_ENABLE, "Counter": 1}),
            is_extended_id=False,
        )
    )
    _until(lambda: fw.state == cc.STATE_ACTIVE)


def _until(cond, timeout: float = 3.0) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError("condition not reached in time")
        time.sleep(0.001)


def _drive(dev: CanDevice, seconds: float, fx: float, fy: float) -> None:
    t0 = time.perf_counter()
    k = 0
    while time.perf_counter() - t0 < seconds:
        k += 1
        dev.read()
        dev.command(fx, fy)
        delay = t0 + k * 0.001 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)


def test_realtime_watchdog_trips_after_n_periods_latches_and_resets(channel: str) -> None:
    n = 20
    # a generous watchdog while driving (this VM stalls threads for up to ~30 ms), the short one when silent
    with FirmwareEmulator(channel, mode="realtime", watchdog_periods=500) as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.0008) as dev:
            dev.enable()
            _drive(dev, 0.1, 20.0, -10.0)
            assert fw.state == cc.STATE_ACTIVE and not fw.watchdog_tripped
            np.testing.assert_allclose(fw.applied, [20.0, -10.0])
            fw.watchdog_periods = n
            # the host goes silent
            _until(lambda: fw.watchdog_tripped)
            assert fw.state == cc.STATE_ERROR
            # in device periods, by bus timestamps: exactly n periods without a fresh command
            assert fw.trip_seq - fw.alive_seq == n
            assert fw.alive_seq == fw.last_cmd_seq
            _until(lambda: fw.periods > 0 and np.all(fw.applied == 0.0))
            s = dev.read()
            assert s.status & Status.FAULT and s.status & Status.WATCHDOG and not s.status & Status.ENABLED
            assert dev.device_faults.get("FaultWatchdog") == 1  # the fault frame arrived
            # latched: commands do not clear it, enable is refused
            _drive(dev, 0.05, 20.0, -10.0)
            assert fw.state == cc.STATE_ERROR and np.all(fw.applied == 0.0)
            with pytest.raises(DeviceFault):
                dev.enable()
            # reset clears it (without enabling), enable works again
            dev.reset()
            assert fw.state == cc.STATE_INACTIVE and not fw.watchdog_tripped
            fw.watchdog_periods = 500
            dev.enable()
            _drive(dev, 0.05, 5.0, 5.0)
            assert fw.state == cc.STATE_ACTIVE
            np.testing.assert_allclose(fw.applied, [5.0, 5.0])
            s = dev.read()
            assert s.status & Status.ENABLED and not s.status & (Status.FAULT | Status.WATCHDOG)


def test_repeated_counter_does_not_feed_the_watchdog(channel: str) -> None:
    """A host stuck re-sending the same frame (same rolling counter) is not alive."""
    codec = cc.FrameCodec()
    with FirmwareEmulator(channel, mode="realtime", watchdog_periods=15) as fw:
        with can.Bus(interface="virtual", channel=channel) as host:
            enable(host, codec, fw)
            frame = codec.encode(cc.ID_FORCE_CMD, {"Fx": 8.0, "Fy": 0.0, "Counter": 42})
            t0 = time.perf_counter()
            while not fw.watchdog_tripped and time.perf_counter() - t0 < 2.0:
                host.send(can.Message(arbitration_id=cc.ID_FORCE_CMD, data=frame, is_extended_id=False))
                time.sleep(0.001)
            assert fw.watchdog_tripped and fw.trip_seq - fw.alive_seq == 15
            assert fw.commands_rx >= 2  # frames kept arriving (few under load), yet the watchdog tripped


def test_lockstep_watchdog_counts_rejected_command_frames(channel: str) -> None:
    """In lockstep every command frame is a period; corrupted ones are missed periods."""
    codec = cc.FrameCodec()
    n = 10
    with FirmwareEmulator(channel, mode="lockstep", watchdog_periods=n) as fw:
        with can.Bus(interface="virtual", channel=channel) as host:
            enable(host, codec, fw)
            good = codec.encode(cc.ID_FORCE_CMD, {"Fx": 3.0, "Fy": 0.0, "Counter": 1})
            host.send(can.Message(arbitration_id=cc.ID_FORCE_CMD, data=good, is_extended_id=False))
            _until(lambda: fw.periods == 1)
            np.testing.assert_allclose(fw.applied, [3.0, 0.0])
            bad = good[:-1] + bytes([good[-1] ^ 0xFF])
            for k in range(1, n + 1):
                host.send(can.Message(arbitration_id=cc.ID_FORCE_CMD, data=bad, is_extended_id=False))
                _until(lambda k=k: fw.periods == 1 + k)
                if k < n:
                    assert fw.state == cc.STATE_ACTIVE
                    np.testing.assert_allclose(fw.applied, [3.0, 0.0])  # force held until the trip
            assert fw.state == cc.STATE_ERROR and fw.watchdog_tripped
            np.testing.assert_allclose(fw.applied, [0.0, 0.0])
            assert fw.commands_rejected == n
            # the fault frame went out
            seen = []
            while (m := host.recv(timeout=0.2)) is not None:
                if m.arbitration_id == cc.ID_FAULT:
                    seen.append(codec.decode(cc.ID_FAULT, m.data))
            assert any(v["State"] == cc.STATE_ERROR and v["FaultWatchdog"] == 1 for v in seen)
            assert any(v["FaultCmdRejected"] == 1 for v in seen)


def test_bus_off_device_trips_its_watchdog_and_goes_quiet(channel: str) -> None:
    with FirmwareEmulator(channel, mode="realtime", watchdog_periods=500) as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.0008) as dev:
            dev.enable()
            _drive(dev, 0.05, 15.0, 15.0)
            np.testing.assert_allclose(fw.applied, [15.0, 15.0])
            fw.watchdog_periods = 20
            fw.faults.bus_off = True
            _until(lambda: fw.watchdog_tripped)
            _until(lambda: np.all(fw.applied == 0.0))
            time.sleep(0.01)
            dev.read()  # drain what was in flight
            stale = 0
            for _ in range(20):
                stale += bool(dev.read().status & Status.STALE)
            assert stale == 20 and dev.stats.consecutive_losses >= 20


def test_realtime_device_clock_keeps_wall_time(channel: str) -> None:
    with FirmwareEmulator(channel, mode="realtime") as fw:
        t0 = time.perf_counter()
        s0 = fw.seq
        time.sleep(0.3)
        ds, dt = fw.seq - s0, time.perf_counter() - t0
    # absolute deadlines: the count follows wall time (a stall longer than max_catchup is skipped)
    # never ahead of wall time; behind only by what a starved thread has not caught up yet
    info = (ds, dt, fw.overruns, fw.late_periods)
    assert ds <= dt / 0.001 + 2, info
    assert ds >= 0.7 * dt / 0.001 - 50 * fw.overruns, info


def slip_recovery(shift, periods: int = 400, slip_at: int = 100) -> tuple[float, int]:
    """A model of the host's and the device's timing (ms; host tick k at time k): the device's boundary j at
    ``j + phase`` sends sample j, in 0.05 ms at the host; the host reads the next sample it has not read, waiting
    until it is there, and its command arrives 0.15 ms after the read; the device takes a command at its first
    boundary after it and moves its phase by ``shift(error)`` (s), the error against a 0.3 ms lead. At
    ``slip_at`` the host's tick starts 0.7 ms late and reads the newest sample there is: the next period's (a slip).
    Returns the phase before the slip (ms) and the number of later ticks that waited more than 0.1 ms."""
    phase, nxt, waited, before = 0.0, 0, 0, 0.0
    for k in range(periods):
        start = k + (0.7 if k == slip_at else 0.0)
        if k == slip_at:
            before = phase
            nxt = max(nxt, math.floor(start - 0.05 - phase))  # the newest sample already there
        read = max(start, nxt + phase + 0.05)
        waited += k > slip_at and read - start > 0.1
        nxt += 1
        arrive = read + 0.15
        boundary = math.ceil(arrive - phase) + phase
        phase -= shift((boundary - arrive - 0.3) * 1e-3) * 1e3
    return before, waited


def test_realtime_phase_lock_recovers_from_a_slip_in_tens_of_periods() -> None:
    """The device period locks to the host's commands (fresh ones arrive ``phase_lead_s`` before its boundary), so the
    host's tick finds the period's sample already there. A tick delayed past the next boundary takes the next
    period's sample early (a slip, as a tick delayed on a loaded VM does), and every tick after it waits in
    ``read()`` until the lock has moved the boundary back by about half a period. With the lock's law
    (:func:`phase_shift`) that takes ~10 periods; with the earlier 5 us step ~110, which was the tick body's p99 in
    30 s ``phri bench loop`` runs (docs/can-bus.md)."""
    before, waited = slip_recovery(phase_shift)
    assert -0.7 < before < -0.5  # locked: the sample ~0.55 ms before the host's tick
    assert 5 <= waited <= 15, waited
    _, waited_old = slip_recovery(lambda e: max(-5e-6, min(5e-6, 0.05 * e)))
    assert waited_old > 80, waited_old


def test_emulator_rejects_bad_configuration() -> None:
    with pytest.raises(ValueError):
        FirmwareEmulator("x", mode="fast")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        FirmwareEmulator("x", watchdog_periods=0)
