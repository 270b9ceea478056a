"""``phri demo [--out DIR]``: the whole study headless on the simulated device, end to end.

1. Experiment 1 pilot (``protocols/exp1_pilot.yaml``) for 14 simulated participants (virtual time);
2. ``phri identify`` on it -> ``DIR/constraints.yaml`` (the identified force, velocity, acceleration limits);
3. Experiment 2 pilot for 16 participants with a copy of ``protocols/exp2_pilot.yaml`` whose constraints are
   replaced by ``constraints_file: DIR/constraints.yaml`` (so its force levels are the identified ones);
4. ``phri analyze`` -> Table II, the omnibus table and Fig. 9 in ``DIR/analysis``; both are printed.

Every step is the real command (same code path as a user typing it); the data are pilot data and stay marked so.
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


def exp2_protocol_with_constraints(src: Path, constraints: Path, dst: Path) -> Path:
    """Copy the Exp 2 protocol with its ``constraints`` block replaced by ``constraints_file: <constraints>``."""
    text = src.read_text(encoding="utf-8")
    new, n = re.subn(r"(?m)^constraints:.*$", f"constraints_file: {constraints.resolve()}", text)
    if n != 1:
        raise UserError(f"{src}: constraints: expected exactly one top-level 'constraints:' line to replace")
    dst.write_text(new, encoding="utf-8")
    return dst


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
                                "--seed", seed, "--data", str(exp1_data)])  # fmt: skip
    step("identify", ["identify", str(exp1_data), "--out", str(constraints), "--include-pilot"])
    protocol2 = exp2_protocol_with_constraints(args.exp2_protocol, constraints, out / "exp2_identified.yaml")
    step("Experiment 2 pilot", ["pilot", str(protocol2), "--participants", str(args.exp2_participants),
                                "--seed", seed, "--data", str(exp2_data)])  # fmt: skip
    step("analyze", ["analyze", str(exp2_data), "--out", str(out / "analysis"), "--include-pilot"])
    print(f"\ndemo finished in {time.perf_counter() - t_all:.1f} s; outputs in {out}", file=sys.stderr)
    return 0
