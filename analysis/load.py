"""Load ratings for analysis: the long ratings CSV (``shared/data/exp2_synth_SCHEMA.md``) or a session tree.

Both loaders return a :class:`Study`: one tidy row per participant x condition with one column per questionnaire
item (values on the item's own orientation, NaN = missing), the condition order of the protocol (never string
sorting), the sessions read and the incomplete participants with what they miss. Validation is strict: every bad
value is a :class:`~experiment.errors.UserError` whose message starts with ``file:line: column``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from experiment.errors import UserError, where
from experiment.protocol.instruments import Instrument, load_instrument
from experiment.storage.session import unstarted_leftover, within

PARTICIPANT_RE = re.compile(r"^P[0-9]{2,4}$")

#: Experiment 2 conditions in protocol order: id -> peak force (N) (paper Sec. V.C).
EXP2_FORCES_N: dict[str, float] = {"a": 6.25, "b": 12.5, "c": 25.0, "d": 250.0}
#: The instruments each experiment asks after every condition.
EXPERIMENT_INSTRUMENTS: dict[str, tuple[str, ...]] = {
    "exp1": ("exp1_force_rating",),
    "exp2": ("godspeed_v", "comfort_continuum"),
}
CSV_KEY_COLUMNS = ("participant", "condition", "force_N", "position", "sequence")
RATINGS_TSV_COLUMNS = ("participant", "experiment", "condition_index", "condition", "instrument", "item", "value")


@dataclass
class Study:
    """Ratings of one experiment, ready for scoring.

    ``ratings``: columns ``participant, condition, position`` + one column per item; ``condition`` is an ordered
    Categorical in protocol order. ``conditions``: the protocol's condition dicts (``id`` + parameters).
    ``incomplete``: DataFrame ``participant, status, missing`` (human-readable list of what is missing).
    """

    experiment: str
    ratings: pd.DataFrame
    conditions: list[dict]
    items: list[str]
    instruments: dict[str, Instrument]
    sessions: list[dict] = field(default_factory=list)
    incomplete: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=["participant", "status", "missing"]))
    pilot: bool = False
    source: str = ""
    excluded: list[tuple[str, str]] = field(default_factory=list)  # (participant, kind) of simulated sessions left out

    @property
    def condition_ids(self) -> list[str]:
        """Condition ids in protocol order."""
        return [str(c["id"]) for c in self.conditions]


def _instruments(names: tuple[str, ...] | list[str]) -> tuple[dict[str, Instrument], dict[str, str]]:
    """Load instruments; return them and ``item id -> instrument id`` (item ids must not collide)."""
    insts = {n: load_instrument(n) for n in names}
    item_of: dict[str, str] = {}
    for name, inst in insts.items():
        for it in inst.items:
            if it.id in item_of:
                raise UserError(f"questionnaires/{name}.yaml: items: item id {it.id} also in {item_of[it.id]}")
            item_of[it.id] = name
    return insts, item_of


def _parse_value(raw: str, inst: Instrument, loc: str) -> float:
    """One answer cell: empty -> NaN; else a number the instrument accepts."""
    raw = raw.strip()
    if raw == "" or raw.lower() in ("nan", "na"):
        return math.nan
    try:
        v = float(raw)
    except ValueError:
        raise UserError(f"{loc}: {raw!r} is not a number") from None
    if not math.isfinite(v) or not inst.valid(v):
        lo, hi = inst.bounds
        raise UserError(f"{loc}: {raw} is not a valid answer ({inst.id}: {lo:g}..{hi:g})")
    return v


def _incomplete_table(
    ratings: pd.DataFrame, condition_ids: list[str], items: list[str], status: dict[str, str]
) -> pd.DataFrame:
    """List participants with a missing cell (condition x item) or a session that did not complete."""
    rows = []
    participants = sorted(set(ratings["participant"]) | set(status))
    for p in participants:
        sub = ratings[ratings["participant"] == p].set_index("condition", drop=False)
        missing = []
        for c in condition_ids:
            gone = items if c not in sub.index else [it for it in items if pd.isna(sub.loc[c, it])]
            if gone:
                missing.append(f"{c}: {'all' if len(gone) == len(items) else ', '.join(gone)}")
        st = status.get(p, "completed")
        if missing or st != "completed":
            rows.append({"participant": p, "status": st, "missing": "; ".join(missing) or "-"})
    return pd.DataFrame(rows, columns=["participant", "status", "missing"])


def _finish(df: pd.DataFrame, condition_ids: list[str], items: list[str], participants: list[str]) -> pd.DataFrame:
    """A row per participant x condition (a missing condition is a row of NaN cells), condition as an ordered
    Categorical in protocol order, rows sorted by participant then condition."""
    df = df.copy()
    df["condition"] = df["condition"].astype(str)
    full = pd.MultiIndex.from_product([sorted(participants), condition_ids], names=["participant", "condition"])
    df = df.set_index(["participant", "condition"]).reindex(full).reset_index()
    df["condition"] = pd.Categorical(df["condition"], categories=condition_ids, ordered=True)
    df = df.sort_values(["participant", "condition"], kind="stable").reset_index(drop=True)
    for it in items:
        df[it] = df[it].astype(float)
    return df


def read_ratings_csv(path: str | Path) -> Study:
    """Read an Experiment 2 ratings CSV (schema ``exp2_synth_SCHEMA.md``) with strict validation.

    Errors (UserError, ``file:line: column: ...``): wrong/missing/duplicated columns, bad participant ids,
    unknown condition ids, force_N not matching the condition, bad position/sequence, out-of-range answers and
    duplicated participant x condition cells (never silently averaged). Missing rows are not errors: the
    participant is listed in ``Study.incomplete``.
    """
    path = Path(path)
    insts, item_of = _instruments(EXPERIMENT_INSTRUMENTS["exp2"])
    items = list(item_of)
    expected = list(CSV_KEY_COLUMNS) + items
    conds = list(EXP2_FORCES_N)
    fh = io.StringIO(_read_text(path, "ratings"), newline="")
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise UserError(f"{where(path, 1, 'header')}: empty file (expected a header row)") from None
        except csv.Error as exc:
            raise UserError(f"{where(path, 1, 'header')}: unreadable CSV ({exc})") from None
        header = [h.strip() for h in header]
        dup = sorted({h for h in header if header.count(h) > 1})
        missing = [c for c in expected if c not in header]
        unknown = [c for c in header if c not in expected]
        if dup or missing or unknown:
            parts = []
            if missing:
                parts.append("missing column(s) " + ", ".join(missing))
            if unknown:
                parts.append("unknown column(s) " + ", ".join(ascii(u) if not u.isprintable() else u for u in unknown))
            if dup:
                parts.append("duplicated column(s) " + ", ".join(dup))
            raise UserError(f"{where(path, 1, 'header')}: " + "; ".join(parts))
        col = {h: i for i, h in enumerate(header)}
        records: list[dict] = []
        seen: dict[tuple[str, str], int] = {}
        sequence_of: dict[str, tuple[str, int]] = {}
        try:
            end = reader.line_num
            for row in reader:
                line, end = end + 1, reader.line_num  # the line the row starts on (a quoted cell may span lines)
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != len(header):
                    raise UserError(f"{where(path, line)}: expected {len(header)} fields, got {len(row)}")

                def cell(name: str, row: list[str] = row) -> str:
                    return row[col[name]].strip()

                p = cell("participant")
                if not PARTICIPANT_RE.match(p):
                    raise UserError(f"{where(path, line, 'participant')}: {ascii(p)} is not a participant id (P01..)")
                c = cell("condition")
                if c not in EXP2_FORCES_N:
                    raise UserError(f"{where(path, line, 'condition')}: {c!r} is not one of {', '.join(conds)}")
                try:
                    f = float(cell("force_N"))
                except ValueError:
                    raise UserError(f"{where(path, line, 'force_N')}: {cell('force_N')!r} is not a number") from None
                if not math.isclose(f, EXP2_FORCES_N[c], rel_tol=1e-9):
                    raise UserError(
                        f"{where(path, line, 'force_N')}: {f:g} does not match condition {c} ({EXP2_FORCES_N[c]:g} N)"
                    )
                seq = cell("sequence")
                if sorted(seq) != conds:
                    raise UserError(f"{where(path, line, 'sequence')}: {seq!r} is not a permutation of abcd")
                pos_raw = cell("position")
                if not pos_raw.isdigit() or not 1 <= int(pos_raw) <= len(conds):
                    raise UserError(f"{where(path, line, 'position')}: {pos_raw!r} is not an integer 1..{len(conds)}")
                pos = int(pos_raw)
                if seq[pos - 1] != c:
                    raise UserError(
                        f"{where(path, line, 'position')}: condition {c} is at position {seq.index(c) + 1} "
                        f"of sequence {seq}, not {pos}"
                    )
                if p in sequence_of and sequence_of[p][0] != seq:
                    raise UserError(
                        f"{where(path, line, 'sequence')}: {seq} differs from {sequence_of[p][0]} "
                        f"given for {p} at line {sequence_of[p][1]}"
                    )
                sequence_of.setdefault(p, (seq, line))
                if (p, c) in seen:
                    raise UserError(
                        f"{where(path, line, 'condition')}: duplicated cell participant {p} x condition {c} "
                        f"(first at line {seen[(p, c)]}); refusing to average"
                    )
                seen[(p, c)] = line
                rec: dict = {"participant": p, "condition": c, "position": pos}
                for it in items:
                    rec[it] = _parse_value(cell(it), insts[item_of[it]], where(path, line, it))
                records.append(rec)
        except csv.Error as exc:
            raise UserError(f"{where(path, reader.line_num, 'row')}: unreadable CSV ({exc})") from None
    if not records:
        raise UserError(f"{where(path, 2, 'rows')}: no data rows")
    raw = pd.DataFrame.from_records(records)
    df = _finish(raw, conds, items, sorted(set(raw["participant"])))
    conditions = [{"id": c, "force_N": f} for c, f in EXP2_FORCES_N.items()]
    return Study(
        experiment="exp2",
        ratings=df,
        conditions=conditions,
        items=items,
        instruments=insts,
        incomplete=_incomplete_table(df, conds, items, {}),
        source=str(path),
    )


def _read_text(path: Path, what: str) -> str:
    """The whole file as UTF-8 text; an unreadable file or a bad byte is a UserError (with the byte's line)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise UserError(f"{path}: cannot read {what} ({exc.strerror})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise UserError(f"{where(path, line, 'encoding')}: not UTF-8 ({exc.reason} at byte {exc.start})") from None


def _read_json(path: Path) -> dict:
    if not path.exists():
        raise UserError(f"{path}: missing")
    try:
        obj = json.loads(_read_text(path, "JSON"))
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}:{exc.lineno}: corrupt JSON ({exc.msg})") from None
    if not isinstance(obj, dict):
        raise UserError(f"{path}:1: expected a JSON object")
    return obj


