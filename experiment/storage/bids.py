"""The BIDS files of a study tree, derived from the crash-safe recording (``docs/data-layout.md``).

Dataset level: ``dataset_description.json`` (with ``GeneratedBy``: one entry per software version x protocol
hash that wrote a session, and ``PhriTree``: the platform's format and the pilot mark), ``README`` (the study
codebook, generated here), ``participants.json`` and ``.bidsignore``. Run level (one run = one *completed*
condition, run index = its position in the order): ``*_motion.tsv`` (no header, columns as ``*_channels.tsv``
lists them), ``*_channels.tsv``, ``*_motion.json``, ``*_events.tsv/.json`` and ``beh/*_beh.tsv/.json``.

Everything here runs after a condition has ended, in the protocol process (never in the loop). A file is
written to a temporary name and hard-linked into place, so it is either whole or absent, and an existing file is
never replaced: writing the run again (after a crash, on resume) completes what is missing and keeps the rest.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiment import __version__
from experiment.storage.layout import (
    BIDS_VERSION,
    SOURCEDATA,
    TRACKSYS,
    Layout,
    trace_name,
)
from experiment.storage.textfile import read_utf8
from experiment.storage.timeseries import check_trace_rows, fsync_dir, read_timeseries, write_json_atomic

DATASET_FORMAT = "phri-data/2"
NA = "n/a"

#: channels of the 1 kHz trace in the BIDS motion datatype: name -> (type, component, tracked_point, units).
#: The handle's position and velocity are POS/VEL of the tracked point ``handle``; forces, references, commands
#: and the controller's diagnostics are MISC with their units; ``dev_t`` (the device clock) becomes LATENCY.
CHANNEL_TYPES: dict[str, tuple[str, str, str, str]] = {
    "px": ("POS", "x", "handle", "m"),
    "py": ("POS", "y", "handle", "m"),
    "vx": ("VEL", "x", "handle", "m/s"),
    "vy": ("VEL", "y", "handle", "m/s"),
}
MISC_UNITS = {"m": "m", "m/s": "m/s", "N": "N", "s": "s", "us": "us", "1": NA, "m or m/s": NA}

#: what each events ``trial_type`` means (the events sidecar's Levels)
EVENT_TYPES: dict[str, str] = {
    "condition_start": "the condition (this run) started: the first sample of the motion file",
    "condition_end": "the condition ended (details.status: completed | aborted | faulted)",
    "pulse": "Exp 1 force pulse applied by the device (duration = pulse length; details: axis, direction, peak_N)",
    "target_onset": "Exp 2 target shown (details: target index, angle, position in m)",
    "hit": "Exp 2 target reached (duration = time to hit)",
    "miss": "Exp 2 target timed out (duration = time shown)",
    "fault": "a safety fault latched: zero force (details: code, name, cause)",
    "questionnaire_start": "a questionnaire was shown",
    "questionnaire_end": "a questionnaire was answered",
    "loop_exception": "the real-time loop raised; it failed closed",
    "display_died": "the participant display process died",
    "break": "a break before the condition",
}


# ------------------------------------------------------------------------------------------------- writing helpers
def _synced_temp(path: Path, data: bytes) -> Path:
    """A new hidden temp file beside ``path`` (unique across threads and processes) holding ``data``, fsynced."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp")
    try:
        with open(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644), "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return tmp


def create_file(path: Path, data: bytes) -> bool:
    """Create ``path`` holding ``data`` (temp file, fsync, hard link: whole or absent); False when it exists
    (left as it is)."""
    if path.exists():
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _synced_temp(path, data)
    try:
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    fsync_dir(path.parent)
    return True


def _json_bytes(obj: object) -> bytes:
    return (json.dumps(obj, indent=2, default=str) + "\n").encode("utf-8")


def cell(v: object) -> str:
    """A BIDS TSV cell: missing/non-finite -> ``n/a``; dicts/lists as compact JSON."""
    if v is None or v == "":
        return NA
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else NA
    if isinstance(v, dict | list):
        return json.dumps(v, separators=(",", ":"), ensure_ascii=True)
    s = str(v)
    if "\t" in s or "\n" in s:
        raise ValueError(f"TSV cell must not contain tabs or newlines: {s!r}")
    return s


