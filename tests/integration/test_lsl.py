"""Lab Streaming Layer: an inlet receives the RT process's markers and a second of state, and the values are the
recorded trace's, stamped t0 + t on the LSL clock. liblsl is restricted to this machine (``lsl_api.cfg``
``ResolveScope = machine`` through ``LSLAPICFG``) and the whole exchange runs in a network namespace with only
``lo`` (``unshare -n``), so no packet can leave the machine."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from experiment.rt.recorder import COL, COLUMN_NAMES
from experiment.storage.timeseries import read_timeseries
from tests.paths import ROOT


def _unshare_ok() -> str | None:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "unshare or ip not installed"
    r = subprocess.run(["unshare", "-n", "sh", "-c", "ip link set lo up"], capture_output=True, text=True)
    return None if r.returncode == 0 else f"unshare -n not permitted here ({r.stderr.strip()[:80]})"


pylsl = pytest.importorskip("pylsl", reason="pylsl not installed (extra [lsl])")
UNSHARE = _unshare_ok()
pytestmark = [pytest.mark.skipif(UNSHARE is not None, reason=str(UNSHARE)), pytest.mark.slow]


@pytest.fixture(scope="module")
def received(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("lsl")
    cfg = tmp / "lsl_api.cfg"
    cfg.write_text("[multicast]\nResolveScope = machine\n[lab]\nKnownPeers = {127.0.0.1}\n")
    out = tmp / "received.json"
    env = {**os.environ, "LSLAPICFG": str(cfg), "PYTHONPATH": str(ROOT)}
    cmd = f"ip link set lo up && exec {sys.executable} {ROOT / 'tests' / 'integration' / 'lsl_probe.py'} {out}"
    r = subprocess.run(["unshare", "-n", "sh", "-c", cmd], env=env, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(out.read_text())


def test_state_stream_is_the_recorded_trace(received: dict) -> None:
    assert received["labels"] == list(COLUMN_NAMES)
    assert received["units"][COL["px"]] == "m" and received["units"][COL["fx"]] == "N"
    assert received["participant"] == "P07" and received["protocol_sha256"] == received["expected_sha"]
    got = np.asarray(received["samples"])
    stamps = np.asarray(received["stamps"])
    trace = read_timeseries(received["trace"]).to_numpy()
    # the inlet was open before the condition started: it received every recorded row, in order, the very
    # float64 values of the trace (every column), covering more than a second of the condition
    np.testing.assert_array_equal(got, trace)
    assert trace[-1, COL["t"]] - trace[0, COL["t"]] >= 1.0
    t0 = received["t0"]
    assert t0 is not None and t0 > 0
    np.testing.assert_allclose(stamps, t0 + trace[:, COL["t"]], rtol=0, atol=1e-9)


def test_markers_condition_targets_and_estop(received: dict) -> None:
    marks = sorted(received["markers"], key=lambda m: m[1])
    kinds = [m[0]["type"] for m in marks]
    assert kinds[0] == "condition_start" and kinds[-1] == "condition_end"
    assert "target_onset" in kinds
    faults = [m[0] for m in marks if m[0]["type"] == "fault"]
    assert [f["name"] for f in faults] == ["ESTOP"] and faults[0]["cause"] == "button"
    t0 = received["t0"]
    onset = next(m for m in marks if m[0]["type"] == "target_onset")
    assert t0 <= onset[1] <= t0 + 5.0  # stamped on the same clock as the state, inside the condition
