"""``phri pilot PROTOCOL --participants N --seed S [--data DIR]``: the whole study headless, in virtual time.

One process, the same objects as a real run (sim device, control chain, supervisor, recorder, task) paced by a
virtual clock; simulated participants ``P01..PNN`` drawn from ``S`` (experiment.humans.population) play the task
and answer the questionnaires through the response model (experiment.humans.responses). The protocol's own seed
still draws the orders, first targets and directions, exactly as for real participants. Everything goes to a
pilot tree (default ``data/pilot``) and is marked pilot in every file; a real tree is refused. A tqdm progress
bar runs on stderr; the wall time against the simulated time is printed at the end.
"""

from __future__ import annotations

import argparse
import io
import sys
import time
from pathlib import Path

from experiment.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("protocol", help="protocol YAML file (schema phri-protocol/1)")
    parser.add_argument("--participants", type=int, required=True, metavar="N", help="number of participants")
    parser.add_argument("--seed", type=int, required=True, metavar="S", help="seed of the simulated participants")
    parser.add_argument("--data", type=Path, default=Path("data/pilot"), help="pilot tree (default: data/pilot)")


def participant_ids(n: int) -> list[str]:
    """``P01..PNN`` (``P001..`` beyond 99)."""
    width = max(2, len(str(n)))
    return [f"P{k:0{width}d}" for k in range(1, n + 1)]


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from experiment.protocol.console import Console
    from experiment.protocol.loader import load_protocol
    from experiment.protocol.ordering import draw
    from experiment.protocol.runner import (
        SessionRunner,
        Signals,
        VirtualExecutor,
        chain_config,
        device_settings,
        simulated,
    )
    from experiment.storage.session import StudyTree

    if not 1 <= args.participants <= 9999:
        raise UserError(f"--participants: must be 1..9999, got {args.participants}")
    if args.seed < 0:
        raise UserError(f"--seed: must be >= 0, got {args.seed}")
    proto = load_protocol(args.protocol)
    pids = participant_ids(args.participants)
    simulated(proto, args.seed, pids[0])  # simulated_participant is validated before the tree is touched
    tree = StudyTree(args.data, pilot=True)
    for pid in pids:  # refuse before writing anything
        d = tree.session_dir(pid, proto.experiment)
        if d.exists():
            raise UserError(f"{d}: session exists; refusing to overwrite (choose another --data)")
    console = Console(out=io.StringIO(), interactive=False)  # per-condition lines are not shown (tqdm is)
    signals = Signals().install()
    n_cond = len(proto.conditions)
    # a progress bar on a terminal; in a log or a pipe (CI, `phri demo > log`) one plain line per participant
    tty = sys.stderr.isatty()
    bar = tqdm(
        total=len(pids) * n_cond, unit="cond", file=sys.stderr, desc="pilot", dynamic_ncols=True, disable=not tty
    )
    sim_total, t0 = 0.0, time.perf_counter()
    statuses: dict[str, str] = {}
    try:
        for pid in pids:
            draws = draw(proto, pid)
            dev = device_settings(proto, "sim", draws.conditions[0])
            ex = VirtualExecutor(dev["device_kw"], chain_config(proto, draws.order[0]), None)
            runner = SessionRunner(
                proto,
                tree,
                pid,
                ex,
                console,
                signals,
                sim=simulated(proto, args.seed, pid),
                virtual=True,
                extra={"device": {"backend": "sim", **dev}, "pilot_seed": args.seed},
            )
            done_before = bar.n
            runner.on_condition = lambda cid, st: bar.update(1)
            try:
                status, reason = runner.run()
            finally:
                ex.close()
                sim_total += ex.sim_s
            statuses[pid] = status
            bar.update(pid_index_end(bar.n, done_before, n_cond))
            bar.set_postfix_str(f"{pid} {status} sim {sim_total:.0f} s")
            if not tty:
                print(f"pilot: {pid} {status} ({len(statuses)}/{len(pids)}, sim {sim_total:.0f} s)", file=sys.stderr)
            if status == "aborted":
                break
    finally:
        bar.close()
        signals.restore()
    wall = time.perf_counter() - t0
    factor = sim_total / wall if wall > 0 else float("inf")
    done = sum(s == "completed" for s in statuses.values())
    print(f"{tree.root}: {done}/{len(pids)} pilot sessions completed ({proto.experiment}, seed {args.seed})")
    print(f"simulated {sim_total:.1f} s of conditions in {wall:.1f} s wall time: {factor:.1f}x real time")
    if signals.signum:
        return 128 + signals.signum
    return 0 if done == len(pids) else 1


def pid_index_end(n: int, before: int, n_cond: int) -> int:
    """Progress increment that completes one participant's share of the bar."""
    return max(0, before + n_cond - n)
