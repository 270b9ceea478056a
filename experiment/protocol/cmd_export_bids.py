"""``phri export-bids OLD_TREE --out DIR``: convert a study tree written by an earlier version (``phri-data/1``:
``dataset.json``, ``sub-P07/exp2/``) into the BIDS layout of ``docs/data-layout.md``.

The old tree is only read (never modified): each session's files are copied into ``DIR/sourcedata/sub-P07/
ses-exp2/`` as they are (session.json, the event and rating logs, every raw trace), and the BIDS files of each
completed condition are derived from them exactly as a run writes them (``Session.write_bids``). Old traces have
no device-clock column, so their motion files carry no LATENCY channel. ``DIR`` must not exist or be empty.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from experiment.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("tree", type=Path, help="study tree of an earlier version (with dataset.json)")
    parser.add_argument("--out", type=Path, required=True, help="new BIDS study tree (must not exist or be empty)")


def export_tree(old: Path, out: Path) -> list[tuple[str, str, int]]:
    """Convert ``old`` into ``out``; returns ``(participant, experiment, BIDS runs written)`` per session."""
    from experiment.protocol.instruments import instrument_doc, load_instrument
    from experiment.storage import bids
    from experiment.storage.ids import validate_experiment_name, validate_participant_id
    from experiment.storage.layout import OLD_DATASET, SESSION_JSON, is_old_tree
    from experiment.storage.session import Session, StudyTree

    old = Path(old)
    if not is_old_tree(old):
        raise UserError(f"{old / OLD_DATASET}: missing (not a tree of an earlier version; nothing to convert)")
    try:
        ds = json.loads((old / OLD_DATASET).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{old / OLD_DATASET}: unreadable ({exc})") from None
    if not isinstance(ds, dict) or ds.get("format") != "phri-data/1":
        raise UserError(f"{old / OLD_DATASET}: format: expected 'phri-data/1'")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f"{out}: exists and is not empty; refusing to write into it")
    if out.resolve().is_relative_to(old.resolve()):
        raise UserError(f"{out}: inside the old tree {old}; choose a folder outside it")
    sources = []
    for sj in sorted(old.glob(f"sub-*/*/{SESSION_JSON}")):
        pid = validate_participant_id(sj.parent.parent.name[4:], where=f"{sj.parent.parent}: folder name")
        exp = validate_experiment_name(sj.parent.name, where=f"{sj.parent}: folder name")
        sources.append((pid, exp, sj.parent))
    tree = StudyTree(out, pilot=bool(ds.get("pilot")))
    done = []
    for pid, exp, src in sources:
        dst = tree.session_dir(pid, exp)
        dst.mkdir(parents=True)
        for f in sorted(src.iterdir()):
            if f.is_file() and not f.is_symlink() and f.name != ".lock" and not f.name.endswith(".tmp"):
                shutil.copy2(f, dst / f.name)
        s = Session.open(tree, pid, exp)
        tree.add_participant(pid)
        bids.note_protocol(tree.layout, exp, s.meta["protocol_sha256"], str(s.meta.get("software_version")), tree.pilot)
        instruments = {}
        for r in s.ratings():
            if r["instrument"] not in instruments:
                instruments[r["instrument"]] = instrument_doc(load_instrument(r["instrument"]))
        runs = 0
        for c in s.meta["conditions"]:
            if c.get("completed_attempt") is not None:
                bids.write_run(tree.layout, s.meta, c, s.dir, s.events(), s.ratings(), instruments)
                runs += 1
        done.append((pid, exp, runs))
    return done


def run(args: argparse.Namespace) -> int:
    done = export_tree(args.tree, args.out)
    for pid, exp, runs in done:
        print(f"export-bids: {pid} {exp}: {runs} completed condition(s) -> BIDS runs")
    print(f"export-bids: {len(done)} session(s) of {args.tree} written to {args.out} (the old tree is unchanged)")
    return 0
