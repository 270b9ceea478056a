"""``phri power PROTOCOL [--population NAME|FILE] --n 8:40:4 --sims 1000 [--correction none|holm|bonferroni]
[--alpha 0.05] [--set controller.K=V ...] [--jobs N | --scheduler ADDR] --out DIR``.

Simulation-based power of the Experiment 2 analysis (docs/power.md): per sample size, ``--sims`` whole studies
from the fast path (:mod:`analysis.power_sim`), each analysed as ``phri analyze`` would (:mod:`analysis.power`).
First the closed-loop cache of the protocol (+ ``--set`` controller changes) is completed in ``--cache`` (default
``OUT/fastpath``; reused by later runs with the same protocol, controller and code); then the studies run in
chunks as Dask tasks. Writes ``power.csv``, ``power.json``, ``needed_n.csv``, ``power.png`` / ``power.pdf`` (never
replacing files unless ``--force``) and prints the needed-n table for ``--correction``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from experiment.errors import UserError

OUTPUTS = ("power.csv", "power.json", "needed_n.csv", "power.png", "power.pdf")
#: What the units import (the closed-loop participants and the study chunks): loaded before a local cluster forks
#: its workers (experiment.parallel.dask_client).
UNIT_MODULES = (
    "analysis.power_sim",
    "analysis.power_fast",
    "experiment.protocol.fastpath",
    "experiment.protocol.runner",
)
CHUNK = 250  # studies per Dask task (the results do not depend on it: every study has its own streams)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from experiment import parallel
    from experiment.protocol.fastpath import CACHE_PARTICIPANTS

    parser.add_argument("protocol", help="Experiment 2 protocol YAML (e.g. protocols/exp2.yaml)")
    parser.add_argument("--population", default="paper", help="named population or a population file (default: paper)")
    parser.add_argument("--n", default="8:40:4", help="sample sizes: START:STOP:STEP or a,b,c (default 8:40:4)")
    parser.add_argument("--sims", type=int, default=1000, help="simulated studies per sample size (default 1000)")
    parser.add_argument(
        "--correction",
        choices=("none", "holm", "bonferroni"),
        default="holm",
        help="correction of the printed needed-n table and the figure (default holm; the files hold all three)",
    )
    parser.add_argument("--alpha", type=float, default=0.05, help="significance level (default 0.05)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the simulated studies (default 1)")
    parser.add_argument(
        "--set", action="append", default=[], metavar="controller.K=V", help="change the controller (repeatable)"
    )
    parser.add_argument("--cache", type=Path, help="closed-loop cache folder (default: OUT/fastpath)")
    parser.add_argument(
        "--cache-participants",
        type=int,
        default=CACHE_PARTICIPANTS,
        metavar="N",
        help=f"closed-loop participants in the cache (default {CACHE_PARTICIPANTS})",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--force", action="store_true", help="replace existing output files in --out")
    parallel.add_arguments(parser, "closed-loop participants and simulated studies")


def check_args(args: argparse.Namespace) -> list[int]:
    from analysis.power_sim import load_population, parse_n_grid
    from experiment import parallel

    ns = parse_n_grid(args.n)
    if not 1 <= args.sims <= 1_000_000:
        raise UserError(f"--sims: must be 1..1000000, got {args.sims}")
    if not 0.0 < args.alpha < 1.0:
        raise UserError(f"--alpha: must be in (0, 1), got {args.alpha}")
    if args.seed < 0:
        raise UserError(f"--seed: must be >= 0, got {args.seed}")
    if not 1 <= args.cache_participants <= 9999:
        raise UserError(f"--cache-participants: must be 1..9999, got {args.cache_participants}")
    parallel.check_jobs(args.jobs, args.scheduler)
    load_population(args.population)
    if args.out.exists() and not args.out.is_dir():
        raise UserError(f"{args.out}: not a directory")
    if not args.force:
        for name in OUTPUTS:
            if (args.out / name).exists():
                raise UserError(f"{args.out / name}: already exists; choose another --out or pass --force")
    return ns


def compute(args: argparse.Namespace, ns: list[int], client: Any = None) -> dict[str, Any]:
    """Cache, simulation and power tables (no files but the cache); ``client`` reuses an open Dask client."""
    from analysis.power import needed_n, power_table, undefined_counts
    from analysis.power_sim import load_population, merge_chunks, simulate_chunk
    from experiment import parallel
    from experiment.protocol import fastpath as fp

    proto = fp.load_with_overrides(args.protocol, args.set)
    if proto.task != "targets":
        raise UserError(f"{args.protocol}: task: phri power needs an Experiment 2 (targets) protocol")
    if proto.stop_on:
        raise UserError(f"{args.protocol}: stop_on: phri power's fast path does not model stop rules (Exp 2 has none)")
    population = load_population(args.population)
    cids = [c.id for c in proto.conditions]
    cache_dir = args.cache if args.cache is not None else args.out / "fastpath"
    t0 = time.perf_counter()

    closed_loop_map = parallel.mapper(
        client=client, desc="closed loop", unit="participant",
        line=lambda i, r, d: f"power: closed-loop {r['participant']} {r['status']} ({d} done)",
    )  # fmt: skip
    cache = fp.build_cache(
        args.protocol, args.set, n=args.cache_participants, folder=cache_dir, map_fn=closed_loop_map,
        progress=lambda msg: print(msg, file=sys.stderr),
    )  # fmt: skip
    t_cache = time.perf_counter() - t0
    chunks = [list(range(a, min(a + CHUNK, args.sims))) for a in range(0, args.sims, CHUNK)]
    units = [(str(args.protocol), list(args.set), cache, population, args.seed, c, max(ns), ns) for c in chunks]
    parts = parallel.run_units(
        simulate_chunk, units, client=client, desc="power", unit="chunk",
        line=lambda i, r, d: f"power: chunk {d}/{len(units)} ({CHUNK} studies)",
    )  # fmt: skip
    res = merge_chunks(parts)
    power = power_table(res, ns, cids, args.alpha)
    return {
        "power": power,
        "needed": needed_n(power),
        "undefined": undefined_counts(res, ns, cids),
        "cache": cache,
        "cache_file": str(fp.cache_path(cache_dir, cache.key, cache.seed)),
        "population": population,
        "protocol": proto,
        "conditions": cids,
        "wall_cache_s": t_cache,
        "wall_studies_s": time.perf_counter() - t0 - t_cache,
    }


def needed_text(needed: Any, correction: str) -> str:
    """The needed-n table of one correction as aligned text (``> grid`` when the grid never reaches the target)."""
    import pandas as pd

    sub = needed[needed["correction"].isin([correction, "none"] if correction != "none" else ["none"])]
    sub = sub[(sub["correction"] == correction) | sub["contrast"].str.startswith("omnibus")]
    lines = [f"{'measure':<22} {'contrast':<11} {'correction':<11} {'n(80%)':>7} {'n(90%)':>7}"]
    for _, r in sub.iterrows():
        cells = ["> grid" if pd.isna(v) else str(int(v)) for v in (r["n_80"], r["n_90"])]
        lines.append(f"{r['measure']:<22} {r['contrast']:<11} {r['correction']:<11} {cells[0]:>7} {cells[1]:>7}")
    return "\n".join(lines)


def figure(power: Any, correction: str, path_stem: Path, labels: dict[str, str] | None = None) -> list[Path]:
    """Power curves: one panel per measure, a line per contrast (``--correction``), omnibus dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from analysis.power import OMNIBUS, OMNIBUS_GG, power_column

    measures = list(dict.fromkeys(power["measure"]))
    fig, axes = plt.subplots(1, len(measures), figsize=(3.2 * len(measures), 3.2), sharey=True, squeeze=False)
    col = power_column(correction)
    for ax, m in zip(axes[0], measures, strict=True):
        sub = power[power["measure"] == m]
        for lab, g in sub.groupby("contrast", sort=False):
            omni = lab in (OMNIBUS, OMNIBUS_GG)
            if lab == OMNIBUS_GG:
                continue
            y = g["power"] if omni else g[col]
            name = "omnibus" if omni else "(" + ")-(".join(lab.split("-")) + ")"
            ax.plot(g["n"], y, "k--" if omni else "-o", ms=3, lw=1.2, label=name)
        for target in (0.8, 0.9):
            ax.axhline(target, color="0.7", lw=0.8, zorder=0)
        ax.set_title((labels or {}).get(m, m), fontsize=9)
        ax.set_xlabel("participants n")
        ax.set_ylim(0, 1.02)
    axes[0][0].set_ylabel(f"power ({'no correction' if correction == 'none' else correction})")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    paths = [path_stem.with_suffix(".png"), path_stem.with_suffix(".pdf")]
    for p in paths:
        fig.savefig(p, dpi=150)
    plt.close(fig)
    return paths


