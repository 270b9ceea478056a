"""``phri bench <name>``: the benchmarks whose figures the README and the issues quote.

``controller``, ``loop``, ``codec``, ``rate``, ``analysis`` and ``power`` measure the product and ship with it
(``experiment.bench``); ``faults`` and ``crash`` are harnesses that attack it, kept in the checkout's top-level
``harness/`` package, which ``pip install .`` does not ship: from a checkout they are found beside the
``experiment`` package; in an installed copy they say so.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from pathlib import Path

import experiment

BENCHES = {
    "controller": ("experiment.bench.controller", "per-tick GPC latency against cvxpy and the closed form"),
    "loop": ("experiment.bench.loop", "the 1 kHz real-time loop against an empty loop, and virtual time"),
    "codec": ("experiment.bench.codec", "one CAN frame on the host: codec against cantools, udp_multicast send/recv"),
    "rate": ("experiment.bench.mpc_rate", "closed-loop study behind the experiments' MPC period"),
    "faults": ("harness.faults", "fault matrix on the device path: time to zero force per fault"),
    "crash": ("harness.crash", "seeded SIGKILLs of headless sessions: data survived / samples lost"),
    "analysis": ("experiment.bench.analysis", "wall time of the Exp. 2 analysis of a session tree"),
    "power": ("experiment.bench.power", "phri power (10 sizes x 1000 studies) and the pilot --jobs 2 speed-up"),
}


def find_harness() -> bool:
    """Make the checkout's ``harness`` package importable (the folder holding the imported ``experiment``
    package, i.e. the clone); False in an installed copy without one. Its spawned children inherit the path."""
    if importlib.util.find_spec("harness") is not None:
        return True
    checkout = Path(experiment.__file__).resolve().parent.parent
    if not (checkout / "harness" / "__init__.py").is_file():
        return False
    sys.path.append(str(checkout))
    return True


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    find_harness()
    for name, (module, help_text) in BENCHES.items():
        sp = sub.add_parser(name, help=help_text, description=help_text)
        try:
            importlib.import_module(module).add_arguments(sp)
        except ModuleNotFoundError as exc:  # a bench whose module is missing from this checkout
            sp.set_defaults(missing=str(exc))


def run(args: argparse.Namespace) -> int:
    if getattr(args, "missing", None):
        raise SystemExit(f"phri bench {args.bench}: not available: {args.missing}")
    return int(importlib.import_module(BENCHES[args.bench][0]).run(args) or 0)
