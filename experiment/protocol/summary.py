"""What a participant experienced in one condition, condensed from its 1 kHz trace (and the task's events).

:func:`summarize_trace` is used by the runner (the summary goes into ``session.json`` and, in pilot runs and with
``--simulate-participant``, to the questionnaire response model of :mod:`experiment.humans.responses`) and by
``phri replay`` (recorded vs replayed). Keys (SI units, in the names):

* ``duration_s``, ``samples``: length of the trace;
* ``peak_force_N``: max |measured interaction force| (``fx, fy``), the response model's ``F``;
* ``rms_error_m``: RMS distance of the handle from the reference (``px - rx, py - ry``; the reference is the
  centre in both experiments, so this equals the response model's RMS distance from the centre);
* ``peak_disturbance_m``: max distance of the handle from the reference;
* ``peak_command_N``: max |force command sent| (``cmdx, cmdy``), ``peak_mpc_force_N``: max |u_safe|,
  ``resist_force_N``: largest per-axis |u_safe| (the robot's resisting force the per-axis limit bounds);
* ``time_at_force_bound_s``: time the MPC output sat at its force bound on either axis
  (``|u_safe| >= (1 - rel_tol) force_bound``; None without a bound, e.g. Exp 1 without MPC);
* ``time_at_velocity_bound_s``: time the handle moved at or beyond the velocity bound on either axis;
* ``clips``: ticks the independent limiter changed the command; ``fault``: the last fault code (0 none);
* ``final_command_N``: |command| of the last recorded tick (0 after a clean stop or a fault);
* from the events: ``pulses`` (Exp 1), ``hits``, ``misses``, ``mean_time_to_hit_s`` (Exp 2; None without hits).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import pandas as pd

Event = tuple[float, float, str, Mapping[str, Any]]

BOUND_REL_TOL = 1e-3  # |u_safe| within 0.1 % of the bound counts as "at the bound"


def _xy(df: pd.DataFrame, a: str, b: str) -> np.ndarray:
    return np.hypot(df[a].to_numpy(dtype=float), df[b].to_numpy(dtype=float))


def summarize_trace(
    df: pd.DataFrame,
    events: Iterable[Event] = (),
    force_bound_N: float | None = None,
    velocity_bound_mps: float | None = None,
    rate_hz: float | None = None,
) -> dict[str, Any]:
    """The experience summary of one condition's trace ``df`` (columns of docs/data-layout.md).

    ``events`` are the task's ``(onset_s, duration_s, type, details)`` tuples; ``force_bound_N`` (N) and
    ``velocity_bound_mps`` (m/s) are the condition's MPC bounds; ``rate_hz`` defaults to the trace's own.
    Raises ValueError for an empty trace.
    """
    if len(df) == 0:
        raise ValueError("summary of an empty trace (no samples recorded)")
    rate = float(rate_hz or df.attrs.get("meta", {}).get("rate_hz", 1000.0))
    dt = 1.0 / rate
    f = _xy(df, "fx", "fy")
    ex = df["px"].to_numpy(dtype=float) - df["rx"].to_numpy(dtype=float)
    ey = df["py"].to_numpy(dtype=float) - df["ry"].to_numpy(dtype=float)
    err = np.hypot(ex, ey)
    cmd = _xy(df, "cmdx", "cmdy")
    out: dict[str, Any] = {
        "duration_s": len(df) * dt,
        "samples": int(len(df)),
        "peak_force_N": float(f.max()),
        "rms_error_m": float(np.sqrt(np.mean(err**2))),
        "peak_disturbance_m": float(err.max()),
        "peak_command_N": float(cmd.max()),
        "peak_mpc_force_N": float(_xy(df, "usx", "usy").max()),
        "resist_force_N": float(np.abs(df[["usx", "usy"]].to_numpy(dtype=float)).max()),
        "time_at_force_bound_s": None,
        "time_at_velocity_bound_s": None,
        "clips": int(df["clip"].to_numpy().sum()),
        "fault": int(df["fault"].to_numpy()[-1]),
        "final_command_N": float(cmd[-1]),
    }
    if force_bound_N is not None and force_bound_N > 0:
        lim = (1.0 - BOUND_REL_TOL) * float(force_bound_N)
        at = (np.abs(df["usx"].to_numpy()) >= lim) | (np.abs(df["usy"].to_numpy()) >= lim)
        out["time_at_force_bound_s"] = float(np.count_nonzero(at) * dt)
    if velocity_bound_mps is not None and velocity_bound_mps > 0:
        vl = (1.0 - BOUND_REL_TOL) * float(velocity_bound_mps)
        at = (np.abs(df["vx"].to_numpy()) >= vl) | (np.abs(df["vy"].to_numpy()) >= vl)
        out["time_at_velocity_bound_s"] = float(np.count_nonzero(at) * dt)
    pulses = hits = misses = 0
    tth: list[float] = []
    for ev in events:
        kind = ev[2]
        if kind == "pulse":
            pulses += 1
        elif kind == "hit":
            hits += 1
            tth.append(float(ev[1]))
        elif kind == "miss":
            misses += 1
    out.update(pulses=pulses, hits=hits, misses=misses, mean_time_to_hit_s=float(np.mean(tth)) if tth else None)
    return out


def json_safe(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The summary with non-finite floats replaced by None (strict JSON)."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in summary.items()}
