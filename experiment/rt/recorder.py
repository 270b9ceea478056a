"""The 1 kHz recorder: the loop fills one preallocated row per tick; full blocks go to a writer thread.

The trace columns and their order are the contract of ``docs/data-layout.md`` (the analysis relies on them) and are
defined once here, in :data:`TRACE_COLUMNS`. The loop writes the values of a tick into :attr:`Recorder.row` (a
preallocated ``(n_cols,)`` float64 array; use :data:`COL` for the indices), through :attr:`Recorder.row_view` (a
memoryview of the same memory, whose item writes cost half of numpy's), and calls :meth:`Recorder.commit`,
which copies the row into the current block of a preallocated ring of blocks (``block_rows`` rows each, 0.5 s at
1 kHz; a block is also handed off once it spans ``block_rows`` ticks of time). A SIGKILL just after a hand-off
loses the handed block, not yet written, *and* the current one: half-second blocks keep that sum within the
storage contract's 1 s (1 s blocks allowed up to 2 s in that instant). A full block is handed to a writer thread
through a queue (one small tuple per block); the thread appends it to the
:class:`~experiment.storage.timeseries.TimeseriesWriter` (file I/O releases the GIL), and ``sync()`` / ``close()``
fsync at condition boundaries; with an LSL publisher (``experiment.rt.lsl``) the same thread then pushes the
block to the state outlet, so the tick never touches LSL. Nothing is allocated per tick. If the writer falls
behind by the whole ring, a new block is allocated (counted in ``overflow_blocks``) rather than dropping data or
blocking the loop.
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
from pathlib import Path
from typing import Any

import numpy as np

from experiment.storage.timeseries import TimeseriesWriter

TRACE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("t", "s", "time since condition start"),
    ("tick", "1", "tick index"),
    ("late", "s", "how late this tick started against its absolute deadline"),
    ("px", "m", "measured handle position x"),
    ("py", "m", "measured handle position y"),
    ("vx", "m/s", "measured handle velocity x"),
    ("vy", "m/s", "measured handle velocity y"),
    ("fx", "N", "measured interaction force x (F/T sensor at the grasp)"),
    ("fy", "N", "measured interaction force y (F/T sensor at the grasp)"),
    ("fhx", "N", "estimated human force used by the MPC, x"),
    ("fhy", "N", "estimated human force used by the MPC, y"),
    ("rx", "m", "reference (MPC target) x"),
    ("ry", "m", "reference (MPC target) y"),
    ("usx", "N", "u_safe, the MPC output (or the task's disturbance force in Exp 1), x"),
    ("usy", "N", "u_safe, the MPC output (or the task's disturbance force in Exp 1), y"),
    ("pdx", "m", "admittance output, desired position p_d, x"),
    ("pdy", "m", "admittance output, desired position p_d, y"),
    ("ucx", "N", "position-loop output u_c, x"),
    ("ucy", "N", "position-loop output u_c, y"),
    ("cmdx", "N", "force command sent to the device, after the limiter, x"),
    ("cmdy", "N", "force command sent to the device, after the limiter, y"),
    ("solver", "1", "MPC status: 0 not solved this tick, 1 solved, 2 solved-and-clipped, -1 fallback"),
    ("slack", "m or m/s", "largest soft-constraint slack this solve (0 = no violation)"),
    ("solve_us", "us", "MPC solve time this tick (0 if not solved)"),
    ("clip", "1", "1 when the independent limiter changed the command"),
    ("fault", "1", "fault code (0 = none)"),
    ("status", "1", "device Status flags"),
    ("dev_t", "s", "device timestamp of the sample (device clock)"),
)
COLUMN_NAMES: tuple[str, ...] = tuple(c[0] for c in TRACE_COLUMNS)
COL: dict[str, int] = {name: i for i, name in enumerate(COLUMN_NAMES)}
N_COLS = len(TRACE_COLUMNS)
#: the storage contract: a SIGKILL at any moment loses at most this much of the running condition's trace (s)
MAX_LOST_S = 1.0

_STOP = None  # writer-thread sentinel


class RecorderError(RuntimeError):
    """The writer thread could not write the trace (disk full, read-only, I/O error)."""


class Recorder:
    """Records one condition's trace to ``<stem>.f64/.json`` (refuses to overwrite; see TimeseriesWriter).

    ``stem=None`` keeps the blocks in memory instead (``blocks()`` / ``array()``), for virtual-time runs and tests
    that do not need a file.
    """

    def __init__(
        self,
        stem: Path | str | None,
        meta: dict | None = None,
        rate_hz: float = 1000.0,
        block_rows: int = 500,
        ring: int = 8,
        publisher: Any = None,
    ) -> None:
        if block_rows < 1 or ring < 2:
            raise ValueError("block_rows must be >= 1 and ring >= 2")
        self.rate_hz = float(rate_hz)
        self.block_rows = int(block_rows)
        self._ring = [np.zeros((block_rows, N_COLS)) for _ in range(ring)]
        self._free: queue.SimpleQueue[int] = queue.SimpleQueue()
        for i in range(1, ring):
            self._free.put(i)
        self._cur = 0
        self._block = self._ring[0]
        self._i = 0
        self.row = np.zeros(N_COLS)
        self.row_view = memoryview(self.row)  # the same memory: an item write from Python costs half of numpy's
        self._tick0 = 0.0  # column ``tick`` of the current block's first row
        self.rows = 0  # rows committed so far
        self.overflow_blocks = 0
        self.error: BaseException | None = None  # a writer-thread failure: raised by the next commit(), or close()
        self._reported = False
        self._memory: list[np.ndarray] | None = None
        self._writer: TimeseriesWriter | None = None
        if stem is None:
            self._memory = []
        else:
            self._writer = TimeseriesWriter(Path(stem), TRACE_COLUMNS, self.rate_hz, meta)
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._synced = threading.Event()
        self._thread = threading.Thread(target=self._run_writer, name="phri-recorder", daemon=True)
        self._thread.start()
        self.closed = False
        self.t0_monotonic_s: float | None = None  # set by the loop's run(): t = 0 on CLOCK_MONOTONIC (LSL clock)
        # an LSL publisher (experiment.rt.lsl.LslPublisher): the writer thread pushes each block it has written
        self.publisher = publisher
        self.publish_errors = 0

    @property
    def path(self) -> Path | None:
        """The ``.f64`` data file (None when recording to memory)."""
        return None if self._writer is None else self._writer.data_path

    def commit(self) -> None:
        """Copy :attr:`row` into the current block; hand the block to the writer when it is full or when it spans
        ``block_rows`` ticks of time (column ``tick``): after a stall the clock skips deadlines, and a block counted
        in rows alone would then hold more than 1 s of the condition (found by ``phri bench crash``: 1.027 s lost)."""
        if self.error is not None and not self._reported:
            self._reported = True  # raised once, into the loop, which fails closed (zero force) and reports it
            raise RecorderError(f"{self.path}: recording failed ({self.error!r})") from self.error
        i = self._i
        self._block[i] = self.row
        tick = self.row_view[1]  # column "tick"
        if i == 0:
            self._tick0 = tick
        self._i = i = i + 1
        self.rows += 1
        if i == self.block_rows or tick - self._tick0 >= self.block_rows - 1:
            self._hand_off()

    def _hand_off(self) -> None:
        if self._i == 0:
            return
        self._q.put((self._cur, self._i))
        try:
            self._cur = self._free.get_nowait()
        except queue.Empty:  # writer is a whole ring behind: grow rather than drop or block
            self._ring.append(np.zeros((self.block_rows, N_COLS)))
            self._cur = len(self._ring) - 1
            self.overflow_blocks += 1
        self._block = self._ring[self._cur]
        self._i = 0

    def flush(self) -> None:
        """Hand the partial block to the writer now (does not wait; used when a fault is latched)."""
        self._hand_off()

    def sync(self, timeout: float = 10.0) -> bool:
        """Flush, then wait until the writer has written and fsynced everything so far; True if it did."""
        self._hand_off()
        self._synced.clear()
        self._q.put(("sync", 0))
        return self._synced.wait(timeout)

    def close(self, timeout: float = 30.0) -> None:
        """Flush, fsync and close the file; re-raises a writer failure. Idempotent."""
        if self.closed:
            return
        self.closed = True
        self._hand_off()
        self._q.put(_STOP)
        self._thread.join(timeout)
        if self._writer is not None:
            self._writer.close()
        if self.error is not None and not self._reported:
            self._reported = True
            raise RecorderError(f"recorder writer failed: {self.error!r}") from self.error

    def _run_writer(self) -> None:
        # threads inherit SCHED_FIFO from the loop thread: stay real-time (an ordinary thread preempted while it
        # holds the GIL would stall the loop) but below the loop, so the file I/O never delays a tick
        with contextlib.suppress(OSError, AttributeError):
            if os.sched_getscheduler(0) == os.SCHED_FIFO:
                prio = max(1, os.sched_getparam(0).sched_priority - 2)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        while True:
            item = self._q.get()
            if item is _STOP:
                return
            idx, n = item
            try:
                if idx == "sync":
                    if self._writer is not None:
                        self._writer.sync()
                    self._synced.set()
                    continue
                block = self._ring[idx]
                if self._writer is not None:
                    self._writer.append(block[:n])
                else:
                    self._memory.append(block[:n].copy())
                if self.publisher is not None and self.t0_monotonic_s is not None:
                    try:  # after the block is safe on disk; a failing outlet never stops the recording
                        self.publisher.push_block(block[:n], self.t0_monotonic_s)
                    except Exception:  # noqa: BLE001
                        self.publish_errors += 1
            except BaseException as exc:  # noqa: BLE001 - reported by close(); the loop must not die of it
                self.error = exc
                self._synced.set()
            finally:
                if idx != "sync":
                    self._free.put(idx)

    def array(self) -> np.ndarray:
        """All rows recorded to memory so far (``stem=None`` only), shape ``(rows, n_cols)``."""
        if self._memory is None:
            raise RuntimeError("array() is only available for in-memory recorders")
        if not self.closed:
            self.sync()
        return np.concatenate(self._memory) if self._memory else np.zeros((0, N_COLS))

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
