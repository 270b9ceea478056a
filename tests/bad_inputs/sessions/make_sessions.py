"""Corrupted session trees: a valid tree written by the real storage code, then one corruption per case.

``build_exp2(root)`` writes a real (non-pilot) Exp 2 tree with ``experiment.storage.session`` from
protocols/exp2.yaml: P01 and P03 completed, P02 stopped in its third condition (status running, as after a
crash) so ``phri run --resume`` would continue it. ``build_exp1(root)`` writes an Exp 1 tree with 1 kHz traces
(``TimeseriesWriter``, the recorder's columns) for ``phri identify``. ``CASES`` maps a case name to
``(tree, corrupt, command, file, line, field, what)``: ``corrupt(root)`` damages the tree in place; ``command`` is
the CLI argv with ``{data}`` / ``{out}`` placeholders; ``file`` is the path (relative to the tree) the one-line
error must name, ``line`` its line (``None``: no line) and ``field`` the field (``-``: a line-level error).
tests/test_bad_inputs_cli.py runs every case through the real CLI.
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


def _trace_json(fn: Callable[[dict], None]) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        p = sorted((root / "sub-P01" / "exp1").glob("cond-01_*.json"))[0]
        d = json.loads(p.read_text())
        fn(d)
        p.write_text(json.dumps(d, indent=2) + "\n")

    return corrupt


def _trace_bytes(fn: Callable[[bytes], bytes]) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        p = sorted((root / "sub-P01" / "exp1").glob("cond-01_*.json"))[0]
        p.write_bytes(fn(p.read_bytes()))

    return corrupt


def _mkdir(rel: str) -> Callable[[Path], None]:
    def corrupt(root: Path) -> None:
        (root / rel).mkdir(parents=True)
        (root / rel / "session.json").write_text("{}\n")

    return corrupt


ANALYZE = ["analyze", "{data}", "--out", "{out}", "--no-figures"]
RESUME = ["run", str(EXP2), "--participant", "P02", "--data", "{data}", "--resume", "--no-display"]
IDENTIFY = ["identify", "{data}", "--out", "{out}/constraints.json", "--no-figure"]
S1, R1, E2 = "sub-P01/exp2/session.json", "sub-P01/exp2/ratings.tsv", "sub-P02/exp2/events.tsv"
S2 = "sub-P02/exp2/session.json"
T1 = "sub-P01/exp1/cond-01_"  # + condition id + .json (the first condition of P01's order)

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
    "dataset_json_corrupt": ("exp2", _bytes("dataset.json", lambda b: b"{"), ANALYZE, "dataset.json", 1, "-", "{"),
    "dataset_json_pilot": ("exp2", _set("dataset.json", "pilot", True), ANALYZE, "dataset.json", None, "pilot", ""),
    "sub_folder_bad_name": ("exp2", _mkdir("sub-P1/exp2"), ANALYZE, "sub-P1", None, "-", "not sub-<id>"),
    "ratings_torn_last_row": ("exp2", _bytes(R1, lambda b: b[:-7]), ANALYZE, R1, -1, "-", "crash mid-write"),
    "ratings_extra_field": ("exp2", _tsv_line(R1, 2, lambda s: s + "\tx"), ANALYZE, R1, 2, "-", "12 fields"),
    "ratings_short_row": ("exp2", _tsv_line(R1, 3, lambda s: s.rsplit("\t", 3)[0]), ANALYZE, R1, 3, "-", "8 fields"),
    "ratings_header_renamed": (
        "exp2",
        _tsv_line(R1, 1, lambda s: s.replace("value", "answer")),
        ANALYZE,
        R1,
        1,
        "header",
        "value column renamed",
    ),  # fmt: skip
    "ratings_participant_lies": ("exp2", _tsv_cell(R1, 2, "participant", "P02"), ANALYZE, R1, 2, "participant", ""),
    "ratings_experiment_lies": ("exp2", _tsv_cell(R1, 2, "experiment", "exp1"), ANALYZE, R1, 2, "experiment", ""),
    "ratings_unknown_condition": ("exp2", _tsv_cell(R1, 2, "condition", "e"), ANALYZE, R1, 2, "condition", "e"),
    "ratings_unknown_instrument": (
        "exp2",
        _tsv_cell(R1, 2, "instrument", "nasa_tlx"),
        ANALYZE,
        R1,
        2,
        "instrument",
        "not administered",
    ),  # fmt: skip
    "ratings_unknown_item": ("exp2", _tsv_cell(R1, 2, "item", "happy_sad"), ANALYZE, R1, 2, "item", "no such item"),
    "ratings_duplicated_cell": ("exp2", _dup_line(R1, 2), ANALYZE, R1, -1, "item", "line 2 again at the end"),
    "ratings_value_out_of_range": ("exp2", _tsv_cell(R1, 2, "value", "9.0"), ANALYZE, R1, 2, "value", "9 of 1..5"),
    "ratings_value_text": ("exp2", _tsv_cell(R1, 2, "value", "calm"), ANALYZE, R1, 2, "value", "a word"),
    "ratings_not_utf8": (
        "exp2",
        _bytes(R1, lambda b: b.replace(b"\tgodspeed_v\t", b"\tgodspeed_v\xe9\t", 1)),
        ANALYZE,
        R1,
        2,
        "encoding",
        "a Latin-1 byte",
    ),  # fmt: skip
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
        _append("sub-P02/exp2/ratings.tsv", b"P02\texp2\n"),
        RESUME,
        "sub-P02/exp2/ratings.tsv",
        -1,
        "-",
        "2 of 11 fields",
    ),  # fmt: skip
    "resume_participants_bad_id": (
        "exp2",
        _tsv_cell("participants.tsv", 2, "participant_id", "P0\u04401"),
        RESUME,
        "participants.tsv",
        2,
        "participant_id",
        "look-alike id",
    ),  # fmt: skip
    "resume_dataset_format": (
        "exp2",
        _set("dataset.json", "format", "bids/1"),
        RESUME,
        "dataset.json",
        None,
        "format",
        "not phri-data/1",
    ),  # fmt: skip
    "resume_dataset_pilot": (
        "exp2",
        _set("dataset.json", "pilot", True),
        RESUME,
        "dataset.json",
        None,
        "pilot",
        "a pilot tree opened as real",
    ),  # fmt: skip
    # -- phri identify reads the 1 kHz traces: column dictionaries that lie, corrupt or missing
    "trace_json_corrupt": ("exp1", _trace_bytes(lambda b: b[:50]), IDENTIFY, T1, -1, "-", "cut"),
    "trace_json_format": ("exp1", _trace_json(lambda d: d.update(format="csv")), IDENTIFY, T1, None, "format", ""),
    "trace_json_fewer_columns": (
        "exp1",
        _trace_json(lambda d: d.update(columns=d["columns"][:20])),
        IDENTIFY,
        T1.replace(".json", ".f64"),
        None,
        "columns",
        "says 20 columns, rows have 33",
    ),
    "trace_json_swapped_columns": (
        "exp1",
        _trace_json(lambda d: d["columns"].insert(0, d["columns"].pop(5))),
        IDENTIFY,
        T1,
        None,
        "columns",
        "t moved",
    ),  # fmt: skip
    "trace_json_duplicate_name": (
        "exp1",
        _trace_json(lambda d: d["columns"][3].update(name="t")),
        IDENTIFY,
        T1,
        None,
        "columns",
        "two columns named t",
    ),  # fmt: skip
    "trace_json_columns_strings": (
        "exp1",
        _trace_json(lambda d: d.update(columns=["t", "tick"])),
        IDENTIFY,
        T1,
        None,
        "columns",
        "names without objects",
    ),  # fmt: skip
    "trace_json_dtype": ("exp1", _trace_json(lambda d: d.update(dtype=">f4")), IDENTIFY, T1, None, "dtype", "f4"),
    "trace_json_list": ("exp1", _trace_bytes(lambda b: b"[]\n"), IDENTIFY, T1, None, "format", "a JSON list"),
}
