"""The study tree is BIDS 1.9 (motion datatype): what `phri pilot` and a real-time `phri run` write passes the
official schema validator (``bids-validator-deno``) with 0 errors, the BIDS files hold what the raw recording
holds, and `phri export-bids` converts a tree of the earlier layout (never touching it) into one that validates
and analyses to the same Table II."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.load import load_sessions
from experiment.storage.bids import read_motion
from experiment.storage.layout import Layout
from experiment.storage.timeseries import read_timeseries
from tests.paths import ROOT
from tests.phri_cli import phri, short_protocol

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)

VALIDATOR = shutil.which("bids-validator-deno") or (
    str(Path(sys.executable).with_name("bids-validator-deno"))
    if Path(sys.executable).with_name("bids-validator-deno").exists()
    else None
)
needs_validator = pytest.mark.skipif(VALIDATOR is None, reason="bids-validator-deno not installed (pip extra [test])")


def validate(tree: Path) -> tuple[list[dict], list[dict]]:
    """(errors, warnings) of the official BIDS validator on ``tree``."""
    assert VALIDATOR is not None
    r = subprocess.run([VALIDATOR, "--format", "json", str(tree)], capture_output=True, text=True, timeout=300)
    out = json.loads(r.stdout)
    issues = out["issues"]["issues"]
    return [i for i in issues if i["severity"] == "error"], [i for i in issues if i["severity"] == "warning"]


@pytest.fixture(scope="module")
def pilot_tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("bids")
    r = phri(
        "pilot",
        str(short_protocol(tmp, "exp2.yaml", name="exp2_small.yaml")),
        "--participants",
        "3",
        "--seed",
        "4",
        "--data",
        str(tmp / "pilot"),
    )
    assert r.returncode == 0, r.stderr
    return tmp / "pilot"


@needs_validator
def test_pilot_tree_is_valid_bids(pilot_tree: Path) -> None:
    errors, warnings = validate(pilot_tree)
    assert errors == [], [(e["code"], e.get("location"), e.get("issueMessage", "")[:200]) for e in errors]
    # every warning is one docs/data-layout.md lists and justifies
    documented = (ROOT / "docs" / "data-layout.md").read_text()
    undocumented = sorted({w["code"] for w in warnings if f"`{w['code']}`" not in documented})
    assert undocumented == [], f"warnings not listed in docs/data-layout.md: {undocumented}"


def test_pilot_tree_files_hold_the_recording(pilot_tree: Path) -> None:
    lay = Layout(pilot_tree)
    desc = json.loads(lay.dataset_description.read_text())
    assert desc["BIDSVersion"] == "1.9.0" and desc["PhriTree"]["pilot"] is True and "PILOT" in desc["Name"]
    assert any("protocol sha256" in g["Description"] for g in desc["GeneratedBy"])
    parts = pd.read_csv(lay.participants_tsv, sep="\t")
    assert list(parts["participant_id"]) == ["sub-P01", "sub-P02", "sub-P03"]
    assert set(json.loads(lay.participants_json.read_text())) >= set(parts.columns)
    assert "PILOT" in lay.readme.read_text()
    for pid in ("P01", "P02", "P03"):
        src = lay.source_session(pid, "exp2")
        meta = json.loads((src / "session.json").read_text())
        for c in meta["conditions"]:
            run = lay.run(pid, "exp2", c["index"])
            raw = read_timeseries(src / c["attempts"][-1]["stem"])
            got = read_motion(run.motion_tsv)
            assert list(got.columns) == list(raw.columns) and len(got) == len(raw) > 0
            for col in raw.columns:  # lossless: full float64 precision (dev_t relative to the first sample)
                want = raw[col].to_numpy() - (raw[col].iloc[0] if col == "dev_t" else 0.0)
                np.testing.assert_array_equal(got[col].to_numpy(), want)
            chans = pd.read_csv(run.channels_tsv, sep="\t", keep_default_na=False)
            types = dict(zip(chans["name"], chans["type"], strict=True))
            assert types["px"] == "POS" and types["vx"] == "VEL" and types["fx"] == "MISC"
            assert types["dev_t"] == "LATENCY" and types["cmdx"] == "MISC"
            assert dict(zip(chans["name"], chans["units"], strict=True))["fx"] == "N"
            mj = json.loads(run.motion_json.read_text())
            assert mj["PhriCondition"] == c["id"] and mj["SamplingFrequency"] == 1000.0
            assert mj["PhriPilot"] is True and mj["PhriProtocolSha256"] == meta["protocol_sha256"]
            ev = pd.read_csv(run.events_tsv, sep="\t", keep_default_na=False)
            assert list(ev.columns) == ["onset", "duration", "trial_type", "details"]
            assert ev["onset"].is_monotonic_increasing and ev["trial_type"].iloc[0] == "condition_start"
            assert "" not in set(ev["details"]) and all(isinstance(json.loads(d), dict) for d in ev["details"])
            beh = pd.read_csv(run.beh_tsv, sep="\t")
            assert list(beh["condition"]) == [c["id"]]
            side = json.loads(run.beh_json.read_text())
            assert side["quiescent_surprised"]["ReverseKeyed"] is True
            assert side["anxious_relaxed"]["Anchors"] == {"min": "Anxious", "max": "Relaxed"}
            assert side["comfort"]["Instrument"] == "comfort_continuum"


@needs_validator
def test_realtime_run_tree_is_valid_bids(tmp_path: Path) -> None:
    """A real-time `phri run` (RT process, 1 kHz, scripted answers) writes a tree the validator accepts."""
    from tests.integration.test_runner import exp1
    from tests.phri_cli import ENV

    (tmp_path / "exp1.yaml").write_text(exp1(False, 2))
    (tmp_path / "answers.yaml").write_text("format: phri-answers/1\ndefault: {exp1_force_rating: {force: 2}}\n")
    data = tmp_path / "data"
    args = ["run", str(tmp_path / "exp1.yaml"), "--participant", "P01", "--data", str(data), "--no-display"]
    args += ["--answers", str(tmp_path / "answers.yaml"), "--simulate-participant"]
    r = subprocess.run(
        [sys.executable, "-m", "experiment", *args],
        env=ENV,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
        stdin=subprocess.DEVNULL,
    )
    assert r.returncode == 0, r.stderr
    lay = Layout(data)
    assert len(list((data / "sub-P01" / "ses-exp1" / "motion").glob("*_motion.tsv"))) == 3
    mj = json.loads(lay.run("P01", "exp1", 1).motion_json.read_text())
    assert mj["PhriT0MonotonicS"] > 0  # t = 0 of the trace on CLOCK_MONOTONIC, the LSL clock
    errors, _ = validate(data)
    assert errors == [], [(e["code"], e.get("location"), e.get("issueMessage", "")[:200]) for e in errors]


def old_layout_copy(tree: Path, old: Path) -> None:
    """The tree as the earlier version (phri-data/1) wrote it: dataset.json, participants.tsv with bare ids,
    ``sub-P07/exp2/`` holding session.json, the event/rating logs and the raw traces (exactly sourcedata's)."""
    old.mkdir()
    pilot = json.loads((tree / "dataset_description.json").read_text())["PhriTree"]["pilot"]
    (old / "dataset.json").write_text(json.dumps({"format": "phri-data/1", "pilot": pilot, "created": "2024"}))
    rows = (tree / "participants.tsv").read_text().replace("sub-P", "P")
    (old / "participants.tsv").write_text(rows)
    for ses in sorted((tree / "sourcedata").glob("sub-*/ses-*")):
        shutil.copytree(ses, old / ses.parent.name / ses.name[4:])


def digest(d: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(d.rglob("*")):
        h.update(str(p.relative_to(d)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


def test_export_bids_converts_an_old_tree(pilot_tree: Path, tmp_path: Path) -> None:
    old = tmp_path / "old"
    old_layout_copy(pilot_tree, old)
    before = digest(old)
    out = tmp_path / "converted"
    r = phri("export-bids", str(old), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "3 session(s)" in r.stdout and digest(old) == before  # the old tree is never modified
    # the analysis refuses the old tree with a pointer to the converter, and reads the converted one
    a_old = phri("analyze", str(old), "--include-pilot", "--out", str(tmp_path / "a_old"), "--no-figures")
    assert a_old.returncode == 2 and "phri export-bids" in a_old.stderr
    # what Table II is computed from (the ratings table, positions, conditions) is the same from both trees
    new, conv = load_sessions(pilot_tree, include_pilot=True), load_sessions(out, include_pilot=True)
    pd.testing.assert_frame_equal(new.ratings, conv.ratings)
    assert new.conditions == conv.conditions and len(new.ratings) == 12
    # converting again, or into a non-empty folder, is refused with one line
    again = phri("export-bids", str(old), "--out", str(out))
    assert again.returncode == 2 and "not empty" in again.stderr and len(again.stderr.strip().splitlines()) == 1
    if VALIDATOR is not None:
        errors, _ = validate(out)
        assert errors == [], [(e["code"], e.get("location")) for e in errors]
