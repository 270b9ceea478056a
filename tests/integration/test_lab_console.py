"""The experimenter's side of a session (issue 14): display settings precedence, participant kind, run sheet and
break records, console lines, plausibility warnings, events written once, no tracebacks (BrokenPipe, Ctrl-C)."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiment.errors import UserError
from experiment.protocol.console import Console, fault_name
from experiment.protocol.executors import Sink
from experiment.protocol.loader import load_protocol
from experiment.protocol.ordering import draw
from experiment.protocol.plausibility import limit_warnings, protocol_warnings, trace_warnings
from experiment.protocol.runner import participant_kind
from experiment.protocol.runsheet import brief, build_runsheet, format_runsheet
from experiment.storage.session import EVENT_COLUMNS, PARTICIPANT_COLUMNS, Session, StudyTree, read_tsv
from experiment.ui.lab_config import load_lab_config, resolve_display
from tests.paths import ROOT

EXP1 = load_protocol(ROOT / "protocols" / "exp1.yaml")
EXP2 = load_protocol(ROOT / "protocols" / "exp2.yaml")


# ------------------------------------------------------------------------------------------ display settings
def test_display_settings_protocol_then_lab_config_then_command_line(tmp_path: Path) -> None:
    lab = tmp_path / "lab.yaml"
    lab.write_text("format: phri-lab/1\ndisplay: {screen: 1, resolution: [1920, 1080]}\n")
    eff, src = resolve_display(EXP2.display)
    assert eff == {"screen": "last", "mode": "fullscreen", "resolution": (1280, 800)}
    assert set(src.values()) == {"protocol"}
    eff, src = resolve_display(EXP2.display, lab, {"screen": 0, "mode": None, "resolution": None})
    assert eff == {"screen": 0, "mode": "fullscreen", "resolution": (1920, 1080)}
    assert src == {"screen": "command line", "mode": "protocol", "resolution": str(lab)}


@pytest.mark.parametrize(
    "text, field",
    [
        ("format: phri-lab/2\n", "format"),
        ("format: phri-lab/1\ndisplay: {screen: -1}\n", "display.screen"),
        ("format: phri-lab/1\ndisplay: {mode: full}\n", "display.mode"),
        ("format: phri-lab/1\ndisplay: {resolution: 1280x}\n", "display.resolution"),
        ("format: phri-lab/1\ndisplay: {fps: 30}\n", "display.fps"),
    ],
)
def test_bad_lab_config_is_one_line_naming_the_field(tmp_path: Path, text: str, field: str) -> None:
    lab = tmp_path / "lab.yaml"
    lab.write_text(text)
    with pytest.raises(UserError, match=rf"^{lab}: {field}") as exc:
        load_lab_config(lab)
    assert "\n" not in str(exc.value)


def test_display_override_options_do_not_change_the_protocol_hash(tmp_path: Path) -> None:
    """`--screen/--display-mode/--resolution` are refused when malformed, and never touch the protocol."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    before = EXP2.sha256
    r = subprocess.run(
        [sys.executable, "-m", "experiment", "run", "protocols/exp2.yaml", "--participant", "P01", "--data",
         str(tmp_path / "d"), "--resolution", "1280by800", "--no-display"],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=60, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert r.returncode == 2 and "--resolution: '1280by800' must be WIDTHxHEIGHT" in r.stderr
    assert "Traceback" not in r.stderr
    assert load_protocol(ROOT / "protocols" / "exp2.yaml").sha256 == before


# ------------------------------------------------------------------------------------------ participant kind
def test_participant_kind_in_session_json_and_participants_tsv_and_resume_refuses_another(tmp_path: Path) -> None:
    assert participant_kind(False, False) == "person"
    assert participant_kind(True, False) == "simulated_handle"
    assert participant_kind(False, True) == "simulated_answers"
    assert participant_kind(True, True) == "simulated"
    tree = StudyTree(tmp_path / "data", pilot=False)
    demo = {"age": 31, "sex": "female", "handedness": "left"}
    s = Session.create(tree, "P01", "exp2", EXP2.text, EXP2.sha256, draw(EXP2, "P01").to_dict(), demographics=demo)
    s.close("aborted", "test")
    (row,) = read_tsv(tree.participants_path, PARTICIPANT_COLUMNS)
    assert (row["kind"], row["age"], row["sex"], row["handedness"]) == ("person", "31", "female", "left")
    meta = json.loads((s.dir / "session.json").read_text())
    assert meta["participant_kind"] == "person" and "age" not in json.dumps(meta)  # demographics only in the tsv
    before = (s.dir / "session.json").read_bytes()
    with pytest.raises(UserError, match="participant_kind: the session was started as 'person', not 'simulated'"):
        Session.resume(tree, "P01", "exp2", EXP2.sha256, kind="simulated")
    assert (s.dir / "session.json").read_bytes() == before
    # another experiment of the same id with a simulated handle: refused, nothing left behind
    with pytest.raises(UserError, match="P01 is listed as 'person'"):
        Session.create(tree, "P01", "exp1", EXP1.text, EXP1.sha256, draw(EXP1, "P01").to_dict(), kind="simulated")
    assert not (tree.root / "sourcedata" / "sub-P01" / "ses-exp1").exists()
    Session.resume(tree, "P01", "exp2", EXP2.sha256, kind="person").close("aborted", "again")


# ------------------------------------------------------------------------------------------ run sheet, console
def test_run_sheet_has_no_break_after_the_last_condition() -> None:
    sheet = build_runsheet(EXP2, "P03")
    assert [r.break_s for r in sheet.rows] == [60.0, 60.0, 60.0, 0.0]
    assert sheet.total_s == pytest.approx(sum(r.duration_s for r in sheet.rows) + 180.0)
    text = format_runsheet(sheet)
    assert text.count("break 60 s") == 3 and text.rstrip().splitlines()[-3].endswith("end of the session")
    row = sheet.rows[0]
    way = {"cw": "clockwise", "ccw": "counter-clockwise"}[row.direction]
    assert brief(row) == (
        f"condition {row.condition} ({row.label}), peak force {row.peak_force_N:g} N, first target "
        f"{row.first_target}, {way}"
    )
    assert brief(build_runsheet(EXP1, "P03").rows[0]).endswith(" pulses")


def test_console_names_faults_and_counts_the_break_down() -> None:
    out = io.StringIO()
    c = Console(stdin=io.StringIO(), out=out, interactive=False)
    c.status("[1/4] a", {"t": 1.0, "fault": 12.0, "late": 142.0}, 1, force=True)
    assert fault_name(12) == "SIGNAL" and "latched SIGNAL" in out.getvalue() and "late ticks 142" in out.getvalue()
    waited = c.countdown(0.3)
    assert 0.25 <= waited < 1.0 and "break: over after 0 s" in out.getvalue()


def test_break_event_records_what_happened(tmp_path: Path) -> None:
    tree = StudyTree(tmp_path / "data", pilot=False)
    s = Session.create(tree, "P02", "exp2", EXP2.text, EXP2.sha256, draw(EXP2, "P02").to_dict())
    cid = s.order[1]
    s.event("break", duration_s=12.5, condition_id=cid, attempt=1, details={"planned_s": 60.0, "ended_early": True})
    s.close("aborted", "test")
    (b,) = [e for e in read_tsv(s.dir / "events.tsv", EVENT_COLUMNS) if e["type"] == "break"]
    assert b["attempt"] == "1" and float(b["duration_s"]) == 12.5 and json.loads(b["details"])["planned_s"] == 60


def test_a_latched_fault_is_one_events_row(tmp_path: Path) -> None:
    """The RT process reports a latch live and again in the condition's summary, with different times."""
    tree = StudyTree(tmp_path / "data", pilot=False)
    s = Session.create(tree, "P04", "exp2", EXP2.text, EXP2.sha256, draw(EXP2, "P04").to_dict())
    cid = s.order[0]
    s.start_condition(cid)

    class Runner:
        session = s

    sink = Sink(Runner(), cid)  # type: ignore[arg-type]
    sink.fault(1.627, 1, "ESTOP", "received SIGINT")
    sink.fault(1.612, 1, "ESTOP", "received SIGINT")
    s.finish_condition(cid, "aborted", reason="test")
    s.close("aborted", "test")
    assert [e["type"] for e in read_tsv(s.dir / "events.tsv", EVENT_COLUMNS)].count("fault") == 1


def test_broken_pipe_is_not_a_traceback() -> None:
    """`phri check ... | head`: the reader leaves before the output is written."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen(
        [sys.executable, "-m", "experiment", "check", "protocols/exp2.yaml", "--participant", "P01"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=ROOT,
    )  # fmt: skip
    p.stdout.close()  # type: ignore[union-attr]
    err = p.stderr.read().decode()  # type: ignore[union-attr]
    assert p.wait(60) == 0 and "Traceback" not in err and "BrokenPipe" not in err, err


def test_run_help_lists_keys_and_exit_codes() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "experiment", "run", "--help"], capture_output=True, text=True, cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=60,
    )  # fmt: skip
    assert r.returncode == 0
    for s in ("e, space, Esc", "Ctrl-C", "130", "143", "--simulate-handle", "--simulate-answers", "--lab-config"):
        assert s in r.stdout


# ------------------------------------------------------------------------------------------ plausibility
def _trace(f: float, n: int = 2000) -> pd.DataFrame:
    t = np.arange(n) * 1e-3
    return pd.DataFrame({"t": t, "fx": np.full(n, f), "fy": np.zeros(n)})


def test_plausibility_warnings() -> None:
    (w,) = trace_warnings(_trace(0.2), [])
    assert w.startswith("nobody seems to hold the handle")
    pulse = [(0.5, 0.4, "pulse", {"index": 0, "peak_N": 4.0})]
    (w2,) = trace_warnings(_trace(0.6), pulse)
    assert "pulse 0: peak |f| 0.60 N for 4 N commanded" in w2
    assert trace_warnings(_trace(3.5), pulse) == []
    late = _trace(3.5).assign(status=1.0)
    late.loc[:20, "status"] = float(1 | 128)  # 21 of 2000 ticks flagged CMD_LATE: above 1 %
    (w3,) = trace_warnings(late, [])
    assert w3.startswith("21 of 2000 commands (1.1 %) reached the device after its period boundary")
    late.loc[:19, "status"] = 1.0  # 1 of 2000: tolerated
    assert trace_warnings(late, []) == []
    text = EXP2.text.replace("constraints: {force_N: 12.5,", "constraints: {force_N: 0.22,")
    low = load_protocol_text(text)
    assert any("condition a: force bound 0.11 N" in w for w in protocol_warnings(low))
    with __import__("tempfile").TemporaryDirectory() as d:
        (Path(d) / "exp2.yaml").write_text(text)
        r = subprocess.run(
            [sys.executable, "-m", "experiment", "check", str(Path(d) / "exp2.yaml")], capture_output=True, text=True,
            cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=60,
        )  # fmt: skip
    assert r.returncode == 0 and "WARNING:" in r.stderr and "force bound 0.11 N is below 1 N" in r.stderr
    assert protocol_warnings(EXP2) == []
    assert limit_warnings({"force_N": 0.223, "velocity_mps": 0.03, "acceleration_mps2": 0.3})[0].startswith(
        "force_N 0.223 is far from the paper's 12.5"
    )
    assert limit_warnings({"force_N": 12.0}, {"force_N": 8.0}) == [
        "force_N 12 differs from the previous run's 8 by more than 25%"
    ]


def load_protocol_text(text: str):  # noqa: ANN201
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "exp2.yaml"
        p.write_text(text)
        return load_protocol(p)


# ------------------------------------------------------------------------------------------ Ctrl-C, display
def test_ctrl_c_with_the_display_prints_no_traceback_and_writes_each_event_once(tmp_path: Path) -> None:
    """Ctrl-C reaches the whole process group (protocol, RT and display processes)."""
    proto = tmp_path / "exp1.yaml"
    from tests.integration.test_runner import exp1

    proto.write_text(exp1(False, 12).replace("display: {enabled: false}", "display: {enabled: true}"))
    answers = tmp_path / "answers.yaml"
    answers.write_text("format: phri-answers/1\ndefault: {exp1_force_rating: {force: 2}}\n")
    env = {
        **os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy", "PHRI_RT_REALTIME": "0",
        "PHRI_SIM_SUPERVISOR": json.dumps({"max_overruns": 1_000_000, "max_stall_s": 5.0}),
    }  # fmt: skip
    data = tmp_path / "data"
    proc = subprocess.Popen(
        [sys.executable, "-m", "experiment", "run", str(proto), "--participant", "P01", "--data", str(data),
         "--answers", str(answers), "--simulate-participant"],
        env=env, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        start_new_session=True, text=True,
    )  # fmt: skip
    sdir = data / "sourcedata" / "sub-P01" / "ses-exp1"
    try:
        end = time.monotonic() + 90
        while time.monotonic() < end:
            ev = sdir / "events.tsv"
            if ev.exists() and "\tpulse\t" in ev.read_text():
                break
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)  # what the terminal does on Ctrl-C
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, out
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out
    assert "to continue: phri run" in out and "--resume" in out
    events = read_tsv(sdir / "events.tsv", EVENT_COLUMNS)
    faults = [(e["type"], e["details"]) for e in events if e["type"] == "fault"]
    assert len(faults) == len(set(faults)) >= 1
    assert [e["type"] for e in events].count("participant_message") == 1


def test_demographics_are_asked_once_optional_and_validated() -> None:
    import argparse

    from experiment.protocol.cmd_run import ask_demographics

    args = argparse.Namespace(age=None, sex=None, handedness="left")
    out = io.StringIO()
    c = Console(stdin=io.StringIO("abc\n34\nfemalee\nfemale\n"), out=out, interactive=True)
    assert ask_demographics(args, c) == {"age": 34, "sex": "female", "handedness": "left"}  # invalid input re-asked
    c = Console(stdin=io.StringIO("\n\n"), out=io.StringIO(), interactive=True)
    assert ask_demographics(argparse.Namespace(age=None, sex=None, handedness=None), c) == {
        "age": None, "sex": None, "handedness": None,
    }  # fmt: skip
    with pytest.raises(UserError, match="--age: 300"):
        ask_demographics(argparse.Namespace(age=300, sex=None, handedness=None), c)
    assert "never names" in out.getvalue()
