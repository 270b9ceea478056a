"""Run ``phri`` as a child process of this checkout, and shortened copies of the shipped protocols to run."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

from tests.paths import PROTOCOLS, ROOT

# The environment of a ``phri run`` child in the tests: this checkout's code, no real-time scheduling, a supervisor
# that tolerates a loaded CI machine's overruns, and no display.
ENV = {
    **os.environ,
    "PHRI_RT_REALTIME": "0",
    "PHRI_SIM_SUPERVISOR": json.dumps({"max_overruns": 1_000_000, "max_stall_s": 5.0}),
    "PYTHONPATH": str(ROOT),
}
ENV.pop("DISPLAY", None)
ENV.pop("SDL_VIDEODRIVER", None)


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


def exp1_protocol_text(
    pilot: bool = False, n_pulses: int = 1, conditions: str = '[{id: "1", peak_N: 4}]', stop_on: bool = False
) -> str:
    """A small Exp 1 pulse protocol (no MPC, fixed order, one rating, no display): ``conditions`` as YAML flow
    text; ``stop_on``: a "too high" rating (4) ends the experiment."""
    stop = "stop_on: [{instrument: exp1_force_rating, item: force, values: [4], action: end_experiment}]\n"
    return f"""\
schema: phri-protocol/1
experiment: exp1
task: pulses
version: 1
seed: 7
pilot: {"true" if pilot else "false"}
controller: {{mpc_enabled: false}}
order: {{policy: fixed}}
pulses: {{shape: half_sine, pulse_s: 0.2, interval_s: 0.5, jitter_s: 0.05, first_onset_s: 0.3, n_pulses: {n_pulses},
         settle_s: 0.3}}
procedure: {{break_s: 0, questionnaires: [exp1_force_rating], wait_for_experimenter: false}}
{stop if stop_on else ""}conditions: {conditions}
display: {{enabled: false}}
"""
