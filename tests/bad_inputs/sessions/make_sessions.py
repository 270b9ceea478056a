"""Corrupted session trees: a valid tree written by the real storage code, then one corruption per case.

``build_exp2(root)`` writes a real (non-pilot) Exp 2 tree with ``experiment.storage.session`` from
protocols/exp2.yaml: P01 and P03 completed, P02 stopped in its third condition (status running, as after a
crash) so ``phri run --resume`` would continue it. ``build_exp1(root)`` writes an Exp 1 tree with 1 kHz traces
(``TimeseriesWriter``, the recorder's columns) for ``phri identify``. ``CASES`` maps a case name to
``(tree, corrupt, command, file, line, field, what)``: ``corrupt(root)`` damages the tree in place; ``command`` is
the CLI argv with ``{data}`` / ``{out}`` placeholders; ``file`` is the path (relative to the tree) the one-line
error must name, ``line`` its line (``None``: no line) and ``field`` the field (``-``: a line-level error).
tests/integration/test_bad_inputs_cli.py runs every case through the real CLI.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
EXP1 = REPO / "protocols" / "exp1.yaml"
EXP2 = REPO / "protocols" / "exp2.yaml"

ANSWERS = {"anxious_relaxed": 4, "agitated_calm": 3, "quiescent_surprised": 2, "comfort": 40}


def _session(tree, protocol: Path, pid: str, stop_after: int | None, answers: Callable[[str], dict]) -> None:
    from experiment.protocol.loader import load_protocol
    from experiment.protocol.ordering import draw
    from experiment.rt.recorder import TRACE_COLUMNS
    from experiment.storage.session import Session
    from experiment.storage.timeseries import TimeseriesWriter

    proto = load_protocol(protocol)
    draws = draw(proto, pid)
    s = Session.create(tree, pid, proto.experiment, proto.text, proto.sha256, draws.to_dict())
    for k, cid in enumerate(s.order):
        stem = s.start_condition(cid)
        w = TimeseriesWriter(stem, TRACE_COLUMNS, 1000.0, s.trace_meta(cid))
        rows = np.zeros((200, len(TRACE_COLUMNS)))
        rows[:, 0] = np.arange(200) / 1000.0  # t (s)
        rows[:, 1] = np.arange(200)  # tick
        names = [c[0] for c in TRACE_COLUMNS]
        peak = proto.peak_force_N(cid)
        pulse = peak * np.sin(np.linspace(0, np.pi, 200))
        for col in ("fx", "usx", "cmdx"):
            rows[:, names.index(col)] = pulse
        rows[:, names.index("px")] = np.cumsum(pulse) * 1e-7
        rows[:, names.index("vx")] = pulse * 1e-4
        w.append(rows)
        w.close()
        if stop_after is not None and k == stop_after:
            s.release()  # as if the process died here: condition running, session running
            return
        for inst in proto.questionnaires(cid):
            for item, value in answers(inst).items():
                s.rating(cid, inst, item, value, shown={}, rt_s=1.0)
        s.finish_condition(cid, "completed", timing={"period_s": 0.001, "ticks": 200, "skipped": 0, "overruns": 0})
    s.close("completed")


def build_exp2(root: Path) -> Path:
    """A real Exp 2 tree at ``root``: P01, P03 completed; P02 interrupted in its third condition."""
    from experiment.storage.session import StudyTree

    tree = StudyTree(root, pilot=False)
    godspeed = {k: v for k, v in ANSWERS.items() if k != "comfort"}

    def ans(inst: str) -> dict:
        return godspeed if inst == "godspeed_v" else {"comfort": ANSWERS["comfort"]}

    for pid, stop in (("P01", None), ("P02", 2), ("P03", None)):
        _session(tree, EXP2, pid, stop, ans)
    return root


def build_exp1(root: Path) -> Path:
    """A real Exp 1 tree at ``root``: P01 and P02 completed, one 200-sample trace per condition."""
    from experiment.storage.session import StudyTree

    tree = StudyTree(root, pilot=False)
    for pid in ("P01", "P02"):
        _session(tree, EXP1, pid, None, lambda inst: {"force": 2})
    return root


# -- corruptions ---------------------------------------------------------------------------------------------
def _edit_json(rel: str, fn: Callable[[dict], None]) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        p = root / rel
        d = json.loads(p.read_text())
        fn(d)
        p.write_text(json.dumps(d, indent=2) + "\n")

    return corrupt


def _set(rel: str, key: str, value: object) -> Callable[[Path], None]:
    return _edit_json(rel, lambda d: d.__setitem__(key, value))


def _drop(rel: str, key: str) -> Callable[[Path], None]:
    return _edit_json(rel, lambda d: d.pop(key))


def _bytes(rel: str, fn: Callable[[bytes], bytes]) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        p = root / rel
        p.write_bytes(fn(p.read_bytes()))

    return corrupt


def _tsv_cell(rel: str, line: int, column: str, value: str) -> Callable[[Path], None]:
    def fn(b: bytes) -> bytes:
        lines = b.decode().split("\n")
        header = lines[0].split("\t")
        cells = lines[line - 1].split("\t")
        cells[header.index(column)] = value
        lines[line - 1] = "\t".join(cells)
        return "\n".join(lines).encode()

    return _bytes(rel, fn)


def _tsv_line(rel: str, line: int, fn: Callable[[str], str]) -> Callable[[Path], None]:
    def edit(b: bytes) -> bytes:
        lines = b.decode().split("\n")
        lines[line - 1] = fn(lines[line - 1])
        return "\n".join(lines).encode()

    return _bytes(rel, edit)


def _dup_line(rel: str, line: int) -> Callable[[Path], None]:
    return _bytes(rel, lambda b: b + b.split(b"\n")[line - 1] + b"\n")


def _append(rel: str, text: bytes) -> Callable[[Path], None]:
    return _bytes(rel, lambda b: b + text)


def _mkdir(rel: str) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        (root / rel).mkdir(parents=True)
        (root / rel / "session.json").write_text("{}\n")

    return corrupt


ANALYZE = ["analyze", "{data}", "--out", "{out}", "--no-figures"]
RESUME = ["run", str(EXP2), "--participant", "P02", "--data", "{data}", "--resume", "--no-display"]
IDENTIFY = ["identify", "{data}", "--out", "{out}/constraints.json", "--no-figure"]
S1, E2 = "sourcedata/sub-P01/ses-exp2/session.json", "sourcedata/sub-P02/ses-exp2/events.tsv"
S2 = "sourcedata/sub-P02/ses-exp2/session.json"
R1 = "sub-P01/ses-exp2/beh/sub-P01_ses-exp2_task-exp2_run-01_beh.tsv"  # the BIDS ratings of P01's first run
M1 = "sub-P01/ses-exp1/motion/sub-P01_ses-exp1_task-exp1_tracksys-haptic_run-01_motion.tsv"
C1 = M1.replace("_motion.tsv", "_channels.tsv")
DS = "dataset_description.json"


def _symlink_out(rel: str) -> Callable[[Path], None]:
    """Move ``rel`` (a file or a session folder) out of the tree and leave a symlink to it in its place."""

    def corrupt(root: Path) -> None:
        outside = root.parent / f"outside-{Path(rel).name}"
        (root / rel).rename(outside)
        (root / rel).symlink_to(outside)

    return corrupt


Case = tuple[str, Callable[[Path], None], list[str], str, int | None, str, str]
CASES: dict[str, Case] = {
    # -- phri analyze reads session.json and ratings.tsv of every participant
    "session_json_truncated": ("exp2", _bytes(S1, lambda b: b[: len(b) // 2]), ANALYZE, S1, -1, "-", "cut"),
    "session_json_empty": ("exp2", _bytes(S1, lambda b: b""), ANALYZE, S1, 1, "-", "zero bytes"),
    "session_json_list": ("exp2", _bytes(S1, lambda b: b"[1, 2]\n"), ANALYZE, S1, 1, "-", "not an object"),
    "session_json_latin1": (
        "exp2",
        _bytes(S1, lambda b: b.replace(b'"P01"', b'"P01\xe9"', 1)),
        ANALYZE,
        S1,
        -1,
        "encoding",
        "a Latin-1 byte",
    ),  # fmt: skip
    "session_json_nul": ("exp2", _bytes(S1, lambda b: b"\x00" * len(b)), ANALYZE, S1, 1, "-", "zeroed by a crash"),
    "session_participant_lies": ("exp2", _set(S1, "participant", "P02"), ANALYZE, S1, None, "participant", "P02"),
    "session_experiment_lies": ("exp2", _set(S1, "experiment", "exp1"), ANALYZE, S1, None, "experiment", "exp1"),
    "session_conditions_not_list": ("exp2", _set(S1, "conditions", "abcd"), ANALYZE, S1, None, "conditions", "str"),
    "session_conditions_differ": (
        "exp2",
        _edit_json(S2, lambda d: d["conditions"].reverse()),
        ANALYZE,
        S2,
        None,
        "conditions",
        "another condition list",
    ),  # fmt: skip
    "session_order_missing": ("exp2", _drop(S1, "order"), ANALYZE, S1, None, "order", "no order key"),
    "session_pilot_in_real_tree": ("exp2", _set(S1, "pilot", True), ANALYZE, S1, None, "pilot", "pilot session"),
    "dataset_json_corrupt": ("exp2", _bytes(DS, lambda b: b"{"), ANALYZE, DS, 1, "-", "{"),
    "dataset_json_pilot": (
        "exp2",
        _edit_json(DS, lambda d: d["PhriTree"].update(pilot=True)),
        ANALYZE,
        DS,
        None,
        "PhriTree.pilot",
        "a real tree marked pilot",
    ),  # fmt: skip
    "sub_folder_bad_name": (
        "exp2",
        _mkdir("sourcedata/sub-P1/ses-exp2"),
        ANALYZE,
        "sourcedata/sub-P1",
        None,
        "-",
        "not sub-<id>",
    ),  # fmt: skip
    # the ratings the analysis reads: the BIDS beh file of each completed run (one header, one row)
    "ratings_torn_last_row": ("exp2", _bytes(R1, lambda b: b[:-7]), ANALYZE, R1, 2, "-", "crash mid-write"),
    "ratings_extra_field": ("exp2", _tsv_line(R1, 2, lambda s: s + "\tx"), ANALYZE, R1, 2, "-", "one field more"),
    "ratings_short_row": ("exp2", _tsv_line(R1, 2, lambda s: s.rsplit("\t", 3)[0]), ANALYZE, R1, 2, "-", "3 fewer"),
    "ratings_header_renamed": (
        "exp2",
        _tsv_line(R1, 1, lambda s: s.replace("comfort\t", "answer\t")),
        ANALYZE,
        R1,
        1,
        "answer",
        "item column renamed",
    ),  # fmt: skip
    "ratings_condition_lies": ("exp2", _tsv_cell(R1, 2, "condition", "e"), ANALYZE, R1, 2, "condition", "e"),
    "ratings_attempt_lies": ("exp2", _tsv_cell(R1, 2, "attempt", "2"), ANALYZE, R1, 2, "attempt", "2"),
    "ratings_unknown_item": (
        "exp2",
        _tsv_line(R1, 1, lambda s: s.replace("agitated_calm\t", "happy_sad\t")),
        ANALYZE,
        R1,
        1,
        "happy_sad",
        "no such item",
    ),  # fmt: skip
    "ratings_duplicated_cell": ("exp2", _dup_line(R1, 2), ANALYZE, R1, 3, "-", "the row twice"),
    "ratings_value_out_of_range": (
        "exp2",
        _tsv_cell(R1, 2, "anxious_relaxed", "9"),
        ANALYZE,
        R1,
        2,
        "anxious_relaxed",
        "9 of 1..5",
    ),  # fmt: skip
    "ratings_value_text": ("exp2", _tsv_cell(R1, 2, "agitated_calm", "calm"), ANALYZE, R1, 2, "agitated_calm", "word"),
    "ratings_not_utf8": (
        "exp2",
        _bytes(R1, lambda b: b.replace(b"\tagitated_calm", b"\tagitated_calm\xe9", 1)),
        ANALYZE,
        R1,
        1,
        "encoding",
        "a Latin-1 byte",
    ),  # fmt: skip
    "ratings_missing": ("exp2", lambda root: (root / R1).unlink(), ANALYZE, R1, None, "-", "BIDS file lost"),
    # -- phri run --resume validates session.json, events.tsv, ratings.tsv and participants.tsv before anything
    "resume_format_tag": ("exp2", _set(S2, "format", "phri-session/0"), RESUME, S2, None, "format", "old tag"),
    "resume_status_unknown": ("exp2", _set(S2, "status", "paused"), RESUME, S2, None, "status", "no such status"),
    "resume_order_not_permutation": (
        "exp2",
        _edit_json(S2, lambda d: d["order"].pop()),
        RESUME,
        S2,
        None,
        "order",
        "a condition lost from the order",
    ),  # fmt: skip
    "resume_condition_status": (
        "exp2",
        _edit_json(S2, lambda d: d["conditions"][1].update(status="??")),
        RESUME,
        S2,
        None,
        "conditions[1]",
        "bad condition status",
    ),  # fmt: skip
    "resume_missing_key": ("exp2", _drop(S2, "protocol_sha256"), RESUME, S2, None, "protocol_sha256", "no hash"),
    "resume_session_json_truncated": ("exp2", _bytes(S2, lambda b: b[:100]), RESUME, S2, -1, "-", "cut"),
    "resume_events_torn": ("exp2", _bytes(E2, lambda b: b[:-5]), RESUME, E2, -1, "-", "crash mid-write"),
    "resume_events_header": (
        "exp2",
        _tsv_line(E2, 1, lambda s: s.replace("onset_s", "onset")),
        RESUME,
        E2,
        1,
        "header",
        "renamed column",
    ),  # fmt: skip
    "resume_events_extra_field": ("exp2", _tsv_line(E2, 2, lambda s: s + "\t1"), RESUME, E2, 2, "-", "9 fields"),
    "resume_events_not_utf8": ("exp2", _append(E2, b"\xff\xfe\n"), RESUME, E2, -1, "-", "junk bytes"),
    "resume_ratings_short": (
        "exp2",
        _append("sourcedata/sub-P02/ses-exp2/ratings.tsv", b"P02\texp2\n"),
        RESUME,
        "sourcedata/sub-P02/ses-exp2/ratings.tsv",
        -1,
        "-",
        "2 of 11 fields",
    ),  # fmt: skip
    "resume_participants_bad_id": (
        "exp2",
        _tsv_cell("participants.tsv", 2, "participant_id", "sub-P0\u04401"),
        RESUME,
        "participants.tsv",
        2,
        "participant_id",
        "look-alike id",
    ),  # fmt: skip
    "resume_dataset_format": (
        "exp2",
        _edit_json(DS, lambda d: d["PhriTree"].update(format="bids/1")),
        RESUME,
        DS,
        None,
        "PhriTree.format",
        "not phri-data/2",
    ),  # fmt: skip
    "resume_dataset_pilot": (
        "exp2",
        _edit_json(DS, lambda d: d["PhriTree"].update(pilot=True)),
        RESUME,
        DS,
        None,
        "PhriTree.pilot",
        "a pilot tree opened as real",
    ),  # fmt: skip
    # -- phri identify reads the BIDS motion files: channel lists that lie, corrupt or missing motion rows
    "motion_cut": ("exp1", _bytes(M1, lambda b: b[: len(b) // 2]), IDENTIFY, M1, "any", "-", "cut mid-row"),
    "motion_text_cell": (
        "exp1",
        _tsv_line(M1, 3, lambda s: "abc" + s[s.index("\t") :]),
        IDENTIFY,
        M1,
        None,
        "-",
        "a word in a number column",
    ),  # fmt: skip
    "channels_fewer": (
        "exp1",
        _bytes(C1, lambda b: b.rsplit(b"\n", 2)[0] + b"\n"),
        IDENTIFY,
        M1,
        1,
        "-",
        "one dropped",
    ),
    "channels_swapped": (
        "exp1",
        _bytes(
            C1, lambda b: b"\n".join([b.split(b"\n")[0], *b.split(b"\n")[2:4], b.split(b"\n")[1], *b.split(b"\n")[4:]])
        ),
        IDENTIFY,
        M1,
        None,
        "columns",
        "t moved",
    ),  # fmt: skip
    "channels_duplicate_name": (
        "exp1",
        _tsv_cell(C1, 4, "name", "t"),
        IDENTIFY,
        C1,
        None,
        "name",
        "two channels named t",
    ),  # fmt: skip
    "channels_no_name": (
        "exp1",
        _tsv_line(C1, 1, lambda s: s.replace("name", "label", 1)),
        IDENTIFY,
        C1,
        1,
        "name",
        "",
    ),
    "channels_short_row": ("exp1", _tsv_line(C1, 5, lambda s: s.split("\t")[0]), IDENTIFY, C1, 5, "-", "1 field"),
    "motion_missing": ("exp1", lambda root: (root / M1).unlink(), IDENTIFY, M1, None, "-", "BIDS file lost"),
    # issue 10: writes and reads that would leave the tree through a symlink
    "events_symlinked_out_resume": ("exp2", _symlink_out(E2), RESUME, E2, None, "-", "append outside the tree"),
    "ratings_symlinked_out_resume": (
        "exp2",
        _symlink_out("sourcedata/sub-P02/ses-exp2/ratings.tsv"),
        RESUME,
        "sourcedata/sub-P02/ses-exp2/ratings.tsv",
        None,
        "-",
        "append outside the tree",
    ),  # fmt: skip
    "session_folder_symlinked_out_identify": (
        "exp1",
        _symlink_out("sourcedata/sub-P01/ses-exp1"),
        IDENTIFY,
        "sourcedata/sub-P01/ses-exp1/session.json",
        None,
        "-",
        "read outside",
    ),  # fmt: skip
    "session_folder_symlinked_out_analyze": (
        "exp2",
        _symlink_out("sourcedata/sub-P01/ses-exp2"),
        ANALYZE,
        "sourcedata/sub-P01/ses-exp2/session.json",
        None,
        "-",
        "read outside",
    ),  # fmt: skip
}
