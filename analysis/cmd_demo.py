"""``phri demo [--out DIR]``: the whole study headless on the simulated device, end to end.

1. Experiment 1 pilot (``protocols/exp1_pilot.yaml``) for 14 simulated participants (virtual time);
2. ``phri identify`` on it -> ``DIR/constraints.yaml`` (the identified force, velocity, acceleration limits);
3. Experiment 2 pilot for 16 participants with a copy of ``protocols/exp2_pilot.yaml`` whose constraints are
   replaced by ``constraints_file: DIR/constraints.yaml`` (so its force levels are the identified ones);
4. ``phri analyze`` -> Table II, the omnibus table and Fig. 9 in ``DIR/analysis``; both are printed;
5. the paper's Table II beside ours (:func:`compare_table2`): per cell the paper's F and p label as printed and
   ours (F with the corrected df F(1, n-1), our p label), and the number of cells whose significance (p < 0.05
   or not) agrees, and whose label is identical.

Every step is the real command (same code path as a user typing it); the data are pilot data and stay marked so.
``--jobs N`` / ``--scheduler ADDRESS`` are passed to both pilots (participants on Dask; results identical to serial).
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import time
from pathlib import Path

from experiment.errors import UserError
from experiment.resources import data_dir

PROTOCOLS = data_dir("protocols")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    p.add_argument("--seed", type=int, default=1, help="seed of the simulated participants")
    p.add_argument("--exp1-participants", type=int, default=14)
    p.add_argument("--exp2-participants", type=int, default=16)
    p.add_argument("--exp1-protocol", type=Path, default=PROTOCOLS / "exp1_pilot.yaml")
    p.add_argument("--exp2-protocol", type=Path, default=PROTOCOLS / "exp2_pilot.yaml")
    p.add_argument("--force", action="store_true", help="replace an existing demo folder")
    from experiment import parallel

    parallel.add_arguments(p, "participants of both pilots")


def exp2_protocol_with_constraints(src: Path, constraints: Path, dst: Path) -> Path:
    """Copy the Exp 2 protocol with its ``constraints`` block replaced by ``constraints_file: <constraints>``."""
    text = src.read_text(encoding="utf-8")
    new, n = re.subn(r"(?m)^constraints:.*$", f"constraints_file: {constraints.resolve()}", text)
    if n != 1:
        raise UserError(f"{src}: constraints: expected exactly one top-level 'constraints:' line to replace")
    dst.write_text(new, encoding="utf-8")
    return dst


def compare_table2(table2_csv: Path) -> str:
    """The paper's printed Table II beside ours (``table2.csv`` of ``phri analyze``), one line per cell, and the
    agreement counts."""
    import pandas as pd

    from analysis.paper_notes import CONTRASTS, LABELS, MEASURES, PRINTED, PRINTED_DF
    from analysis.tables import format_F, format_p

    ours = pd.read_csv(table2_csv).set_index(["measure", "contrast"])
    lines = [f"{'measure':<20}{'contrast':>9}  {'paper F':>14} {'p':>8}   {'ours F':>14} {'p':>8}  sig"]
    agree = same = total = 0
    for i, m in enumerate(MEASURES):
        df1, df2 = PRINTED_DF[m]
        for c in CONTRASTS:
            F_p, lab_p = PRINTED[c][i]
            if (m, c) not in ours.index:
                continue
            r = ours.loc[(m, c)]
            lab_o = format_p(float(r["p"]))
            # "< x" is significant; "= x" (a printed exact p) when x < 0.05, or = 0.01 as the paper's b-d
            sig_p = lab_p.startswith("<") or (lab_p.startswith("=") and float(lab_p[1:]) < 0.05)
            sig_o = float(r["p"]) < 0.05
            total += 1
            agree += sig_p == sig_o
            same += lab_p == lab_o
            paper_cell = f"F({df1},{df2}) {format_F(F_p)}"
            our_cell = f"F({int(r['df1'])},{int(r['df2'])}) {format_F(float(r['F']))}"
            lines.append(
                f"{LABELS[i]:<20}{c:>9}  {paper_cell:>14} {lab_p:>8}   {our_cell:>14} {lab_o:>8}  "
                f"{'agree' if sig_p == sig_o else 'DIFFER'}"
            )
    lines.append(
        f"significance (p < 0.05 or not) agrees in {agree} of {total} cells; identical p label in {same} of {total}"
        " (paper: printed labels, its df as printed; ours: uncorrected p, F(1, n-1))"
    )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from experiment.cli import main

    out: Path = args.out
    if out.exists():
        if not args.force:
            raise UserError(f"{out}: exists; refusing to overwrite (pass --force or another --out)")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    t_all = time.perf_counter()
    seed = str(args.seed)
    par = ["--jobs", str(args.jobs)] + (["--scheduler", args.scheduler] if args.scheduler else [])

    def step(title: str, argv: list[str]) -> None:
        print(f"\n== {title}: phri {' '.join(argv)}", flush=True)
        t0 = time.perf_counter()
        rc = main(argv)
        if rc != 0:
            raise SystemExit(rc)
        print(f"== {title}: {time.perf_counter() - t0:.1f} s", flush=True)

    exp1_data, exp2_data = out / "pilot-exp1", out / "pilot-exp2"
    constraints = out / "constraints.yaml"
    step("Experiment 1 pilot", ["pilot", str(args.exp1_protocol), "--participants", str(args.exp1_participants),
                                "--seed", seed, "--data", str(exp1_data), *par])  # fmt: skip
    step("identify", ["identify", str(exp1_data), "--out", str(constraints), "--include-pilot"])
    protocol2 = exp2_protocol_with_constraints(args.exp2_protocol, constraints, out / "exp2_identified.yaml")
    step("Experiment 2 pilot", ["pilot", str(protocol2), "--participants", str(args.exp2_participants),
                                "--seed", seed, "--data", str(exp2_data), *par])  # fmt: skip
    step("analyze", ["analyze", str(exp2_data), "--out", str(out / "analysis"), "--include-pilot"])
    print("\n== Table II: the paper beside this demo")
    print(compare_table2(out / "analysis" / "table2.csv"))
    print(f"\ndemo finished in {time.perf_counter() - t_all:.1f} s; outputs in {out}", file=sys.stderr)
    return 0
