"""The task contract the real-time loop is written against, plus the shared event buffer.

A task runs inside the 1 kHz tick. Per tick the loop calls ``task.step(t, p, v, r_out, u_override_out)`` with
the loop time ``t`` (s since the condition started), the measured handle position ``p`` (m) and velocity ``v``
(m/s), arrays (2,); the task fills the MPC reference ``r_out`` (m) and, if it wants to drive the motor itself
(Exp 1), the force ``u_override_out`` (N), two items each (the loop passes lists of two floats), and returns True
when ``u_override_out`` replaces the MPC's output this tick.
``step`` allocates nothing except when an event happens (an event tuple is appended).

Events are ``(onset_s, duration_s, type, details)``, with ``onset_s`` in the same time base as the ``t`` given
to ``step`` (the runner shifts it to session time for ``events.tsv``); ``details`` is a JSON-serialisable dict.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, MutableSequence
from typing import Any

import numpy as np

from experiment.errors import UserError

Event = tuple[float, float, str, dict[str, Any]]

FEEDBACK_NONE, FEEDBACK_HIT, FEEDBACK_MISS = 0, 1, 2


class Task(ABC):
    """Base class of the experiment tasks (Exp 1 pulses, Exp 2 targets)."""

    done: bool = False

    def __init__(self) -> None:
        self.done = False
        self._events: list[Event] = []

    @abstractmethod
    def reset(self, t0: float) -> None:
        """Start (or restart) the task at loop time ``t0`` (s); clears pending events."""

    @abstractmethod
    def step(
        self,
        t: float,
        p: np.ndarray,
        v: np.ndarray,
        r_out: MutableSequence[float],
        u_override_out: MutableSequence[float],
    ) -> bool:
        """One tick; see the module docstring. Returns True when ``u_override_out`` (N) is to be used."""

    def drain_events(self) -> list[Event]:
        """Return the events since the last call (oldest first) and forget them."""
        if not self._events:
            return []
        out = self._events
        self._events = []
        return out

    def publish(self, a: memoryview, index: Mapping[str, int]) -> None:
        """Write the task fields of the shared state (``target``, ``targets_done``, ``n_targets``,
        ``feedback``, ``feedback_t``) into the shared state's slot ``a`` (see experiment.rt.shared_state.FIELDS)."""
        a[index["target"]] = -1.0
        a[index["targets_done"]] = 0.0
        a[index["n_targets"]] = 0.0
        a[index["feedback"]] = float(FEEDBACK_NONE)
        a[index["feedback_t"]] = 0.0

    def _emit(self, onset_s: float, duration_s: float, kind: str, details: dict[str, Any]) -> None:
        self._events.append((float(onset_s), float(duration_s), kind, details))


def make_task(experiment: str, params: Mapping[str, Any], seed: int | None = None, where: str = "") -> Task:
    """Build the task of ``experiment`` ("exp1" or "exp2") from protocol parameters.

    ``params`` are the keyword arguments of :class:`~experiment.tasks.exp1.PulseTask` or
    :class:`~experiment.tasks.exp2.TargetTask`; ``seed`` (Exp 1) seeds the pulse schedule. A bad value raises
    :class:`UserError` prefixed with ``where`` (e.g. ``"protocols/exp1.yaml:12: conditions[0]"``).
    """
    from experiment.tasks.exp1 import PulseTask
    from experiment.tasks.exp2 import TargetTask

    prefix = f"{where}: " if where else ""
    kwargs = dict(params)
    try:
        if experiment == "exp1":
            if seed is not None and "seed" not in kwargs and "rng" not in kwargs:
                kwargs["seed"] = seed
            return PulseTask(**kwargs)
        if experiment == "exp2":
            return TargetTask(**kwargs)
    except TypeError as exc:  # unknown or missing keyword
        raise UserError(f"{prefix}{exc}") from None
    except ValueError as exc:
        raise UserError(f"{prefix}{exc}") from None
    raise UserError(f"{prefix}experiment: unknown task {experiment!r} (use 'exp1' or 'exp2')")
