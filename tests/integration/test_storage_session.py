"""Study tree and sessions: layout, ids, refusal to overwrite, resume after a real kill, pilot isolation,
corrupt files, paths inside the tree."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experiment.errors import UserError
from experiment.protocol.loader import load_protocol
from experiment.protocol.ordering import draw
from experiment.storage.ids import participant_number, validate_participant_id
from experiment.storage.session import EVENT_COLUMNS, PARTICIPANT_COLUMNS, RATING_COLUMNS, Session, StudyTree, read_tsv
from experiment.storage.timeseries import TimeseriesWriter, read_timeseries
from tests.paths import ROOT

CHILD_ENV = {**os.environ, "PYTHONPATH": str(ROOT)}  # a child runs this checkout's code
EXP2 = load_protocol(ROOT / "protocols" / "exp2.yaml")


def _create(tree: StudyTree, pid: str = "P03") -> Session:
    return Session.create(tree, pid, "exp2", EXP2.text, EXP2.sha256, draw(EXP2, pid).to_dict())


@pytest.mark.parametrize("pid", ["P00", "P07", "P123", "P9999"])
def test_valid_ids(pid: str) -> None:
    assert validate_participant_id(pid) == pid


@pytest.mark.parametrize(
    "pid",
    [
        "P7",
        "P12345",
        "p07",
        "P07 ",
        " P07",
        "P 07",
        "P07\n",
        "../P07",
        "P07/..",
        "P07/x",
        "P07\\x",
        "..",
        "",
        "\u0420" + "07",  # Cyrillic Er looks like P
        "P\uff10\uff17",  # full-width digits
        "P\u0660\u0667",  # Arabic-Indic digits (\d would accept them)
        "P07\u200b",  # zero-width space
    ],
)
def test_invalid_ids_are_rejected_and_named(pid: str) -> None:
    with pytest.raises(UserError) as exc:
        validate_participant_id(pid)
    assert ascii(pid) in str(exc.value)


def test_participant_number() -> None:
    assert participant_number("P07") == 7 and participant_number("P0120") == 120


def test_layout_matches_data_layout(tmp_path: Path) -> None:
    tree = StudyTree(tmp_path / "data", pilot=False)
    s = _create(tree)
    d = tmp_path / "data" / "sourcedata" / "sub-P03" / "ses-exp2"
    ds = json.loads((tmp_path / "data" / "dataset_description.json").read_text())
    assert ds["PhriTree"]["format"] == "phri-data/2" and ds["PhriTree"]["pilot"] is False
    assert ds["BIDSVersion"] == "1.9.0" and ds["DatasetType"] == "raw"
    assert [g["Description"] for g in ds["GeneratedBy"]] == [
        f"phri run: experiment exp2, protocol sha256 {EXP2.sha256}"
    ]
    assert read_tsv(tmp_path / "data" / "participants.tsv", PARTICIPANT_COLUMNS)[0]["participant_id"] == "sub-P03"
    assert set(json.loads((tmp_path / "data" / "participants.json").read_text())) == set(PARTICIPANT_COLUMNS)
    assert "# pHRI study tree (real)" in (tmp_path / "data" / "README").read_text()
    cid = s.order[0]
    stem = s.start_condition(cid)
    assert stem == d / f"cond-01_{cid}" and s.trace_stem(1, cid) == stem
    w = TimeseriesWriter(stem, [("t", "s", "time"), ("fx", "N", "force")], 1000.0, meta=s.trace_meta(cid))
    w.append(np.array([[0.0, 1.0], [0.001, 2.0]]))
    w.close()
    s.event("target_onset", onset_s=1.5, condition_id=cid, details={"target": 3})
    s.rating(cid, "godspeed_v", "anxious_relaxed", 4, {"position": 2, "flipped": False}, 2.5)
    s.rating(cid, "godspeed_v", "quiescent_surprised", None, {"position": 3}, None)
    s.finish_condition(cid, timing={"ticks": 2}, summary={"hits": 1})
    s.close("aborted", "experimenter stopped")
    meta = json.loads((d / "session.json").read_text())
    assert meta["status"] == "aborted" and meta["reason"] == "experimenter stopped"
    assert meta["protocol"] == EXP2.text and meta["protocol_sha256"] == EXP2.sha256
    assert meta["order"] == s.order and meta["draws"]["order"] == s.order
    assert [c["id"] for c in meta["conditions"]] == ["a", "b", "c", "d"]  # listed order; index = position
    c0 = next(c for c in meta["conditions"] if c["id"] == cid)
    assert c0["index"] == 1 and c0["status"] == "completed" and c0["completed_attempt"] == 1
    assert c0["attempts"][0]["timing"] == {"ticks": 2} and c0["attempts"][0]["summary"] == {"hits": 1}
    ev = read_tsv(d / "events.tsv", EVENT_COLUMNS)
    assert [e["type"] for e in ev] == [
        "session_start",
        "condition_start",
        "target_onset",
        "condition_end",
        "session_end",
    ]
    onset = next(e for e in ev if e["type"] == "target_onset")
    assert float(onset["onset_s"]) == 1.5 and json.loads(onset["details"]) == {"target": 3}
    assert onset["condition_index"] == "1" and onset["pilot"] == "0"
    rt = read_tsv(d / "ratings.tsv", RATING_COLUMNS)
    assert [(r["item"], r["value"], r["rt_s"]) for r in rt] == [
        ("anxious_relaxed", "4", "2.5"),  # rating_cell: whole answers as integers
        ("quiescent_surprised", "", ""),
    ]
    assert read_timeseries(stem)["fx"].tolist() == [1.0, 2.0]
    assert json.loads(stem.with_suffix(".json").read_text())["pilot"] is False


def test_refuses_to_overwrite_an_existing_session(tmp_path: Path) -> None:
    tree = StudyTree(tmp_path, pilot=False)
    s = _create(tree)
    s.release()
    before = (tmp_path / "sourcedata" / "sub-P03" / "ses-exp2" / "session.json").read_bytes()
    with pytest.raises(UserError, match=r"sub-P03/ses-exp2: session exists; refusing to overwrite"):
        _create(tree)
    assert (tmp_path / "sourcedata" / "sub-P03" / "ses-exp2" / "session.json").read_bytes() == before


def test_a_trace_is_never_overwritten(tmp_path: Path) -> None:
    s = _create(StudyTree(tmp_path, pilot=False))
    cid = s.order[0]
    stem = s.start_condition(cid)
    stem.with_suffix(".f64").write_bytes(b"")
    s.finish_condition(cid, status="faulted", reason="test")
    for c in s.meta["conditions"]:
        if c["id"] == cid:
            c["attempts"] = []
    with pytest.raises(UserError, match="refusing to overwrite"):
        s.start_condition(cid)


def test_resume_picks_first_unfinished_with_stored_order(tmp_path: Path) -> None:
    tree = StudyTree(tmp_path, pilot=False)
    s = _create(tree)
    order = s.order
    for cid in order[:2]:
        s.start_condition(cid)
        s.finish_condition(cid)
    s.start_condition(order[2])
    s.release()  # the process "dies" mid-condition
    r = Session.resume(tree, "P03", "exp2", EXP2.sha256)
    assert r.order == order and r.next_condition == 3
    assert r.condition(order[2])["status"] == "interrupted"
    assert r.start_condition(order[2]).name == f"cond-03_{order[2]}-r2"
    with pytest.raises(UserError, match="protocol changed"):
        Session.resume(tree, "P03", "exp2", "0" * 64)


def test_resume_after_a_real_kill(tmp_path: Path) -> None:
    """A child process records a condition and is SIGKILLed mid-run; the data up to then stay readable."""
    child = f"""