def _is_pilot(value: object) -> bool:
    return str(value).strip().lower() in ("1", "true", "1.0", "yes")


def _read_ratings_tsv(
    path: Path,
    participant: str,
    experiment: str,
    cond_ids: list[str],
    insts: dict,
    item_of: dict,
    counted: dict[str, int | None] | None = None,
) -> tuple[list[dict], bool]:
    """Rows of one session's ratings.tsv as ``{participant, condition, item: value}`` records; and pilot flag.

    ``counted`` maps a condition to the attempt that counts (session.json ``completed_attempt``): rows of other
    attempts (a condition re-run after a crash) are skipped; a condition without a completed attempt counts none.
    Conditions absent from ``counted`` (sessions without attempts) keep all their rows."""
    records: dict[str, dict] = {}
    seen: dict[tuple[str, str], int] = {}
    pilot = False
    if not path.exists():
        return [], False
    text = _read_text(path, "ratings")
    if text and not text.endswith("\n"):
        raise UserError(f"{where(path, text.count(chr(10)) + 1)}: torn last row (crash during a write?)")
    with io.StringIO(text, newline="") as fh:
        reader = csv.reader(fh, delimiter="\t", quoting=csv.QUOTE_NONE)
        header = next(reader, None)
        if header is None:
            return [], False
        header = [h.strip() for h in header]
        missing = [c for c in RATINGS_TSV_COLUMNS if c not in header]
        if missing:
            raise UserError(f"{where(path, 1, 'header')}: missing column(s) {', '.join(missing)}")
        col = {h: i for i, h in enumerate(header)}
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                n = len(header)
                raise UserError(f"{where(path, line)}: expected {n} tab-separated fields, got {len(row)}")
            get = {h: row[i].strip() for h, i in col.items()}
            if get["participant"] != participant:
                raise UserError(f"{where(path, line, 'participant')}: {get['participant']!r} in {participant}'s folder")
            if get["experiment"] != experiment:
                raise UserError(f"{where(path, line, 'experiment')}: {get['experiment']!r}, expected {experiment}")
            c = get["condition"]
            if c not in cond_ids:
                raise UserError(f"{where(path, line, 'condition')}: {c!r} is not a condition of session.json")
            if counted is not None and c in counted and "attempt" in col:
                if counted[c] is None or get["attempt"] != str(counted[c]):
                    continue
            inst_id, item = get["instrument"], get["item"]
            if inst_id not in insts:
                raise UserError(f"{where(path, line, 'instrument')}: {inst_id!r} not used by {experiment}")
            if item_of.get(item) != inst_id:
                raise UserError(f"{where(path, line, 'item')}: {item!r} is not an item of {inst_id}")
            if (c, item) in seen:
                raise UserError(
                    f"{where(path, line, 'item')}: duplicated cell {participant} x condition {c} x {item} "
                    f"(first at line {seen[(c, item)]}); refusing to average"
                )
            seen[(c, item)] = line
            if "pilot" in col and _is_pilot(get["pilot"]):
                pilot = True
            rec = records.setdefault(c, {"participant": participant, "condition": c})
            rec[item] = _parse_value(get["value"], insts[inst_id], where(path, line, "value"))
    return list(records.values()), pilot