def tsv_bytes(header: Sequence[str] | None, rows: Sequence[Sequence[object]]) -> bytes:
    lines = ([("\t".join(header))] if header is not None else []) + ["\t".join(cell(v) for v in r) for r in rows]
    return ("\n".join(lines) + "\n").encode("utf-8")


# ------------------------------------------------------------------------------------------------ dataset level
def tree_mark(description: Mapping[str, Any]) -> dict[str, Any]:
    """The platform's mark in dataset_description.json: ``{"format", "pilot", "created"}`` ({} if absent)."""
    mark = description.get("PhriTree")
    return dict(mark) if isinstance(mark, dict) else {}


def dataset_description(pilot: bool, created: str, generated_by: list[dict[str, Any]] | None = None) -> dict:
    return {
        "Name": "pHRI study" + (" -- PILOT / simulated data, not for analysis" if pilot else ""),
        "BIDSVersion": BIDS_VERSION,
        "DatasetType": "raw",
        "GeneratedBy": generated_by or [{"Name": "phri", "Version": __version__, "Description": "tree created"}],
        "PhriTree": {"format": DATASET_FORMAT, "pilot": bool(pilot), "created": created},
    }


#: participants.tsv columns described in participants.json (only the columns present are written)
PARTICIPANT_COLUMN_DOCS: dict[str, dict[str, Any]] = {
    "participant_id": {"Description": "pseudonymous participant id (the key to identities is kept outside)"},
    "pilot": {"Description": "1 when the row belongs to a pilot tree", "Levels": {"0": "real", "1": "pilot"}},
    "created": {"Description": "when the participant was first listed (ISO 8601, UTC)"},
    "kind": {
        "Description": "who produced the data (experiment.storage.session.PARTICIPANT_KINDS)",
        "Levels": {
            "person": "a human participant",
            "simulated_handle": "a simulated human at the handle, a person answering",
            "simulated_answers": "a person at the handle, simulated questionnaire answers",
            "simulated": "a simulated participant (handle and answers; phri pilot)",
        },
    },
    "age": {"Description": "age of the participant (n/a = not given)", "Units": "year"},
    "sex": {
        "Description": "sex of the participant (n/a = not given)",
        "Levels": {"female": "female", "male": "male", "diverse": "diverse"},
    },
    "handedness": {
        "Description": "handedness of the participant (n/a = not given)",
        "Levels": {"right": "right", "left": "left", "ambidextrous": "ambidextrous"},
    },
}


def participants_json(columns: Sequence[str]) -> dict[str, Any]:
    return {c: PARTICIPANT_COLUMN_DOCS.get(c, {"Description": c}) for c in columns}


def write_dataset_files(lay: Layout, pilot: bool, created: str) -> None:
    """A new tree's dataset_description.json (atomically, first), README, participants.json, .bidsignore."""
    write_json_atomic(lay.dataset_description, dataset_description(pilot, created), True)  # FileExistsError: made
    refresh_dataset_files(lay)


def refresh_dataset_files(lay: Layout, participant_columns: Sequence[str] | None = None) -> None:
    """Rewrite the generated metadata (README codebook, participants.json, .bidsignore) atomically."""
    desc = json.loads(lay.dataset_description.read_text(encoding="utf-8"))
    _replace(lay.readme, codebook(desc).encode("utf-8"))
    cols = participant_columns
    if cols is None:
        cols = ("participant_id", "pilot", "created")
        if lay.participants_tsv.exists():
            first = lay.participants_tsv.read_text(encoding="utf-8").split("\n", 1)[0]
            cols = tuple(first.split("\t")) if first else cols
    _replace(lay.participants_json, _json_bytes(participants_json(cols)))
    # sourcedata/ is ignored by BIDS by definition; a real tree's default pilot tree lives in pilot/ beside it
    _replace(lay.bidsignore, b"pilot/\n*.tmp\n")


