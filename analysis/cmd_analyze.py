"""``phri analyze [DATA] [--ratings FILE.csv] --out DIR``: Experiment 2 RM-ANOVA, Table II, alpha, Fig. 9."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiment.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", nargs="?", type=Path, help="study tree (sub-P*/exp2/...) written by phri run/pilot")
    parser.add_argument("--ratings", type=Path, help="ratings CSV instead of a tree (shared/data/exp2_synth_SCHEMA.md)")
    parser.add_argument("--out", type=Path, required=True, help="output folder for tables and figures")
    parser.add_argument("--experiment", default="exp2", help="experiment folder name in the tree (default exp2)")
    parser.add_argument("--include-pilot", action="store_true", help="analyse pilot data (refused otherwise)")
    parser.add_argument(
        "--include-simulated", action="store_true", help="count sessions with a simulated handle or answers"
    )
    parser.add_argument("--force", action="store_true", help="replace existing output files in --out")
    parser.add_argument("--no-figures", action="store_true", help="skip Fig. 9")


def run(args: argparse.Namespace) -> int:
    from analysis.exp2 import analyze_study, write_results
    from analysis.load import load_sessions, read_ratings_csv
    from analysis.tables import FOOTNOTE, omnibus_text, table2_text

    if (args.data is None) == (args.ratings is None):
        raise UserError("phri analyze: give either DATA (a study tree) or --ratings FILE.csv, not both/neither")
    if args.ratings is not None:
        study = read_ratings_csv(args.ratings)
    else:
        study = load_sessions(
            args.data, experiment=args.experiment, include_pilot=args.include_pilot,
            include_simulated=args.include_simulated,
        )  # fmt: skip
        if study.excluded:
            names = ", ".join(f"{p} ({k})" for p, k in study.excluded)
            print(
                f"left out, simulated ({len(study.excluded)}): {names}; --include-simulated counts them",
                file=sys.stderr,
            )
    if len(study.incomplete):
        print(f"incomplete participants ({len(study.incomplete)}):", file=sys.stderr)
        for _, r in study.incomplete.iterrows():
            print(f"  {r['participant']} [{r['status']}]: missing {r['missing']}", file=sys.stderr)
    from analysis.methods import methods_paragraph

    res = analyze_study(study)
    paths = write_results(res, args.out, overwrite=args.force, figures=not args.no_figures)
    mark = ", PILOT" if study.pilot else ""
    participants = sorted(set(study.ratings["participant"].astype(str)))
    print(f"Participants ({study.source}{mark})")
    print(methods_paragraph(args.data, participants, f"Experiment {args.experiment.removeprefix('exp')}"))
    print()
    if res["tested"]:
        print(f"Table II: planned comparisons ({study.source}{mark})")
        print(table2_text(res["table2"], res["tested"], res["labels"]))
        print(f"Note. {FOOTNOTE}")
        print()
        print("Omnibus one-way RM-ANOVA (listwise deletion per measure)")
        print(omnibus_text(res["omnibus"], res["labels"]))
        print()
    if len(res["untested"]):
        print("not tested (their descriptives and figures are written; the reason says what is missing):")
        for r in res["untested"].itertuples():
            print(f"  {res['labels'].get(r.measure, r.measure)}: n = {r.n} complete; {r.reason}")
        print()
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