import sys, time, numpy as np
from experiment.protocol.loader import load_protocol
from experiment.protocol.ordering import draw
from experiment.storage.session import Session, StudyTree
from experiment.storage.timeseries import TimeseriesWriter
p = load_protocol({str(ROOT / "protocols" / "exp2.yaml")!r})
tree = StudyTree({str(tmp_path)!r}, pilot=False)
s = Session.create(tree, "P05", "exp2", p.text, p.sha256, draw(p, "P05").to_dict())
c = s.order[0]
s.start_condition(c); s.finish_condition(c)
c = s.order[1]
w = TimeseriesWriter(s.start_condition(c), [("t", "s", ""), ("fx", "N", "")], 1000.0)
k = 0
while True:
    w.append(np.array([[k * 0.001, 1.0]])); s.event("tick", condition_id=c, details={{"k": k}}); k += 1
    if k == 50: print("ready", flush=True)
    time.sleep(0.001)
"""
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, text=True, env=CHILD_ENV)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    tree = StudyTree(tmp_path, pilot=False)
    r = Session.resume(tree, "P05", "exp2")
    order = draw(EXP2, "P05").order
    assert r.order == order and r.next_condition == 2
    assert r.condition(order[0])["status"] == "completed" and r.condition(order[1])["status"] == "interrupted"
    ticks = [e for e in r.events() if e["type"] == "tick"]
    assert len(ticks) >= 50 and [int(json.loads(e["details"])["k"]) for e in ticks] == list(range(len(ticks)))
    trace = read_timeseries(tmp_path / "sourcedata" / "sub-P05" / "ses-exp2" / f"cond-02_{order[1]}")
    assert len(trace) >= 50 and (trace["fx"] == 1.0).all()
    assert r.start_condition(order[1]).name == f"cond-02_{order[1]}-r2"


def test_completed_session_cannot_be_resumed(tmp_path: Path) -> None:
    tree = StudyTree(tmp_path, pilot=False)
    s = _create(tree)
    s.close("completed")
    with pytest.raises(UserError, match="already completed"):
        Session.resume(tree, "P03", "exp2")


def test_second_writer_is_refused(tmp_path: Path) -> None:
    tree = StudyTree(tmp_path, pilot=False)
    _create(tree)  # still open in this process
    with pytest.raises(UserError, match="open in another process"):
        Session.resume(tree, "P03", "exp2")


def test_pilot_isolation(tmp_path: Path) -> None:
    real = StudyTree(tmp_path / "data", pilot=False)
    pilot = StudyTree(tmp_path / "data" / "pilot", pilot=True)
    with pytest.raises(UserError, match="real .*refusing to open it as pilot"):
        StudyTree(tmp_path / "data", pilot=True)
    with pytest.raises(UserError, match="a pilot study tree; refusing to open it as real"):
        StudyTree(tmp_path / "data" / "pilot", pilot=False)
    s = _create(pilot, "P01")
    cid = s.order[0]
    s.start_condition(cid)
    s.rating(cid, "comfort_continuum", "comfort", -20.0, {"history": [0.0, -20.0]}, 3.0)
    s.finish_condition(cid)
    s.close("completed")
    d = tmp_path / "data" / "pilot" / "sourcedata" / "sub-P01" / "ses-exp2"
    ds = json.loads((tmp_path / "data" / "pilot" / "dataset_description.json").read_text())
    assert ds["PhriTree"]["pilot"] is True and "PILOT" in ds["Name"]
    assert json.loads((d / "session.json").read_text())["pilot"] is True
    assert all(e["pilot"] == "1" for e in read_tsv(d / "events.tsv", EVENT_COLUMNS))
    assert all(r["pilot"] == "1" for r in read_tsv(d / "ratings.tsv", RATING_COLUMNS))
    assert pilot.participants() == ["P01"] and real.participants() == []
    assert not (tmp_path / "data" / "sub-P01").exists()


def test_corrupt_session_json_is_named_and_left_alone(tmp_path: Path) -> None:
    tree = StudyTree(tmp_path, pilot=False)
    _create(tree).release()
    path = tmp_path / "sourcedata" / "sub-P03" / "ses-exp2" / "session.json"
    text = path.read_text()
    cut = text[: len(text) // 2]
    path.write_text(cut)
    with pytest.raises(UserError, match=rf"{path}:\d+: corrupt JSON"):
        Session.resume(tree, "P03", "exp2")
    assert path.read_text() == cut


def test_corrupt_tsv_is_named_with_line(tmp_path: Path) -> None:
    tree = StudyTree(tmp_path, pilot=False)
    _create(tree).release()
    ev = tmp_path / "sourcedata" / "sub-P03" / "ses-exp2" / "events.tsv"
    with open(ev, "a") as fh:
        fh.write("1.0\t0.0\tbroken row\n")
    with pytest.raises(UserError, match=rf"{ev}:3: expected 8 tab-separated fields, got 3"):
        Session.resume(tree, "P03", "exp2")
    with open(ev, "a") as fh:
        fh.write("torn")
    with pytest.raises(UserError, match=rf"{ev}:4: torn last row"):
        Session.open(tree, "P03", "exp2")
    assert ev.read_text().endswith("torn")


def test_writes_stay_inside_the_tree(tmp_path: Path) -> None:
    tree = StudyTree(tmp_path / "tree", pilot=False)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (tmp_path / "tree" / "sourcedata").mkdir()
    (tmp_path / "tree" / "sourcedata" / "sub-P09").symlink_to(outside)
    with pytest.raises(UserError, match="outside the study tree"):
        _create(tree, "P09")
    assert list(outside.iterdir()) == []
    with pytest.raises(UserError, match="invalid participant id"):
        _create(tree, "../P09")
    with pytest.raises(UserError, match="invalid experiment name"):
        tree.session_dir("P09", "../exp2")


def test_analysis_reads_the_tree(tmp_path: Path) -> None:
    """The storage contract with the analysis: analysis.load reads what Session writes."""
    load = pytest.importorskip("analysis.load")
    tree = StudyTree(tmp_path, pilot=False)
    for pid in ("P01", "P02"):
        s = _create(tree, pid)
        for cid in s.order:
            s.start_condition(cid)
            for item, v in (("anxious_relaxed", 4), ("agitated_calm", 3), ("quiescent_surprised", 2)):
                s.rating(cid, "godspeed_v", item, v, {}, 1.0)
            s.rating(cid, "comfort_continuum", "comfort", 10.0, {}, 1.0)
            s.finish_condition(cid)
        s.close("completed")
    study = load.load_sessions(tmp_path, "exp2")
    assert len(study.ratings) == 8 and set(study.ratings["participant"]) == {"P01", "P02"}


# -- a start killed before session.json: recognised, reported, started again ---------------------------------------
def _killed_start(root: Path) -> Path:
    """Really SIGKILL a process in ``Session.create`` just before it writes session.json (the TSVs and the lock
    are made, the folder is there): the state a power cut or kill -9 at that instant leaves."""
    code = f"""
