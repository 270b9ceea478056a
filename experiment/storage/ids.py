"""Validated names for everything that becomes a path component in the study tree.

Participant ids are pseudonyms ``P`` + 2..4 ASCII digits (``P07``); the id key (who is P07) stays outside the
tree. Anything else (path separators, ``..``, spaces, control characters, unicode look-alikes such as the
Cyrillic ``Р`` or full-width digits) is refused with a UserError that shows the offending id escaped.
"""

from __future__ import annotations

import re

from experiment.errors import UserError

PARTICIPANT_RE = re.compile(r"P[0-9]{2,4}", re.ASCII)
EXPERIMENT_RE = re.compile(r"[a-z][a-z0-9]{0,31}", re.ASCII)
CONDITION_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9-]{0,15}", re.ASCII)


def _shown(value: object) -> str:
    """The value escaped to ASCII, so a look-alike or an invisible character is visible in the message."""
    return ascii(value) if isinstance(value, str) else repr(value)


def validate_participant_id(pid: object, where: str = "participant") -> str:
    """Return ``pid`` if it matches ``^P[0-9]{2,4}$`` (ASCII only), else raise UserError naming it."""
    if not isinstance(pid, str) or PARTICIPANT_RE.fullmatch(pid) is None:
        raise UserError(
            f"{where}: invalid participant id {_shown(pid)}: expected 'P' and 2-4 ASCII digits, e.g. P07 "
            "(no paths, separators, spaces or look-alike characters)"
        )
    return pid


def participant_number(pid: str) -> int:
    """The number in a participant id (``P07`` -> 7); indexes the Latin-square row."""
    return int(validate_participant_id(pid)[1:])


def validate_experiment_name(name: object, where: str = "experiment") -> str:
    """An experiment name (``exp1``, ``exp2`` or a free name): lower-case ASCII letters and digits, <= 32 (it is
    the BIDS session and task label, which allow no ``_`` or ``-``)."""
    if not isinstance(name, str) or EXPERIMENT_RE.fullmatch(name) is None:
        raise UserError(
            f"{where}: invalid experiment name {_shown(name)}: expected [a-z][a-z0-9]{{0,31}} (a BIDS label)"
        )
    return name


def validate_condition_id(cid: object, where: str = "condition") -> str:
    """A condition id (``1``, ``a``, ``low``): ASCII letters, digits and ``-``, <= 16 characters, no ``_``."""
    if not isinstance(cid, str) or CONDITION_RE.fullmatch(cid) is None:
        raise UserError(f"{where}: invalid condition id {_shown(cid)}: expected [A-Za-z0-9][A-Za-z0-9-]{{0,15}}")
    return cid
