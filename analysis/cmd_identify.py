"""``phri identify DATA --out constraints.yaml``: Experiment 1 limits for the Experiment 2 protocol."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", type=Path, help="study tree with sub-P*/exp1/ sessions")
    parser.add_argument("--out", type=Path, required=True, help="constraint file to write (never overwritten)")
    parser.add_argument(
        "--rule",
        help="rule: key=value,... or a YAML file; keys max_rating (2), min_fraction (0.5), "
        "statistic (paper = of the participant-averaged traces, the default | mean|median|max of the "
        "per-participant peaks), axis (x = horizontal, the default | y | max)",
    )
    parser.add_argument("--include-pilot", action="store_true", help="use pilot data (refused otherwise)")
    parser.add_argument(
        "--include-simulated", action="store_true", help="count sessions with a simulated handle or answers"
    )
    parser.add_argument("--previous", type=Path, help="an earlier constraints file: warn when the limits moved")
    parser.add_argument("--fig", type=Path, help="write Fig. 8 to this stem (.png + .pdf); default beside --out")
    parser.add_argument("--no-figure", action="store_true", help="skip Fig. 8")


def run(args: argparse.Namespace) -> int:
    from analysis.identify import constraints_document, force_average, identify, parse_rule
    from experiment.errors import UserError
    from experiment.protocol.constraints import write_constraints

    rule = parse_rule(args.rule)
    fig_stem = args.fig or args.out.with_name(args.out.stem + "_fig8")
    targets = [args.out] + ([] if args.no_figure else [fig_stem.with_suffix(".png"), fig_stem.with_suffix(".pdf")])
    for target in targets:
        if target.exists():
            raise UserError(f"{target}: already exists; refusing to overwrite (choose another --out / --fig)")
    from analysis.identify import load_constraints
    from experiment.protocol.plausibility import limit_warnings

    res = identify(args.data, rule, include_pilot=args.include_pilot, include_simulated=args.include_simulated)
    study = res["study"]
    if study.excluded:
        names = ", ".join(f"{p} ({k})" for p, k in study.excluded)
        print(f"left out, simulated ({len(study.excluded)}): {names}; --include-simulated counts them", file=sys.stderr)
    previous = load_constraints(args.previous) if args.previous is not None else None
    res["warnings"] = limit_warnings(res["limits"], previous)
    for w in res["warnings"]:
        print(f"WARNING: {w}", file=sys.stderr)
    if len(study.incomplete):
        print(f"incomplete participants ({len(study.incomplete)}):", file=sys.stderr)
        for _, r in study.incomplete.iterrows():
            print(f"  {r['participant']} [{r['status']}]: missing {r['missing']}", file=sys.stderr)
    path = write_constraints(args.out, constraints_document(res))
    print(f"Experiment 1: {len(study.sessions)} sessions ({study.source}{', PILOT' if study.pilot else ''})")
    print(
        f"{'cond':<5} {'peak N':>7} {'n':>3} {'disturb um':>11} {'force N':>8} {'vel m/s':>8} {'acc m/s2':>9}  ratings"
    )
    for r in res["summary"].itertuples():
        rat = " ".join(f"{k}={v}" for k, v in r.ratings.items())
        print(
            f"{r.condition:<5} {r.peak_N:>7.3g} {r.n_traces:>3} {r.disturbance_m * 1e6:>11.1f} {r.force_N:>8.3f} "
            f"{r.velocity_mps:>8.3f} {r.acceleration_mps2:>9.3f}  {rat}  comfortable={r.fraction_comfortable:.0%}"
        )
    lim = res["limits"]
    print(
        f"identified (condition {lim['condition']}, rule {rule}): force {lim['force_N']:.3f} N, "
        f"velocity {lim['velocity_mps']:.3f} m/s, acceleration {lim['acceleration_mps2']:.3f} m/s^2"
    )
    print(f"wrote {path}")
    if not args.no_figure:
        from analysis.figures import fig8

        figs = fig8(force_average(study), fig_stem, study.conditions, pilot=bool(study.pilot))
        print("wrote " + ", ".join(str(p) for p in figs))
    return 0