def _replace(path: Path, data: bytes) -> None:
    """Replace generated metadata atomically (never recorded data)."""
    if path.is_symlink():
        raise OSError(40, "is a symbolic link; refusing to replace it", str(path))
    if path.exists() and path.read_bytes() == data:
        return
    tmp = _synced_temp(path, data)
    try:
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    fsync_dir(path.parent)


def note_protocol(lay: Layout, experiment: str, protocol_sha256: str, version: str, pilot: bool) -> None:
    """List (version, protocol hash) in dataset_description.json's GeneratedBy (once) and refresh the README."""
    desc = json.loads(lay.dataset_description.read_text(encoding="utf-8"))
    gen = [g for g in desc.get("GeneratedBy", []) if g.get("Description") != "tree created"]
    entry = {
        "Name": "phri",
        "Version": version,
        "Description": f"{'phri pilot' if pilot else 'phri run'}: experiment {experiment}, "
        f"protocol sha256 {protocol_sha256}",
    }
    if entry not in gen:
        desc["GeneratedBy"] = [*gen, entry]
        write_json_atomic(lay.dataset_description, desc)
    refresh_dataset_files(lay)


def codebook(desc: Mapping[str, Any]) -> str:
    """The top-level README: what each file and column of this tree holds."""
    mark = tree_mark(desc)
    gen = "\n".join(f"- phri {g.get('Version')}: {g.get('Description')}" for g in desc.get("GeneratedBy", []))
    pilot = mark.get("pilot")
    chans = "\n".join(f"| {n} | {t} | {u} |" for n, (t, _c, _p, u) in CHANNEL_TYPES.items())
    events = "\n".join(f"| {k} | {v} |" for k, v in EVENT_TYPES.items())
    return f"""# pHRI study tree ({"PILOT: simulated participants, never analysed as real data" if pilot else "real"})

Written by the phri platform (format {mark.get("format")}, created {mark.get("created")}); a BIDS {BIDS_VERSION}
dataset with the motion datatype. This README is generated: it is rewritten when a session starts.

## Sessions recorded by
{gen or "- (none yet)"}

## Files
- `participants.tsv` / `participants.json`: one row per participant (`sub-P07`: pseudonyms only).
- `sub-<id>/ses-<experiment>/motion/*_tracksys-{TRACKSYS}_run-NN_motion.tsv`: the 1 kHz trace of the condition
  run NN-th in this participant's order (only completed conditions); columns as `*_channels.tsv` lists them;
  `*_motion.json` names the condition (`PhriCondition`), its attempt and the raw trace it was derived from.
- `sub-<id>/ses-<experiment>/motion/*_run-NN_events.tsv`: what happened during that run (onset in s from the
  run's first sample; `trial_type` below; `details` JSON).
- `sub-<id>/ses-<experiment>/beh/*_run-NN_beh.tsv`: the questionnaire answers given after that run, one column
  per item, as stored by the instrument (before reverse keying); `*_beh.json` describes each item (instrument,
  anchors, reverse keying, valid range).
- `{SOURCEDATA}/sub-<id>/ses-<experiment>/`: the crash-safe recording the files above are derived from:
  `session.json` (protocol copy and hash, seeds, order, per-condition attempts and status), `events.tsv` and
  `ratings.tsv` (append-only logs of the whole session, every attempt), `cond-NN_<id>[-rK].f64/.json` (raw
  1 kHz float64 rows and their column dictionary; aborted or interrupted attempts stay here only), `.lock`.

## Motion channels (all others are MISC with the units in channels.tsv)
| name | type | units |
|---|---|---|
{chans}
| dev_t | LATENCY | s (device clock, from the run's first sample) |

## Event types
| trial_type | meaning |
|---|---|
{events}

See docs/data-layout.md of the platform for the full contract.
"""


# ---------------------------------------------------------------------------------------------------- run level
def channel_rows(columns: Sequence[Mapping[str, str]]) -> list[tuple[str, str, str, str, str, str]]:
    """``channels.tsv`` rows (name, component, type, tracked_point, units, description) of trace columns."""
    rows = []
    for c in columns:
        name, unit, desc = c["name"], c.get("unit", "1"), c.get("description", "")
        if name in CHANNEL_TYPES:
            typ, comp, point, units = CHANNEL_TYPES[name]
        elif name == "dev_t":
            typ, comp, point, units = "LATENCY", NA, NA, "s"
            desc = "device clock, seconds from the run's first sample"
        else:
            typ, comp, point, units = "MISC", NA, NA, MISC_UNITS.get(unit, unit)
        rows.append((name, comp, typ, point, units, desc))
    return rows


