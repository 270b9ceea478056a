"""The one 2-DOF device interface that every backend implements (python-can's ``BusABC`` style).

Conventions: axis 0 = x, axis 1 = y; positions in m (0 = workspace centre), velocities in m/s, forces in N,
times in s. ``command(fx, fy)`` sets the motor force held for the next period. ``read()`` returns the
*same* :class:`Sample` object every call, updated in place (nothing is allocated per tick).

Lifecycle (ros2_control's states): ``unconfigured -> (open) inactive -> (enable) active -> (disable)
inactive -> (close) finalized``; any fault moves to ``error`` with forces off, left only by ``reset()``
from the caller followed by ``enable()``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import MutableSequence, Sequence
from dataclasses import dataclass, field
from enum import IntFlag, StrEnum
from typing import Protocol

import numpy as np


class Status(IntFlag):
    """Status flags of a sample (bitwise)."""

    ENABLED = 1
    FAULT = 2
    WATCHDOG = 4  # firmware watchdog tripped: no command for too many periods
    STALE = 8  # no new status frame arrived this period (the sample repeats the last one)
    RANGE = 16  # a frame carried an out-of-range value and was rejected
    BUS_ERROR = 32
    HEARTBEAT = 64  # the device's heartbeat is overdue (set together with FAULT)
    CMD_LATE = 128  # the device made this sample without the host's last command (it came after the period boundary)


# The same flags as plain ints, for the per-tick code (devices, supervisor): an IntFlag operation costs ~2 us on
# the 2-core VM of docs/realtime.md, an int one ~0.05 us. One table: every user of a flag as an int imports these.
ST_ENABLED, ST_FAULT, ST_WATCHDOG, ST_STALE, ST_RANGE, ST_BUS_ERROR, ST_HEARTBEAT, ST_CMD_LATE = (
    int(Status.ENABLED),
    int(Status.FAULT),
    int(Status.WATCHDOG),
    int(Status.STALE),
    int(Status.RANGE),
    int(Status.BUS_ERROR),
    int(Status.HEARTBEAT),
    int(Status.CMD_LATE),
)


class DeviceState(StrEnum):
    """Lifecycle state of a device (ros2_control's hardware states, python-can's ``BusState`` in spirit)."""

    UNCONFIGURED = "unconfigured"  # built, not opened
    INACTIVE = "inactive"  # open, forces off
    ACTIVE = "active"  # enabled: commands move the motor
    ERROR = "error"  # a latched device fault: forces off until reset() and enable()
    FINALIZED = "finalized"  # closed


@dataclass(frozen=True)
class DeviceSpec:
    """What a device can do: workspace half-range per axis (m), maximum force per axis (N), period (s)."""

    name: str
    workspace_m: tuple[float, float] = (0.15, 0.15)
    max_force_N: float = 300.0
    period_s: float = 0.001


@dataclass
class Sample:
    """One device reading; mutated in place by ``Device.read()``."""

    t: float = 0.0  # device timestamp (s)
    seq: int = 0  # device sample counter
    p: np.ndarray = field(default_factory=lambda: np.zeros(2))  # position (m)
    v: np.ndarray = field(default_factory=lambda: np.zeros(2))  # velocity (m/s)
    f: np.ndarray = field(default_factory=lambda: np.zeros(2))  # measured interaction force at the grasp (N)
    status: int = 0  # Status flags


class Human(Protocol):
    """A simulated human holding the handle: fills ``out`` with the force (N) it exerts at time ``t`` on the
    handle at position ``p`` (m) and velocity ``v`` (m/s). ``p``, ``v`` and ``out`` hold two items (x, y): the sim
    device passes lists of plain floats (its per-tick arithmetic stays off numpy), tests may pass arrays (2,)."""

    def force(self, t: float, p: Sequence[float], v: Sequence[float], out: MutableSequence[float]) -> None: ...


class Device(ABC):
    """Abstract 2-DOF device; use as a context manager (``with open_device("sim") as dev``)."""

    spec: DeviceSpec
    #: the part of the last ``read()`` spent waiting for the period's sample once the frames already queued were
    #: taken (ns: waiting for frames not yet arrived, and taking them as they came); 0 for a device whose sample is
    #: always there (sim, replay). The loop times it as the stage ``read_wait``, apart from ``read``.
    wait_ns: int = 0

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def enable(self) -> None: ...

    @abstractmethod
    def disable(self) -> None:
        """Forces off and motors disabled; must be safe to call at any time, repeatedly."""

    @abstractmethod
    def close(self) -> None: ...

    @abstractmethod
    def read(self) -> Sample: ...

    @abstractmethod
    def command(self, fx: float, fy: float) -> None:
        """Send the motor force (N) for the next period."""

    def reset(self) -> None:
        """Clear a latched device fault (does not enable)."""

    @property
    @abstractmethod
    def state(self) -> DeviceState:
        """The lifecycle state (see the module docstring)."""

    def after_tick(self) -> None:
        """Per-tick work off the critical path: called once the tick's command is out, recorded and published, so
        what it costs is not between the sample and the command (the loop's stage ``after``, outside the tick body).
        Never raises for the bus; what it finds shows in the next ``read()``. Default: nothing to do."""

    def drain(self, max_s: float = 5.0) -> None:
        """Drop what the device queued while nothing ticked (idle), then read one fresh sample, so that ``enable()``
        finds its answer in time; at most ``max_s`` s. Never raises (a failure shows in the next tick's read).
        Default: nothing is queued."""

    def commands_late(self) -> int:
        """How many new samples so far the device reported it made without the host's last command (the command came
        after the device's period boundary: ``Status.CMD_LATE``); 0 for devices that apply every command in its
        period (sim, replay)."""
        return 0

    def attach_human(self, human: Human | None) -> bool:
        """Let ``human`` (a simulated participant) hold the handle from now on; False when the backend has no
        simulated handle of its own (real hardware, or a CAN device whose emulator lives elsewhere)."""
        return False

    def __enter__(self) -> Device:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.disable()
        finally:
            self.close()
