"""SIGINT/SIGTERM in the protocol process: remembered, and raised as :class:`Interrupted` only where waiting is safe
to abandon (input, breaks), so no session write is ever cut in half (``phri run`` exits 130 / 143 after them)."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from typing import Any


class Interrupted(BaseException):
    """Raised (only inside :meth:`Signals.interruptible`) when SIGINT/SIGTERM arrived."""

    def __init__(self, reason: str, signum: int) -> None:
        super().__init__(reason)
        self.reason, self.signum = reason, signum


class Signals:
    """SIGINT/SIGTERM handlers: remember the first signal; raise :class:`Interrupted` only where waiting is
    safe to abandon (input, breaks), so no session write is ever cut in half."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.signum = 0
        self._raise = 0
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.reason is None:
            self.reason, self.signum = f"received {signal.Signals(signum).name}", signum
        if self._raise:
            raise Interrupted(self.reason, self.signum)

    def install(self) -> Signals:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handler)
        return self

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()

    def check(self) -> None:
        if self.reason is not None:
            raise Interrupted(self.reason, self.signum)

    @contextlib.contextmanager
    def interruptible(self) -> Iterator[None]:
        self.check()
        self._raise += 1
        try:
            yield
        finally:
            self._raise -= 1
