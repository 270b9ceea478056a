"""CanDevice end to end against the firmware emulator on python-can's virtual bus (lockstep unless stated)."""

from __future__ import annotations

import itertools
import statistics
import time
import uuid

import can
import numpy as np
import pytest

from experiment.devices import can_config as cc
from experiment.devices.base import Status
from experiment.devices.can_device import CanDevice, DeviceFault
from experiment.devices.firmware import FaultyBus, FirmwareEmulator
from experiment.devices.sim import SimDevice
from experiment.errors import UserError
from experiment.rt.realtime import rt_section

_counter = itertools.count()


@pytest.fixture
def channel() -> str:
    return f"candev-{next(_counter)}-{uuid.uuid4().hex[:8]}"


@pytest.fixture(params=cc.SAMPLE_FRAMES)
def sample_frame(request: pytest.FixtureRequest) -> str:
    """The device's sample as three classic CAN frames or one CAN FD frame: the host takes either the same way."""
    return request.param


class SpringHuman:
    """A human pulling the handle towards (0.05, -0.03) m with 200 N/m and 10 N s/m (test double of a person)."""

    def force(self, t: float, p: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
        out[0] = 200.0 * (0.05 - p[0]) - 10.0 * v[0]
        out[1] = 200.0 * (-0.03 - p[1]) - 10.0 * v[1] + 2.0 * np.sin(6.0 * t)


def _wait_periods(fw: FirmwareEmulator, n: int, timeout: float = 5.0) -> None:
    end = time.monotonic() + timeout
    while fw.periods < n:
        if time.monotonic() > end:
            raise AssertionError(f"emulator did not reach {n} periods (at {fw.periods})")
        time.sleep(0.0002)


def _step(dev: CanDevice, fw: FirmwareEmulator, fx: float = 0.0, fy: float = 0.0):
    """Command one period, wait until the lockstep emulator has answered, then read (no timing luck involved)."""
    n = fw.periods
    dev.command(fx, fy)
    _wait_periods(fw, n + 1)
    return dev.read()


def test_lockstep_closed_loop_matches_sim_device(channel: str, sample_frame: str) -> None:
    """Same seed, same commands: the CAN path reproduces the sim device to the DBC's quantisation."""
    seed, n = 11, 1500
    sim = SimDevice(human=SpringHuman(), seed=seed)
    cmds = np.zeros((n, 2))
    ref = np.zeros((n, 7))
    with sim:
        sim.enable()
        for k in range(n):
            s = sim.read()
            ref[k] = (s.t, *s.p, *s.v, *s.f)
            # a PD controller holding the centre, on the measured state, quantised to the DBC's 0.01 N
            u = -300.0 * s.p - 20.0 * s.v
            cmds[k] = np.round(np.clip(u, -300, 300), 2)
            sim.command(*cmds[k])
        sim_state = sim.sim.state()
    got = np.zeros((n, 7))
    seqs = np.zeros(n, dtype=int)
    flags = np.zeros(n, dtype=int)
    with FirmwareEmulator(channel, mode="lockstep", sample_frame=sample_frame, human=SpringHuman(), seed=seed) as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.5) as dev:
            dev.enable()
            for k in range(n):
                s = dev.read()
                got[k] = (s.t, *s.p, *s.v, *s.f)
                seqs[k], flags[k] = s.seq, s.status
                dev.command(*cmds[k])
            assert dev.stats.lost_total == 0 and dev.stats.range_errors == 0
            _wait_periods(fw, n)
            can_state = fw.sim.state()  # before disable() on exit steps it once more
    assert np.all(flags == Status.ENABLED)
    assert np.array_equal(seqs, np.arange(n))
    np.testing.assert_allclose(got[:, 0], ref[:, 0], atol=1e-12)
    assert np.abs(got[:, 1:3] - ref[:, 1:3]).max() <= 0.5e-7 + 1e-12  # position: 1e-7 m steps
    assert np.abs(got[:, 3:5] - ref[:, 3:5]).max() <= 1.0e-6 + 1e-12  # velocity: 2e-6 m/s steps
    assert np.abs(got[:, 5:7] - ref[:, 5:7]).max() <= 0.005 + 1e-9  # force: 0.01 N steps
    # the physics underneath is the same trajectory (commands were exact multiples of the command LSB)
    np.testing.assert_allclose(can_state[0], sim_state[0], atol=1e-12)
    np.testing.assert_allclose(can_state[1], sim_state[1], atol=1e-12)
    assert np.abs(ref[:, 1:3]).max() > 1e-3  # the trajectory actually moved


