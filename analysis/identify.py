"""Experiment 1 identification (paper Sec. V.B): per-condition kinematics, ratings and the identified limits.

Per participant x condition, from the 1 kHz trace (``docs/data-layout.md``):

* ``disturbance_m``: position disturbance, the time average of the distance ``|p - c|`` (m) of the handle from
  the workspace centre ``c = (0, 0)`` over the whole condition (the paper: 144.2, 4275, 6595 um);
* ``force_x_N``, ``force_y_N``: peak measured interaction force per axis, ``max(|F_max|, |F_min|)`` (N);
* ``velocity_x_mps``, ``velocity_y_mps``: peak ``|v|`` per axis of the recorded velocity (m/s);
* ``acceleration_x_mps2``, ``acceleration_y_mps2``: peak ``|a|`` per axis (m/s^2), where ``a`` is the central
  difference of the recorded velocity after a zero-phase 2nd-order Butterworth low-pass (``ACC_CUTOFF_HZ``
  = 10 Hz, ``scipy.signal.filtfilt`` with odd padding of 3 / cutoff s): differentiating raw 1 kHz velocity
  would amplify sensor noise by ``1/dt``;
* ``rating``: the ``exp1_force_rating`` answer (1 weak, 2 normal, 3 high, 4 too high).

The rule (configurable, :data:`DEFAULT_RULE`), the paper's (Sec. V.B): a condition is *comfortable* when at
least ``min_fraction`` of the participants who rated it gave a rating <= ``max_rating`` (2 = normal), i.e. when
not most of them rated it high or worse; conditions are walked in order of peak force and the chosen one is the
last comfortable condition before the first that is not (the paper: 64 % rated condition 2 high, so condition 1
is reported). If the lowest condition is already not comfortable, nothing is identified (an error).

The identified limits (``statistic``):

* ``paper`` (default): as the paper computes them from Fig. 8, ``max(|F_max|, |F_min|)`` of the
  *participant-averaged* force trace of the chosen condition on ``axis`` (default ``x``, the horizontal axis;
  ``y``, or ``max`` = the larger of the two axes' values), and the same of the averaged velocity trace and of the
  acceleration of the averaged velocity (filtered as above). Traces are averaged sample by sample on the common
  1 kHz grid from the condition's start up to the shortest trace, so the statistic keeps the pulses' shape only
  when every participant had the same schedule (``protocols/exp1.yaml``'s periodic pulses);
* ``mean``, ``median``, ``max``: that statistic over participants of the per-participant peaks on ``axis``
  (``max`` = the larger of the two axes per participant).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import signal

from analysis.load import Study, load_sessions
from experiment import __version__
from experiment.errors import UserError
from experiment.protocol.constraints import (
    DEFAULT_RULE,
    FORMAT,
    validate_rule,
)
from experiment.protocol.yamlpos import read_yaml
from experiment.storage.timeseries import read_timeseries

ACC_CUTOFF_HZ = 10.0
ACC_FILTER_ORDER = 2
CENTER_M = (0.0, 0.0)
AVERAGE_DT_S = 0.001  # grid of the participant-averaged traces of the paper statistic (s)
METRICS = ("force", "velocity", "acceleration")
UNITS = {"force": "N", "velocity": "mps", "acceleration": "mps2"}
LIMIT_KEYS = {"force": "force_N", "velocity": "velocity_mps", "acceleration": "acceleration_mps2"}


# ----------------------------------------------------------------------------------------------------- the rule
def parse_rule(text: str | None) -> dict:
    """``--rule``: None (defaults), a YAML file path, or ``key=value,key=value`` (e.g. ``axis=x,min_fraction=0.6``)."""
    if text is None:
        return dict(DEFAULT_RULE)
    path = Path(text)
    if path.suffix in (".yaml", ".yml", ".json"):
        _text, raw = read_yaml(path, "rule file", mapping=False)
        return validate_rule(raw or {}, str(path))
    rule: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep:
            raise UserError(f"--rule: {part!r}: expected key=value")
        rule[key.strip()] = value.strip()
    return validate_rule(rule)


# ------------------------------------------------------------------------------------------------- trace metrics
def acceleration(t: np.ndarray, v: np.ndarray, cutoff_hz: float = ACC_CUTOFF_HZ) -> np.ndarray:
    """Acceleration (m/s^2) from velocity samples (m/s) at times ``t`` (s): zero-phase Butterworth low-pass of
    order :data:`ACC_FILTER_ORDER` at ``cutoff_hz``, then central differences."""
    if len(t) < 2:
        return np.zeros_like(v)
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    b, a = signal.butter(ACC_FILTER_ORDER, cutoff_hz / (fs / 2.0))
    # pad (odd extension) over ~3 filter time constants so the start/end transients stay out of the trace
    padlen = min(len(v) - 1, int(round(3.0 * fs / cutoff_hz)))
    vf = signal.filtfilt(b, a, v, padlen=padlen) if len(v) > 3 * max(len(a), len(b)) else v
    return np.gradient(vf, t)


def trace_metrics(trace: pd.DataFrame, center: tuple[float, float] = CENTER_M) -> dict[str, float]:
    """Disturbance (m), per-axis peak force (N), velocity (m/s), acceleration (m/s^2) of one condition's trace."""
    if len(trace) < 2:
        raise ValueError("trace has fewer than 2 samples")
    t = trace["t"].to_numpy()
    out = {"duration_s": float(t[-1] - t[0]), "samples": len(trace)}
    dist = np.hypot(trace["px"].to_numpy() - center[0], trace["py"].to_numpy() - center[1])
    out["disturbance_m"] = float(dist.mean())
    for ax in ("x", "y"):
        f = trace[f"f{ax}"].to_numpy()
        v = trace[f"v{ax}"].to_numpy()
        out[f"force_{ax}_N"] = float(max(abs(f.max()), abs(f.min())))
        out[f"velocity_{ax}_mps"] = float(np.abs(v).max())
        out[f"acceleration_{ax}_mps2"] = float(np.abs(acceleration(t, v)).max())
    return out


