"""Experiment 1 identification on a synthetic tree with known answers; the constraint file and its validator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from analysis.identify import acceleration, choose_limits, constraints_document, identify, parse_rule
from experiment.cli import main
from experiment.errors import UserError
from experiment.protocol.constraints import DEFAULT_RULE, load_constraints, write_constraints
from tests.study_trees import exp1_trace, exp1_tree

pytestmark = pytest.mark.slow  # every test here takes > ~5 s (or shares a fixture that does)


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("exp1") / "data"
    return root, exp1_tree(root)


@pytest.fixture(scope="module")
def result(tree: tuple[Path, dict]) -> dict:
    return identify(tree[0])


def test_per_trace_metrics_match_the_truth(result: dict, tree: tuple[Path, dict]) -> None:
    truth = tree[1]
    m = result["metrics"].set_index(["participant", "condition"])
    assert len(m) == 14 * 3
    for key, t in truth.items():
        r = m.loc[key]
        assert r["force_x_N"] == pytest.approx(t["force_x_N"], rel=1e-12)  # max(|Fmax|, |Fmin|)
        assert r["force_y_N"] == pytest.approx(t["force_y_N"], rel=1e-12)
        assert r["disturbance_m"] == pytest.approx(t["disturbance_m"], rel=1e-9)
        assert r["velocity_x_mps"] == pytest.approx(t["velocity_x_mps"], abs=2e-3)  # + velocity noise
        # 2e-4 m/s white velocity noise (the sim's is 1e-4) through the 10 Hz low-pass: < 0.02 m/s^2 on the peak
        assert r["acceleration_x_mps2"] == pytest.approx(t["acceleration_x_mps2"], abs=0.02)
        assert r["rating"] == t["rating"]


def test_low_pass_is_needed_for_acceleration() -> None:
    tr = exp1_trace(1.0, 1.0, 1.0, v_amp=0.1, radius_m=1e-4, vel_noise=1e-3, seed=1)
    t, v = tr[:, 0], tr[:, 5]
    raw = np.abs(np.gradient(v, t)).max()
    filt = np.abs(acceleration(t, v)).max()
    assert filt == pytest.approx(np.pi * 0.1, rel=0.05)
    assert raw > 2 * np.pi * 0.1  # differentiating raw 1 kHz velocity: noise dominates


def test_rule_picks_the_highest_comfortable_condition(result: dict, tree: tuple[Path, dict]) -> None:
    truth = tree[1]
    dist = result["distribution"].set_index(["condition", "label"])
    assert dist.loc[("2", "high"), "fraction"] == pytest.approx(9 / 14)  # the paper's 64 %
    summary = result["summary"].set_index("condition")
    assert list(summary["comfortable"]) == [True, False, False]
    lim = result["limits"]
    assert lim["condition"] == "1"
    # the paper's statistic: max(|F_max|, |F_min|) of the participant-averaged horizontal (x) trace; the synthetic
    # traces are in phase, so the averaged positive / negative half-waves peak at the mean amplitudes
    t1 = [truth[(f"P{i:02d}", "1")] for i in range(1, 15)]
    want = max(np.mean([t["force_x_pos_N"] for t in t1]), np.mean([t["force_x_neg_N"] for t in t1]))
    assert lim["force_N"] == pytest.approx(want, rel=1e-6)
    assert lim["velocity_mps"] == pytest.approx(np.mean([t["velocity_x_mps"] for t in t1]), abs=1e-3)
    assert lim["acceleration_mps2"] == pytest.approx(np.mean([t["acceleration_x_mps2"] for t in t1]), abs=0.01)
    # the per-participant statistic stays an option
    per = identify(tree[0], parse_rule("statistic=mean,axis=max"))["limits"]
    assert per["force_N"] == pytest.approx(np.mean([max(t["force_x_N"], t["force_y_N"]) for t in t1]), rel=1e-12)
    disturb = [np.mean([truth[(f"P{i:02d}", c)]["disturbance_m"] for i in range(1, 15)]) for c in "123"]
    np.testing.assert_allclose(summary["disturbance_m"], disturb, rtol=1e-9)


def test_rule_is_configurable(tree: tuple[Path, dict]) -> None:
    root, truth = tree
    lenient = identify(root, parse_rule("max_rating=3,min_fraction=0.7,statistic=max,axis=x"))
    assert lenient["limits"]["condition"] == "2"
    assert lenient["limits"]["force_N"] == pytest.approx(
        max(truth[(f"P{i:02d}", "2")]["force_x_N"] for i in range(1, 15))
    )
    with pytest.raises(UserError, match="the lowest condition already fails the rule"):
        identify(root, {"min_fraction": 1.0})
    with pytest.raises(UserError, match=r"--rule: statistic: must be one of"):
        parse_rule("statistic=mode")
    with pytest.raises(UserError, match=r"--rule: colour: unknown rule key"):
        parse_rule("colour=red")
    rule_file = root.parent / "rule.yaml"
    rule_file.write_text("max_rating: 2\naxis: y\n")
    assert parse_rule(str(rule_file)) == {**DEFAULT_RULE, "axis": "y"}


def test_rule_stops_at_the_first_condition_most_rate_high() -> None:
    # the paper's rule: the last comfortable condition before the first one that is not, even if a higher one
    # happens to pass again
    rows = [
        {"condition": c, "peak_N": p, "comfortable": ok, "fraction_comfortable": 0.0, "force_N": p,
         "velocity_mps": 0.1, "acceleration_mps2": 0.1}
        for c, p, ok in (("3", 12.0, True), ("1", 4.0, True), ("2", 8.0, False))
    ]  # fmt: skip
    lim = choose_limits(pd.DataFrame(rows), DEFAULT_RULE)
    assert lim["condition"] == "1" and lim["force_N"] == 4.0


def test_constraint_file_round_trip_and_no_overwrite(result: dict, tmp_path: Path) -> None:
    path = write_constraints(tmp_path / "constraints.yaml", constraints_document(result))
    doc = load_constraints(path)
    raw = yaml.safe_load(path.read_text())
    assert list(raw) == [
        "format",
        "force_N",
        "velocity_mps",
        "acceleration_mps2",
        "rule",
        "per_condition",
        "warnings",
        "provenance",
    ]
    assert raw["warnings"] == []  # plausibility warnings (none without --previous and near the paper's limits)
    assert doc["force_N"] == pytest.approx(result["limits"]["force_N"])
    assert doc["rule"]["chosen_condition"] == "1" and len(doc["per_condition"]) == 3
    prov = doc["provenance"]
    assert len(prov["sessions"]) == 14 and prov["pilot"] is False and prov["software_version"]
    with pytest.raises(UserError, match="already exists"):
        write_constraints(path, constraints_document(result))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d.update(format="phri-constraints/2"), r":2: format: expected phri-constraints/1"),
        (lambda d: d.update(force_N=-1), r":3: force_N: must be a positive number"),
        (lambda d: d.pop("velocity_mps"), r"velocity_mps: missing"),
        (lambda d: d.update(extra=1), r"extra: unknown key"),
        (lambda d: d["provenance"].pop("sessions"), r"provenance.sessions: missing"),
        (lambda d: d["rule"].update(axis="z"), r"rule: axis: must be one of"),
    ],
)
def test_load_constraints_rejects_bad_files(result: dict, tmp_path: Path, edit, match: str) -> None:
    doc = constraints_document(result)
    edit(doc)
    p = tmp_path / "c.yaml"
    p.write_text("# comment\n" + yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(UserError, match=match) as exc:
        load_constraints(p)
    assert str(exc.value).startswith(str(p))


def test_pilot_tree_refused_unless_included(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    root = tmp_path / "pilot"
    exp1_tree(root, n=6, pilot=True, duration_s=1.0)
    out = tmp_path / "c.yaml"
    assert main(["identify", str(root), "--out", str(out)]) == 2
    assert "--include-pilot" in capsys.readouterr().err
    rc = main(["identify", str(root), "--out", str(out), "--include-pilot", "--rule", "min_fraction=0.5"])
    assert rc == 0, capsys.readouterr().err
    assert "identified (condition 1" in capsys.readouterr().out
    assert load_constraints(out)["provenance"]["pilot"] is True
    assert (tmp_path / "c_fig8.png").stat().st_size > 1000 and (tmp_path / "c_fig8.pdf").exists()
    assert main(["identify", str(root), "--out", str(out), "--include-pilot"]) == 2  # never overwritten


def test_protocol_loader_accepts_the_written_file(result: dict, tmp_path: Path) -> None:
    from experiment.protocol.loader import load_constraints_file

    path = write_constraints(tmp_path / "constraints.yaml", constraints_document(result))
    cons, sha = load_constraints_file(path)
    assert cons.force_N == pytest.approx(result["limits"]["force_N"]) and len(sha) == 64