def session_dirs(data: Path, experiment: str) -> list[Path]:
    """``<tree>/sub-*/<experiment>/`` folders holding a session.json, sorted by participant. A folder left by a
    start that was killed before anything ran (``experiment.storage.session.unstarted_leftover``) is skipped;
    any other folder without session.json is a UserError (a participant is never dropped silently)."""
    if not data.is_dir():
        raise UserError(f"{data}: not a directory (expected a study tree with sub-P*/ folders)")
    out = []
    for sub in sorted(data.glob("sub-*")):
        if not sub.is_dir():
            continue
        if not PARTICIPANT_RE.match(sub.name[4:]):
            raise UserError(f"{sub}: folder name is not sub-<participant id>")
        d = sub / experiment
        if (d / "session.json").exists():
            within(data, d / "session.json", "session folder")  # a symlink out of the tree is refused
            out.append(d)
        elif d.is_dir() and unstarted_leftover(d) is None:  # data without its session.json: never skipped silently
            raise UserError(f"{d / 'session.json'}: missing, but the folder holds recorded files; left untouched")
    return out


def session_kind(sj: dict) -> str:
    """A session's participant kind (``person``, ``simulated_handle``, ``simulated_answers``, ``simulated``); a
    session.json written before the field existed is ``simulated`` when it carries ``simulated_participant``."""
    return str(sj.get("participant_kind") or ("simulated" if "simulated_participant" in sj else "person"))