import os, signal, sys
from experiment.storage import session as S
from experiment.protocol.loader import load_protocol
from experiment.protocol.ordering import draw
P = load_protocol({str(ROOT / "protocols" / "exp2.yaml")!r})
S.Session._save = lambda self: os.kill(os.getpid(), signal.SIGKILL)
S.Session.create(S.StudyTree({str(root)!r}, pilot=False), "P03", "exp2", P.text, P.sha256, draw(P, "P03").to_dict())
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=CHILD_ENV)
    assert r.returncode == -signal.SIGKILL, r.stderr
    return root / "sourcedata" / "sub-P03" / "ses-exp2"


def test_a_start_killed_before_session_json_is_started_again_and_says_so(tmp_path: Path) -> None:
    d = _killed_start(tmp_path)
    assert sorted(p.name for p in d.iterdir()) == [".lock", ".reserve", "events.tsv", "ratings.tsv"]
    tree = StudyTree(tmp_path, pilot=False)
    with pytest.raises(UserError, match=r"session\.json: missing -- the session's start was interrupted"):
        Session.resume(tree, "P03", "exp2")
    s = _create(tree)
    ev = read_tsv(d / "events.tsv", EVENT_COLUMNS)
    assert [e["type"] for e in ev] == ["session_start", "start_recovered"]
    assert json.loads(ev[1]["details"]) == {
        "left_by_an_interrupted_start": [".lock", ".reserve", "events.tsv", "ratings.tsv"]
    }
    s.release()
    assert Session.open(tree, "P03", "exp2").status == "running"