def test_out_of_range_command_never_reaches_the_bus(channel: str) -> None:
    with FirmwareEmulator(channel, mode="lockstep") as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.5) as dev:
            dev.enable()
            _step(dev, fw, 1.0, 1.0)
            rx, tx = fw.commands_rx, dev.stats.frames_tx
            for bad in ((300.02, 0.0), (0.0, -301.0), (float("nan"), 0.0), (0.0, float("inf"))):
                with pytest.raises(cc.FrameRangeError):
                    dev.command(*bad)
            time.sleep(0.05)
            assert fw.commands_rx == rx and dev.stats.frames_tx == tx
            s = _step(dev, fw, 300.0, -300.0)  # the limits themselves are fine
            assert not s.status & Status.STALE
            np.testing.assert_allclose(fw.applied, [300.0, -300.0])


def test_disable_sends_zero_force_and_disable_and_is_idempotent(channel: str) -> None:
    with FirmwareEmulator(channel, mode="lockstep") as fw:
        dev = CanDevice(interface="virtual", channel=channel, read_timeout_s=0.5)
        dev.disable()  # before open: no-op
        dev.open()
        dev.enable()
        assert fw.state == cc.STATE_ACTIVE
        _step(dev, fw, 12.0, -7.0)
        np.testing.assert_allclose(fw.applied, [12.0, -7.0])
        n = fw.periods
        dev.disable()
        _wait_periods(fw, n + 1)  # the zero-force command stepped the device once, with zero force
        end = time.monotonic() + 2
        while fw.state != cc.STATE_INACTIVE and time.monotonic() < end:
            time.sleep(0.001)
        assert fw.state == cc.STATE_INACTIVE
        np.testing.assert_allclose(fw.applied, [0.0, 0.0])
        np.testing.assert_allclose(fw.cmd, [0.0, 0.0])
        dev.disable()
        dev.disable()
        s = _step(dev, fw, 50.0, 50.0)  # commands while disabled are not applied
        assert not s.status & Status.ENABLED
        np.testing.assert_allclose(fw.applied, [0.0, 0.0])
        dev.close()
        dev.disable()  # after close: no-op
        dev.close()


def test_dropped_frames_give_stale_with_consecutive_loss_count(channel: str, sample_frame: str) -> None:
    with FirmwareEmulator(channel, mode="lockstep", sample_frame=sample_frame) as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.002) as dev:
            dev.enable()
            for _ in range(3):
                s = _step(dev, fw)
            assert not s.status & Status.STALE
            last_seq, last_p = s.seq, s.p.copy()
            # single drop
            fw.faults.drop(1)
            s = _step(dev, fw)
            assert s.status & Status.STALE and dev.stats.consecutive_losses == 1
            assert s.seq == last_seq and np.array_equal(s.p, last_p)  # the last sample, repeated
            s = _step(dev, fw)
            assert not s.status & Status.STALE and dev.stats.consecutive_losses == 0
            assert s.seq == last_seq + 2 and dev.stats.seq_gaps == 1
            # burst of 5
            fw.faults.drop(5)
            counts = []
            for _ in range(6):
                s = _step(dev, fw)
                counts.append(dev.stats.consecutive_losses)
            assert counts == [1, 2, 3, 4, 5, 0]
            assert dev.stats.max_consecutive_losses == 5
            # permanent
            fw.faults.drop(-1)
            for k in range(1, 31):
                s = _step(dev, fw)
                assert s.status & Status.STALE and dev.stats.consecutive_losses == k
            fw.faults.clear()
            s = _step(dev, fw)
            assert not s.status & Status.STALE and dev.stats.consecutive_losses == 0
            assert dev.stats.lost_total == 1 + 5 + 30
            assert dev.stats.range_errors == 0


