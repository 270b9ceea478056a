"""Keep the real-time CPUs from halting between ticks where the kernel cannot: idle-class pollers.

Between two ticks the loop sleeps ~0.75 ms. A CPU with nothing to run halts (``HLT``) then; in a virtual machine
that exits to the hypervisor, which may run other work on the physical core, and the tick after the wake-up
starts on cold caches. Real-time Linux setups keep the CPUs polling instead: cyclictest holds
``/dev/cpu_dma_latency`` at 0 us (:func:`experiment.rt.realtime.apply_realtime` does the same, ``cpu_latency_us``),
which makes the kernel's cpuidle driver pick its polling state -- but only where there *is* a cpuidle driver.
Where there is none (``/sys/devices/system/cpu/cpuidle/current_driver`` is ``none`` or absent: this platform's
VMs), the kernel halts regardless, and the only way to keep the CPU polling without a boot parameter
(``idle=poll``) is a task that runs whenever nothing else does: a poller, one process pinned to each CPU the RT
process and its helpers run on, at ``SCHED_IDLE`` (below every ordinary task, which preempts it on waking; the
loop's ``SCHED_FIFO`` at once). It burns those CPUs' idle time, no one else's.

Measured here (docs/realtime.md; four pairs of 10 s ``phri bench loop`` ``can`` runs, ``--idle-poll off`` / ``on``
alternating): the tick body p50 177-192 -> 129-153 us, p99 253-345 -> 214-258 us; the read stage p50 88-97 -> 68-79
us.

Decided here:

* :func:`wanted` (``RTConfig.idle_poll`` None, the default) turns it on only without a cpuidle driver; True / False
  force it.
* It watches the RT process (``watch_pid``) and ends within a few ms of that process's end, however it ended;
  :class:`IdlePoller.stop` ends it at once. It has no part in the safety chain: its death costs only speed.
* It ignores SIGINT (a Ctrl-C goes to the whole process group: the RT process decides).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

CPUIDLE_DRIVER = Path("/sys/devices/system/cpu/cpuidle/current_driver")
CHECK_EVERY = 50_000  # loop passes between two looks at the watched process (~1 ms of polling here)


def cpuidle_driver(path: Path = CPUIDLE_DRIVER) -> str | None:
    """The kernel's cpuidle driver (``intel_idle``, ``acpi_idle``, ``haltpoll``, ...), or None when there is none."""
    try:
        name = path.read_text().strip()
    except OSError:
        return None
    return None if name in ("", "none") else name


def wanted(setting: bool | None, path: Path = CPUIDLE_DRIVER) -> bool:
    """Whether to run the poller: ``setting`` if given, else only when the kernel has no cpuidle driver."""
    return setting if setting is not None else cpuidle_driver(path) is None


class IdlePoller:
    """One poller process per CPU in ``cpus`` for as long as process ``watch_pid`` runs (see the module doc)."""

    def __init__(self, cpus: set[int], watch_pid: int) -> None:
        self.cpus = sorted(cpus)
        self.watch_pid = watch_pid
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self) -> IdlePoller:
        for cpu in self.cpus:
            cmd = [sys.executable, "-m", "experiment.rt.idle_poll", str(cpu), str(self.watch_pid)]
            self.procs.append(subprocess.Popen(cmd, stdin=subprocess.DEVNULL))
        return self

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
            p.wait()
        self.procs = []


def poll(cpu: int, watch_pid: int) -> None:
    """The poller's body: pin to ``cpu``, drop to SCHED_IDLE, spin until ``watch_pid`` is gone."""
    from experiment.shm import pid_alive

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    while pid_alive(watch_pid):
        for _ in range(CHECK_EVERY):
            pass


if __name__ == "__main__":
    poll(int(sys.argv[1]), int(sys.argv[2]))
