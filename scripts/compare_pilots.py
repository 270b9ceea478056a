"""Compare two pilot study trees run with the same participants and seed under two controller settings.

    python scripts/compare_pilots.py A B [--experiment exp2]

Prints how many participant x condition rating rows are identical (every questionnaire item, read with
:func:`analysis.load.load_sessions`, the analysis' own reader), then, per condition summary of session.json
(peak forces in N, RMS error in m, hits, ...), the largest and the mean absolute difference between A and B, and
the faults of each. Exit 2, one line, when a tree is not a study tree or the two do not hold the same
participants and conditions. Used for the ``mpc_delay_ticks`` A/B of docs/realtime.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from analysis.load import Study, load_sessions  # noqa: E402
from experiment.errors import UserError  # noqa: E402

METRICS = ("peak_force_N", "peak_command_N", "peak_mpc_force_N", "rms_error_m", "peak_disturbance_m", "hits",
           "misses", "time_at_force_bound_s")  # fmt: skip


def summaries(study: Study) -> dict[tuple[str, str], dict]:
    """(participant, condition id) -> the summary of its last attempt, from the session.json each of ``study``'s
    sessions was read from."""
    out = {}
    for ses in study.sessions:
        sj = ses["session"]
        for c in sj["conditions"]:
            if c.get("attempts"):
                out[(ses["participant"], c["id"])] = c["attempts"][-1].get("summary") or {}
    return out


def compare(a: Path, b: Path, experiment: str = "exp2") -> dict:
    """The comparison as a mapping: ``rows``, ``identical_rows``, ``faults`` (A, B) and ``metrics`` (name ->
    max_abs_diff, mean_abs_diff); ValueError when the trees do not hold the same participants and conditions."""
    study_a = load_sessions(a, experiment, include_pilot=True)
    study_b = load_sessions(b, experiment, include_pilot=True)
    ra, rb = study_a.ratings, study_b.ratings
    key = ["participant", "condition"]
    ra, rb = ra.sort_values(key).reset_index(drop=True), rb.sort_values(key).reset_index(drop=True)
    if ra[key].astype(str).values.tolist() != rb[key].astype(str).values.tolist():
        raise ValueError("their rated participants and conditions differ")
    items = [c for c in ra.columns if c not in ("participant", "condition", "position")]
    same = (ra[items].fillna(-1e9).to_numpy() == rb[items].fillna(-1e9).to_numpy()).all(axis=1)
    sa, sb = summaries(study_a), summaries(study_b)
    if set(sa) != set(sb):
        raise ValueError("their sessions' participants and conditions differ")
    metrics = {}
    for m in METRICS:
        d = [abs(sa[k][m] - sb[k][m]) for k in sa if sa[k].get(m) is not None and sb[k].get(m) is not None]
        if d:
            metrics[m] = {"max_abs_diff": float(np.max(d)), "mean_abs_diff": float(np.mean(d))}
    faults = (sum(1 for s in sa.values() if s.get("fault")), sum(1 for s in sb.values() if s.get("fault")))
    return {"rows": len(ra), "identical_rows": int(same.sum()), "faults": faults, "metrics": metrics}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--experiment", default="exp2")
    args = ap.parse_args(argv)
    try:
        res = compare(args.a, args.b, args.experiment)
    except UserError as exc:  # a tree the analysis' reader refuses (its message names the file)
        print(f"compare_pilots: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"compare_pilots: {args.a} and {args.b}: {exc}", file=sys.stderr)
        return 2
    print(f"rating rows identical: {res['identical_rows']} of {res['rows']} (participant x condition, every item)")
    print(f"{'summary':24s} {'max |A-B|':>12s} {'mean |A-B|':>12s}")
    for m, v in res["metrics"].items():
        print(f"{m:24s} {v['max_abs_diff']:12.4f} {v['mean_abs_diff']:12.4f}")
    print(f"conditions that faulted: A {res['faults'][0]}, B {res['faults'][1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
