"""Bounded inputs (issue 10, findings 5, 6, 7 and 10): size limits on every file read, alias expansion bounded,
duplicate keys refused naming both lines, ``--set`` values read as YAML 1.2 numbers, argparse errors in one line."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiment.errors import UserError
from experiment.protocol.cmd_replay import parse_sets
from experiment.protocol.loader import parse_protocol
from experiment.protocol.yamlpos import read_yaml, yaml12_scalar
from tests.paths import ROOT

EXP2 = (ROOT / "protocols" / "exp2.yaml").read_text()


def phri(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "experiment", *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})  # fmt: skip


@pytest.mark.parametrize(
    "argv",
    [
        ["check", "/dev/zero"],
        ["run", str(ROOT / "protocols" / "exp1.yaml"), "--participant", "P01", "--answers", "/dev/zero"],
        ["analyze", "--ratings", "/dev/zero", "--out", "out"],
    ],
    ids=["protocol", "answers", "ratings"],
)
@pytest.mark.slow
def test_an_endless_file_is_refused_at_its_size_limit(argv: list[str], tmp_path: Path) -> None:
    r = phri(*argv, cwd=tmp_path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr[-500:]
    assert "/dev/zero" in r.stderr and "the limit" in r.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written (no data/, no out/)


def test_duplicate_keys_are_refused_naming_both_lines(tmp_path: Path) -> None:
    text = EXP2.replace("seed: 20130502\n", "seed: 20130502\nseed: 7\n")
    with pytest.raises(UserError, match=r"p\.yaml:\d+: seed: duplicate key \(first on line \d+\)"):
        parse_protocol(text, tmp_path / "p.yaml")
    nested = EXP2.replace("lam: 0.3,", "lam: 0.3, lam: 0.4,")
    with pytest.raises(UserError, match="lam: duplicate key"):
        parse_protocol(nested, tmp_path / "p.yaml")
    (tmp_path / "a.yaml").write_text("format: phri-answers/1\ndefault: {}\ndefault: {}\n")
    with pytest.raises(UserError, match=r"a\.yaml:3: default: duplicate key \(first on line 2\)"):
        read_yaml(tmp_path / "a.yaml", "answers file")


def test_an_alias_bomb_under_mpc_axes_is_refused_quickly(tmp_path: Path) -> None:
    levels = ["&a0 [x, x, x, x, x, x, x, x, x, x]"] + [
        f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)
    ]
    text = EXP2.replace(
        "  admittance: {enabled: true}", "  admittance: {enabled: true}\n  mpc_axes: [" + ", ".join(levels) + "]"
    )
    t = time.perf_counter()
    with pytest.raises(UserError, match="aliases expand to more than"):
        parse_protocol(text, tmp_path / "p.yaml")
    assert time.perf_counter() - t < 2.0
    with pytest.raises(UserError, match="recursive alias"):
        parse_protocol(EXP2.replace("  admittance: {enabled: true}", "  admittance: &r {enabled: true, x: *r}"),
                       tmp_path / "p.yaml")  # fmt: skip


def test_set_values_are_yaml_1_2_numbers() -> None:
    assert yaml12_scalar("1e+6") == 1.0e6 and yaml12_scalar("1e6") == 1.0e6 and yaml12_scalar("-2") == -2
    assert yaml12_scalar("true") is True and yaml12_scalar("osqp") == "osqp"
    assert parse_sets(["limits.force_N=1e+1"]) == [(("limits", "force_N"), 10.0)]  # used to be the string '1e+1'
    assert parse_sets(["controller.mpc.lam=1e308"]) == [(("controller", "mpc", "lam"), 1.0e308)]


def test_argparse_errors_are_one_line(tmp_path: Path) -> None:
    r = phri("run", str(ROOT / "protocols" / "exp1.yaml"), "--participant", "-rf", cwd=tmp_path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--participant" in r.stderr, r.stderr
    assert "usage:" not in r.stderr and list(tmp_path.iterdir()) == []
