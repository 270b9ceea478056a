"""Run ``phri`` as a child process of this checkout, and shortened copies of the shipped protocols to run."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from tests.paths import PROTOCOLS, ROOT


def phri(*args: str, timeout: float = 600, **kw: object) -> subprocess.CompletedProcess:
    """``python -m experiment ARGS`` from the checkout (text output captured; ``kw`` to ``subprocess.run``)."""
    kw.setdefault("cwd", ROOT)
    return subprocess.run(
        [sys.executable, "-m", "experiment", *args], capture_output=True, text=True, timeout=timeout, **kw
    )


def short_protocol(
    tmp: Path, source: str = "exp2_pilot.yaml", n_targets: int = 2, timeout_s: float = 1.0, name: str | None = None
) -> Path:
    """``protocols/<source>`` (an Exp 2 protocol) with ``n_targets`` targets and ``timeout_s`` s target timeouts,
    written to ``tmp/<name>`` (default: the source's name): a few simulated seconds per condition."""
    text = (PROTOCOLS / source).read_text(encoding="utf-8")
    text, n = re.subn(r"n_targets: 8\b", f"n_targets: {n_targets}", text)
    text, m = re.subn(r"timeout_s: [0-9.]+", f"timeout_s: {timeout_s}", text)
    assert n == 1 and m == 1, f"{source}: n_targets/timeout_s not found once"
    path = tmp / (name or source)
    path.write_text(text, encoding="utf-8")
    return path
