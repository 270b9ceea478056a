"""Writes stay in the tree and fresh-tree starts never race (issue 10, findings 8, 9, 10): O_NOFOLLOW on every
file a session appends to or replaces, unique temporaries and atomic creation of dataset_description.json /
participants.tsv,
strict JSON, nothing written before the inputs are validated, one-line refusals."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiment.errors import UserError
from experiment.protocol.loader import load_protocol
from experiment.protocol.ordering import draw
from experiment.storage.session import PARTICIPANT_COLUMNS, Session, StudyTree, read_tsv
from experiment.storage.timeseries import write_json_atomic
from tests.paths import ROOT

P = load_protocol(ROOT / "protocols" / "exp2.yaml")


def create(tree: StudyTree, pid: str) -> Session:
    return Session.create(tree, pid, "exp2", P.text, P.sha256, draw(P, pid).to_dict())


@pytest.mark.parametrize("name", ["events.tsv", "ratings.tsv", "session.json", ".lock"])
def test_resume_refuses_a_file_symlinked_out_of_the_tree(tmp_path: Path, name: str) -> None:
    tree = StudyTree(tmp_path / "data", pilot=False)
    s = create(tree, "P01")
    s.release()
    d = s.dir
    outside = tmp_path / "outside.txt"
    outside.write_bytes((d / name).read_bytes() if name != ".lock" else b"")
    before = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file() and p.name != name}
    (d / name).unlink()
    (d / name).symlink_to(outside)
    copy = outside.read_bytes()
    with pytest.raises(UserError, match="symbolic link") as exc:
        Session.resume(tree, "P01", "exp2")
    assert "\n" not in str(exc.value)
    assert outside.read_bytes() == copy  # nothing appended outside the tree
    assert {p.name: p.read_bytes() for p in d.iterdir() if p.is_file() and p.name != name} == before


def test_json_is_strict_and_temporaries_are_unique(tmp_path: Path) -> None:
    write_json_atomic(tmp_path / "x.json", {"a": math.inf, "b": [math.nan, 1.5]})
    text = (tmp_path / "x.json").read_text()
    assert "Infinity" not in text and "NaN" not in text and json.loads(text) == {"a": None, "b": [None, 1.5]}
    with pytest.raises(FileExistsError):
        write_json_atomic(tmp_path / "x.json", {}, exclusive=True)
    (tmp_path / "link.json").symlink_to(tmp_path / "x.json")
    with pytest.raises(OSError):
        write_json_atomic(tmp_path / "link.json", {})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "x.json"]


def test_a_dangling_data_symlink_is_one_clear_line(tmp_path: Path) -> None:
    (tmp_path / "data").symlink_to(tmp_path / "nowhere")
    with pytest.raises(UserError, match="does not exist; create it first"):
        StudyTree(tmp_path / "data", pilot=False)
    assert not (tmp_path / "nowhere").exists()


STARTER = """
import sys, time
from pathlib import Path
from experiment.errors import UserError
from experiment.protocol.loader import load_protocol
from experiment.protocol.ordering import draw
from experiment.storage.session import Session, StudyTree
P = load_protocol(sys.argv[1])
pid, root, at = sys.argv[2], sys.argv[3], float(sys.argv[4])
while time.time() < at:
    pass
try:
    tree = StudyTree(root, pilot=False)
    Session.create(tree, pid, "exp2", P.text, P.sha256, draw(P, pid).to_dict()).release()
    print("started")
except UserError as exc:
    print("refused:", exc)
"""


@pytest.mark.slow
def test_eight_concurrent_first_starts_never_race(tmp_path: Path) -> None:
    root = tmp_path / "data"
    pids = ["P01", "P01", "P01", "P02", "P02", "P03", "P04", "P05"]
    at = time.time() + 4.0  # all spin until the same instant (the imports are done by then)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", STARTER, str(ROOT / "protocols" / "exp2.yaml"), pid, str(root), str(at)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        for pid in pids
    ]
    outs = [p.communicate(timeout=120) for p in procs]
    for (_out, err), p in zip(outs, procs, strict=True):
        assert p.returncode == 0 and "Traceback" not in err, err
    results = [o.strip() for o, _ in outs]
    for pid in sorted(set(pids)):
        mine = [r for r, q in zip(results, pids, strict=True) if q == pid]
        assert mine.count("started") == 1, (pid, mine)  # exactly one start per participant
        for r in mine:
            assert r == "started" or "session exists" in r or "open in another process" in r, r
    rows = [r["participant_id"] for r in read_tsv(root / "participants.tsv", PARTICIPANT_COLUMNS)]
    assert sorted(rows) == sorted(f"sub-{p}" for p in set(pids))  # every participant once
    assert json.loads((root / "dataset_description.json").read_text())["PhriTree"]["format"] == "phri-data/2"
    assert not [p for p in root.rglob("*.tmp")]


def test_nothing_is_written_before_the_options_are_validated(tmp_path: Path) -> None:
    bad = tmp_path / "p.yaml"
    bad.write_text((ROOT / "protocols" / "exp1.yaml").read_text() + "simulated_participant: {bogus: 1}\n")
    r = subprocess.run(
        [sys.executable, "-m", "experiment", "run", str(bad), "--participant", "P01", "--data", str(tmp_path / "d"),
         "--simulate-participant", "--no-display"],
        capture_output=True, text=True, timeout=120, env={**os.environ, "PHRI_RT_REALTIME": "0"},
    )  # fmt: skip
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "d").exists()
