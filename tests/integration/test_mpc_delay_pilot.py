"""``controller.mpc_delay_ticks: 1`` from a protocol reaches the chain of a whole pilot (session.json records it and
the closed loop differs), and ``scripts/compare_pilots.py`` compares the two trees: the ratings of a short Exp 2
pilot are the same, the peak forces within a fraction of a newton (docs/realtime.md has the 8-participant A/B)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.paths import ROOT
from tests.phri_cli import phri, short_protocol

pytestmark = pytest.mark.slow  # two pilots and a script: ~15 s


def test_delayed_mpc_pilot_against_the_immediate_one(tmp_path: Path) -> None:
    late = short_protocol(tmp_path, n_targets=3, timeout_s=2.0, name="late.yaml")  # the shipped timing: 1
    text = late.read_text(encoding="utf-8")
    assert text.count("\n  mpc_delay_ticks: 1\n") == 1
    now = tmp_path / "now.yaml"
    now.write_text(text.replace("\n  mpc_delay_ticks: 1\n", "\n  mpc_delay_ticks: 0\n"), encoding="utf-8")
    trees = {}
    for name, proto in (("now", now), ("late", late)):
        trees[name] = tmp_path / name
        r = phri("pilot", str(proto), "--participants", "2", "--seed", "5", "--data", str(trees[name]), "--no-traces")
        assert r.returncode == 0 and "2/2 pilot sessions completed" in r.stdout, r.stderr
    for name, d in (("late", 1), ("now", 0)):
        sj = json.loads((trees[name] / "sourcedata/sub-P01/ses-exp2/session.json").read_text())
        assert [c["mpc_delay_ticks"] for c in sj["controller"].values()] == [d] * 4  # per condition
    r = subprocess.run([sys.executable, str(ROOT / "scripts/compare_pilots.py"), str(trees["now"]), str(trees["late"])],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    lines = {ln.split()[0]: ln.split()[1:] for ln in r.stdout.splitlines()[2:] if ln.strip()}
    assert "rating rows identical: 8 of 8" in r.stdout, r.stdout
    peak_max = float(lines["peak_force_N"][0])
    assert 0.0 < peak_max < 0.5, r.stdout  # a different controller, with the same forces to a fraction of a newton
    assert "conditions that faulted: A 0, B 0" in r.stdout
    bad = subprocess.run([sys.executable, str(ROOT / "scripts/compare_pilots.py"), str(trees["now"]), str(tmp_path)],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert bad.returncode == 2 and bad.stderr.startswith("compare_pilots: "), bad.stderr
