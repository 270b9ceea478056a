"""``phri bench analysis``: wall time of the Exp. 2 analysis of a session tree (issue 5: 16 participants < 5 s).

Timed per repeat, in one process, against a baseline measured in the same run: *reading* every BIDS ``beh/*_beh.tsv``
of the tree with pandas (the I/O floor any analysis pays). The full analysis is what ``phri analyze`` does:
load and validate every session (``analysis.load``), score, RM-ANOVA + planned comparisons + Cronbach's alpha
(``analysis.exp2.analyze_study``), and write the tables and Fig. 9 (PNG + PDF) into a temporary folder. The
first repeat includes the one-time imports (pingouin, matplotlib): both the first and the median are printed.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from experiment.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("tree", type=Path, help="study tree (a data/ folder, or a pilot tree with --include-pilot)")
    p.add_argument("--include-pilot", action="store_true", help="accept a pilot tree (as phri analyze does)")
    p.add_argument("--experiment", default="exp2", help="experiment folder in each sub-*/ (default exp2)")
    p.add_argument("--repeat", type=int, default=3, help="timed repeats (default 3)")
    p.add_argument("--target-s", type=float, default=5.0, help="the issue's bound, printed beside the figure")


def _baseline(tree: Path, experiment: str) -> float:
    import pandas as pd

    t0 = time.perf_counter()
    for f in sorted(tree.glob(f"sub-*/ses-{experiment}/beh/*_beh.tsv")):  # what analysis.load reads
        pd.read_csv(f, sep="\t", dtype=str, keep_default_na=False)
    return time.perf_counter() - t0


def _full(tree: Path, experiment: str, include_pilot: bool) -> tuple[float, int]:
    from analysis.exp2 import analyze_study, write_results
    from analysis.load import load_sessions

    with tempfile.TemporaryDirectory(prefix="phri-bench-analysis-") as out:
        t0 = time.perf_counter()
        study = load_sessions(tree, experiment=experiment, include_pilot=include_pilot)
        write_results(analyze_study(study), Path(out))
        elapsed = time.perf_counter() - t0
    return elapsed, int(study.ratings["participant"].nunique())


def run(args: argparse.Namespace) -> int:
    """Print the per-repeat times, the median against the I/O baseline, and the target."""
    if args.repeat < 1:
        raise UserError(f"--repeat: must be >= 1, got {args.repeat}")
    if not args.tree.is_dir():
        raise UserError(f"{args.tree}: no such study tree")
    full: list[float] = []
    base: list[float] = []
    n = 0
    for i in range(args.repeat):
        base.append(_baseline(args.tree, args.experiment))
        t, n = _full(args.tree, args.experiment, args.include_pilot)
        full.append(t)
        print(f"  repeat {i + 1}: analysis {t:6.2f} s   baseline (read beh.tsv) {base[-1]:6.3f} s", flush=True)
    med, bmed = statistics.median(full), statistics.median(base)
    verdict = "met" if med < args.target_s else "NOT met"
    print(
        f"analysis of a {n}-participant tree (load, ANOVA, tables, Fig. 9): median {med:.2f} s, first {full[0]:.2f} s"
        f" (target < {args.target_s:g} s: {verdict}); baseline {bmed:.3f} s, {med / max(bmed, 1e-9):.0f}x the I/O floor"
    )
    return 0
