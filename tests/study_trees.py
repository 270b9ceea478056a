"""Build study trees (docs/data-layout.md) for the analysis tests: real files, written with TimeseriesWriter."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from experiment.protocol.instruments import instrument_doc, load_instrument
from experiment.rt.recorder import COL, TRACE_COLUMNS
from experiment.storage.bids import write_run
from experiment.storage.layout import trace_name
from experiment.storage.session import StudyTree
from experiment.storage.timeseries import TimeseriesWriter
from tests.paths import FIXTURE_CSV

EXP2_CONDITIONS = [{"id": c, "force_N": f} for c, f in (("a", 6.25), ("b", 12.5), ("c", 25.0), ("d", 250.0))]
EXP1_CONDITIONS = [{"id": c, "peak_N": f} for c, f in (("1", 4.0), ("2", 8.0), ("3", 12.0))]


def write_dataset(root: Path, pilot: bool = False) -> None:
    """A new BIDS study tree (dataset_description.json, README, participants.tsv/.json) via StudyTree."""
    StudyTree(root, pilot=pilot)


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
    """One session in the layout of docs/data-layout.md: ``sourcedata/sub-<p>/ses-<experiment>/session.json``
    and raw ``cond-NN_<id>`` traces (``(n, len(TRACE_COLUMNS))`` arrays), then the BIDS run files of every
    condition that has ratings or a trace, written by ``experiment.storage.bids.write_run`` from rating rows
    ``(condition, instrument, item, value-text)`` (empty text = skipped). Returns the sourcedata folder."""
    tree = StudyTree(root, pilot=pilot)
    tree.add_participant(participant)
    d = tree.session_dir(participant, experiment)
    d.mkdir(parents=True)
    used = {r[0] for r in ratings} | set(traces or {})
    conds = []
    for c in conditions:
        idx = order.index(c["id"]) + 1
        done = c["id"] in used
        att = {"attempt": 1, "stem": trace_name(idx, c["id"]), "onset_s": 0.0, "status": "completed"}
        conds.append(
            {
                **c,
                "index": idx,
                "status": "completed" if done else "pending",
                "completed_attempt": 1 if done else None,
                "attempts": [att] if done else [],
            }
        )
    session = {
        "format": "phri-session/1",
        "participant": participant,
        "experiment": experiment,
        "pilot": pilot,
        "status": status,
        "order": order,
        "conditions": conds,
        "protocol_sha256": "0" * 64,
        "software_version": "test",
    }
    (d / "session.json").write_text(json.dumps(session, indent=2))
    for cond, rows in (traces or {}).items():
        idx = order.index(cond) + 1
        tw = TimeseriesWriter(d / trace_name(idx, cond), TRACE_COLUMNS, 1000.0, {"pilot": pilot})
        tw.append(rows)
        tw.close()
    rows_of = [
        {"condition": cond, "attempt": "1", "instrument": inst, "item": item, "value": value, "rt_s": "1.5"}
        for cond, inst, item, value in ratings
    ]
    docs = {i: instrument_doc(load_instrument(i)) for i in {r[1] for r in ratings}}
    for c in conds:
        if c["completed_attempt"] is None:
            continue
        if c["id"] not in (traces or {}):  # a run needs its trace: an empty one (header only) when none given
            TimeseriesWriter(d / trace_name(c["index"], c["id"]), TRACE_COLUMNS, 1000.0, {"pilot": pilot}).close()
        write_run(tree.layout, session, c, d, [], rows_of, docs)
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
    trace[:, COL["tick"]] = np.arange(50)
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
