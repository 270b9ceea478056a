"""Build study trees (docs/data-layout.md) for the analysis tests: real files, written with TimeseriesWriter."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from experiment.rt.recorder import COL, TRACE_COLUMNS
from experiment.storage.timeseries import TimeseriesWriter

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
FIXTURE_CSV = SHARED / "data" / "exp2_synth_seed101.csv"
EXPECTED_MD = SHARED / "data" / "exp2_synth_seed101_expected.md"
# a user's clone has no ../shared: the tests built on the shared ratings fixture skip, named, instead of aborting
needs_shared = pytest.mark.skipif(not FIXTURE_CSV.exists(), reason=f"{FIXTURE_CSV} absent (../shared beside the clone)")
EXP2_CONDITIONS = [{"id": c, "force_N": f} for c, f in (("a", 6.25), ("b", 12.5), ("c", 25.0), ("d", 250.0))]
EXP1_CONDITIONS = [{"id": c, "peak_N": f} for c, f in (("1", 4.0), ("2", 8.0), ("3", 12.0))]
TSV_HEADER = ["participant", "experiment", "condition_index", "condition", "instrument", "item", "value", "shown"]
TSV_HEADER += ["rt_s", "pilot"]


def write_dataset(root: Path, pilot: bool = False) -> None:
    """``dataset.json`` of a tree."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "dataset.json").write_text(json.dumps({"format": "phri-data/1", "pilot": pilot, "created": "2024"}))


def write_session(
    root: Path,
    participant: str,
    experiment: str,
    conditions: list[dict],
    order: list[str],
    ratings: list[tuple[str, str, str, str]],
    traces: dict[str, np.ndarray] | None = None,
    pilot: bool = False,
    status: str = "completed",
) -> Path:
    """One ``sub-<p>/<experiment>/`` folder: session.json, ratings.tsv (rows ``(condition, instrument, item,
    value-text)``, empty text = skipped) and ``cond-NN_<id>`` traces (``(n, len(TRACE_COLUMNS))`` arrays)."""
    d = root / f"sub-{participant}" / experiment
    d.mkdir(parents=True)
    conditions = [dict(c) for c in conditions]
    for c in conditions:  # as experiment.storage writes them: the traced conditions completed in attempt 1
        if traces and str(c["id"]) in traces:
            stem = f"cond-{order.index(str(c['id'])) + 1:02d}_{c['id']}"
            c.update(
                status="completed", completed_attempt=1, attempts=[{"attempt": 1, "stem": stem, "status": "completed"}]
            )
    session = {
        "participant": participant,
        "experiment": experiment,
        "pilot": pilot,
        "status": status,
        "order": order,
        "conditions": conditions,
        "protocol_sha256": "0" * 64,
        "software_version": "test",
    }
    (d / "session.json").write_text(json.dumps(session, indent=2))
    with open(d / "ratings.tsv", "w", newline="") as fh:
        w = csv.writer(fh, delimiter="\t", lineterminator="\n")
        w.writerow(TSV_HEADER)
        for cond, inst, item, value in ratings:
            idx = order.index(cond) + 1
            w.writerow([participant, experiment, idx, cond, inst, item, value, "{}", "1.5", int(pilot)])
    for cond, rows in (traces or {}).items():
        idx = order.index(cond) + 1
        tw = TimeseriesWriter(d / f"cond-{idx:02d}_{cond}", TRACE_COLUMNS, 1000.0, {"pilot": pilot})
        tw.append(rows)
        tw.close()
    return d


def _fmt(v: str) -> str:
    return v.strip()


def exp2_tree_from_csv(root: Path, csv_path: Path = FIXTURE_CSV, pilot: bool = False, drop_rows: int = 1) -> Path:
    """The fixture CSV as a session tree. The first ``drop_rows`` rows whose comfort cell is empty are left out
    of ratings.tsv entirely (a missing row); the other empty cells are written as empty values."""
    write_dataset(root, pilot)
    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    by_p: dict[str, list[dict]] = {}
    for r in rows:
        by_p.setdefault(r["participant"], []).append(r)
    trace = np.zeros((50, len(TRACE_COLUMNS)))
    trace[:, COL["t"]] = np.arange(50) / 1000.0
    dropped = 0
    for p, prow in sorted(by_p.items()):
        order = list(prow[0]["sequence"])
        ratings = []
        for r in prow:
            ratings += [(r["condition"], "godspeed_v", it, _fmt(r[it])) for it in GODSPEED]
            if r["comfort"].strip() == "" and dropped < drop_rows:
                dropped += 1
                continue
            ratings.append((r["condition"], "comfort_continuum", "comfort", _fmt(r["comfort"])))
        write_session(root, p, "exp2", EXP2_CONDITIONS, order, ratings, {c: trace for c in order}, pilot=pilot)
    return root