def test_a_sample_made_without_the_last_command_is_flagged_cmd_late(channel: str) -> None:
    """The test plays the device: a status set whose CmdCounter is not the Counter of the host's last command
    (it came after the period boundary, the device held the one before) reads as CMD_LATE and is counted; the
    lockstep emulator echoes every command (the closed-loop test above sees ENABLED only)."""
    codec = cc.FrameCodec()

    def period(bus: can.BusABC, seq: int, cmd_counter: int) -> None:
        frames = {
            cc.ID_POSITION: {"Px": 0.001 * seq, "Py": 0.0, "Seq": seq},
            cc.ID_VELOCITY: {"Vx": 0.0, "Vy": 0.0, "Seq": seq},
            cc.ID_FORCE: {"Fx": 0.0, "Fy": 0.0, "Seq": seq, "State": cc.STATE_ACTIVE, "Watchdog": 0,
                          "CmdCounter": cmd_counter},
        }  # fmt: skip
        for fid, values in frames.items():
            bus.send(can.Message(arbitration_id=fid, data=codec.encode(fid, values), is_extended_id=False))

    with can.Bus(interface="virtual", channel=channel) as device_bus:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.05) as dev:
            period(device_bus, 0, 0)
            s = dev.read()  # nothing sent yet: nothing to be late
            assert s.status == Status.ENABLED and dev.commands_late() == 0
            dev.command(1.0, 0.0)  # Counter 1
            period(device_bus, 1, 1)  # taken in time
            assert dev.read().status == Status.ENABLED
            dev.command(2.0, 0.0)  # Counter 2, after the device's boundary
            period(device_bus, 2, 1)  # the device held command 1 for this period
            s = dev.read()
            assert s.status == Status.ENABLED | Status.CMD_LATE and s.seq == 2
            assert dev.stats.commands_late == 1 and dev.commands_late() == 1
            s = dev.read()  # no new sample: stale, and no judgement on the command
            assert s.status & Status.STALE and not s.status & Status.CMD_LATE
            period(device_bus, 3, 2)  # command 2 applied one period late; nothing newer was sent
            assert dev.read().status == Status.ENABLED and dev.commands_late() == 1


def test_corrupted_and_out_of_range_frames_give_range(channel: str, sample_frame: str) -> None:
    with FirmwareEmulator(channel, mode="lockstep", sample_frame=sample_frame) as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.002) as dev:
            dev.enable()
            s = _step(dev, fw)
            assert s.status == Status.ENABLED
            fw.faults.corrupt(1)
            s = _step(dev, fw)
            assert s.status & Status.RANGE and s.status & Status.STALE  # incomplete set: not published
            assert dev.stats.range_errors == 1
            s = _step(dev, fw)
            assert s.status == Status.ENABLED
            fw.faults.out_of_range(3)
            for _ in range(3):
                s = _step(dev, fw)
                assert s.status & Status.RANGE
                assert abs(s.p[0]) <= 0.2  # the bad value never reaches the sample
            assert dev.stats.range_errors == 4
            s = _step(dev, fw)
            assert s.status == Status.ENABLED


def test_stuck_sensor_repeats_the_frozen_value(channel: str, sample_frame: str) -> None:
    with FirmwareEmulator(channel, mode="lockstep", sample_frame=sample_frame, human=SpringHuman(), seed=2) as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.5) as dev:
            dev.enable()
            for _ in range(5):
                _step(dev, fw)
            fw.faults.stuck = "force"
            frozen = _step(dev, fw).f.copy()
            seqs, ps = [], []
            for _ in range(20):
                s = _step(dev, fw)
                assert np.array_equal(s.f, frozen) and not s.status & Status.STALE
                seqs.append(s.seq)
                ps.append(s.p[0])
            assert seqs == list(range(seqs[0], seqs[0] + 20))  # fresh frames, frozen value
            assert len(set(ps)) > 1  # position still live
            fw.faults.stuck = None
            assert not np.array_equal(_step(dev, fw).f, frozen)


def test_drain_restarts_the_heartbeat_timeout_and_a_loss_after_it_is_still_a_fault(
    channel: str, sample_frame: str
) -> None:
    # defaults: a heartbeat every 100 periods, lost after 250
    with FirmwareEmulator(channel, mode="lockstep", sample_frame=sample_frame) as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.5) as dev:
            dev.enable()
            for _ in range(150):
                s = _step(dev, fw)
            assert dev.heartbeat_ok
            # the host does not listen for 400 periods, and the heartbeats of that time never reach it (as on a
            # socket that overflowed while nobody read it): its drain does not count that as the device's silence
            fw.faults.heartbeat = False
            for _ in range(400):
                n = fw.periods
                dev.command(0.0, 0.0)
                _wait_periods(fw, n + 1)
            fw.faults.heartbeat = True
            dev.drain()
            s = dev.read()
            assert dev.heartbeat_ok and not s.status & Status.HEARTBEAT
            for _ in range(150):
                s = _step(dev, fw)
            assert dev.heartbeat_ok and not s.status & Status.FAULT
            # while it listens, a device silent for more than 250 periods is a fault
            fw.faults.heartbeat = False
            faulted_at = next((k for k in range(400) if _step(dev, fw).status & Status.HEARTBEAT), None)
            assert faulted_at is not None and 150 <= faulted_at <= 251, faulted_at
            assert dev.stats.heartbeat_losses == 1