def load_sessions(
    data: str | Path, experiment: str = "exp2", include_pilot: bool = False, include_simulated: bool = False
) -> Study:
    """Read every ``sub-*/<experiment>/`` session of a study tree (``docs/data-layout.md``).

    Sessions whose participant was not a person (a simulated handle or simulated/scripted answers:
    :func:`session_kind`) are left out, named in ``Study.excluded``, unless ``include_simulated`` (pilot sessions
    are simulated by design and count with ``include_pilot``).

    Pilot data (``dataset.json``, any session.json or any ratings row marked pilot) are refused unless
    ``include_pilot``. Sessions that did not complete are kept (their ratings count where present) and listed in
    ``Study.incomplete`` with what they miss. All sessions must define the same conditions (ids, in order).
    """
    data = Path(data)
    dirs = session_dirs(data, experiment)
    if not dirs:
        raise UserError(f"{data}: no sub-*/{experiment}/session.json found")
    pilot = False
    ds_path = data / "dataset.json"
    if ds_path.exists():
        ds = _read_json(ds_path)
        if _is_pilot(ds.get("pilot", False)):
            pilot = True
            if not include_pilot:
                raise UserError(f"{ds_path}: pilot: this is a pilot tree; pass --include-pilot to analyse it")
    inst_names = EXPERIMENT_INSTRUMENTS.get(experiment)
    conditions: list[dict] | None = None
    first_conditions_at: Path | None = None
    sessions, records, status = [], [], {}
    excluded: list[tuple[str, str]] = []
    for d in dirs:
        sj_path = d / "session.json"
        sj = _read_json(sj_path)
        participant = d.parent.name[4:]
        for key in ("participant", "experiment", "conditions", "order"):
            if key not in sj:
                raise UserError(f"{sj_path}: {key}: missing")
        if sj["participant"] != participant:
            raise UserError(f"{sj_path}: participant: {sj['participant']!r} in folder {d.parent.name}")
        if sj["experiment"] != experiment:
            raise UserError(f"{sj_path}: experiment: {sj['experiment']!r}, expected {experiment}")
        conds = sj["conditions"]
        if not isinstance(conds, list) or not all(isinstance(c, dict) and "id" in c for c in conds):
            raise UserError(f"{sj_path}: conditions: expected a list of objects with an id")
        if conditions is None:
            conditions, first_conditions_at = conds, sj_path
        elif [str(c["id"]) for c in conds] != [str(c["id"]) for c in conditions]:
            raise UserError(f"{sj_path}: conditions: differ from {first_conditions_at}")
        if _is_pilot(sj.get("pilot", False)):
            pilot = True
            if not include_pilot:
                raise UserError(f"{sj_path}: pilot: pilot session; pass --include-pilot to analyse it")
        if inst_names is None:
            raise UserError(f"{sj_path}: experiment: no analysis is defined for {experiment!r}")
        kind = session_kind(sj)
        if kind != "person" and not include_simulated and not _is_pilot(sj.get("pilot", False)):
            excluded.append((participant, kind))
            continue
        insts, item_of = _instruments(inst_names)
        cond_ids = [str(c["id"]) for c in conds]
        counted = {str(c["id"]): c.get("completed_attempt") for c in conds if "completed_attempt" in c}
        recs, rpilot = _read_ratings_tsv(d / "ratings.tsv", participant, experiment, cond_ids, insts, item_of, counted)
        if rpilot:
            pilot = True
            if not include_pilot:
                raise UserError(f"{d / 'ratings.tsv'}: pilot: pilot ratings; pass --include-pilot to analyse them")
        order = [str(c) for c in sj["order"]]
        for r in recs:
            r["position"] = order.index(r["condition"]) + 1 if r["condition"] in order else np.nan
        records.extend(recs)
        status[participant] = str(sj.get("status", "unknown"))
        sessions.append(
            {
                "participant": participant,
                "path": str(d),
                "status": status[participant],
                "order": order,
                "protocol_sha256": sj.get("protocol_sha256"),
                "software_version": sj.get("software_version"),
                "pilot": _is_pilot(sj.get("pilot", False)),
                "session": sj,
            }
        )
    if not sessions:
        names = ", ".join(f"{p} ({k})" for p, k in excluded)
        raise UserError(f"{data}: only simulated sessions ({names}); pass --include-simulated to analyse them")
    assert conditions is not None
    insts, item_of = _instruments(inst_names)
    items = list(item_of)
    cond_ids = [str(c["id"]) for c in conditions]
    df = pd.DataFrame.from_records(records, columns=["participant", "condition", "position", *items])
    df = _finish(df, cond_ids, items, sorted(status))
    return Study(
        experiment=experiment,
        ratings=df,
        conditions=conditions,
        items=items,
        instruments=insts,
        sessions=sessions,
        incomplete=_incomplete_table(df, cond_ids, items, status),
        pilot=pilot,
        source=str(data),
        excluded=excluded,
    )
