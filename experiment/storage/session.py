"""Study trees and crash-safe sessions, exactly as docs/data-layout.md describes them.

- :class:`StudyTree` is one study folder, a BIDS dataset (``dataset_description.json``, ``README``,
  ``participants.tsv/.json``, ``sub-<id>/``, ``sourcedata/``; every path from :mod:`experiment.storage.layout`);
  a pilot tree is marked pilot in every file, and a real tree refuses to be opened as pilot and vice versa.
- :class:`Session` is one participant x experiment recording, ``sourcedata/sub-<id>/ses-<experiment>/``; the BIDS
  files of each completed condition are derived from it by :mod:`experiment.storage.bids` after it ends.
  ``Session.create`` refuses when the folder exists; ``Session.resume`` reopens it with the stored order (and
  draws) and reports the first unfinished condition.
  ``events.tsv`` and ``ratings.tsv`` rows are appended with one ``write`` each as they happen and fsynced at
  condition boundaries; ``session.json`` is replaced atomically on every state change.
- Nothing is ever overwritten or truncated: a corrupt session.json or TSV is a UserError naming the file and
  line and is left as it is. Every path written is resolved and checked to lie inside the tree.

A condition that was running when the process died is marked ``interrupted`` on resume; it is run again as a
new *attempt* whose trace is ``cond-02_b-r2`` (the first attempt's trace stays as recorded). Every events and
ratings row carries its ``attempt``; ``conditions[*].completed_attempt`` in session.json says which one counts.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import io
import json
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from experiment import __version__
from experiment.errors import UserError
from experiment.storage import bids
from experiment.storage.ids import validate_condition_id, validate_participant_id
from experiment.storage.layout import (
    EVENTS_LOG,
    LOCK,
    RATINGS_LOG,
    SESSION_JSON,
    Layout,
    is_old_tree,
    participant_of,
    subject,
    trace_name,
)
from experiment.storage.textfile import read_utf8
from experiment.storage.timeseries import fsync_dir, write_json_atomic

DATASET_FORMAT = bids.DATASET_FORMAT
SESSION_FORMAT = "phri-session/1"
PARTICIPANT_COLUMNS = ("participant_id", "pilot", "created", "kind", "age", "sex", "handedness")
PARTICIPANT_KINDS = ("person", "simulated_handle", "simulated_answers", "simulated")  # docs/data-layout.md
EVENT_COLUMNS = ("onset_s", "duration_s", "condition_index", "condition", "attempt", "type", "details", "pilot")
RATING_COLUMNS = (
    "participant",
    "experiment",
    "condition_index",
    "condition",
    "attempt",
    "instrument",
    "item",
    "value",
    "shown",
    "rt_s",
    "pilot",
)
# pandas dtypes of ratings.tsv (``ratings_frame``): a header-only file (a session aborted before any rating) reads as
# typed empty columns, so concatenating the files of a study never turns the numeric columns into ``object``
RATING_DTYPES = {
    "participant": "string", "experiment": "string", "condition_index": "Int64", "condition": "string",
    "attempt": "Int64", "instrument": "string", "item": "string", "value": "float64", "shown": "string",
    "rt_s": "float64", "pilot": "Int64",
}  # fmt: skip
SESSION_STATUS = ("running", "completed", "aborted", "faulted")
RESERVE = ".reserve"  # space held back while a session is open, so that a full disk can still record "faulted"
RESERVE_BYTES = 128 * 1024
CONDITION_STATUS = ("pending", "running", "completed", "aborted", "faulted", "interrupted", "skipped")


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _read_json(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise UserError(f"{path}: missing") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read ({exc})") from exc
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}:{exc.lineno}: corrupt JSON ({exc.msg}); left untouched") from exc
    if not isinstance(obj, dict):
        raise UserError(f"{path}:1: expected a JSON object; left untouched")
    return obj


@contextlib.contextmanager
def writing(path: Path) -> Iterator[None]:
    """Turn an OS error while writing under ``path`` (read-only folder, disk full, quota) into a one-line
    UserError naming the file; what was recorded before stays as it is (appends and atomic replaces only)."""
    try:
        yield
    except UserError:
        raise
    except OSError as exc:
        name = exc.filename or path
        if exc.errno == errno.ELOOP:
            raise UserError(f"{name}: is a symbolic link; refusing to write through it (real files only)") from exc
        raise UserError(f"{name}: cannot write ({exc.strerror or exc}); data recorded so far are kept") from exc


def _cell(v: object) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v) if np.isfinite(v) else ""
    if isinstance(v, dict | list | tuple):
        return json.dumps(v, separators=(",", ":"), ensure_ascii=True, default=str)
    s = str(v)
    if "\t" in s or "\n" in s or "\r" in s:
        raise ValueError(f"TSV cell must not contain tabs or newlines: {s!r}")
    return s


def rating_cell(value: float | None) -> int | float | None:
    """A rating as stored: an integral value as an integer (``2``, not ``2.0``), else the float; None empty."""
    if value is None:
        return None
    v = float(value)
    return int(v) if v.is_integer() else v


def ratings_frame(path: Path) -> Any:
    """One ratings.tsv as a pandas DataFrame with :data:`RATING_DTYPES` (header-only files included)."""
    import pandas as pd

    return pd.read_csv(
        path, sep="\t", dtype=RATING_DTYPES, keep_default_na=False, na_values={"value": [""], "rt_s": [""]}
    )


def read_tsv(path: Path, columns: Sequence[str]) -> list[dict[str, str]]:
    """Rows of a TSV written here; a wrong header, a short/long row or a torn last line is a UserError."""
    text = read_utf8(path, note="; left untouched")
    if not text:
        raise UserError(f"{path}:1: empty file (no header); left untouched")
    if not text.endswith("\n"):
        raise UserError(f"{path}:{text.count(chr(10)) + 1}: torn last row (crash during a write?); left untouched")
    rows = list(csv.reader(io.StringIO(text), delimiter="\t", quoting=csv.QUOTE_NONE))
    if tuple(rows[0]) != tuple(columns):
        raise UserError(f"{path}:1: header: expected {' '.join(columns)}; left untouched")
    out = []
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(columns):
            raise UserError(f"{path}:{i}: expected {len(columns)} tab-separated fields, got {len(row)}")
        out.append(dict(zip(columns, row, strict=True)))
    return out


class TsvAppender:
    """Appends whole rows to a TSV with one ``write(2)`` each (O_APPEND), so a killed process never tears one."""

    def __init__(self, path: Path, columns: Sequence[str], create: bool) -> None:
        self.path, self.columns = path, tuple(columns)
        self._fd = -1
        with writing(path):
            if create:  # header written to a temporary file, then linked in: never an empty or half header
                tmp = path.with_name(f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp")
                try:
                    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
                    try:
                        os.write(fd, ("\t".join(self.columns) + "\n").encode())
                        os.fsync(fd)
                    finally:
                        os.close(fd)
                    os.link(tmp, path)  # fails if path exists (like O_EXCL)
                finally:
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(tmp)
                self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_NOFOLLOW)
            else:  # never through a symlink: O_NOFOLLOW first, then read what we opened
                self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_NOFOLLOW)
                self.rows = len(read_tsv(path, self.columns))
        self.rows = 0 if create else self.rows

    def append(self, values: Sequence[object]) -> None:
        if len(values) != len(self.columns):
            raise ValueError(f"{self.path}: {len(values)} values for {len(self.columns)} columns")
        line = ("\t".join(_cell(v) for v in values) + "\n").encode("utf-8")
        with writing(self.path):
            n = os.write(self._fd, line)
            if n != len(line):  # disk full part-way: the row is torn; refuse to go on (read_tsv reports it)
                raise OSError(28, "No space left on device (short write)", str(self.path))
        self.rows += 1

    def sync(self) -> None:
        with writing(self.path):
            os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            try:
                with writing(self.path):
                    os.fsync(fd)
            finally:
                os.close(fd)


class StudyTree:
    """One study folder. ``pilot`` must match the tree's dataset_description.json mark; a new folder is created
    as asked."""

    def __init__(self, root: Path | str, pilot: bool, create: bool = True) -> None:
        root = Path(root)
        self.pilot = bool(pilot)
        lay = Layout(root)
        ds = lay.dataset_description
        if is_old_tree(root):
            raise UserError(
                f"{lay.old_dataset}: a tree of an earlier version (phri-data/1); convert it with "
                f"`phri export-bids {root} --out NEW_TREE` (it is never modified in place)"
            )
        if root.is_symlink() and not root.exists():
            raise UserError(f"{root}: a symbolic link to {os.readlink(root)!r}, which does not exist; create it first")
        if not ds.exists() and create:
            if root.exists() and not root.is_dir():
                raise UserError(f"{root}: not a directory")
            made = not root.exists()
            try:
                with writing(root):
                    root.mkdir(parents=True, exist_ok=True)
                    # atomic create: of concurrent first starts exactly one writes it, the others read it below
                    with contextlib.suppress(FileExistsError):
                        bids.write_dataset_files(lay, self.pilot, _now())
            except UserError:
                if made:  # a full disk or a read-only parent: leave no empty tree behind
                    with contextlib.suppress(OSError):
                        root.rmdir()
                raise
        if ds.exists():
            if ds.is_symlink():
                raise UserError(f"{ds}: is a symbolic link; refusing to use it (the tree must hold real files)")
            meta = _read_json(ds)
            mark = bids.tree_mark(meta)
            if mark.get("format") != DATASET_FORMAT:
                raise UserError(f"{ds}: PhriTree.format: expected {DATASET_FORMAT!r}, got {mark.get('format')!r}")
            if bool(mark.get("pilot")) != self.pilot:
                kind = "a pilot" if mark.get("pilot") else "a real (non-pilot)"
                raise UserError(
                    f"{ds}: PhriTree.pilot: {root} is {kind} study tree; refusing to open it as "
                    f"{'pilot' if self.pilot else 'real'} (pilot data go to a separate tree)"
                )
        else:
            raise UserError(f"{root}: not a study tree (no {ds.name})")
        self.root = root.resolve()
        self.layout = Layout(self.root)
        self.participants_path = self.layout.participants_tsv
        if not self.participants_path.exists():
            try:
                TsvAppender(self.participants_path, PARTICIPANT_COLUMNS, create=True).close()
            except UserError:
                if not self.participants_path.exists():  # another first start linked it in first: that is fine
                    raise
        self.participants()  # validate

    def inside(self, *parts: str) -> Path:
        """``root / parts`` resolved, refused unless it lies inside the tree (no ``..``, no symlink escape)."""
        p = self.root.joinpath(*parts).resolve()
        if not p.is_relative_to(self.root):
            raise UserError(f"{self.root.joinpath(*parts)}: resolves outside the study tree {self.root}")
        return p

    def participants(self) -> list[str]:
        """Participant ids listed in participants.tsv (validated, pilot flag checked)."""
        rows = read_tsv(self.participants_path, PARTICIPANT_COLUMNS)
        out = []
        for i, r in enumerate(rows, start=2):
            pid = participant_of(r["participant_id"], where=f"{self.participants_path}:{i}: participant_id")
            if r["pilot"] != ("1" if self.pilot else "0"):
                raise UserError(
                    f"{self.participants_path}:{i}: pilot: {r['pilot']!r} in a tree with pilot={self.pilot}"
                )
            out.append(pid)
        return out

    def participant_row(self, participant: str) -> dict[str, str] | None:
        """The participants.tsv row of ``participant`` (None when not listed)."""
        for r in read_tsv(self.participants_path, PARTICIPANT_COLUMNS):
            if r["participant_id"] == subject(participant):
                return r
        return None

    def add_participant(
        self, participant: str, kind: str = "person", demographics: Mapping[str, Any] | None = None
    ) -> None:
        """List ``participant`` in participants.tsv once, with its ``kind`` (PARTICIPANT_KINDS) and optional
        demographics (``age`` in years, ``sex``, ``handedness``; never names). A participant listed with another
        kind is refused: simulated sessions never mix with a person's under one id."""
        validate_participant_id(participant)
        if kind not in PARTICIPANT_KINDS:
            raise ValueError(f"participant kind {kind!r} is not one of {PARTICIPANT_KINDS}")
        row = self.participant_row(participant)
        if row is not None:
            if row["kind"] != kind:
                raise UserError(
                    f"{self.participants_path}: kind: {participant} is listed as {row['kind']!r}; refusing a "
                    f"{kind!r} session under the same id (use another id for rehearsals and simulations)"
                )
            return
        demo = dict(demographics or {})
        app = TsvAppender(self.participants_path, PARTICIPANT_COLUMNS, create=False)
        try:
            fcntl.flock(app._fd, fcntl.LOCK_EX)  # concurrent starts of one participant: one row, checked under it
            if self.participant_row(participant) is None:
                # BIDS: a missing value is n/a, never an empty cell
                na = {k: "n/a" if demo.get(k) in (None, "") else demo[k] for k in ("age", "sex", "handedness")}
                app.append((subject(participant), self.pilot, _now(), kind, na["age"], na["sex"], na["handedness"]))
        finally:
            with contextlib.suppress(UserError):
                app.close()

    def session_dir(self, participant: str, experiment: str) -> Path:
        """``<tree>/sourcedata/sub-<participant>/ses-<experiment>``, the session's recording (validated names,
        inside the tree)."""
        rel = self.layout.source_session(participant, experiment).relative_to(self.root)
        return self.inside(*rel.parts)