def test_heartbeat_loss_sets_fault(channel: str, sample_frame: str) -> None:
    with FirmwareEmulator(channel, mode="lockstep", sample_frame=sample_frame, heartbeat_periods=10) as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.5, heartbeat_timeout_periods=25) as dev:
            dev.enable()
            for _ in range(30):
                s = _step(dev, fw)
            assert dev.heartbeat_ok and not s.status & Status.FAULT
            fw.faults.heartbeat = False
            faulted_at = None
            for k in range(40):
                s = _step(dev, fw)
                if s.status & Status.FAULT and faulted_at is None:
                    faulted_at = k
                    assert s.status & Status.HEARTBEAT  # says why
            assert faulted_at is not None and 15 <= faulted_at <= 26
            assert dev.stats.heartbeat_losses == 1 and not dev.heartbeat_ok
            fw.faults.heartbeat = True
            for _ in range(10):
                s = _step(dev, fw)
            assert dev.heartbeat_ok and not s.status & (Status.FAULT | Status.HEARTBEAT)


def test_host_bus_errors_never_raise(channel: str) -> None:
    with FirmwareEmulator(channel, mode="lockstep") as fw:
        bus = FaultyBus(can.Bus(interface="virtual", channel=channel), fw.faults)
        dev = CanDevice(bus=bus, read_timeout_s=0.5)
        with dev:
            dev.enable()
            _step(dev, fw, 5.0, 5.0)
            fw.faults.host_send_error = True
            dev.command(3.0, 3.0)  # does not raise
            assert dev.stats.bus_errors == 1
            t0 = time.perf_counter()
            s = dev.read()
            assert s.status & Status.BUS_ERROR and s.status & Status.STALE
            assert time.perf_counter() - t0 < 0.6
            dev.disable()  # does not raise either
            assert dev.stats.bus_errors == 3
            fw.faults.host_send_error = False
            fw.faults.host_recv_error = True
            s = dev.read()
            assert s.status & Status.BUS_ERROR
            fw.faults.host_recv_error = False
            with pytest.raises(DeviceFault):
                fw.faults.host_send_error = True
                dev.enable()
            fw.faults.host_send_error = False
            dev.enable()
            s = _step(dev, fw)
            assert s.status == Status.ENABLED | Status.BUS_ERROR  # the failed enable's send, reported once
            s = _step(dev, fw)
            assert s.status == Status.ENABLED
        bus.inner.recv(timeout=0)  # still open: a bus handed in is the caller's to close
        bus.shutdown()
        with pytest.raises(can.CanOperationError):  # what a closed one does
            bus.inner.recv(timeout=0)


def test_read_never_blocks_longer_than_its_bound(channel: str) -> None:
    bound = 0.0005
    with FirmwareEmulator(channel, mode="lockstep") as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=bound) as dev:
            fw.faults.bus_off = True  # nothing will answer
            reads, sleeps = [], []
            for _ in range(200):
                t0 = time.perf_counter()
                s = dev.read()
                t1 = time.perf_counter()
                time.sleep(bound)  # baseline: what a plain wait of the bound costs on this (shared) machine now
                t2 = time.perf_counter()
                reads.append(t1 - t0)
                sleeps.append(t2 - t1)
                assert s.status & Status.STALE
            assert dev.stats.consecutive_losses == 200
    reads.sort()
    sleeps.sort()
    q = int(0.9 * len(reads))
    # the bound plus the scheduling noise a plain sleep of the bound sees; a blocking recv would take for ever
    assert statistics.median(reads) < statistics.median(sleeps) + 0.0005, (reads[::20], sleeps[::20])
    assert reads[q] < sleeps[q] + 0.001, (reads[::20], sleeps[::20])
    assert reads[len(reads) // 4] >= bound * 0.9  # it did wait, up to the bound


def test_read_reports_how_long_it_waited_for_the_sample(channel: str) -> None:
    """``wait_ns`` (the loop's stage ``read_wait``) is the time read() spent waiting for a sample that was not yet
    queued: the whole bound when the device is silent, (almost) nothing when the sample was already there."""
    bound = 0.002
    with FirmwareEmulator(channel, mode="lockstep") as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=bound) as dev:
            dev.enable()
            queued = []
            for _ in range(50):
                _step(dev, fw)  # the emulator has answered before read() is called
                queued.append(dev.wait_ns)
            fw.faults.bus_off = True  # nothing will answer
            silent = []
            for _ in range(20):
                s = dev.read()
                assert s.status & Status.STALE
                silent.append(dev.wait_ns)
    assert min(silent) >= bound * 0.9e9, silent  # waited up to the bound for a sample that never came
    assert statistics.median(queued) < 0.1 * bound * 1e9, queued  # took the queued sample, waited for nothing