def _counted(rows: Sequence[Mapping[str, str]], cid: str, attempt: int) -> list[Mapping[str, str]]:
    return [r for r in rows if r.get("condition") == cid and r.get("attempt") == str(attempt)]


def instrument_docs(meta: Mapping[str, Any]) -> dict[str, Any]:
    """``session.json`` ``instruments``: ``{instrument id: description}`` (see :func:`beh_sidecar`)."""
    inst = meta.get("instruments")
    return inst if isinstance(inst, dict) else {}


def beh_sidecar(items: Sequence[tuple[str, str]], instruments: Mapping[str, Any]) -> dict[str, Any]:
    """Column descriptions of a beh.tsv: ``condition``, ``attempt``, then per item its value and response time.

    ``instruments`` maps an instrument id to ``{"title", "version", "type", "min", "max", "options":
    {value: label}, "items": {item: {"left", "right", "reverse"}}}`` (what the runner stores in session.json)."""
    out: dict[str, Any] = {
        "condition": {"Description": "condition id of this run (session.json conditions[].id)"},
        "attempt": {"Description": "attempt of the condition these answers belong to (the completed one)"},
    }
    for inst_id, item in items:
        doc = instruments.get(inst_id, {})
        it = doc.get("items", {}).get(item, {})
        col: dict[str, Any] = {
            "LongName": f"{doc.get('title', inst_id)}: {it.get('left', item)} - {it.get('right', '')}".rstrip(" -"),
            "Description": f"item {item} of instrument {inst_id} (version {doc.get('version', 'n/a')}), stored on "
            "the item's own orientation (before reverse keying); n/a = not answered",
            "Instrument": inst_id,
            "InstrumentVersion": doc.get("version"),
            "Anchors": {"min": it.get("left"), "max": it.get("right")},
            "ReverseKeyed": bool(it.get("reverse", False)),
        }
        if doc.get("options"):
            col["Levels"] = {str(k): v for k, v in doc["options"].items()}
        if doc.get("min") is not None:
            col["MinValue"], col["MaxValue"] = doc["min"], doc["max"]
        out[item] = col
        out[f"{item}_rt"] = {"Description": f"response time of {item} (s from the questionnaire shown)", "Units": "s"}
    return out


