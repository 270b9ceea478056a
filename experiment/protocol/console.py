"""The experimenter's console of ``phri run``: run sheet, waits between conditions, live status, e-stop key.

Interactive only when stdin is a terminal: then the console waits for Enter between conditions (when the
protocol says ``wait_for_experimenter``), lets Enter cut a break short, puts the terminal in cbreak mode while
a condition runs so that one key press (``e``, ``space`` or ``Esc``) latches the e-stop, and redraws a status
line (condition, time, |force|, command, faults with the latched fault's name, late ticks = loop ticks that
started after their 1 ms deadline) from the shared state about five times a second. Breaks count down.
Without a terminal (scripted or harness runs) nothing waits and the status is printed once every 10 s.
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import sys
import time
from collections.abc import Callable, Iterator
from typing import TextIO

ESTOP_KEYS = ("e", "E", " ", "\x1b")
STATUS_EVERY_S = 0.2  # interactive status line period (s)
LOG_EVERY_S = 10.0  # non-interactive status period (s)


def fault_name(code: int) -> str:
    """The supervisor's name of a fault code (``12`` -> ``SIGNAL``); the number when unknown."""
    from experiment.rt.supervisor import Fault

    try:
        return Fault(int(code)).name
    except ValueError:
        return str(code)


class Console:
    """Experimenter console on ``stdin``/``out`` (default: the process's stdin and stderr)."""

    def __init__(self, stdin: TextIO | None = None, out: TextIO | None = None, interactive: bool | None = None) -> None:
        self.stdin = sys.stdin if stdin is None else stdin
        self.out = sys.stderr if out is None else out
        if interactive is None:
            try:
                interactive = self.stdin.isatty()
            except (AttributeError, ValueError):
                interactive = False
        self.interactive = bool(interactive)
        self._last_status = -math.inf
        self._status_shown = False

    def say(self, text: str) -> None:
        """Print a line for the experimenter (ends a pending status line first)."""
        if self._status_shown:
            print(file=self.out)
            self._status_shown = False
        print(text, file=self.out, flush=True)

    def wait_for_experimenter(self, prompt: str) -> None:
        """Wait for Enter (interactive only)."""
        if not self.interactive:
            return
        self.say(f"{prompt}  [Enter to continue]")
        self.stdin.readline()

    def countdown(self, seconds: float, label: str = "break", sleep: Callable[[float], None] = time.sleep) -> float:
        """Wait ``seconds`` (s), counting the remaining time down (one redraw a second when interactive, a line
        every 10 s otherwise); Enter ends it early when interactive. Returns the seconds actually waited."""
        if seconds <= 0:
            return 0.0
        self.say(f"{label}: {seconds:g} s" + (" (Enter to end it early)" if self.interactive else ""))
        start = time.monotonic()
        end = start + seconds
        shown = math.ceil(seconds)
        while (left := end - time.monotonic()) > 0:
            whole = math.ceil(left)
            if self.interactive:
                if whole < shown:
                    print(f"\r{label}: {whole:4d} s left  ", end="", file=self.out, flush=True)
                    self._status_shown = True
                    shown = whole
                r, _, _ = select.select([self.stdin], [], [], min(left, 1.0))
                if r:
                    self.stdin.readline()
                    break
            else:
                if whole <= shown - LOG_EVERY_S:
                    self.say(f"{label}: {whole} s left")
                    shown = whole
                sleep(min(left, 0.25))
        waited = time.monotonic() - start
        self.say(f"{label}: over after {waited:.0f} s" + (" (ended early)" if waited < seconds - 0.5 else ""))
        return waited

    @contextlib.contextmanager
    def keys(self) -> Iterator[Callable[[], str | None]]:
        """While a condition runs: yields ``poll()`` that returns a pressed key (or None) without waiting."""
        if not self.interactive:
            yield lambda: None
            return
        import termios
        import tty

        fd = self.stdin.fileno()
        try:
            old = termios.tcgetattr(fd)
        except termios.error:
            yield lambda: None
            return
        tty.setcbreak(fd)

        def poll() -> str | None:
            r, _, _ = select.select([fd], [], [], 0)
            return os.read(fd, 1).decode(errors="replace") if r else None

        try:
            yield poll
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, old)

    def status(self, label: str, snap: dict[str, float] | None, faults: int, force: bool = False) -> None:
        """Redraw the live status line from a shared-state snapshot (rate-limited)."""
        now = time.monotonic()
        every = STATUS_EVERY_S if self.interactive else LOG_EVERY_S
        if not force and now - self._last_status < every:
            return
        self._last_status = now
        if snap is None:
            line = f"{label}  (no state)"
        else:
            f = math.hypot(snap.get("fx", 0.0), snap.get("fy", 0.0))
            u = math.hypot(snap.get("ux", 0.0), snap.get("uy", 0.0))
            fault = int(snap.get("fault", 0))
            line = (
                f"{label}  t {snap.get('t', 0.0):6.1f} s  |f| {f:5.1f} N  |cmd| {u:5.1f} N  "
                f"faults {faults}{f' (latched {fault_name(fault)})' if fault else ''}  "
                f"late ticks {int(snap.get('late', 0))}"
            )
        if self.interactive:
            print("\r" + line + "  [e = E-STOP]", end="", file=self.out, flush=True)
            self._status_shown = True
        else:
            print(line, file=self.out, flush=True)