def find_trace(session_dir: Path, condition: str) -> Path | None:
    """The counted trace stem of ``condition`` in a session folder, or None.

    Only counted data: the ``completed_attempt`` of a completed condition of a *completed* session, read from its
    session.json (a re-run attempt ``cond-02_b-r2`` included); an interrupted, aborted or faulted attempt is never
    read, so it can neither feed the limits nor block the tree. A session still running in another process is a
    UserError (identify after it ends); a trace that resolves outside the study tree is refused.
    """
    from experiment.storage.session import session_in_use, within

    d = Path(session_dir)
    sj = d / "session.json"
    try:
        meta = json.loads(sj.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{sj}: cannot read ({exc})") from None
    status = meta.get("status")
    if status == "running" and session_in_use(d):
        raise UserError(f"{sj}: status: the session is still running; run phri identify after it ends")
    if status != "completed":
        return None
    for c in meta.get("conditions", []):
        if not isinstance(c, dict) or str(c.get("id")) != condition or c.get("status") != "completed":
            continue
        k, atts = c.get("completed_attempt"), c.get("attempts", [])
        if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= len(atts) or "stem" not in atts[k - 1]:
            raise UserError(f"{sj}: conditions[{condition}].completed_attempt: {k!r} is not a recorded attempt")
        stem = d / str(atts[k - 1]["stem"])
        within(d.parent.parent, stem.with_suffix(".json"), "trace")
        within(d.parent.parent, stem.with_suffix(".f64"), "trace")
        return stem if stem.with_suffix(".json").exists() else None
    return None


def exp1_metrics(study: Study) -> pd.DataFrame:
    """One row per participant x condition: :func:`trace_metrics` plus ``rating`` and ``has_trace``."""
    ratings = study.ratings.set_index(["participant", "condition"])
    rows = []
    for s in study.sessions:
        for c in study.condition_ids:
            row: dict[str, Any] = {"participant": s["participant"], "condition": c}
            key = (s["participant"], c)
            row["rating"] = float(ratings.loc[key, "force"]) if key in ratings.index else math.nan
            stem = find_trace(Path(s["path"]), c)
            row["has_trace"] = stem is not None
            if stem is not None:
                try:
                    row.update(trace_metrics(read_timeseries(stem)))
                except (KeyError, ValueError) as exc:
                    raise UserError(f"{stem.with_suffix('.f64')}: unusable trace ({exc})") from None
            rows.append(row)
    df = pd.DataFrame(rows)
    df["condition"] = pd.Categorical(df["condition"], categories=study.condition_ids, ordered=True)
    return df


def _axis_value(df: pd.DataFrame, metric: str, axis: str) -> pd.Series:
    u = UNITS[metric]
    if axis == "max":
        return np.maximum(df[f"{metric}_x_{u}"], df[f"{metric}_y_{u}"])
    return df[f"{metric}_{axis}_{u}"]


def rating_distribution(metrics: pd.DataFrame, study: Study) -> pd.DataFrame:
    """Counts and fractions of each rating option per condition (``condition, value, label, count, fraction``)."""
    inst = study.instruments["exp1_force_rating"]
    rows = []
    for c in study.condition_ids:
        r = metrics.loc[metrics["condition"] == c, "rating"].dropna()
        for opt in inst.options:
            k = int((r == opt.value).sum())
            rows.append(
                {
                    "condition": c,
                    "value": opt.value,
                    "label": opt.label,
                    "count": k,
                    "fraction": k / len(r) if len(r) else math.nan,
                }
            )
    return pd.DataFrame(rows)


def average_traces(study: Study, condition: str, columns: tuple[str, ...], dt_s: float) -> dict[str, np.ndarray]:
    """Traces of ``condition`` averaged over participants on a common grid ``t`` (step ``dt_s``, s, from 0 up to
    the shortest trace): ``{"t": grid, "n": participants, column: mean, column + "_sd": SD (ddof 1)}``; empty
    without traces."""
    traces = []
    for s in study.sessions:
        stem = find_trace(Path(s["path"]), condition)
        if stem is not None:
            tr = read_timeseries(stem)
            if len(tr) >= 2:
                traces.append(tr)
    if not traces:
        return {}
    t_end = min(float(tr["t"].iloc[-1]) for tr in traces)
    grid = np.arange(0.0, t_end + 1e-12, dt_s)
    out: dict[str, Any] = {"t": grid, "n": len(traces)}
    for col in columns:
        stack = np.vstack([np.interp(grid, tr["t"].to_numpy(), tr[col].to_numpy()) for tr in traces])
        out[col] = stack.mean(axis=0)
        out[col + "_sd"] = stack.std(axis=0, ddof=1) if len(traces) > 1 else np.zeros_like(grid)
    return out


def paper_statistic(study: Study, condition: str, axis: str) -> dict[str, float]:
    """The paper's limits of ``condition``: ``max(|max|, |min|)`` of the participant-averaged force and velocity
    traces and of the acceleration of the averaged velocity, on ``axis`` (x, y or max of both); NaN without
    traces."""
    avg = average_traces(study, condition, ("fx", "fy", "vx", "vy"), AVERAGE_DT_S)
    if not avg:
        return {LIMIT_KEYS[m]: math.nan for m in METRICS}
    t = avg["t"]
    per_axis = {}
    for ax in ("x", "y"):
        f, v = avg[f"f{ax}"], avg[f"v{ax}"]
        per_axis[ax] = {
            "force_N": float(max(abs(f.max()), abs(f.min()))),
            "velocity_mps": float(np.abs(v).max()),
            "acceleration_mps2": float(np.abs(acceleration(t, v)).max()),
        }
    if axis == "max":
        return {k: max(per_axis["x"][k], per_axis["y"][k]) for k in per_axis["x"]}
    return per_axis[axis]


def per_condition(metrics: pd.DataFrame, study: Study, rule: dict) -> pd.DataFrame:
    """Per-condition summary the rule chooses from: the rule's statistic (``paper``: of the participant-averaged
    traces; else over the per-participant peaks), the mean disturbance, the rating counts and whether the
    condition counts as comfortable."""
    inst = study.instruments["exp1_force_rating"]
    paper = rule["statistic"] == "paper"
    agg = None if paper else {"mean": np.mean, "median": np.median, "max": np.max}[rule["statistic"]]
    rows = []
    for cond in study.conditions:
        c = str(cond["id"])
        d = metrics[(metrics["condition"] == c)]
        traced = d[d["has_trace"]]
        rated = d["rating"].dropna()
        row: dict[str, Any] = {
            "condition": c,
            "peak_N": float(cond["peak_N"]) if "peak_N" in cond else None,
            "n_traces": len(traced),
            "n_ratings": len(rated),
        }
        if paper:
            row.update(
                paper_statistic(study, c, rule["axis"]) if len(traced) else {LIMIT_KEYS[m]: math.nan for m in METRICS}
            )
        else:
            for m in METRICS:
                vals = _axis_value(traced, m, rule["axis"]).to_numpy() if len(traced) else np.zeros(0)
                row[LIMIT_KEYS[m]] = float(agg(vals)) if len(vals) else math.nan
        row["disturbance_m"] = float(traced["disturbance_m"].mean()) if len(traced) else math.nan
        row["ratings"] = {o.label: int((rated == o.value).sum()) for o in inst.options}
        frac = float((rated <= rule["max_rating"]).mean()) if len(rated) else math.nan
        row["fraction_comfortable"] = frac
        row["comfortable"] = bool(len(rated) and frac >= rule["min_fraction"] and len(traced))
        rows.append(row)
    return pd.DataFrame(rows)


def choose_limits(summary: pd.DataFrame, rule: dict, source: str = "") -> dict[str, Any]:
    """The limits of the last comfortable condition before the first one that is not (by ``peak_N``, else
    protocol order); see the module docstring."""
    ordered = summary.sort_values("peak_N", kind="stable") if summary["peak_N"].notna().all() else summary
    chosen = None
    for r in ordered.itertuples():
        if not r.comfortable:
            break
        chosen = r
    if chosen is None:
        fr = ", ".join(f"{r.condition}: {r.fraction_comfortable:.2f}" for r in summary.itertuples())
        raise UserError(
            f"{source}: the lowest condition already fails the rule (>= {rule['min_fraction']:g} of ratings <= "
            f"{rule['max_rating']}); fractions {fr}"
        )
    limits = {LIMIT_KEYS[m]: float(getattr(chosen, LIMIT_KEYS[m])) for m in METRICS}
    bad = [k for k, v in limits.items() if not (math.isfinite(v) and v > 0)]
    if bad:
        raise UserError(f"{source}: condition {chosen.condition}: {', '.join(bad)} not positive/finite")
    return {"condition": str(chosen.condition), **limits}


# ------------------------------------------------------------------------------------------------ Fig. 8 data
def force_average(study: Study, dt_s: float = 0.01) -> pd.DataFrame:
    """Measured force averaged over participants on a common time grid (step ``dt_s``, s; up to the shortest
    trace of the condition): columns ``condition, t, n, fx_mean, fx_sd, fy_mean, fy_sd`` (N; SD over
    participants, ddof 1)."""
    frames = []
    for c in study.condition_ids:
        avg = average_traces(study, c, ("fx", "fy"), dt_s)
        if not avg:
            continue
        out = {"condition": c, "t": avg["t"], "n": avg["n"]}
        for ax in ("x", "y"):
            out[f"f{ax}_mean"] = avg[f"f{ax}"]
            out[f"f{ax}_sd"] = avg[f"f{ax}_sd"]
        frames.append(pd.DataFrame(out))
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


# ----------------------------------------------------------------------------------------------- whole pipeline
def identify(
    data: str | Path, rule: dict | None = None, include_pilot: bool = False, include_simulated: bool = False
) -> dict[str, Any]:
    """Read the Exp 1 sessions of ``data`` (simulated participants only with ``include_simulated``) and apply
    ``rule``; returns ``{"study", "metrics", "distribution", "summary", "limits", "rule"}``."""
    rule = validate_rule(rule or {})
    study = load_sessions(data, experiment="exp1", include_pilot=include_pilot, include_simulated=include_simulated)
    for c in study.conditions:
        if "peak_N" not in c:
            raise UserError(f"{study.sessions[0]['path']}/session.json: conditions[{c['id']}].peak_N: missing")
    metrics = exp1_metrics(study)
    summary = per_condition(metrics, study, rule)
    limits = choose_limits(summary, rule, str(data))
    return {
        "study": study,
        "metrics": metrics,
        "distribution": rating_distribution(metrics, study),
        "summary": summary,
        "limits": limits,
        "rule": rule,
    }


def _plain(v: Any) -> Any:
    """YAML-safe plain Python values (no numpy scalars, NaN -> None)."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def constraints_document(result: dict[str, Any]) -> dict[str, Any]:
    """The ``phri-constraints/1`` mapping for an :func:`identify` result."""
    study: Study = result["study"]
    lim = result["limits"]
    summary = result["summary"].to_dict("records")
    return _plain(
        {
            "format": FORMAT,
            "force_N": lim["force_N"],
            "velocity_mps": lim["velocity_mps"],
            "acceleration_mps2": lim["acceleration_mps2"],
            "rule": {**result["rule"], "chosen_condition": lim["condition"]},
            "per_condition": summary,
            "warnings": list(result.get("warnings", [])),
            "provenance": {
                "sessions": [
                    {
                        "participant": s["participant"],
                        "path": s["path"],
                        "status": s["status"],
                        "protocol_sha256": s["protocol_sha256"],
                        "software_version": s["software_version"],
                    }
                    for s in study.sessions
                ],
                "software_version": __version__,
                "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                "pilot": bool(study.pilot),
                "data": study.source,
                "acceleration_filter": f"butterworth order {ACC_FILTER_ORDER}, {ACC_CUTOFF_HZ:g} Hz, zero-phase",
            },
        }
    )