def write_run(
    lay: Layout,
    meta: Mapping[str, Any],
    cond: Mapping[str, Any],
    source_dir: Path,
    events: Sequence[Mapping[str, str]],
    ratings: Sequence[Mapping[str, str]],
    instruments: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write the BIDS files of the completed attempt of ``cond`` (a session.json condition record) from the raw
    trace in ``source_dir`` and the session's event and rating log rows; returns the files newly written."""
    att_no = int(cond["completed_attempt"])
    att = next(a for a in cond["attempts"] if int(a["attempt"]) == att_no)
    pid, exp, run = str(meta["participant"]), str(meta["experiment"]), int(cond["index"])
    files = lay.run(pid, exp, run)
    if all(p.exists() for p in files.all()):
        return []
    stem = source_dir / trace_name(run, str(cond["id"]), att_no)
    written: list[Path] = []
    # a session recorded without traces (phri pilot --no-traces: session.json traces_kept false) gets no motion files
    if meta.get("traces_kept", True) and stem.with_suffix(".json").exists():
        written += _write_motion(lay, meta, cond, att, stem, files)
    # events of this run: onsets from the run's first sample, sorted
    t0 = float(att["onset_s"])
    ev = []
    for r in _counted(events, str(cond["id"]), att_no):
        onset = float(r["onset_s"]) - t0
        if onset < -1e-9:  # before the run's first sample (the break before it): in the sourcedata log only
            continue
        details = json.loads(r["details"]) if r["details"] not in ("", "{}") else None
        ev.append((max(onset, 0.0), float(r["duration_s"] or 0.0), r["type"], details))
    ev.sort(key=lambda e: e[0])
    ev_header = ("onset", "duration", "trial_type", "details")
    if create_file(files.events_tsv, tsv_bytes(ev_header, ev)):
        written.append(files.events_tsv)
    ev_json = {
        "onset": {"Description": "seconds from the run's first sample (session clock)", "Units": "s"},
        "duration": {"Description": "duration of the event (0 = instantaneous)", "Units": "s"},
        "trial_type": {
            "Description": "kind of event",
            "Levels": {k: EVENT_TYPES.get(k, "event recorded by the platform") for k in sorted({e[2] for e in ev})},
        },
        "details": {"Description": "event parameters as compact JSON (n/a = none)"},
    }
    if create_file(files.events_json, _json_bytes(ev_json)):
        written.append(files.events_json)
    # ratings: one row, one column per item (+ its response time)
    rows = _counted(ratings, str(cond["id"]), att_no)
    items = [(r["instrument"], r["item"]) for r in rows]
    values: list[object] = [str(cond["id"]), att_no]
    for r in rows:
        v = float(r["value"]) if r["value"] else None
        # whole answers as integers: a categorical item's value must match its Levels keys ("2", not "2.0")
        values += [int(v) if v is not None and v.is_integer() else v, float(r["rt_s"]) if r["rt_s"] else None]
    beh_header = ["condition", "attempt"] + [h for _i, it in items for h in (it, f"{it}_rt")]
    docs = instruments if instruments is not None else instrument_docs(meta)
    if create_file(files.beh_json, _json_bytes(beh_sidecar(items, docs))):
        written.append(files.beh_json)
    if create_file(files.beh_tsv, tsv_bytes(beh_header, [values])):
        written.append(files.beh_tsv)
    return written


def _write_motion(
    lay: Layout, meta: Mapping[str, Any], cond: Mapping[str, Any], att: Mapping[str, Any], stem: Path, files: Any
) -> list[Path]:
    """The motion, channels and motion.json files of a run from its raw trace ``stem``."""
    exp, att_no = str(meta["experiment"]), int(att["attempt"])
    written: list[Path] = []
    trace = read_timeseries(stem)
    tmeta = trace.attrs["meta"]
    columns = tmeta["columns"]
    names = [c["name"] for c in columns]
    data = trace.to_numpy(dtype=float, copy=True)
    if "dev_t" in names and len(data):
        j = names.index("dev_t")
        data[:, j] -= data[0, j]
    rate = float(tmeta.get("rate_hz", 1000.0))
    chans = channel_rows(columns)
    counts: dict[str, int] = {}
    for r in chans:
        counts[r[2]] = counts.get(r[2], 0) + 1
    t = trace["t"].to_numpy() if "t" in trace else np.arange(len(trace)) / rate
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    motion_json = {
        "TaskName": exp,
        "TaskDescription": f"{exp}, condition {cond['id']} ({cond.get('label', '')})".replace(" ()", ""),
        "SamplingFrequency": rate,
        "SamplingFrequencyEffective": (len(t) - 1) / duration if duration > 0 else rate,
        "RecordingDuration": duration,
        "TrackingSystemName": TRACKSYS,
        "Manufacturer": "n/a",
        "ManufacturersModelName": str((meta.get("device") or {}).get("backend", "n/a"))
        if isinstance(meta.get("device"), dict)
        else "n/a",
        "MotionChannelCount": len(chans),
        "POSChannelCount": counts.get("POS", 0),
        "VELChannelCount": counts.get("VEL", 0),
        "MISCChannelCount": counts.get("MISC", 0),
        "LATENCYChannelCount": counts.get("LATENCY", 0),
        "TrackedPointsCount": 1,
        **{f"{k}ChannelCount": 0 for k in ("ACCEL", "ANGACCEL", "GYRO", "JNTANG", "MAGN", "ORNT")},
        "MissingValues": "n/a (non-finite samples)",
        "SoftwareVersions": f"phri {meta.get('software_version', 'n/a')}",
        "PhriCondition": str(cond["id"]),
        "PhriConditionParameters": {k: v for k, v in cond.items() if k not in ("attempts", "status", "index")},
        "PhriAttempt": att_no,
        "PhriSourceTrace": str(stem.relative_to(lay.root)) if stem.is_relative_to(lay.root) else stem.name,
        "PhriProtocolSha256": meta.get("protocol_sha256"),
        "PhriPilot": bool(meta.get("pilot")),
        "PhriT0MonotonicS": (att.get("timing") or {}).get("t0_monotonic_s"),
    }
    if create_file(files.motion_json, _json_bytes(motion_json)):
        written.append(files.motion_json)
    header = ("name", "component", "type", "tracked_point", "units", "description")
    if create_file(files.channels_tsv, tsv_bytes(header, chans)):
        written.append(files.channels_tsv)
    # the motion file: no header (BIDS), full float64 precision, n/a for non-finite values
    body = "\n".join("\t".join(cell(float(v)) for v in row) for row in data) + ("\n" if len(data) else "")
    if create_file(files.motion_tsv, body.encode("ascii")):
        written.append(files.motion_tsv)
    return written


# ------------------------------------------------------------------------------------------------------- reading
def read_motion(motion_tsv: Path) -> pd.DataFrame:
    """A run's ``*_motion.tsv`` as a DataFrame named by its ``*_channels.tsv`` (the trace column names; ``n/a``
    -> NaN). Refused (UserError naming the file, line and field): a channel list without ``name`` or with
    duplicated names, rows whose field count differs from the channel list, text cells, and rows that cannot be
    the trace (``tick`` not a counter, ``t`` not a time: a channel list that lies about the column order)."""
    from experiment.errors import UserError
    from experiment.storage.layout import channels_of

    chans_path = channels_of(motion_tsv)
    head, rows = _tsv_lines(chans_path)
    cols = head.split("\t")
    if "name" not in cols:
        raise UserError(f"{chans_path}:1: name: no 'name' column in the header")
    names = []
    for i, r in enumerate(rows, start=2):
        cells = r.split("\t")
        if len(cells) != len(cols):
            raise UserError(f"{chans_path}:{i}: expected {len(cols)} tab-separated fields, got {len(cells)}")
        names.append(cells[cols.index("name")])
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise UserError(f"{chans_path}: name: duplicated channel name(s) {dup}")
    first, body = _tsv_lines(motion_tsv)
    for i, r in enumerate([first, *body], start=1):
        n = r.count("\t") + 1
        if n != len(names):
            raise UserError(f"{motion_tsv}:{i}: {n} tab-separated fields, {chans_path.name} lists {len(names)}")
    try:
        df = pd.read_csv(motion_tsv, sep="\t", header=None, names=names, na_values=[NA], dtype=float)
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise UserError(f"{motion_tsv}: not numbers ({exc})") from None
    check_trace_rows(df, motion_tsv, chans_path)
    return df


def _tsv_lines(path: Path) -> tuple[str, list[str]]:
    """First line and the others of a text file; a missing/unreadable/non-UTF-8/empty file is a UserError."""
    from experiment.errors import UserError

    missing = "a completed condition without its BIDS files: resume the session to write them"
    lines = read_utf8(path, missing).splitlines()
    if not lines:
        raise UserError(f"{path}:1: empty file")
    return lines[0], lines[1:]


def read_beh(beh_tsv: Path) -> dict[str, str]:
    """The one row of a run's ``*_beh.tsv`` as ``{column: cell}`` (UserError naming the file and line otherwise)."""
    from experiment.errors import UserError

    first, rows = _tsv_lines(beh_tsv)
    if len(rows) != 1:
        line = 3 if len(rows) > 1 else 2  # the first extra row, or the missing one
        raise UserError(f"{beh_tsv}:{line}: expected a header and one row, got {len(rows) + 1} lines")
    head, row = first.split("\t"), rows[0].split("\t")
    if len(head) != len(row):
        raise UserError(f"{beh_tsv}:2: expected {len(head)} tab-separated fields, got {len(row)}")
    return dict(zip(head, row, strict=True))
