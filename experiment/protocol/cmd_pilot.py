"""``phri pilot PROTOCOL --participants N --seed S [--data DIR] [--jobs N | --scheduler ADDR] [--no-traces]``.

The whole study headless, in virtual time: per participant the same objects as a real run (sim device, control
chain, supervisor, recorder, task) paced by a virtual clock; simulated participants ``P01..PNN`` drawn from ``S``
(experiment.humans.population) play the task and answer the questionnaires through the response model
(experiment.humans.responses). The protocol's own seed still draws the orders, first targets and directions,
exactly as for real participants. Everything goes to a pilot tree (default ``data/pilot``) and is marked pilot in
every file; a real tree is refused.

Participants are independent units (:mod:`experiment.parallel`): ``--jobs 1`` runs them one after the other in this
process, ``--jobs N`` on a local Dask cluster, ``--scheduler`` on an existing one; every random stream derives from
(seed, participant, condition), so the tree is the same in every mode (timing fields excepted). Each unit writes
only its own session (sourcedata/ and BIDS folders); in parallel mode this process creates the dataset metadata
(dataset_description.json with GeneratedBy, README, participants.json) and lists every participant in
participants.tsv (in id order) before any unit starts, so no two writers share a file. ``--no-traces`` deletes each
condition's 1 kHz trace once its summary and ratings are recorded (ratings, events and per-condition summaries
stay; ``phri identify`` and ``phri replay`` need traces); session.json says ``"traces_kept": false``.
A tqdm progress bar (per participant) runs on stderr; the wall time against the simulated time is printed.
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path
from typing import Any

from experiment.errors import UserError

SIGNALS: Any = None  # the serial pilot's installed Signals (this process only; Dask workers never get signals)
#: What :func:`pilot_participant` imports: loaded before a local cluster forks its workers (experiment.parallel).
UNIT_MODULES = (
    "experiment.humans.participant",
    "experiment.protocol.executors",
    "experiment.protocol.runner",
    "experiment.storage.session",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from experiment import parallel

    parser.add_argument("protocol", help="protocol YAML file (schema phri-protocol/1)")
    parser.add_argument("--participants", type=int, required=True, metavar="N", help="number of participants")
    parser.add_argument("--seed", type=int, required=True, metavar="S", help="seed of the simulated participants")
    parser.add_argument("--data", type=Path, default=Path("data/pilot"), help="pilot tree (default: data/pilot)")
    parser.add_argument(
        "--no-traces", action="store_true", help="keep ratings, events and per-condition summaries only (no traces)"
    )
    parallel.add_arguments(parser, "participants")


def participant_ids(n: int) -> list[str]:
    """``P01..PNN`` (``P001..`` beyond 99)."""
    width = max(2, len(str(n)))
    return [f"P{k:0{width}d}" for k in range(1, n + 1)]


def remove_trace(session_dir: Path, stem_name: str) -> None:
    """Delete one recorded trace (``--no-traces``): its ``.f64`` samples and ``.json`` column dictionary."""
    for ext in (".f64", ".json"):
        (session_dir / (stem_name + ext)).unlink(missing_ok=True)


def pilot_participant(
    protocol_path: str, protocol_sha256: str, data: str, pid: str, seed: int, keep_traces: bool
) -> dict[str, Any]:
    """One simulated participant's whole session into ``data`` (a Dask unit). Returns ``{participant, status,
    reason, sim_s}``; status ``not started`` when a signal stopped the serial pilot before this participant."""
    from experiment.humans.participant import simulated as simulated_participant
    from experiment.protocol.console import Console
    from experiment.protocol.executors import VirtualExecutor, device_settings
    from experiment.protocol.loader import load_protocol
    from experiment.protocol.ordering import draw
    from experiment.protocol.runner import SessionRunner, chain_config
    from experiment.protocol.signals import Signals
    from experiment.storage.session import StudyTree

    signals = SIGNALS if SIGNALS is not None else Signals()
    if signals.reason is not None:
        return {"participant": pid, "status": "not started", "reason": signals.reason, "sim_s": 0.0}
    proto = load_protocol(protocol_path)
    if proto.sha256 != protocol_sha256:
        raise UserError(f"{protocol_path}: changed while the pilot ran (sha256 differs); start again")
    tree = StudyTree(Path(data), pilot=True)
    draws = draw(proto, pid)
    dev = device_settings(proto, "sim", draws.conditions[0])
    ex = VirtualExecutor(dev["device_kw"], chain_config(proto, draws.order[0]), None)
    extra: dict[str, Any] = {"device": {"backend": "sim", **dev}, "pilot_seed": seed}
    if not keep_traces:
        extra["traces_kept"] = False
    runner = SessionRunner(
        proto,
        tree,
        pid,
        ex,
        Console(out=io.StringIO(), interactive=False),  # per-condition lines are not shown (the bar is)
        signals,
        sim=simulated_participant(proto, seed, pid),
        virtual=True,
        extra=extra,
    )

    def drop_traces(cid: str, status: str) -> None:
        for att in runner.session.condition(cid)["attempts"]:
            remove_trace(runner.session.dir, att["stem"])

    if not keep_traces:
        runner.on_condition = drop_traces
    try:
        status, reason = runner.run()
    finally:
        ex.close()
        if not keep_traces and runner.session is not None:  # also what an interrupted condition left
            for c in runner.session.meta["conditions"]:
                drop_traces(c["id"], "")
    return {"participant": pid, "status": status, "reason": reason, "sim_s": ex.sim_s}


def run(args: argparse.Namespace) -> int:
    global SIGNALS
    from experiment import parallel
    from experiment.humans.participant import simulated
    from experiment.protocol.loader import load_protocol
    from experiment.protocol.signals import Signals
    from experiment.storage.session import StudyTree

    if not 1 <= args.participants <= 9999:
        raise UserError(f"--participants: must be 1..9999, got {args.participants}")
    if args.seed < 0:
        raise UserError(f"--seed: must be >= 0, got {args.seed}")
    parallel.check_jobs(args.jobs, args.scheduler)
    proto = load_protocol(args.protocol)
    pids = participant_ids(args.participants)
    simulated(proto, args.seed, pids[0])  # simulated_participant is validated before the tree is touched
    tree = StudyTree(args.data, pilot=True)  # dataset_description.json, participants.tsv: created here, one writer
    for pid in pids:  # refuse before writing anything
        d = tree.session_dir(pid, proto.experiment)
        if d.exists():
            raise UserError(f"{d}: session exists; refusing to overwrite (choose another --data)")
    serial = args.jobs == 1 and args.scheduler is None
    if not serial:
        for pid in pids:  # listed here, in id order, so that no two units append to participants.tsv
            tree.add_participant(pid, "simulated")  # a pilot participant is simulated (handle and answers)
        # the dataset metadata (GeneratedBy, README, participants.json) written here too: the units find it current
        from experiment import __version__
        from experiment.storage import bids

        bids.note_protocol(tree.layout, proto.experiment, proto.sha256, __version__, True)
    units = [
        (str(Path(args.protocol).resolve()), proto.sha256, str(tree.root), pid, args.seed, not args.no_traces)
        for pid in pids
    ]
    state = {"sim": 0.0}

    def done(i: int, res: dict[str, Any]) -> None:
        state["sim"] += res["sim_s"]

    def line(i: int, res: dict[str, Any], n_done: int) -> str:
        return f"pilot: {res['participant']} {res['status']} ({n_done}/{len(pids)}, sim {state['sim']:.0f} s)"

    t0 = time.perf_counter()
    if serial:
        SIGNALS = Signals().install()
    try:
        results = parallel.run_units(
            pilot_participant,
            units,
            jobs=args.jobs,
            scheduler=args.scheduler,
            desc="pilot",
            unit="participant",
            on_done=done,
            line=line,
            preload=UNIT_MODULES,
        )
    finally:
        signals, SIGNALS = SIGNALS, None
        if signals is not None:
            signals.restore()
    wall = time.perf_counter() - t0
    sim_total = state["sim"]
    factor = sim_total / wall if wall > 0 else float("inf")
    n_done = sum(r["status"] == "completed" for r in results)
    print(f"{tree.root}: {n_done}/{len(pids)} pilot sessions completed ({proto.experiment}, seed {args.seed})")
    print(f"simulated {sim_total:.1f} s of conditions in {wall:.1f} s wall time: {factor:.1f}x real time")
    if signals is not None and signals.signum:
        return 128 + signals.signum
    return 0 if n_done == len(pids) else 1