def test_enable_refused_while_latched_and_unconfirmed(channel: str) -> None:
    with FirmwareEmulator(channel, mode="lockstep", lockstep_timeout_s=0.05) as fw:
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.5) as dev:
            dev.enable()
            time.sleep(0.2)  # no commands: the lockstep wall-clock guard trips the watchdog
            assert fw.state == cc.STATE_ERROR and fw.watchdog_tripped
            with pytest.raises(DeviceFault, match="ERROR"):
                dev.enable()
            s = _step(dev, fw, 10.0, 10.0)
            assert s.status & Status.FAULT and s.status & Status.WATCHDOG and not s.status & Status.ENABLED
            np.testing.assert_allclose(fw.applied, [0.0, 0.0])
            dev.reset()
            s = _step(dev, fw)
            assert s.status == 0
            dev.enable()
            s = _step(dev, fw, 1.0, 0.0)
            assert s.status == Status.ENABLED
            fw.faults.bus_off = True
            dev.enable_timeout_s = 0.05
            with pytest.raises(DeviceFault, match="did not answer"):
                dev.reset()


def test_python_can_configuration_resolution(channel: str, monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    for k in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    with pytest.raises(UserError, match="CAN bus"):
        CanDevice().open()
    with FirmwareEmulator(channel, mode="lockstep") as fw:
        # environment
        monkeypatch.setenv("CAN_INTERFACE", "virtual")
        monkeypatch.setenv("CAN_CHANNEL", channel)
        with CanDevice(read_timeout_s=0.5) as dev:
            dev.enable()
            assert _step(dev, fw).status == Status.ENABLED
        monkeypatch.delenv("CAN_INTERFACE")
        monkeypatch.delenv("CAN_CHANNEL")
        # config file ~/can.conf
        (tmp_path / "can.conf").write_text(f"[default]\ninterface = virtual\nchannel = {channel}\n")
        with CanDevice(read_timeout_s=0.5) as dev:
            dev.enable()
            assert _step(dev, fw).status == Status.ENABLED
        # arguments win over the file
        with pytest.raises(UserError, match="nosuch"):
            CanDevice(interface="nosuch").open()


def test_realtime_emulator_end_to_end(channel: str, sample_frame: str) -> None:
    """Real-time clocking: a host loop at ~1 kHz reads fresh samples and its forces are applied. Host and
    emulator threads at SCHED_FIFO where permitted, as in the RT process (a busy CI neighbour starves them)."""
    with (
        rt_section() as rt,
        FirmwareEmulator(channel, mode="realtime", sample_frame=sample_frame, watchdog_periods=200) as fw,
    ):
        rt.beside(fw.thread)  # as the RT process places it
        with CanDevice(interface="virtual", channel=channel, read_timeout_s=0.0008) as dev:
            dev.enable()
            fresh = 0
            t0 = time.perf_counter()
            n = 300
            for k in range(1, n + 1):
                s = dev.read()
                fresh += not s.status & Status.STALE
                dev.command(4.0, -2.0)
                delay = t0 + k * 0.001 - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            assert s.status & Status.ENABLED
            assert fresh > n // 2, (fresh, dev.stats)
            assert dev.stats.range_errors == 0 and dev.stats.bus_errors == 0
            np.testing.assert_allclose(fw.applied, [4.0, -2.0])
            assert s.v[0] > 0 and s.v[1] < 0  # the commanded forces moved the handle
