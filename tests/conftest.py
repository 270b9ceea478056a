"""Shared fixtures and the layout of the suite (docs/architecture.md, "Tests").

Where a test file sits says how it runs (``tests/unit/test_architecture.py`` checks it from the imports):
``tests/unit/`` one process, Python APIs only; ``tests/integration/`` the ``phri`` command line (in process or
as a child) and real child processes (RT process, CAN emulator, R, the BIDS validator, Xvfb, a wheel install);
``tests/harness/`` the product under injected faults through the top-level ``harness`` package.
Helpers are modules of the ``tests`` package: ``tests.paths`` (checkout, shipped protocols, ``../shared`` and
``needs_shared``), ``tests.phri_cli`` (the CLI as a child, shortened protocols), ``tests.study_trees`` (study
trees). ``@pytest.mark.slow``: a test that takes more than ~5 s; ``python -m pytest -m "not slow"`` is the quick loop.

``PHRI_TEST_TIMES=FILE`` appends one JSON line per test phase: node id, phase, wall seconds and CPU seconds of
this process and its waited-for children (``resource.getrusage``), the measure the slow marks were set from
(wall time alone misleads on a loaded machine: CPU time does not grow with the load, a real-time wait does not
shrink with it).
"""

from __future__ import annotations

import json
import os
import resource
import time
from collections.abc import Callable, Generator
from pathlib import Path

import pytest

from tests.phri_cli import exp1_protocol_text

TIMES = os.environ.get("PHRI_TEST_TIMES")


def _cpu() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Generator[None, object, object]:
    return (yield from _timed(item, "call"))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Generator[None, object, object]:
    return (yield from _timed(item, "setup"))


def _timed(item: pytest.Item, phase: str) -> Generator[None, object, object]:
    if not TIMES:
        return (yield)
    w, c = time.perf_counter(), _cpu()
    try:
        return (yield)
    finally:
        rec = {"id": item.nodeid, "phase": phase, "wall_s": time.perf_counter() - w, "cpu_s": _cpu() - c}
        with open(TIMES, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(rec) + "\n")


@pytest.fixture
def exp1_protocol(tmp_path: Path) -> Callable[..., Path]:
    """Writes a small Exp 1 pulse protocol (``tests.phri_cli.exp1_protocol_text`` keywords, plus ``name``) into
    ``tmp_path`` and returns its path."""

    def write(name: str = "exp1.yaml", **kw: object) -> Path:
        path = tmp_path / name
        path.write_text(exp1_protocol_text(**kw), encoding="utf-8")  # type: ignore[arg-type]
        return path

    return write