@pytest.mark.parametrize("left", [[], [".lock"], [".lock", ".events.tsv.123.tmp"]])
def test_an_empty_interrupted_start_folder_is_reused(tmp_path: Path, left: list[str]) -> None:
    d = tmp_path / "sourcedata" / "sub-P03" / "ses-exp2"
    d.mkdir(parents=True)
    for n in left:
        (d / n).write_bytes(b"")
    s = _create(StudyTree(tmp_path, pilot=False))
    assert s.json_path.is_file() and not list(d.glob("*.tmp"))


@pytest.mark.parametrize(
    "name, content",
    [
        ("notes.txt", b"anything not made by a start"),
        ("cond01_F1_a1.tsv", b"t\tpx\n0\t0\n"),
        ("events.tsv", ("\t".join(EVENT_COLUMNS) + "\n" + "\t".join(["0"] * len(EVENT_COLUMNS)) + "\n").encode()),
        ("ratings.tsv", b"not a ratings header\n"),
    ],
)
def test_a_folder_without_session_json_but_with_data_is_kept(tmp_path: Path, name: str, content: bytes) -> None:
    d = tmp_path / "sourcedata" / "sub-P03" / "ses-exp2"
    d.mkdir(parents=True)
    (d / name).write_bytes(content)
    with pytest.raises(UserError, match="session exists; refusing to overwrite"):
        _create(StudyTree(tmp_path, pilot=False))
    assert sorted(p.name for p in d.iterdir()) == [name] and (d / name).read_bytes() == content


def test_an_interrupted_start_being_retried_elsewhere_is_left_alone(tmp_path: Path) -> None:
    import fcntl

    d = _killed_start(tmp_path)
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    fd = os.open(d / ".lock", os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # another process holds it (a separate open file description)
    try:
        with pytest.raises(UserError, match="session is open in another process"):
            _create(StudyTree(tmp_path, pilot=False))
    finally:
        os.close(fd)
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before


def test_a_leftover_that_became_a_session_before_the_lock_is_left_alone(tmp_path: Path, monkeypatch) -> None:
    # the first look saw an interrupted start, but another start finished it before this one got the lock:
    # the second look (under the lock) sees real data and nothing may be removed
    from experiment.storage import session as S

    tree = StudyTree(tmp_path, pilot=False)
    _create(tree).release()
    d = tmp_path / "sourcedata" / "sub-P03" / "ses-exp2"
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    looks = iter([[".lock"], None])
    monkeypatch.setattr(S, "unstarted_leftover", lambda _d: next(looks))
    with pytest.raises(UserError, match="session exists; refusing to overwrite"):
        _create(tree)
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before
