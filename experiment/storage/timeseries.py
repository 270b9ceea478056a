"""Crash-safe 1 kHz time-series files: raw little-endian float64 rows plus a JSON column dictionary.

Layout of one condition's trace ``<stem>.f64`` + ``<stem>.json``:
- ``<stem>.json`` (written first, atomically): ``{"format": "phri-timeseries/1", "columns": [{"name", "unit",
  "description"}], "rate_hz", "pilot", ...}``;
- ``<stem>.f64``: rows of ``len(columns)`` float64 values, appended in blocks (at most 1 s of samples each) and
  fsynced at condition boundaries. A file cut by a crash is readable up to its last whole row.

Appending raw rows is the cheapest crash-safe format (no compression block, no footer to lose); numpy reads it
with ``np.fromfile``. ``read_timeseries`` returns a pandas DataFrame with the named columns.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from experiment.errors import UserError

FORMAT = "phri-timeseries/1"


def strict_json(obj: object) -> object:
    """``obj`` with every non-finite float (and numpy scalar) made JSON-standard: NaN/inf -> None, numpy -> Python,
    so that no ``NaN``/``Infinity`` token ever reaches a file (RFC 8259)."""
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_json_atomic(path: Path, obj: object, exclusive: bool = False) -> None:
    """Write strict JSON via a uniquely named temporary (``O_EXCL | O_NOFOLLOW``), fsync, then ``rename`` (or, with
    ``exclusive``, ``link``: FileExistsError if ``path`` exists, the atomic create), so a reader never sees half
    a file and concurrent writers never share a temporary. ``path`` itself must not be a symbolic link."""
    path = Path(path)
    if path.is_symlink():
        raise OSError(40, "is a symbolic link; refusing to replace it", str(path))  # ELOOP
    text = json.dumps(strict_json(obj), indent=2, sort_keys=False, default=str, allow_nan=False) + "\n"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
        with open(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if exclusive:
            os.link(tmp, path)
            os.unlink(tmp)
        else:
            os.replace(tmp, path)
    except BaseException:  # disk full, read-only: the old file stays as it was, no half temporary is left
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def fsync_dir(path: Path) -> None:
    """fsync a directory so a newly created or renamed entry survives a power cut."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class TimeseriesWriter:
    """Appends float64 row blocks to ``<stem>.f64``; refuses to touch an existing file (no overwrite)."""

    def __init__(
        self,
        stem: Path,
        columns: Sequence[tuple[str, str, str]],
        rate_hz: float,
        meta: dict | None = None,
    ) -> None:
        self.stem = Path(stem)
        self.data_path = self.stem.with_suffix(".f64")
        self.meta_path = self.stem.with_suffix(".json")
        if self.data_path.exists() or self.meta_path.exists():
            raise UserError(f"{self.data_path}: already exists; refusing to overwrite recorded data")
        self.n_cols = len(columns)
        header = {
            "format": FORMAT,
            "dtype": "<f8",
            "rate_hz": rate_hz,
            "columns": [{"name": n, "unit": u, "description": d} for n, u, d in columns],
            **(meta or {}),
        }
        write_json_atomic(self.meta_path, header)
        self._fh = open(self.data_path, "xb")  # noqa: SIM115 - kept open for appends
        self.rows = 0

    def append(self, block: np.ndarray) -> None:
        """Append rows (shape ``(n, n_cols)``, float64) and flush them to the OS."""
        if block.ndim != 2 or block.shape[1] != self.n_cols:
            raise ValueError(f"block shape {block.shape} does not match {self.n_cols} columns")
        self._fh.write(np.ascontiguousarray(block, dtype="<f8").tobytes())
        self._fh.flush()
        self.rows += block.shape[0]

    def sync(self) -> None:
        """fsync the data file (called at condition boundaries)."""
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self.sync()
            self._fh.close()


def read_timeseries_meta(stem_or_path: Path | str) -> dict:
    """The column dictionary of a trace, given its stem, ``.json`` or ``.f64`` path."""
    meta_path = Path(stem_or_path).with_suffix(".json")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise UserError(f"{meta_path}: missing column dictionary") from exc
    except json.JSONDecodeError as exc:
        raise UserError(f"{meta_path}:{exc.lineno}: corrupt JSON ({exc.msg})") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or not isinstance(meta.get("columns"), list):
        raise UserError(f"{meta_path}: format: not a {FORMAT} column dictionary")
    cols = meta["columns"]
    if not cols or not all(isinstance(c, dict) and isinstance(c.get("name"), str) and c["name"] for c in cols):
        raise UserError(f"{meta_path}: columns: expected a non-empty list of {{name, unit, description}} objects")
    names = [c["name"] for c in cols]
    if len(set(names)) != len(names):
        raise UserError(
            f"{meta_path}: columns: duplicated column name(s) {sorted({n for n in names if names.count(n) > 1})}"
        )
    if meta.get("dtype", "<f8") != "<f8":
        raise UserError(f"{meta_path}: dtype: {meta['dtype']!r}; only little-endian float64 ('<f8') is written here")
    return meta


def read_timeseries(stem_or_path: Path | str) -> pd.DataFrame:
    """Read a trace as a DataFrame; a trailing partial row (crash mid-write) is dropped."""
    meta = read_timeseries_meta(stem_or_path)
    names = [c["name"] for c in meta["columns"]]
    data_path = Path(stem_or_path).with_suffix(".f64")
    raw = np.fromfile(data_path, dtype="<f8") if data_path.exists() else np.zeros(0)
    n = raw.size // len(names)
    df = pd.DataFrame(raw[: n * len(names)].reshape(n, len(names)), columns=names)
    _check_rows(df, data_path, Path(stem_or_path).with_suffix(".json"))
    df.attrs["meta"] = meta
    return df


def _check_rows(df: pd.DataFrame, data_path: Path, meta_path: Path) -> None:
    """Refuse rows that cannot be what the column dictionary says: ``tick`` must be strictly increasing whole
    numbers and ``t`` (s) finite and non-decreasing. A dictionary that lies about the columns (count or order)
    misaligns every row and fails this at once."""
    for name, check in (
        ("tick", lambda v: np.all(np.isfinite(v)) and np.all(v == np.round(v)) and np.all(np.diff(v) > 0)),
        ("t", lambda v: np.all(np.isfinite(v)) and np.all(np.diff(v) >= 0)),
    ):
        if name in df.columns and len(df) and not check(df[name].to_numpy()):
            raise UserError(
                f"{data_path}: columns: the rows do not fit the column dictionary {meta_path.name} "
                f"(column {name!r} is not a {'tick counter' if name == 'tick' else 'time'}); left untouched"
            )
