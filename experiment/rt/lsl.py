"""Lab Streaming Layer outlets of the RT process (optional extra ``[lsl]``: pylsl; protocol ``lsl: {enabled: true}``).

Two streams, both with ``source_id`` ``phri-<participant>`` so LabRecorder finds them again after a restart:

* ``phri-state`` (type ``MoCap``, 1000 Hz, float64): every trace column of :data:`experiment.rt.recorder.
  TRACE_COLUMNS` (position, velocity, forces, commands, diagnostics) with its label and unit in the stream's
  ``desc/channels``; ``desc`` also holds the participant pseudonym, the protocol sha256 and the software version.
  The recorder's **writer thread** pushes each block it has just written (:meth:`LslPublisher.push_block`), never
  the tick; sample timestamps are ``t0 + t`` on the LSL clock, where ``t0`` is the condition's t = 0 on
  CLOCK_MONOTONIC (``pylsl.local_clock()`` is CLOCK_MONOTONIC on Linux) and ``t`` the trace column.
* ``phri-markers`` (type ``Markers``, irregular, string): one JSON object per event -- ``condition_start``,
  ``condition_end``, the task's events (``target_onset``, ``hit``, ``miss``, ``pulse``) and ``fault`` (the
  e-stop is fault ``ESTOP``) -- pushed by the RT process between ticks (or with the fault message), stamped on
  the same clock (task events at ``t0 + onset``).

Every trace records its t0 on that clock (session.json ``attempts[].timing.t0_monotonic_s``, motion.json
``PhriT0MonotonicS``), so XDF files of other devices line up with the recorded trace.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from experiment import __version__
from experiment.errors import UserError
from experiment.rt.recorder import COL, TRACE_COLUMNS

STATE_STREAM = "phri-state"
MARKER_STREAM = "phri-markers"


def load_pylsl() -> Any:
    """The pylsl module, or a UserError saying how to install it."""
    try:
        import pylsl
    except (ImportError, RuntimeError) as exc:  # RuntimeError: liblsl not found
        raise UserError(
            f"lsl.enabled: pylsl is not available ({exc}); install the extra: pip install '.[lsl]'"
        ) from exc
    return pylsl


class LslPublisher:
    """The state and marker outlets of one RT process (one participant)."""

    def __init__(self, participant: str, protocol_sha256: str, rate_hz: float = 1000.0) -> None:
        pylsl = load_pylsl()
        self.pylsl = pylsl
        source = f"phri-{participant}"
        info = pylsl.StreamInfo(STATE_STREAM, "MoCap", len(TRACE_COLUMNS), rate_hz, pylsl.cf_double64, source)
        self._describe(info, participant, protocol_sha256)
        chans = info.desc().append_child("channels")
        for name, unit, desc in TRACE_COLUMNS:
            ch = chans.append_child("channel")
            ch.append_child_value("label", name)
            ch.append_child_value("unit", unit)
            ch.append_child_value("description", desc)
        self.state = pylsl.StreamOutlet(info, chunk_size=0, max_buffered=60)
        minfo = pylsl.StreamInfo(MARKER_STREAM, "Markers", 1, pylsl.IRREGULAR_RATE, pylsl.cf_string, source + "-m")
        self._describe(minfo, participant, protocol_sha256)
        self.markers = pylsl.StreamOutlet(minfo)
        self.blocks = 0
        self.t_col = COL["t"]

    @staticmethod
    def _describe(info: Any, participant: str, protocol_sha256: str) -> None:
        d = info.desc()
        d.append_child_value("participant", participant)
        d.append_child_value("protocol_sha256", protocol_sha256)
        d.append_child_value("software", f"phri {__version__}")
        d.append_child_value("clock", "CLOCK_MONOTONIC (pylsl.local_clock)")

    def push_block(self, block: np.ndarray, t0: float) -> None:
        """Push rows of the trace (writer thread): timestamps ``t0 + t``."""
        self.state.push_chunk(np.ascontiguousarray(block, dtype=np.float64), list(t0 + block[:, self.t_col]))
        self.blocks += 1

    def marker(self, kind: str, timestamp: float | None = None, **fields: Any) -> None:
        """Push one marker ``{"type": kind, ...}`` (JSON) at ``timestamp`` (LSL clock; default now)."""
        text = json.dumps({"type": kind, **fields}, separators=(",", ":"), default=str)
        self.markers.push_sample([text], self.pylsl.local_clock() if timestamp is None else timestamp)

    def task_events(self, events: Sequence[Sequence[Any]], t0: float | None, condition: int) -> None:
        """Markers for the task's ``(onset_s, duration_s, kind, details)`` events of the running condition."""
        for onset, dur, kind, details in events:
            ts = None if t0 is None else t0 + float(onset)
            self.marker(str(kind), ts, condition=condition, duration_s=float(dur), details=dict(details or {}))

    def fault(self, info: Mapping[str, Any], t0: float | None) -> None:
        ts = None if t0 is None else t0 + float(info.get("t", 0.0))
        self.marker("fault", ts, **{k: v for k, v in info.items() if k != "t"})
