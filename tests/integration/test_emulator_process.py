"""The emulated device in its own process on python-can's udp_multicast bus, inside a private loopback-only network
namespace (needs root or user namespaces: skipped with the reason where neither is available)."""

from __future__ import annotations

import os
import time

import pytest

from experiment.devices import can_config as cc
from experiment.devices import netns
from experiment.devices.base import Status
from experiment.devices.can_device import CanDevice
from experiment.devices.emulator_process import EmulatorProcess

WHY = netns.available()
pytestmark = pytest.mark.skipif(WHY is not None, reason=f"no private network namespace here: {WHY}")


def _until(pred, timeout: float = 5.0) -> bool:  # noqa: ANN001
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.002)
    return False


def test_private_namespace_has_only_loopback_and_is_left_after_the_block() -> None:
    before = netns.interfaces()
    with netns.private_netns():
        assert netns.interfaces() == ["lo"]
    assert netns.interfaces() == before


def test_host_and_emulated_device_talk_across_processes() -> None:
    # a 0.5 s firmware watchdog: this test process is an ordinary one on a shared machine (it stalls)
    with netns.private_netns(), EmulatorProcess(seed=0, watchdog_periods=500) as emu:
        assert emu.pid != os.getpid() and emu.alive
        with CanDevice(**emu.bus_kwargs, read_timeout_s=0.002) as dev:
            dev.enable()
            assert _until(lambda: emu.state == cc.STATE_ACTIVE)
            fresh = 0
            for _ in range(300):
                s = dev.read()
                fresh += not s.status & Status.STALE
                dev.command(2.0, -1.0)
                time.sleep(0.0005)
            assert fresh >= 100 and emu.commands_rx >= 100 and emu.periods > 0
            assert s.status & Status.ENABLED
            emu.faults.drop(-1)  # the shared injector: the emulator process stops sending status frames
            assert _until(lambda: dev.read().status & Status.STALE and dev.stats.consecutive_losses >= 20)
            emu.faults.clear()
            assert _until(lambda: not dev.read().status & Status.STALE)
            # the host goes silent: the device's own watchdog switches the force off after exactly 500 periods
            assert _until(lambda: emu.watchdog_tripped, 5.0)
            assert emu.state == cc.STATE_ERROR and emu.trip_seq - emu.alive_seq == 500
    assert not emu.alive


def test_read_after_a_stall_publishes_the_newest_of_the_queued_samples() -> None:
    # the host stalls 30 ms: ~30 samples queue on its socket; read() takes them all (newest wins), not the oldest
    with netns.private_netns(), EmulatorProcess(seed=0, watchdog_periods=500) as emu:
        with CanDevice(**emu.bus_kwargs, read_timeout_s=0.002) as dev:
            dev.enable()
            assert _until(lambda: emu.state == cc.STATE_ACTIVE)
            for _ in range(5):
                dev.read()
                dev.command(0.0, 0.0)
                dev.after_tick()
                time.sleep(0.03)
                before = emu.seq
                s = dev.read()
                assert not s.status & Status.STALE
                assert s.seq >= before - 1, (s.seq, before)  # the device's newest, not the first one queued
                assert dev.stats.seq_gaps > 0


class RestingHuman:
    """A hand resting on the handle (picklable; sent to the emulator process through RTProcess)."""

    def force(self, t: float, p, v, out) -> None:  # noqa: ANN001
        out[0] = out[1] = 0.0


@pytest.mark.slow
def test_rt_process_runs_the_emulated_device_in_its_own_process() -> None:
    from experiment.rt.process import ConditionSpec, RTConfig, RTProcess

    cfg = RTConfig(
        device="can",
        # plumbing, not timing (the shared CI machine stalls): a tolerant supervisor, firmware watchdog and enable wait
        device_kw={"interface": "udp_multicast", "enable_timeout_s": 3.0},
        emulator={"mode": "realtime", "seed": 0, "watchdog_periods": 5000},
        supervisor={"max_overruns": 1_000_000, "max_stall_s": 5.0, "max_lost_frames": 1000},
        realtime=False,
    )
    with RTProcess(cfg) as rt:
        assert "its own process" in rt.info["realtime_note"]
        emu = rt.emulator
        assert emu.alive and emu.pid not in (os.getpid(), rt.pid)
        rt.start_condition(ConditionSpec(condition=0, human=RestingHuman(), limits={"force_N": 12.5}, duration_s=1.0))
        done = rt.wait_done(60)
        assert done["ticks"] > 0 and done["fault"] == 0, done.get("fault_cause")
        assert emu.commands_rx > 0 and set(done["stages"]) >= {"read", "mpc", "write", "record", "publish"}
    assert not emu.alive
