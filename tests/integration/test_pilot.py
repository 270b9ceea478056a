"""`phri pilot`: a small headless study in virtual time whose tree loads in the analysis; pilot isolation."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest

from analysis.load import load_sessions
from experiment.errors import UserError
from experiment.storage.bids import dataset_description
from experiment.storage.session import EVENT_COLUMNS, PARTICIPANT_COLUMNS, RATING_COLUMNS, read_tsv
from experiment.storage.timeseries import read_timeseries
from tests.phri_cli import phri, short_protocol

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)


def small_exp2(tmp: Path, pilot: bool) -> Path:
    """protocols/exp2.yaml with 3 targets and 1.5 s timeouts (about 3-6 s of simulated time per condition)."""
    p = short_protocol(tmp, "exp2.yaml", 3, 1.5, "exp2_small_pilot.yaml" if pilot else "exp2_small.yaml")
    p.write_text(p.read_text().replace("pilot: false", f"pilot: {'true' if pilot else 'false'}"))
    return p


def _sims(stderr: str) -> list[str]:
    return re.findall(r"^pilot: P0\d completed \(\d/4, sim (\d+) s\)$", stderr, flags=re.M)


@pytest.fixture(scope="module")
def pilot_tree(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess]:
    tmp = tmp_path_factory.mktemp("pilot")
    proto = small_exp2(tmp, pilot=False)  # a real protocol: the pilot marks everything pilot anyway
    r = phri("pilot", str(proto), "--participants", "4", "--seed", "3", "--data", str(tmp / "pilot"))
    return tmp / "pilot", r


def test_pilot_runs_and_marks_every_file_pilot(pilot_tree: tuple[Path, subprocess.CompletedProcess]) -> None:
    tree, r = pilot_tree
    assert r.returncode == 0, r.stderr
    assert "4/4 pilot sessions completed" in r.stdout and "x real time" in r.stdout
    # stderr is a pipe here: one plain line per participant instead of the terminal's progress bar
    assert [ln for ln in r.stderr.splitlines() if ln.startswith("pilot: ")] == [
        f"pilot: P0{i} completed ({i}/4, sim {s} s)" for i, s in zip(range(1, 5), _sims(r.stderr), strict=True)
    ]
    assert "\r" not in r.stderr
    assert json.loads((tree / "dataset_description.json").read_text())["PhriTree"]["pilot"] is True
    for row in read_tsv(tree / "participants.tsv", PARTICIPANT_COLUMNS):
        assert row["pilot"] == "1"
    orders = set()
    for pid in ("P01", "P02", "P03", "P04"):
        sdir = tree / "sourcedata" / f"sub-{pid}" / "ses-exp2"
        meta = json.loads((sdir / "session.json").read_text())
        assert meta["pilot"] is True and meta["status"] == "completed" and meta["mode"] == "pilot"
        assert meta["simulated_participant"]["participant_id"] == pid and meta["simulated_participant"]["seed"] == 3
        orders.add(tuple(meta["order"]))
        assert all(row["pilot"] == "1" for row in read_tsv(sdir / "events.tsv", EVENT_COLUMNS))
        ratings = read_tsv(sdir / "ratings.tsv", RATING_COLUMNS)
        assert all(row["pilot"] == "1" for row in ratings)
        assert {row["condition"] for row in ratings} == {"a", "b", "c", "d"}
        for c in meta["conditions"]:
            att = c["attempts"][0]
            df = read_timeseries(sdir / att["stem"])
            assert df.attrs["meta"]["pilot"] is True
            assert len(df) == att["timing"]["ticks"] > 0
            s = att["summary"]
            assert s["hits"] + s["misses"] == 3  # every target finished, by a hit or a time-out
            # the MPC output respects the condition's force bound (u_min/u_max = -/+ F)
            assert s["resist_force_N"] <= meta["limits"][c["id"]]["force_N"] * 1.001 + 2.0
    assert len(orders) == 4  # Williams rows 1..4 for P01..P04


def test_pilot_loads_in_the_analysis_only_with_include_pilot(
    pilot_tree: tuple[Path, subprocess.CompletedProcess], tmp_path: Path
) -> None:
    tree, r = pilot_tree
    assert r.returncode == 0, r.stderr
    with pytest.raises(UserError, match="pilot"):
        load_sessions(tree, "exp2")
    study = load_sessions(tree, "exp2", include_pilot=True)
    assert study.pilot and len(study.ratings) == 16
    # answers the population leaves missing (experiment.humans.responses) list their participant as incomplete
    items = [c for c in ("anxious_relaxed", "agitated_calm", "quiescent_surprised", "comfort") if c in study.ratings]
    gaps = sorted(study.ratings.loc[study.ratings[items].isna().any(axis=1), "participant"].unique())
    assert sorted(study.incomplete["participant"]) == gaps
    refused = phri("analyze", str(tree), "--out", str(tmp_path / "a0"), "--no-figures")
    assert refused.returncode == 2 and "--include-pilot" in refused.stderr
    ok = phri("analyze", str(tree), "--include-pilot", "--out", str(tmp_path / "a1"), "--no-figures")
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "a1" / "table2.csv").exists() and (tmp_path / "a1" / "omnibus.csv").exists()


def test_pilot_refuses_a_real_tree(tmp_path: Path) -> None:
    proto = small_exp2(tmp_path, pilot=True)
    real = tmp_path / "real"
    real.mkdir()
    (real / "dataset_description.json").write_text(json.dumps(dataset_description(False, "2024")))
    r = phri("pilot", str(proto), "--participants", "1", "--seed", "1", "--data", str(real))
    assert r.returncode == 2 and "pilot" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in real.iterdir()) == ["dataset_description.json"]


def test_pilot_refuses_to_overwrite_existing_pilot_sessions(
    pilot_tree: tuple[Path, subprocess.CompletedProcess],
) -> None:
    tree, _ = pilot_tree
    before = (tree / "sourcedata" / "sub-P01" / "ses-exp2" / "session.json").read_bytes()
    proto = next(tree.parent.glob("exp2_small.yaml"))
    r = phri("pilot", str(proto), "--participants", "1", "--seed", "3", "--data", str(tree))
    assert r.returncode == 2 and "session exists" in r.stderr
    assert (tree / "sourcedata" / "sub-P01" / "ses-exp2" / "session.json").read_bytes() == before
