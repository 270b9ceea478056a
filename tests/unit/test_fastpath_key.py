"""The ratings fast path's cache key follows the closed loop's code, not its docstrings or comments."""

from __future__ import annotations

from pathlib import Path

import experiment
from experiment.protocol.fastpath import CLOSED_LOOP_CODE, code_fingerprint

SOURCE = '''"""Module docstring."""


def gain(x: float) -> float:
    """Twice x."""
    return 2.0 * x  # a comment


class Plant:
    """A plant."""

    def step(self) -> None:
        """Nothing."""
'''


def test_docstrings_and_comments_do_not_change_the_fingerprint() -> None:
    edited = (
        SOURCE.replace("Module docstring.", "Another text, see tests/unit/x.py.")
        .replace("Twice x.", "x doubled (units: N).")
        .replace("# a comment", "# another comment")
        .replace('"""Nothing."""', '"""Does nothing,\n        on two lines."""')
    )
    assert edited != SOURCE
    assert code_fingerprint(edited) == code_fingerprint(SOURCE)


def test_any_code_change_changes_the_fingerprint() -> None:
    for old, new in (("2.0 * x", "2.5 * x"), ("x: float) -> float", "y: float) -> float"), ("-> None", "-> int")):
        assert code_fingerprint(SOURCE.replace(old, new)) != code_fingerprint(SOURCE), (old, new)
    # a function whose body is only a docstring keeps a body (pass) and differs from one that returns something
    assert code_fingerprint(SOURCE) != code_fingerprint(SOURCE + "        return None\n")


def test_every_closed_loop_module_has_a_fingerprint() -> None:
    for rel in CLOSED_LOOP_CODE:
        assert code_fingerprint((Path(experiment.__file__).parent / rel).read_text(encoding="utf-8"))
