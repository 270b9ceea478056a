"""What a simulated participant experienced in one condition, condensed from the recorded trace.

The response model (:mod:`experiment.humans.responses`) answers from these summaries only, so they are the
interface between the closed loop and the questionnaires: ``phri pilot`` computes them from each condition's trace
(:func:`condition_experience`) and the ratings fast path (:mod:`experiment.protocol.fastpath`) caches them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import pandas as pd


def _peak_and_rms(p: np.ndarray, f: np.ndarray) -> tuple[float, float, float]:
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    f = np.asarray(f, dtype=float).reshape(-1, 2)
    if len(p) == 0 or len(f) == 0:
        raise ValueError("summary of an empty trace")
    r = np.hypot(p[:, 0], p[:, 1])
    return float(np.hypot(f[:, 0], f[:, 1]).max()), float(np.sqrt(np.mean(r**2))), float(r.max())


def summarize_exp1(p: np.ndarray, f: np.ndarray) -> dict[str, float]:
    """Summary of an Exp 1 condition from the trace: ``p`` (N, 2) handle position (m), ``f`` (N, 2) measured
    interaction force (N). Keys: ``peak_force_N`` (max |f|), ``rms_error_m`` (RMS distance from the centre),
    ``peak_disturbance_m`` (max distance from the centre)."""
    peak, rms, pmax = _peak_and_rms(p, f)
    return {"peak_force_N": peak, "rms_error_m": rms, "peak_disturbance_m": pmax}


def summarize_exp2(
    p: np.ndarray,
    f: np.ndarray,
    events: Iterable[tuple[float, float, str, Mapping]],
    u_robot: np.ndarray | None = None,
) -> dict[str, float]:
    """Summary of an Exp 2 condition: trace as in :func:`summarize_exp1`, the task's events
    ``(onset_s, duration_s, type, details)`` and ``u_robot`` (N, 2), the robot's force (MPC output ``u_safe``,
    trace columns ``usx, usy``; N). Keys: ``peak_force_N``, ``resist_force_N`` (largest per-axis |u_robot|,
    as the per-axis limit bounds it; NaN without it), ``rms_error_m``, ``hits``, ``misses``,
    ``mean_time_to_hit_s`` (NaN without hits)."""
    peak, rms, _ = _peak_and_rms(p, f)
    resist = math.nan
    if u_robot is not None:
        u = np.asarray(u_robot, dtype=float).reshape(-1, 2)
        resist = float(np.abs(u).max()) if len(u) else math.nan
    hits = misses = 0
    tth: list[float] = []
    for _onset, duration, kind, _details in events:
        if kind == "hit":
            hits += 1
            tth.append(float(duration))
        elif kind == "miss":
            misses += 1
    return {
        "peak_force_N": peak,
        "resist_force_N": resist,
        "rms_error_m": rms,
        "hits": hits,
        "misses": misses,
        "mean_time_to_hit_s": float(np.mean(tth)) if tth else math.nan,
    }


def condition_experience(
    experiment: str,
    summary: Mapping[str, Any],
    trace: pd.DataFrame,
    events: Iterable[tuple[float, float, str, Mapping]],
) -> dict[str, Any]:
    """The summary the response model answers from: the runner's trace ``summary``
    (:func:`experiment.protocol.summary.summarize_trace`) with :func:`summarize_exp1` (``exp1``) or
    :func:`summarize_exp2` (``exp2``, robot force from the ``usx, usy`` columns) of ``trace`` on top."""
    pos, force = trace[["px", "py"]].to_numpy(), trace[["fx", "fy"]].to_numpy()
    if experiment == "exp1":
        rs = summarize_exp1(pos, force)
    else:
        rs = summarize_exp2(pos, force, events, u_robot=trace[["usx", "usy"]].to_numpy())
    return {**summary, **rs}
