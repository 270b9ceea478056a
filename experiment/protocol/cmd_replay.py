"""``phri replay SESSION_DIR_OR_TRACE [--set controller.mpc.lam=0.7 ...] --out DIR``: the CLI of
:mod:`experiment.protocol.replay` (what it does and writes is described there). Writes ``comparison.csv`` /
``comparison.json`` and the replayed traces into ``--out`` (never replacing a file) and prints the comparison.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any

from experiment.errors import UserError
from experiment.protocol.replay import METRICS, configure, find_traces, parse_sets, replay_trace, session_summary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", type=Path, help="session folder (sub-P07/exp2) or one trace (.f64/.json/stem)")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="change controller.* or limits.* (repeatable)"
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder (replayed traces, comparison)")
    parser.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="sweep: one replay per combination of the values (repeatable; e.g. controller.mpc.lam=0.3,0.5,0.7)",
    )
    from experiment import parallel

    parallel.add_arguments(parser, "grid points")


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def run(args: argparse.Namespace) -> int:
    if args.grid:
        from experiment.protocol.replay_grid import run_grid

        return run_grid(args)
    sets = parse_sets(args.set)
    stems = find_traces(args.source)
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: not a directory")
    targets = [out / "comparison.csv", out / "comparison.json"]
    targets += [out / (s.name + ext) for s in stems for ext in (".f64", ".json")]
    for t in targets:
        if t.exists():
            raise UserError(f"{t}: exists; refusing to overwrite (choose another --out)")
    for stem in stems:  # every trace's controller is checked before anything is written
        configure(stem, sets, args.set)
    out.mkdir(parents=True, exist_ok=True)
    rows, conds = [], []
    for stem in stems:
        rec, new, info = replay_trace(stem, out / stem.name, sets, args.set)
        recorded_events = session_summary(stem)
        for k in ("hits", "misses"):
            rec[k] = recorded_events.get(k, rec.get(k))
        conds.append({"trace": str(stem), "replayed": str(out / stem.name), "recorded": rec, "replay": new, **info})
        for m in METRICS:
            a, b = rec.get(m), new.get(m)
            diff = b - a if isinstance(a, int | float) and isinstance(b, int | float) else None
            rows.append({"trace": stem.name, "metric": m, "recorded": a, "replayed": b, "difference": diff})
    with open(targets[0], "x", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=["trace", "metric", "recorded", "replayed", "difference"])
        w.writeheader()
        w.writerows(rows)
    with open(targets[1], "x", encoding="utf-8") as fh:
        json.dump({"source": str(args.source), "set": list(args.set), "conditions": conds}, fh, indent=2)
        fh.write("\n")
    print(f"replay of {args.source} with {' '.join(args.set) or 'the recorded controller'}")
    print(f"{'trace':<16} {'metric':<26} {'recorded':>11} {'replayed':>11} {'difference':>11}")
    for r in rows:
        print(
            f"{r['trace']:<16} {r['metric']:<26} {_fmt(r['recorded']):>11} {_fmt(r['replayed']):>11} "
            f"{_fmt(r['difference']):>11}"
        )
    print(f"wrote {targets[0]}, {targets[1]} and {len(stems)} replayed trace(s) in {out}")
    return 0
