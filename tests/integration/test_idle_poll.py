"""The real-time CPUs kept polling: the CPU wake-up latency request the RT process holds, and the idle-class
pollers where the kernel has no cpuidle driver (real processes, the real /dev/cpu_dma_latency)."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiment.rt.idle_poll import IdlePoller, cpuidle_driver, wanted
from experiment.rt.process import RTConfig, RTProcess
from experiment.rt.realtime import CPU_DMA_LATENCY
from experiment.shm import pid_alive, proc_stat


def latency_request() -> int:
    """The kernel's current CPU wake-up latency target (us): the smallest request held, or its default."""
    with open(CPU_DMA_LATENCY, "rb") as f:
        return struct.unpack("i", f.read(4))[0]


def can_request() -> bool:
    try:
        os.close(os.open(CPU_DMA_LATENCY, os.O_WRONLY))
    except OSError:
        return False
    return True


def wait_until(cond, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_the_cpuidle_driver_decides_auto(tmp_path: Path) -> None:
    f = tmp_path / "current_driver"
    f.write_text("none\n")
    assert cpuidle_driver(f) is None and wanted(None, f)
    f.write_text("intel_idle\n")
    assert cpuidle_driver(f) == "intel_idle" and not wanted(None, f)
    assert wanted(True, f) and not wanted(False, tmp_path / "absent")
    assert cpuidle_driver(tmp_path / "absent") is None and wanted(None, tmp_path / "absent")


def test_a_poller_spins_idle_class_on_its_cpu_until_the_watched_process_ends() -> None:
    cpu = max(os.sched_getaffinity(0))
    watched = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    poller = IdlePoller({cpu}, watched.pid).start()
    try:
        (pid,) = poller.pids
        assert wait_until(lambda: os.sched_getscheduler(pid) == os.SCHED_IDLE), "the poller never went SCHED_IDLE"
        assert os.sched_getaffinity(pid) == {cpu}
        ticks = int(proc_stat(pid)[11])  # utime
        time.sleep(0.5)
        ticks2 = int(proc_stat(pid)[11])
        assert ticks2 > ticks, "the poller does not spin"
        watched.kill()
        watched.wait()
        (proc,) = poller.procs
        assert proc.wait(timeout=2) == 0  # it ended by itself, not killed
    finally:
        watched.kill()
        poller.stop()
    assert poller.procs == [] and not pid_alive(pid)


@pytest.mark.skipif(not can_request(), reason=f"{CPU_DMA_LATENCY} is not writable here (needs root)")
def test_the_rt_process_holds_the_latency_request_and_its_pollers_for_its_life() -> None:
    before = latency_request()
    cfg = RTConfig(realtime=True, device_kw={"seed": 1}, idle_poll=True)
    with RTProcess(cfg) as rt:
        assert "CPU wake-up latency 0 us requested" in rt.info["realtime"]["applied"]
        assert latency_request() == 0
        pids = rt.idle_poller.pids
        assert sorted(rt.idle_poller.cpus) == sorted(os.sched_getaffinity(0))
        assert wait_until(lambda: all(os.sched_getscheduler(p) == os.SCHED_IDLE for p in pids))
        assert any("idle pollers on CPU" in a and "forced on" in a for a in rt.info["realtime"]["applied"])
    assert latency_request() == before  # the request ends with the process that held it
    assert not any(pid_alive(p) for p in pids)


def test_pollers_only_when_asked_or_without_a_cpuidle_driver() -> None:
    with RTProcess(RTConfig(realtime=True, device_kw={"seed": 1}, idle_poll=False)) as rt:
        assert rt.idle_poller is None
        assert not any("idle pollers" in a for a in rt.info["realtime"]["applied"])
    with RTProcess(RTConfig(realtime=False, device_kw={"seed": 1}, idle_poll=True)) as rt:
        assert rt.idle_poller is None  # never without real-time
    with RTProcess(RTConfig(realtime=True, device_kw={"seed": 1})) as rt:
        assert (rt.idle_poller is not None) == (cpuidle_driver() is None)


def test_the_pollers_end_when_the_rt_process_is_killed() -> None:
    with RTProcess(RTConfig(realtime=True, device_kw={"seed": 1}, idle_poll=True)) as rt:
        procs = list(rt.idle_poller.procs)
        os.kill(rt.pid, 9)
        for p in procs:
            assert p.wait(timeout=2) == 0
