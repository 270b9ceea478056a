"""``phri population PROTOCOL [--population NAME] [--participants N] [--json FILE]``: a simulated population's
expected Experiment 2 results beside the paper's.

The ratings of N simulated participants (default 2000) come from the ratings fast path
(:mod:`experiment.protocol.fastpath`): closed-loop condition summaries of the protocol (+ ``--set`` controller
overrides), built once with the real loop in virtual time and cached under ``--cache`` (default
``out/fastpath``), then the population's response model. Printed and written (``--json``): per measure
(named as in ``table2.csv``) and contrast the population's |d_z| and the paper's sqrt(F / n), the condition means
and SDs, and the paper's means where it gives them (:mod:`analysis.effects`). The JSON is a list of objects with
keys ``measure, contrast, n, mean_a, mean_b, sd_a, sd_b, mean_diff, sd_diff, dz_population, dz_signed, dz_paper,
direction_paper, F_paper, n_paper, mean_a_paper, mean_b_paper, direction_agrees`` (``a``/``b`` = the contrast's
first / second condition).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from experiment.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("protocol", type=Path, help="Experiment 2 protocol YAML (e.g. protocols/exp2.yaml)")
    parser.add_argument("--population", default=None, help="population name (default: the default population)")
    parser.add_argument("--participants", type=int, default=2000, metavar="N", help="simulated participants")
    parser.add_argument("--seed", type=int, default=1, help="study seed of the simulated participants")
    parser.add_argument("--json", type=Path, help="write the rows as JSON (never replaces a file)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="controller.<path>=VALUE")
    parser.add_argument("--cache", type=Path, default=None, help="fast-path cache folder (default out/fastpath)")
    parser.add_argument(
        "--cache-participants", type=int, default=None, help="closed-loop participants in the cache (default 16)"
    )


def run(args: argparse.Namespace) -> int:
    from analysis.effects import condition_means, effect_table
    from experiment.humans.population import DEFAULT_POPULATION, check_population
    from experiment.protocol import fastpath as fp

    population = args.population or DEFAULT_POPULATION
    try:
        check_population(population)
    except ValueError as exc:
        raise UserError(f"--population: {exc}") from None
    if not 2 <= args.participants <= 1_000_000:
        raise UserError(f"--participants: must be 2..1000000, got {args.participants}")
    if args.json is not None and args.json.exists():
        raise UserError(f"{args.json}: already exists; refusing to overwrite")
    proto = fp.load_with_overrides(args.protocol, args.set)
    if proto.experiment != "exp2":
        raise UserError(f"{args.protocol}: experiment: phri population needs an Experiment 2 protocol")
    cache = fp.build_cache(
        args.protocol,
        args.set,
        n=args.cache_participants or fp.CACHE_PARTICIPANTS,
        folder=args.cache or fp.DEFAULT_FOLDER,
        progress=lambda msg: print(msg, file=sys.stderr),
    )
    ids = [f"P{k:0{max(2, len(str(args.participants)))}d}" for k in range(1, args.participants + 1)]
    study = fp.simulate_study(cache, population, args.seed, ids, proto)
    table = effect_table(study.ratings, study.instruments)
    means = condition_means(study.ratings, study.instruments)
    print(
        f"population {population}: {args.participants} simulated participants (seed {args.seed}) from "
        f"{len(cache.usable)} closed-loop ones (cache {cache.key[:12]})"
    )
    print(f"{'measure':<21}{'contrast':>9}{'|dz| pop':>10}{'|dz| paper':>11}{'diff':>8}{'dir':>5}")
    ok = 0
    for r in table.itertuples():
        good = abs(r.dz_population - r.dz_paper) <= 0.15 and r.direction_agrees
        ok += bool(good)
        print(
            f"{r.measure:<21}{r.contrast:>9}{r.dz_population:10.3f}{r.dz_paper:11.3f}"
            f"{r.dz_population - r.dz_paper:8.3f}{'ok' if r.direction_agrees else 'FLIP':>5}{'' if good else '  <-'}"
        )
    print(f"|d_z| within 0.15 of the paper's and in its direction: {ok} of {len(table)} cells")
    for m in ("comfort", "perceived_safety"):
        sub = means[means["measure"] == m]
        pop_s = "  ".join(f"{c} {v:7.2f}" for c, v in zip(sub["condition"], sub["mean"], strict=True))
        pap_s = "  ".join("   -   " if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:7.2f}"
                          for v in sub["mean_paper"])  # fmt: skip
        print(f"means {m:<17} population {pop_s}   paper {pap_s}")
    full = study.ratings.groupby("participant")["comfort"].apply(lambda s: bool(s.notna().all())).mean()
    print(f"participants with all four comfort answers: {full:.3f} (paper 14 of 16 = {14 / 16:.3f})")
    if args.json is not None:
        rows = [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
                for r in table.to_dict("records")]  # fmt: skip
        args.json.parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, "x", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)
            fh.write("\n")
        print(f"wrote {args.json}")
    return 0