def unstarted_leftover(d: Path) -> list[str] | None:
    """The names in a session folder left by a start that was killed before it finished (no session.json --
    written last, so nothing was run -- and only empty files of the start itself); None if it holds anything
    else, which makes it a session to keep."""
    if not d.is_dir() or d.is_symlink():
        return None
    try:
        names = sorted(p.name for p in d.iterdir())
    except OSError:
        return None
    if SESSION_JSON in names:
        return None
    for n in names:
        if n.endswith(".tmp") or n in (LOCK, RESERVE):
            continue
        if n not in (EVENTS_LOG, RATINGS_LOG):
            return None
        try:
            if read_tsv(d / n, EVENT_COLUMNS if n == EVENTS_LOG else RATING_COLUMNS):
                return None
        except UserError:
            return None
    return names


def session_in_use(d: Path) -> bool:
    """True while another process holds the session's lock (a live ``phri run``/``--resume``); a crashed run's
    lock is released by the kernel, so its ``running`` session.json reads as not in use. Creates nothing."""
    try:
        fd = os.open(d / ".lock", os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def within(root: Path, path: Path, what: str = "file") -> Path:
    """``path`` resolved, refused (one-line UserError) unless it lies inside ``root`` (no symlink leaves the tree)."""
    r = Path(root).resolve()
    p = Path(path).resolve()
    if not p.is_relative_to(r):
        raise UserError(f"{path}: {what} resolves outside the study tree {r} (symlink?); refused")
    return p


def _acquire_lock(d: Path) -> int:
    """An exclusive ``flock`` on ``d/.lock`` (released by the kernel when the process dies); UserError if held."""
    with writing(d / LOCK):
        fd = os.open(d / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError as exc:
        os.close(fd)
        raise UserError(f"{d}: session is open in another process") from exc
    return fd


def _listed_conditions(protocol_copy: str) -> list[dict[str, Any]]:
    try:
        doc = yaml.safe_load(protocol_copy)
        # every scalar parameter of the condition (peak_N, force_N, force_scale, label...): the analysis reads them
        return [
            {**{k: v for k, v in c.items() if isinstance(v, str | int | float | bool)}, "id": str(c["id"])}
            for c in doc["conditions"]
        ]
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise ValueError("protocol_copy has no conditions list; pass conditions=") from exc


class Session:
    """One participant's session of one experiment; use :meth:`create` or :meth:`resume` (or :meth:`open`)."""

    def __init__(self, tree: StudyTree, directory: Path, meta: dict[str, Any], writable: bool) -> None:
        self.tree, self.dir, self.meta = tree, directory, meta
        self.json_path = directory / SESSION_JSON
        self.writable = writable
        self._events: TsvAppender | None = None
        self._ratings: TsvAppender | None = None
        self._lock_fd = -1
        self._t0 = time.monotonic()
        self._offset = 0.0

    # -- construction ------------------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        tree: StudyTree,
        participant: str,
        experiment: str,
        protocol_copy: str,
        protocol_sha256: str,
        draws: Mapping[str, Any],
        conditions: Sequence[Mapping[str, Any]] | None = None,
        extra: Mapping[str, Any] | None = None,
        kind: str = "person",
        demographics: Mapping[str, Any] | None = None,
    ) -> Session:
        """Start a new session; refuses (UserError) when its folder exists.

        ``protocol_copy`` is the exact protocol text and ``protocol_sha256`` its hash (checked); ``draws`` is
        ``Draws.to_dict()`` (must hold ``order``); ``conditions`` (listed order, each with an ``id``) default to
        the protocol's list; ``extra`` is merged into session.json (e.g. constraints provenance, device);
        ``kind`` (who held the handle and answered, PARTICIPANT_KINDS) goes into session.json ``participant_kind``
        and participants.tsv, ``demographics`` only into participants.tsv (first session of the participant).
        """
        import hashlib

        if hashlib.sha256(protocol_copy.encode("utf-8")).hexdigest() != protocol_sha256:
            raise ValueError("protocol_sha256 is not the sha256 of protocol_copy")
        d = tree.session_dir(participant, experiment)
        listed = [dict(c) for c in (conditions if conditions is not None else _listed_conditions(protocol_copy))]
        ids = [validate_condition_id(c["id"], where=f"conditions[{i}].id") for i, c in enumerate(listed)]
        order = [str(c) for c in draws["order"]]
        if sorted(order) != sorted(ids):
            raise ValueError(f"draws order {order} is not a permutation of the conditions {ids}")
        exists = f"{d}: session exists; refusing to overwrite (use --resume to continue it)"
        leftover: list[str] | None = None
        if d.exists():
            leftover = unstarted_leftover(d)
            if leftover is None:
                raise UserError(exists)
        else:
            with writing(d):
                d.parent.mkdir(parents=True, exist_ok=True)
                try:
                    d.mkdir()
                except FileExistsError as exc:
                    raise UserError(exists) from exc
        tree.session_dir(participant, experiment)  # re-check after creation (symlink race)
        try:
            fd = _acquire_lock(d)  # another process creating or running it: refused, nothing touched
        except UserError:
            if leftover is None:  # the folder is ours (just made, empty): leave no trace
                with contextlib.suppress(OSError):
                    d.rmdir()
            raise
        if leftover is not None:
            try:
                leftover = unstarted_leftover(d)  # again, under the lock: another start may have finished since
                if leftover is None:
                    raise UserError(exists)  # real data now: touch nothing
                cls._remove_unstarted(d, keep_dir=True)
            except BaseException:
                os.close(fd)
                raise
        try:
            return cls._create_in(
                d,
                tree,
                participant,
                experiment,
                protocol_copy,
                protocol_sha256,
                draws,
                order,
                listed,
                {**dict(extra or {}), "participant_kind": kind},
                fd,
                leftover,
                demographics,
            )
        except BaseException:
            cls._remove_unstarted(d)  # we hold the lock: only our own files go
            os.close(fd)
            raise

    @staticmethod
    def _remove_unstarted(d: Path, keep_dir: bool = False) -> None:
        """Undo a ``create`` that failed (disk full, read-only) before its first condition: only the files it
        made itself (session.json, empty TSVs, temporaries; the lock unless ``keep_dir``) are removed, then the
        folder, so that the participant can be started again; anything else in the folder keeps it as it is."""
        mine = {SESSION_JSON, EVENTS_LOG, RATINGS_LOG, RESERVE} | (set() if keep_dir else {LOCK})
        with contextlib.suppress(OSError):
            for p in d.iterdir():
                if p.name in mine or p.name.endswith(".tmp"):
                    p.unlink()
            if not keep_dir:
                d.rmdir()

    @classmethod
    def _create_in(
        cls,
        d: Path,
        tree: StudyTree,
        participant: str,
        experiment: str,
        protocol_copy: str,
        protocol_sha256: str,
        draws: Mapping[str, Any],
        order: list[str],
        listed: list[dict[str, Any]],
        extra: Mapping[str, Any] | None,
        lock_fd: int,
        leftover: list[str] | None,
        demographics: Mapping[str, Any] | None = None,
    ) -> Session:
        tree.add_participant(participant, str((extra or {}).get("participant_kind", "person")), demographics)
        bids.note_protocol(tree.layout, experiment, protocol_sha256, __version__, tree.pilot)
        for c in listed:
            c.update(index=order.index(c["id"]) + 1, status="pending", completed_attempt=None, attempts=[])
        meta: dict[str, Any] = {
            "format": SESSION_FORMAT,
            "pilot": tree.pilot,
            "participant": participant,
            "experiment": experiment,
            "software_version": __version__,
            "protocol_sha256": protocol_sha256,
            "protocol": protocol_copy,
            "seeds": {"protocol_seed": draws.get("protocol_seed")},
            "draws": dict(draws),
            "order": order,
            "conditions": listed,
            "status": "running",
            "reason": None,
            "created": _now(),
            "started_unix": time.time(),
            "ended": None,
            "resumes": [],
            **dict(extra or {}),
        }
        s = cls(tree, d, meta, writable=True)
        s._lock_fd = lock_fd
        s._reserve()
        # the TSVs first, session.json last: a start killed before it completes leaves no session.json, which
        # the next start recognises (``unstarted_leftover``) and cleans up, saying so in events.tsv
        s._events = TsvAppender(d / EVENTS_LOG, EVENT_COLUMNS, create=True)
        s._ratings = TsvAppender(d / RATINGS_LOG, RATING_COLUMNS, create=True)
        s._save()
        fsync_dir(d)
        s.event("session_start", duration_s=0.0, details={"order": order})
        if leftover is not None:
            s.event("start_recovered", details={"left_by_an_interrupted_start": leftover})
        return s

    @classmethod
    def open(cls, tree: StudyTree, participant: str, experiment: str) -> Session:
        """Open an existing session read-only (validates session.json and both TSVs)."""
        d = tree.session_dir(participant, experiment)
        if not d.is_dir():
            raise UserError(f"{d}: no such session")
        if unstarted_leftover(d) is not None:
            raise UserError(
                f"{d / SESSION_JSON}: missing -- the session's start was interrupted before anything ran; "
                "start it again without --resume"
            )
        for name in (SESSION_JSON, EVENTS_LOG, RATINGS_LOG, LOCK):
            if (d / name).is_symlink():
                raise UserError(f"{d / name}: is a symbolic link; refusing to use it (the tree must hold real files)")
        meta = _read_json(d / SESSION_JSON)
        cls._validate(d / SESSION_JSON, meta, tree, participant, experiment)
        read_tsv(d / EVENTS_LOG, EVENT_COLUMNS)
        read_tsv(d / RATINGS_LOG, RATING_COLUMNS)
        return cls(tree, d, meta, writable=False)

    @classmethod
    def resume(
        cls,
        tree: StudyTree,
        participant: str,
        experiment: str,
        protocol_sha256: str | None = None,
        kind: str | None = None,
    ) -> Session:
        """Reopen a session to continue it: the stored order and draws are kept, a condition left running is
        marked ``interrupted``; :attr:`next_condition` is the first unfinished one. Refuses a completed session,
        (when given) a protocol whose hash differs from the stored one and a participant ``kind`` other than the
        stored ``participant_kind`` (a person's session never continues with a simulated handle or answers)."""
        s = cls.open(tree, participant, experiment)
        if s.meta["status"] == "completed":
            raise UserError(f"{s.json_path}: status: session already completed; nothing to resume")
        stored = s.meta.get("participant_kind", "person")
        if kind is not None and kind != stored:
            raise UserError(
                f"{s.json_path}: participant_kind: the session was started as {stored!r}, not {kind!r}; "
                "refusing to resume it with another kind of participant"
            )
        if protocol_sha256 is not None and protocol_sha256 != s.meta["protocol_sha256"]:
            raise UserError(
                f"{s.json_path}: protocol_sha256: the protocol changed since the session started "
                f"(stored {s.meta['protocol_sha256'][:12]}, now {protocol_sha256[:12]}); refusing to resume"
            )
        s.writable = True
        s._lock()
        for c in s.meta["conditions"]:
            if c["status"] == "running":
                c["status"] = "interrupted"
                if c["attempts"]:
                    c["attempts"][-1].update(status="interrupted", ended=None, reason="process ended during the run")
        s._offset = time.time() - float(s.meta["started_unix"])
        s._t0 = time.monotonic()
        s.meta["resumes"].append({"at": _now(), "onset_s": s._offset, "previous_status": s.meta["status"]})
        s.meta.update(status="running", reason=None, ended=None)
        s._events = TsvAppender(s.dir / EVENTS_LOG, EVENT_COLUMNS, create=False)  # refused before any write
        s._ratings = TsvAppender(s.dir / RATINGS_LOG, RATING_COLUMNS, create=False)
        s._reserve()
        s._save()
        s.event("session_resume", details={"next_condition": s.next_condition})
        s.write_bids()  # a completed condition whose BIDS files a crash kept from being written gets them now
        return s

    @staticmethod
    def _validate(path: Path, meta: dict[str, Any], tree: StudyTree, participant: str, experiment: str) -> None:
        for key in ("format", "pilot", "participant", "experiment", "protocol_sha256", "order", "conditions", "status"):
            if key not in meta:
                raise UserError(f"{path}: {key}: missing; left untouched")
        if meta["format"] != SESSION_FORMAT:
            raise UserError(f"{path}: format: expected {SESSION_FORMAT!r}, got {meta['format']!r}")
        if bool(meta["pilot"]) != tree.pilot:
            raise UserError(f"{path}: pilot: session pilot={meta['pilot']} in a tree with pilot={tree.pilot}")
        if meta["participant"] != participant or meta["experiment"] != experiment:
            raise UserError(
                f"{path}: participant/experiment: {meta['participant']}/{meta['experiment']} in this folder"
            )
        if meta["status"] not in SESSION_STATUS:
            raise UserError(f"{path}: status: {meta['status']!r} is not one of {', '.join(SESSION_STATUS)}")
        conds = meta["conditions"]
        if not isinstance(conds, list) or not all(isinstance(c, dict) and "id" in c for c in conds):
            raise UserError(f"{path}: conditions: expected a list of objects with an id")
        for i, c in enumerate(conds):
            if c.get("status") not in CONDITION_STATUS or not isinstance(c.get("attempts"), list):
                raise UserError(f"{path}: conditions[{i}]: bad status {c.get('status')!r} or attempts")
        if sorted(meta["order"]) != sorted(c["id"] for c in conds):
            raise UserError(f"{path}: order: {meta['order']} is not a permutation of the conditions")

    # -- state ---------------------------------------------------------------------------------------------
    @property
    def participant(self) -> str:
        return self.meta["participant"]

    @property
    def experiment(self) -> str:
        return self.meta["experiment"]

    @property
    def pilot(self) -> bool:
        return bool(self.meta["pilot"])

    @property
    def order(self) -> list[str]:
        """The stored condition order (condition ids, run order)."""
        return list(self.meta["order"])

    @property
    def draws(self) -> dict[str, Any]:
        return self.meta["draws"]

    @property
    def status(self) -> str:
        return self.meta["status"]

    def condition(self, cid: str) -> dict[str, Any]:
        """The session.json record of condition ``cid``."""
        for c in self.meta["conditions"]:
            if c["id"] == cid:
                return c
        raise KeyError(cid)

    @property
    def next_condition(self) -> int | None:
        """1-based position (in :attr:`order`) of the first condition not completed or skipped; None when done."""
        for pos, cid in enumerate(self.order, start=1):
            if self.condition(cid)["status"] not in ("completed", "skipped"):
                return pos
        return None

    def clock(self) -> float:
        """Seconds since the session started (monotonic; continues from wall time after a resume)."""
        return self._offset + (time.monotonic() - self._t0)

    def trace_stem(self, condition_index: int, condition_id: str, attempt: int = 1) -> Path:
        """Path stem of a condition's 1 kHz trace: ``cond-01_a`` (``cond-01_a-r2`` for a second attempt)."""
        p = (self.dir / trace_name(condition_index, condition_id, attempt)).resolve()
        if not p.is_relative_to(self.tree.root):
            raise UserError(f"{p}: outside the study tree")
        return p

    def trace_meta(self, condition_id: str) -> dict[str, Any]:
        """Metadata to put in the trace's column dictionary (``TimeseriesWriter(meta=...)``)."""
        c = self.condition(condition_id)
        return {
            "pilot": self.pilot,
            "participant": self.participant,
            "experiment": self.experiment,
            "condition": condition_id,
            "condition_index": c["index"],
            "attempt": len(c["attempts"]),
        }

    # -- writing ---------------------------------------------------------------------------------------------
    def _check_writable(self) -> None:
        if not self.writable or self._events is None:
            raise RuntimeError(f"{self.dir}: session is not open for writing")

    def _save(self) -> None:
        self.meta["updated"] = _now()
        with writing(self.json_path):
            write_json_atomic(self.json_path, self.meta)

    def _reserve(self) -> None:
        """Hold :data:`RESERVE_BYTES` of disk in the session folder (released by :meth:`release_reserve` when a
        write fails for lack of space, and at :meth:`close`): the final ``faulted`` session.json always fits."""
        path = self.dir / RESERVE
        with writing(path):
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o644)
            try:
                os.write(fd, b"\0" * RESERVE_BYTES)
                os.fsync(fd)
            finally:
                os.close(fd)

    def release_reserve(self) -> None:
        """Free the held-back space (then the closing writes fit on a full disk)."""
        with contextlib.suppress(OSError):
            os.unlink(self.dir / RESERVE)

    def _lock(self) -> None:
        self._lock_fd = _acquire_lock(self.dir)

    def start_condition(self, condition_id: str, onset_s: float | None = None) -> Path:
        """Mark ``condition_id`` running (a new attempt); returns the trace stem to record into."""
        self._check_writable()
        c = self.condition(condition_id)
        if c["status"] in ("completed", "skipped", "running"):
            raise UserError(f"{self.json_path}: condition {condition_id} is {c['status']}; cannot start it again")
        attempt = len(c["attempts"]) + 1
        stem = self.trace_stem(c["index"], condition_id, attempt)
        if stem.with_suffix(".f64").exists() or stem.with_suffix(".json").exists():
            raise UserError(f"{stem}: trace exists; refusing to overwrite recorded data")
        t = self.clock() if onset_s is None else float(onset_s)
        c["attempts"].append(
            {"attempt": attempt, "stem": stem.name, "started": _now(), "onset_s": t, "ended": None, "status": "running"}
        )
        c["status"] = "running"
        self._save()
        self.event("condition_start", onset_s=t, condition_id=condition_id, details={"stem": stem.name})
        return stem

    def finish_condition(
        self,
        condition_id: str,
        status: str = "completed",
        timing: Mapping[str, Any] | None = None,
        reason: str | None = None,
        summary: Mapping[str, Any] | None = None,
        onset_s: float | None = None,
    ) -> None:
        """End the running attempt with ``status`` (completed | aborted | faulted); fsyncs events and ratings
        first, then records ``timing`` statistics and ``summary`` (e.g. hits, misses, peak force) atomically."""
        self._check_writable()
        if status not in ("completed", "aborted", "faulted"):
            raise ValueError(f"condition status must be completed, aborted or faulted, got {status!r}")
        c = self.condition(condition_id)
        if c["status"] != "running":
            raise UserError(f"{self.json_path}: condition {condition_id} is {c['status']}, not running")
        t = self.clock() if onset_s is None else float(onset_s)
        att = c["attempts"][-1]
        self.event("condition_end", onset_s=t, condition_id=condition_id, details={"status": status, "reason": reason})
        assert self._events is not None and self._ratings is not None
        self._events.sync()
        self._ratings.sync()
        att.update(
            ended=_now(),
            end_onset_s=t,
            status=status,
            reason=reason,
            timing=dict(timing or {}),
            summary=dict(summary or {}),
        )
        c["status"] = status
        if status == "completed":
            c["completed_attempt"] = att["attempt"]
        self._save()
        if status == "completed":
            self.write_bids(condition_id)

    def write_bids(self, condition_id: str | None = None) -> list[Path]:
        """Write the BIDS files (motion, channels, events, beh + sidecars) of the completed condition
        ``condition_id`` (default: of every completed condition still without them); never in the loop -- after
        the condition ended -- and never over an existing file. Returns the files written."""
        out: list[Path] = []
        for c in self.meta["conditions"]:
            if c.get("completed_attempt") is not None and condition_id in (None, c["id"]):
                with writing(self.dir):  # a full disk here is one line (the files are derived again on --resume)
                    out += bids.write_run(self.tree.layout, self.meta, c, self.dir, self.events(), self.ratings())
        return out

    def event(
        self,
        type: str,
        onset_s: float | None = None,
        duration_s: float = 0.0,
        condition_id: str | None = None,
        details: Mapping[str, Any] | None = None,
        attempt: int | None = None,
    ) -> None:
        """Append one events.tsv row (``onset_s`` default: :meth:`clock`); flushed to the OS at once. ``attempt``
        defaults to the condition's latest attempt (a break before a condition passes the one about to start)."""
        self._check_writable()
        idx, att = "", ""
        if condition_id is not None:
            c = self.condition(condition_id)
            idx, att = c["index"], len(c["attempts"]) if attempt is None else int(attempt)
        t = self.clock() if onset_s is None else float(onset_s)
        assert self._events is not None
        self._events.append((t, float(duration_s), idx, condition_id or "", att, type, dict(details or {}), self.pilot))

    def rating(
        self,
        condition_id: str,
        instrument: str,
        item: str,
        value: float | None,
        shown: Mapping[str, Any] | None = None,
        rt_s: float | None = None,
    ) -> None:
        """Append one ratings.tsv row (long format); ``value`` None = not answered (stored empty)."""
        self._check_writable()
        c = self.condition(condition_id)
        assert self._ratings is not None
        self._ratings.append(
            (
                self.participant,
                self.experiment,
                c["index"],
                condition_id,
                len(c["attempts"]),
                instrument,
                item,
                rating_cell(value),
                dict(shown or {}),
                None if rt_s is None else float(rt_s),
                self.pilot,
            )
        )

    def skip_remaining(self, reason: str) -> None:
        """Mark every condition not yet completed as ``skipped`` (e.g. a stop_on rule ended the experiment)."""
        self._check_writable()
        for c in self.meta["conditions"]:
            if c["status"] in ("pending", "interrupted", "aborted", "faulted"):
                c["status"], c["skip_reason"] = "skipped", reason
        self._save()

    def close(self, status: str, reason: str | None = None) -> None:
        """End the session with ``status`` (completed | aborted | faulted) and ``reason``; fsyncs everything."""
        if status not in SESSION_STATUS or status == "running":
            raise ValueError(f"session status must be completed, aborted or faulted, got {status!r}")
        self._check_writable()
        for c in self.meta["conditions"]:
            if c["status"] == "running":
                raise UserError(f"{self.json_path}: condition {c['id']} still running; finish it first")
        self.event("session_end", details={"status": status, "reason": reason})
        assert self._events is not None and self._ratings is not None
        self._events.close()
        self._ratings.close()
        self.meta.update(status=status, reason=reason, ended=_now())
        self.release_reserve()
        self._save()
        self.writable = False
        if self._lock_fd >= 0:
            os.close(self._lock_fd)
            self._lock_fd = -1

    def release(self) -> None:
        """Close the files without changing the status (e.g. before a deliberate crash test)."""
        for app in (self._events, self._ratings):
            if app is not None:
                app.close()
        if self._lock_fd >= 0:
            os.close(self._lock_fd)
            self._lock_fd = -1
        self.writable = False

    def events(self) -> list[dict[str, str]]:
        return read_tsv(self.dir / EVENTS_LOG, EVENT_COLUMNS)

    def ratings(self) -> list[dict[str, str]]:
        return read_tsv(self.dir / RATINGS_LOG, RATING_COLUMNS)
