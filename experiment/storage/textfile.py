"""Reading a text file the platform wrote (TSV tables, sidecars) whole as UTF-8, every failure one UserError line.

The one reader behind ``storage.session.read_tsv`` (events/ratings/participants) and ``storage.bids``'s run files.
"""

from __future__ import annotations

from pathlib import Path

from experiment.errors import UserError


def read_utf8(path: Path, missing: str | None = None, note: str = "") -> str:
    """The text of ``path``. Errors name the file (and the line of a non-UTF-8 byte, field ``encoding``):
    ``missing`` explains a file that is not there (None: reported as unreadable); ``note`` ends every message
    (e.g. ``"; left untouched"``)."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError as exc:
        if missing is None:
            raise UserError(f"{path}: cannot read ({exc.strerror}){note}") from None
        raise UserError(f"{path}: missing ({missing}){note}") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror}){note}") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise UserError(f"{path}:{line}: encoding: not UTF-8 (byte {exc.start}){note}") from None
