"""The emulated device in its own process, on python-can's ``udp_multicast`` bus -- as a real adapter would be.

:class:`EmulatorProcess` runs a :class:`~experiment.devices.firmware.FirmwareEmulator` (``mode="realtime"`` by
default) in a spawned process; the host opens a :class:`~experiment.devices.can_device.CanDevice` with
:attr:`EmulatorProcess.bus_kwargs` (``interface="udp_multicast"``, the group and port). Both must be in the same
loopback-only network namespace (:mod:`experiment.devices.netns`): create the emulator from the thread that
entered it. The emulated device never shares a GIL, a scheduler slot or a CPU with the loop (``cpus``).

Across the process boundary:

* ``faults``: a shared-memory :class:`~experiment.devices.firmware.FaultInjector` (same API as in-process);
* :attr:`seq`, :attr:`periods`, :attr:`state`, :attr:`watchdog_tripped`, :attr:`trip_seq`, :attr:`alive_seq`
  and the counters: the emulator's status, published into shared memory at the end of every device period;
* :meth:`set_human` (the simulated participant of the next condition) and :meth:`stop` over a pipe.

The emulator process outlives a dead host as hardware does: when its parent is gone it keeps stepping until
its watchdog has switched the forces off (or 2 s), then exits.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import time
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from experiment.devices.firmware import FaultInjector
from experiment.shm import open_block, unlink_block

GROUP = "239.74.163.2"  # python-can's default IPv4 group (inside a private namespace nothing else is on it)
PORT = 43113
INTERFACE = "udp_multicast"
_STATUS = (
    "periods",
    "seq",
    "state",
    "watchdog_tripped",
    "trip_seq",
    "alive_seq",
    "last_cmd_seq",
    "overruns",
    "late_periods",
    "commands_rx",
    "commands_rejected",
    "frames_tx",
    "send_errors",
)
_IDX = {n: i for i, n in enumerate(_STATUS)}
SPIN_S = 1e-4  # the emulator owns its process: it spins the last 0.1 ms before each period boundary (s)
SAMPLE_FRAME = "fd"  # the emulated device in its own process sends its sample as one CAN FD frame
PARENT_GRACE_S = 2.0  # after the parent is gone, the longest the emulator waits for its watchdog to trip


class EmulatorError(RuntimeError):
    """The emulator process did not start (bus could not be opened) or did not answer."""


def _publish(status: np.ndarray, fw: Any) -> None:
    s = status
    s[1] = fw.sim.seq
    s[2] = fw.state
    s[3] = 1 if fw.watchdog_tripped else 0
    s[4] = fw.trip_seq
    s[5] = fw.alive_seq
    s[6] = fw.last_cmd_seq
    s[7] = fw.overruns
    s[8] = fw.late_periods
    s[9] = fw.commands_rx
    s[10] = fw.commands_rejected
    s[11] = fw.frames_tx
    s[12] = fw.send_errors
    s[0] = fw.periods  # last


def _apply_sched(priority: int | None, cpus: set[int] | None) -> list[str]:
    done = []
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
            done.append(f"emulator process on CPU {','.join(map(str, sorted(cpus)))}")
        except OSError as exc:
            done.append(f"emulator CPU placement refused ({exc})")
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            done.append(f"emulator process SCHED_FIFO priority {priority}")
        except (OSError, AttributeError) as exc:
            done.append(f"emulator SCHED_FIFO refused ({exc})")
    return done


def _emulator_main(
    conn: Any,
    kw: dict[str, Any],
    faults: FaultInjector,
    status_name: str,
    parent_pid: int,
    priority: int | None,
    cpus: set[int] | None,
) -> None:
    """Entry point of the emulator process."""
    import signal

    from experiment.devices import can_config as cc
    from experiment.devices.firmware import FirmwareEmulator

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the whole group: the host decides
    shm = open_block(status_name)
    box = [np.ndarray((len(_STATUS),), dtype=np.int64, buffer=shm.buf)]  # released before shm.close()
    sched = _apply_sched(priority, cpus)  # before the emulator's thread exists: it inherits both
    fw = None
    try:
        fw = FirmwareEmulator(faults=faults, **kw)
        fw.on_step = lambda f: _publish(box[0], f)
        try:
            fw.start()
        except Exception as exc:  # noqa: BLE001 - reported to the host, which raises EmulatorError
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
            return
        _publish(box[0], fw)
        conn.send(("ready", {"pid": os.getpid(), "sched": sched}))
        lost_at = None
        while True:
            if lost_at is None and os.getppid() != parent_pid:
                lost_at = time.monotonic()
            if lost_at is not None:  # the host is gone: run on until the watchdog has switched forces off
                if fw.state != cc.STATE_ACTIVE or time.monotonic() - lost_at > PARENT_GRACE_S:
                    return
                time.sleep(0.005)
                continue
            try:
                msg = conn.recv() if conn.poll(0.02) else None
            except (EOFError, OSError):
                lost_at = time.monotonic()
                continue
            if msg is None:
                continue
            if msg[0] == "stop":
                conn.send(("ok", "stop"))
                return
            if msg[0] == "human":
                fw.set_human(msg[1])
                conn.send(("ok", "human"))
            else:
                conn.send(("error", f"unknown command {msg[0]!r}"))
    finally:
        if fw is not None:
            fw.stop()
            fw.on_step = None
        box.clear()
        shm.close()


class EmulatorProcess:
    """The firmware emulator in its own process on ``udp_multicast`` (see the module doc).

    ``channel``/``port``: the multicast group and UDP port of the bus; ``priority``: SCHED_FIFO priority of the
    emulator process (None: ordinary scheduling); ``cpus``: the CPUs it may run on (None: all). Other keywords go
    to :class:`~experiment.devices.firmware.FirmwareEmulator` (``mode``, ``spin_s`` (0.1 ms here),
    ``sample_frame`` ("fd" here: the period's sample in one CAN FD frame, measured in docs/realtime.md: each frame
    received costs the host ~40-60 us in python-can's ``udp_multicast``), ``sim``, ``human``, ``seed``,
    ``watchdog_periods``, ...; a ``sim`` or ``human`` must be picklable).
    """

    def __init__(
        self,
        channel: str = GROUP,
        *,
        port: int = PORT,
        priority: int | None = None,
        cpus: set[int] | None = None,
        **emulator_kw: Any,
    ) -> None:
        emulator_kw.setdefault("mode", "realtime")
        emulator_kw.setdefault("spin_s", SPIN_S)
        emulator_kw.setdefault("sample_frame", SAMPLE_FRAME)
        emulator_kw.pop("interface", None)
        self.channel = channel
        self.port = int(port)
        self.priority = priority
        self.cpus = set(cpus) if cpus else None
        self.kw = {"channel": channel, "interface": INTERFACE, "port": self.port, **emulator_kw}
        self.faults: FaultInjector | None = None
        self.proc: Any = None
        self.conn: Any = None
        self.info: dict[str, Any] = {}
        self._shm: shared_memory.SharedMemory | None = None
        self._status = np.zeros(len(_STATUS), dtype=np.int64)

    @property
    def bus_kwargs(self) -> dict[str, Any]:
        """``can.Bus`` / ``CanDevice`` keywords of the host's end of this bus."""
        return {"interface": INTERFACE, "channel": self.channel, "port": self.port}

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def start(self, timeout: float = 30.0) -> EmulatorProcess:
        """Spawn the process, wait until its bus is open and the device is stepping; EmulatorError if not."""
        if self.proc is not None:
            raise RuntimeError("emulator process already started")
        ctx = mp.get_context("spawn")
        self.faults = FaultInjector(shared=True)
        self._shm = open_block(None, 8 * len(_STATUS))
        self._status = np.ndarray((len(_STATUS),), dtype=np.int64, buffer=self._shm.buf)
        self._status[:] = 0
        self._status[_IDX["state"]] = 0
        parent, child = ctx.Pipe(duplex=True)
        args = (child, self.kw, self.faults, self._shm.name, os.getpid(), self.priority, self.cpus)
        self.proc = ctx.Process(target=_emulator_main, args=args, name="phri-emulator", daemon=True)
        self.proc.start()
        child.close()
        self.conn = parent
        try:
            msg = self._recv(timeout)
        except EmulatorError:
            self.stop()
            raise
        if msg[0] != "ready":
            self.stop()
            raise EmulatorError(f"emulated device on {INTERFACE} {self.channel}:{self.port}: {msg[1]}")
        self.info = msg[1]
        return self

    def _recv(self, timeout: float) -> tuple:
        try:
            if not self.conn.poll(timeout):
                raise EmulatorError(f"emulator process did not answer within {timeout:g} s")
            return self.conn.recv()
        except (EOFError, OSError) as exc:
            raise EmulatorError(f"emulator process ended (exit code {self.proc.exitcode})") from exc

    def _request(self, *msg: Any, timeout: float = 5.0) -> None:
        if self.conn is None:
            raise EmulatorError("emulator process not running")
        self.conn.send(msg)
        reply = self._recv(timeout)
        if reply[0] != "ok":
            raise EmulatorError(f"emulator: {reply[1:]}")

    def set_human(self, human: Any) -> None:
        """Attach a (picklable) simulated human to the emulated handle from the next period on."""
        self._request("human", human)

    @property
    def block_names(self) -> tuple[str, ...]:
        """The shared-memory blocks this emulator created (status, fault switches), named ``phri_<pid>_*`` by
        :mod:`experiment.shm` so a later start releases them if their creator died (empty once stopped)."""
        names = [] if self._shm is None else [self._shm.name]
        if self.faults is not None and self.faults.block_name is not None:
            names.append(self.faults.block_name)
        return tuple(names)

    def stop(self, timeout: float = 5.0) -> None:
        """End the process (it stops the device thread and closes its bus) and release the shared blocks."""
        if self.proc is not None:
            if self.proc.is_alive() and self.conn is not None:
                with contextlib.suppress(EmulatorError, OSError, EOFError, BrokenPipeError):
                    self._request("stop", timeout=timeout)
            self.proc.join(timeout)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join(timeout)
            self.proc = None
        if self.conn is not None:
            self.conn.close()
            self.conn = None
        if self._shm is not None:
            self._status = self._status.copy()  # the last status stays readable
            shm, self._shm = self._shm, None
            shm.close()
            unlink_block(shm.name)
        if self.faults is not None:
            self.faults.close()

    def __enter__(self) -> EmulatorProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.is_alive()

    def status(self) -> dict[str, int]:
        """A copy of the emulator's published status (see ``_STATUS`` names)."""
        return {n: int(self._status[i]) for n, i in _IDX.items()}

    def __getattr__(self, name: str) -> Any:
        idx = _IDX.get(name)
        if idx is None:
            raise AttributeError(name)
        v = int(self.__dict__["_status"][idx])
        return bool(v) if name == "watchdog_tripped" else v
