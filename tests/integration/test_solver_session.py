"""A session whose MPC solver process dies: ``phri run`` of a short Exp 2 protocol (the RT process and its solver
process beside the loop, the shipped ``controller.mpc_delay_ticks: 1``) ends the session ``faulted`` with the cause,
zero force from the fault tick on and everything recorded; ``--resume`` starts a new RT process and solver and
completes the session. (Exp 1 protocols run without the MPC: their pulses replace its output.)"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from experiment.rt.recorder import COL
from experiment.rt.supervisor import Fault
from experiment.storage.session import EVENT_COLUMNS, read_tsv
from experiment.storage.timeseries import read_timeseries
from tests.paths import ROOT
from tests.phri_cli import ENV, short_protocol

pytestmark = pytest.mark.slow  # two sessions with the RT process: ~20 s

ANSWERS = """\
format: phri-answers/1
default:
  godspeed_v: {anxious_relaxed: 4, agitated_calm: 4, quiescent_surprised: 2}
  comfort_continuum: {comfort: 20}
"""


def test_solver_death_ends_the_session_faulted_and_resume_completes_it(tmp_path: Path) -> None:
    proto = short_protocol(tmp_path, "exp2.yaml", n_targets=4, timeout_s=1.5)  # the shipped mpc_delay_ticks: 1
    assert "\n  mpc_delay_ticks: 1\n" in proto.read_text()
    (tmp_path / "answers.yaml").write_text(ANSWERS)
    data = tmp_path / "data"
    args = [sys.executable, "-m", "experiment", "run", str(proto), "--participant", "P01", "--data", str(data),
            "--no-display", "--answers", str(tmp_path / "answers.yaml"), "--simulate-participant"]  # fmt: skip
    proc = subprocess.Popen(args, env=ENV, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stderr.readline, "")), daemon=True)
    reader.start()
    sdir = data / "sourcedata" / "sub-P01" / "ses-exp2"
    try:
        end = time.monotonic() + 90
        pid = None
        while time.monotonic() < end and pid is None:
            m = next((re.search(r"MPC solver: its own process (\d+)", ln) for ln in lines if "MPC solver" in ln), None)
            pid = int(m.group(1)) if m else None
            time.sleep(0.02)
        assert pid, "".join(lines)
        while time.monotonic() < end:  # condition 2 running, its first pulse under way
            try:
                if json.loads((sdir / "session.json").read_text())["conditions"][1]["status"] == "running":
                    break
            except (FileNotFoundError, json.JSONDecodeError, KeyError, IndexError):
                pass
            time.sleep(0.02)
        time.sleep(0.5)
        os.kill(pid, signal.SIGKILL)
        assert proc.wait(60) == 1  # faulted
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(5)
    meta = json.loads((sdir / "session.json").read_text())
    assert meta["status"] == "faulted", [(c["status"], c.get("reason")) for c in meta["conditions"]]
    c2 = meta["conditions"][1]
    att = c2["attempts"][-1]
    assert c2["status"] == "faulted" and "CONTROLLER_EXCEPTION" in att["reason"], att
    assert "MPC solver process" in att["reason"]
    faults = [e for e in read_tsv(sdir / "events.tsv", EVENT_COLUMNS) if e["type"] == "fault"]
    assert faults and "MPC solver process" in faults[0]["details"]
    a = read_timeseries(sdir / att["stem"]).to_numpy()
    assert a.shape[0] == att["timing"]["rows"]  # everything recorded up to the end
    k0 = int(np.argmax(a[:, COL["fault"]] != 0))
    assert a[k0, COL["fault"]] == Fault.CONTROLLER_EXCEPTION and (a[:k0, COL["solver"]] > 0).any()
    assert (a[k0:, [COL["cmdx"], COL["cmdy"]]] == 0).all()  # zero force from the fault tick on

    r = subprocess.run([*args, "--resume"], env=ENV, cwd=ROOT, capture_output=True, text=True, timeout=180,
                       stdin=subprocess.DEVNULL)  # fmt: skip
    assert r.returncode == 0, r.stderr
    meta = json.loads((sdir / "session.json").read_text())
    assert meta["status"] == "completed"
    c2 = meta["conditions"][1]
    assert [x["status"] for x in c2["attempts"]] == ["faulted", "completed"]
    assert all(c["status"] == "completed" for c in meta["conditions"])
