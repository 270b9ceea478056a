"""Physical plausibility at validation time (issue 10, findings 2, 3 and 7): the values that made the device chatter
at +-300 N, forces above the device maximum, and the overflow/hang values are refused with one line naming the
field by ``phri check`` (the loader ``phri run``/``pilot`` use), ``phri replay --set`` and ``phri identify``'s
writer, from the one table in experiment.protocol.schema."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from experiment.errors import UserError
from experiment.protocol.constraints import write_constraints
from experiment.protocol.loader import load_protocol, parse_protocol
from experiment.protocol.replay import check_ranges
from experiment.protocol.schema import controller_range_problems
from tests.paths import ROOT

EXP1 = (ROOT / "protocols" / "exp1.yaml").read_text()
EXP2 = (ROOT / "protocols" / "exp2.yaml").read_text()

CASES = [  # (base, old, new, field named)
    (EXP1, "  mpc_enabled: false", "  mpc_enabled: false\n  position: {kp: 1.0e+308, kd: 1.0e+308}", "position.kp"),
    (EXP1, "  mpc_enabled: false", "  mpc_enabled: false\n  admittance: {M: 1.0e-300, D: 0, K: 0}", "admittance.M"),
    (EXP1, "  mpc_enabled: false", "  mpc_enabled: false\n  admittance: {x: {M: 40, D: 1.0e+6, K: 0}}", "x.D"),
    (EXP1, "peak_N: 4}", "peak_N: 1.0e+6}", "conditions[0].peak_N"),
    (EXP1, "peak_N: 12}", "peak_N: 300.5}", "conditions[2].peak_N"),
    (EXP1, "  settle_s: 2.0 ", "  n_pulses: 1000000\n  settle_s: 2.0 ", "pulses.n_pulses"),
    (EXP2, "force_N: 250}", "force_N: 1.0e+6}", "conditions[3].force_N"),
    (EXP2, "force_scale: 0.5}", "force_scale: 1.0e+308}", "conditions[0].force_scale"),
    (EXP2, "force_N: 12.5,", "force_N: 200,", "conditions[2].force_scale"),  # 2 x 200 N > 300 N
    (EXP2, "lam: 0.3,", "lam: 1.0e+308,", "mpc.lam"),
    (EXP2, "N: 30,", "N: 100000,", "mpc.N"),
    (EXP2, "dt: 0.01,", "dt: 1.0e+6,", "mpc.dt"),
    (EXP2, "dt: 0.01,", "dt: 0.0125,", "mpc.dt"),  # not a multiple of the loop period
    (EXP2, "timeout_s: 10.0 ", "timeout_s: 1.0e+308 ", "targets.timeout_s"),
    (EXP2, "velocity_mps: 0.6", "velocity_mps: 40", "constraints.velocity_mps"),
    (EXP2, "  admittance: {enabled: true}", "  admittance: {enabled: true}\n  mpc_axes: [{u_max: 1.0e+6}, {}]", "max"),
]


@pytest.mark.parametrize(("base", "old", "new", "field"), CASES, ids=[c[3] + str(i) for i, c in enumerate(CASES)])
def test_implausible_values_are_refused_naming_the_field(base, old, new, field, tmp_path: Path) -> None:
    assert base.count(old) == 1
    with pytest.raises(UserError) as exc:
        parse_protocol(base.replace(old, new), tmp_path / "p.yaml")
    msg = str(exc.value)
    assert "\n" not in msg and field in msg and msg.startswith(f"{tmp_path / 'p.yaml'}:"), msg


def test_shipped_protocols_are_plausible() -> None:
    for p in sorted((ROOT / "protocols").glob("*.yaml")):
        load_protocol(p)


def test_phri_check_refuses_the_chatter_values_in_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "chatter.yaml"
    bad.write_text(EXP1.replace("  mpc_enabled: false", "  mpc_enabled: false\n  position: {kp: 1.0e+308}"))
    r = subprocess.run([sys.executable, "-m", "experiment", "check", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "controller.position.kp" in r.stderr and "N/m" in r.stderr


@pytest.mark.parametrize(
    ("controller", "limits", "field"),
    [
        ({"position": {"kp": 1.0e308}}, {}, "controller.position.kp"),
        ({"admittance": {"M": 1.0e-300}}, {}, "controller.admittance.M"),
        ({"mpc": {"lam": 1.0e308}}, {}, "controller.mpc.lam"),
        ({"mpc": {"N": 100000}}, {}, "controller.mpc.N"),
        ({}, {"force_N": 1.0e6}, "limits.force_N"),
        ({}, {"velocity_mps": 40.0}, "limits.velocity_mps"),
    ],
)
def test_replay_set_applies_the_same_ranges(controller, limits, field) -> None:
    with pytest.raises(UserError, match=field.replace(".", r"\.")):
        check_ranges(controller, limits, ["x=1"])
    assert list(controller_range_problems({"mpc": {"lam": 0.3}, "position": {"kp": 4000.0}})) == []


def test_identify_writes_no_implausible_limits(tmp_path: Path) -> None:
    doc = {"format": "phri-constraints/1", "force_N": 1.0e6, "velocity_mps": 0.6, "acceleration_mps2": 0.3}
    with pytest.raises(UserError, match="force_N"):
        write_constraints(tmp_path / "c.yaml", doc)
    assert not (tmp_path / "c.yaml").exists()
