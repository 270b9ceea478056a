"""Plausibility warnings: data that are valid but unlikely to be what the experimenter meant.

None of these stops a session; each is shown to the experimenter and recorded (``plausibility`` events in
``events.tsv``, a ``warnings`` list in ``phri identify``'s output). Thresholds (decisions, not from the paper):

* nobody holding the handle: the measured interaction force |f| stays below ``HELD_MIN_N`` (0.5 N) for a
  whole condition (a hand resting on the handle already gives more than the sensor noise);
* a pulse's measured peak |f| below ``PULSE_MIN_FRACTION`` (25 %) of its commanded peak (Exp 1): the
  disturbance was not felt as commanded (handle not held, device not powered, wrong scaling);
* commands late: more than ``CMD_LATE_MAX`` (1 %) of a condition's ticks flagged ``CMD_LATE`` in the trace's
  ``status`` (CAN): the device held the previous command for that many periods because the host's command came
  after its period boundary (a host too slow or too jittery for the bus, docs/can-bus.md);
* an Exp 2 condition's force bound below ``EXP2_MIN_FORCE_N`` (1 N): the robot cannot resist at all (often a
  force scale applied twice or a constraints file in the wrong unit);
* an identified limit outside ``LIMIT_RATIO`` (x1/2 .. x2) of the paper's (12.5 N, 0.6 m/s, 0.3 m/s^2) or more
  than 25 % from the previous run's (:func:`limit_warnings`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import pandas as pd

from experiment.devices.base import ST_CMD_LATE

HELD_MIN_N = 0.5
PULSE_MIN_FRACTION = 0.25
EXP2_MIN_FORCE_N = 1.0
LIMIT_RATIO = 2.0
CMD_LATE_MAX = 0.01
PREVIOUS_REL = 0.25
PAPER_LIMITS = {"force_N": 12.5, "velocity_mps": 0.6, "acceleration_mps2": 0.3}  # Sec. V.B


def trace_warnings(df: pd.DataFrame, events: Iterable[tuple[float, float, str, Mapping[str, Any]]]) -> list[str]:
    """Warnings about one condition's 1 kHz trace (columns of docs/data-layout.md) and its task events."""
    if len(df) == 0:
        return []
    f = np.hypot(df["fx"].to_numpy(dtype=float), df["fy"].to_numpy(dtype=float))
    out = []
    if float(f.max()) < HELD_MIN_N:
        out.append(
            f"nobody seems to hold the handle: measured |f| stayed below {HELD_MIN_N:g} N "
            f"(peak {f.max():.2f} N) for the whole condition"
        )
    t = df["t"].to_numpy(dtype=float)
    low = []
    for onset, dur, kind, details in events:
        if kind != "pulse" or not details.get("peak_N"):
            continue
        m = (t >= onset) & (t <= onset + max(float(dur), 0.0) + 0.05)
        peak = float(f[m].max()) if m.any() else 0.0
        cmd = float(details["peak_N"])
        if peak < PULSE_MIN_FRACTION * cmd:
            low.append((int(details.get("index", len(low))), peak, cmd))
    if low:
        k, peak, cmd = low[0]
        out.append(
            f"{len(low)} pulse(s) measured far below their command (pulse {k}: peak |f| {peak:.2f} N for "
            f"{cmd:g} N commanded, < {PULSE_MIN_FRACTION:.0%})"
        )
    if "status" in df:
        late = int(np.count_nonzero(df["status"].to_numpy(dtype=float).astype(np.int64) & ST_CMD_LATE))
        if late > CMD_LATE_MAX * len(df):
            out.append(
                f"{late} of {len(df)} commands ({100 * late / len(df):.1f} %) reached the device after its period "
                "boundary (status CMD_LATE): it held the previous command for those periods; the host is too slow "
                "or too jittery for the bus"
            )
    return out


def protocol_warnings(protocol: Any) -> list[str]:
    """Warnings about a loaded protocol (Exp 2 condition force bounds far below plausible)."""
    if getattr(protocol, "task", None) != "targets":
        return []
    out = []
    for c in protocol.conditions:
        f = float(protocol.peak_force_N(c.id))
        if f < EXP2_MIN_FORCE_N:
            out.append(
                f"{protocol.path}: condition {c.id}: force bound {f:g} N is below {EXP2_MIN_FORCE_N:g} N "
                "(the robot cannot resist; check force_scale and the constraints' unit)"
            )
    return out


def limit_warnings(limits: Mapping[str, float], previous: Mapping[str, float] | None = None) -> list[str]:
    """Warnings about identified limits (``force_N``, ``velocity_mps``, ``acceleration_mps2``) against the
    paper's and, when given, the previous run's."""
    out = []
    for key, paper in PAPER_LIMITS.items():
        v = limits.get(key)
        if v is None or not np.isfinite(v):
            continue
        if not (paper / LIMIT_RATIO <= v <= paper * LIMIT_RATIO):
            band = f"x1/{LIMIT_RATIO:g}..x{LIMIT_RATIO:g}"
            out.append(f"{key} {v:.3g} is far from the paper's {paper:g} (outside {band})")
        if previous is not None and previous.get(key):
            p = float(previous[key])
            if abs(v - p) > PREVIOUS_REL * abs(p):
                out.append(f"{key} {v:.3g} differs from the previous run's {p:.3g} by more than {PREVIOUS_REL:.0%}")
    return out
