"""The protocol force envelope and the supervisor's command monitors (issue 10, finding 3).

The envelope (docs/realtime.md, "Envelope") is per protocol and per condition, travels in the ConditionSpec and is
enforced by the supervisor's independent limiter; sustained saturation and sign-flip chatter of the command are
faults of their own (SATURATION, CHATTER) that zero the command in the detecting tick."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from experiment.devices.base import DeviceSpec
from experiment.protocol.loader import parse_protocol
from experiment.rt.supervisor import Fault, Supervisor, SupervisorConfig
from experiment.storage.timeseries import read_timeseries
from tests.paths import ROOT

EXP2 = (ROOT / "protocols" / "exp2.yaml").read_text()


def test_envelope_defaults_to_peak_force_plus_the_human_allowance(tmp_path: Path) -> None:
    p = parse_protocol(EXP2, tmp_path / "p.yaml")
    assert [p.envelope_N(c) for c in "abcd"] == [6.25 + 60, 12.5 + 60, 25 + 60, 300.0]  # d: the device maximum
    text = EXP2.replace("force_scale: 0.5}", "force_scale: 0.5, envelope_N: 10}").replace(
        "order: {policy", "envelope: {human_N: 20}\norder: {policy"
    )
    p = parse_protocol(text, tmp_path / "p.yaml")
    assert [p.envelope_N(c) for c in "abcd"] == [10.0, 32.5, 45.0, 270.0]


def sup(**kw) -> Supervisor:
    return Supervisor(DeviceSpec("test"), SupervisorConfig(**kw))


def test_chatter_at_full_strength_faults_and_zeroes_the_detecting_tick() -> None:
    s = sup()
    out = np.zeros(2)
    for k in range(40):
        s.limit(np.array([300.0 if k % 2 else -300.0, 1.0]), out, k * 1e-3)
        if s.latched:
            break
    assert s.fault == Fault.CHATTER and k <= 12, k
    assert (out == 0).all() and "axis x" in s.cause


def test_smooth_commands_and_slow_reversals_do_not_fault() -> None:
    s = sup()
    out = np.zeros(2)
    t = np.arange(0, 5.0, 1e-3)
    for k, tk in enumerate(t):  # a 20 N, 5 Hz sine (reverses every 100 ms) plus 0.5 N of sign-flipping noise
        s.limit(np.array([20 * np.sin(2 * np.pi * 5 * tk), 0.5 * (-1) ** k]), out, tk)
    assert not s.latched


def test_sustained_saturation_faults() -> None:
    s = sup(force_envelope_N=10.0, max_saturated_s=0.5)
    out = np.zeros(2)
    for k in range(499):
        s.limit(np.array([50.0, 0.0]), out, k * 1e-3)
    assert not s.latched and out[0] == 10.0
    s.limit(np.array([50.0, 0.0]), out, 0.5)
    assert s.fault == Fault.SATURATION and (out == 0).all()


def test_the_limiter_enforces_the_condition_envelope_in_a_run(
    tmp_path: Path, exp1_protocol: Callable[..., Path]
) -> None:
    conditions = '[{id: "1", peak_N: 12, envelope_N: 1}, {id: "2", peak_N: 8}]'
    proto = exp1_protocol("p.yaml", pilot=True, n_pulses=2, conditions=conditions)
    data = tmp_path / "pilot"
    r = subprocess.run(
        [sys.executable, "-m", "experiment", "pilot", str(proto), "--participants", "1", "--seed", "1", "--data", data],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    sdir = data / "sourcedata" / "sub-P01" / "ses-exp1"
    a = read_timeseries(sdir / "cond-01_1")
    assert a.attrs["meta"]["envelope_N"] == 1.0
    cmd = np.maximum(np.abs(a["cmdx"]), np.abs(a["cmdy"]))
    assert cmd.max() == pytest.approx(1.0) and a["clip"].sum() > 0  # clipped to 1 N
    b = read_timeseries(sdir / "cond-02_2")
    assert b.attrs["meta"]["envelope_N"] == 68.0 and b["clip"].sum() == 0
    meta = json.loads((sdir / "session.json").read_text())
    assert meta["envelope_N"] == {"1": 1.0, "2": 68.0}