GODSPEED = ("anxious_relaxed", "agitated_calm", "quiescent_surprised")


def exp1_trace(
    f_pos: float,
    f_neg: float,
    fy_amp: float,
    v_amp: float,
    radius_m: float,
    duration_s: float = 4.0,
    vel_noise: float = 1e-3,
    seed: int = 0,
) -> np.ndarray:
    """A synthetic Exp 1 trace with known answers at 1 kHz.

    fx: 0.5 Hz sine, positive half-waves of amplitude ``f_pos``, negative ones ``f_neg`` (peak max of the two).
    fy: ``fy_amp`` sine. vx = vy/2 = ``v_amp`` sin(2 pi 0.5 t) plus white noise ``vel_noise`` (m/s): true peak
    |a_x| = pi v_amp. Position on a circle of ``radius_m`` around the centre: disturbance = radius.
    """
    rng = np.random.default_rng(seed)
    n = int(duration_s * 1000) + 1
    t = np.arange(n) / 1000.0
    s = np.sin(2 * np.pi * 0.5 * t)
    out = np.zeros((n, len(TRACE_COLUMNS)))
    out[:, COL["t"]] = t
    out[:, COL["tick"]] = np.arange(n)
    out[:, COL["fx"]] = np.where(s > 0, f_pos * s, f_neg * s)
    out[:, COL["fy"]] = fy_amp * s
    out[:, COL["vx"]] = v_amp * s + rng.normal(0, vel_noise, n)
    out[:, COL["vy"]] = 0.5 * v_amp * s + rng.normal(0, vel_noise, n)
    theta = 2 * np.pi * 0.3 * t
    out[:, COL["px"]] = radius_m * np.cos(theta)
    out[:, COL["py"]] = radius_m * np.sin(theta)
    return out


#: Exp 1 ratings per condition for 14 participants (1 weak, 2 normal, 3 high, 4 too high): 9/14 = 64 % rate
#: condition 2 "high", as in the paper.
EXP1_RATINGS = {
    "1": [1, 2, 2, 2, 1, 2, 2, 2, 3, 2, 1, 2, 2, 3],
    "2": [3, 3, 2, 3, 3, 2, 3, 3, 2, 3, 3, 2, 2, 3],
    "3": [4, 3, 3, 4, 3, 3, 4, 3, 3, 4, 3, 3, 4, 3],
}


def exp1_tree(root: Path, n: int = 14, pilot: bool = False, duration_s: float = 4.0) -> dict:
    """An Exp 1 tree of ``n`` participants with known per-trace truths; returns ``{(p, cond): truth dict}``."""
    write_dataset(root, pilot)
    truth = {}
    rng = np.random.default_rng(7)
    for i in range(n):
        p = f"P{i + 1:02d}"
        traces, ratings = {}, []
        for k, cond in enumerate(EXP1_CONDITIONS):
            c = cond["id"]
            scale = 1.0 + 0.1 * rng.standard_normal()
            f_pos, f_neg = 3.0 * cond["peak_N"] * scale, 2.5 * cond["peak_N"] * scale * rng.uniform(0.8, 1.3)
            v_amp = 0.05 * (k + 1) * rng.uniform(0.8, 1.2)
            radius = 1e-4 * (k + 1) ** 3 * rng.uniform(0.8, 1.2)
            fy_amp = 0.5 * cond["peak_N"]
            traces[c] = exp1_trace(
                f_pos, f_neg, fy_amp, v_amp, radius, duration_s=duration_s, vel_noise=2e-4, seed=100 * i + k
            )
            truth[(p, c)] = {
                "force_x_N": max(f_pos, f_neg),
                "force_x_pos_N": f_pos,
                "force_x_neg_N": f_neg,
                "force_y_N": fy_amp,
                "velocity_x_mps": v_amp,
                "acceleration_x_mps2": np.pi * v_amp,
                "disturbance_m": radius,
                "rating": EXP1_RATINGS[c][i % 14],
            }
            ratings.append((c, "exp1_force_rating", "force", str(EXP1_RATINGS[c][i % 14])))
        write_session(root, p, "exp1", EXP1_CONDITIONS, ["1", "2", "3"], ratings, traces, pilot=pilot)
    return truth