def run(args: argparse.Namespace) -> int:
    from experiment import parallel

    ns = check_args(args)
    t0 = time.perf_counter()
    with parallel.dask_client(args.jobs, args.scheduler, UNIT_MODULES) as client:
        res = compute(args, ns, client)
    wall = time.perf_counter() - t0
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    power, needed = res["power"], res["needed"]
    power.to_csv(out / "power.csv", index=False)
    needed.to_csv(out / "needed_n.csv", index=False)
    pop = res["population"]
    doc = {
        "format": "phri-power/1",
        "protocol": str(args.protocol),
        "protocol_sha256": res["protocol"].sha256,
        "set": list(args.set),
        "population": {"name": pop.name, "base": pop.base, "settings": pop.settings},
        "n": ns,
        "sims": args.sims,
        "alpha": args.alpha,
        "correction": args.correction,
        "seed": args.seed,
        "conditions": res["conditions"],
        "families": "Holm and Bonferroni over the pairwise contrasts of each measure (as table2.csv p_holm)",
        "cache": {
            "key": res["cache"].key,
            "file": res["cache_file"],
            "closed_loop_participants": len(res["cache"].usable),
        },
        "wall_s": {"total": wall, "cache": res["wall_cache_s"], "studies": res["wall_studies_s"]},
        "power": json.loads(power.to_json(orient="records")),
        "needed_n": json.loads(needed.to_json(orient="records")),
        "undefined": res["undefined"],
    }
    (out / "power.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    figure(power, args.correction, out / "power")
    print(f"power of {args.protocol} ({pop.name}, {args.sims} studies per n, alpha {args.alpha}, {args.correction})")
    print(needed_text(needed, args.correction))
    print(
        f"{args.sims} x {len(ns)} studies in {wall:.1f} s (closed-loop cache {res['wall_cache_s']:.1f} s, "
        f"{len(res['cache'].usable)} participants: {res['cache_file']})"
    )
    print("wrote " + ", ".join(str(out / n) for n in OUTPUTS))
    return 0
