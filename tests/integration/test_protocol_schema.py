"""Shipped protocols match the paper; loader details (lines, merge keys, constraints files); phri check."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiment.cli import main as cli_main
from experiment.control.chain import ChainConfig
from experiment.errors import UserError
from experiment.protocol.loader import load_protocol, parse_protocol
from experiment.protocol.schema import PulsesProtocol, TargetsProtocol
from experiment.protocol.yamlpos import format_loc, line_of
from tests.paths import ROOT

PROTOCOLS = ROOT / "protocols"


def test_exp1_matches_paper() -> None:
    p = load_protocol(PROTOCOLS / "exp1.yaml")
    assert isinstance(p, PulsesProtocol) and not p.pilot
    assert [c.id for c in p.conditions] == ["1", "2", "3"]
    assert [p.peak_force_N(c.id) for c in p.conditions] == [4.0, 8.0, 12.0]
    assert p.order.policy == "fixed"
    assert p.questionnaires("1") == ["exp1_force_rating"]
    assert [(r.instrument, r.item, r.values) for r in p.stop_on] == [("exp1_force_rating", "force", [4.0])]
    # the paper's periodic schedule, one direction sequence for everyone (protocols/exp1.yaml says why)
    assert p.pulses.jitter_s == 0 and isinstance(p.pulses.directions, list) and len(set(p.pulses.directions)) == 4


def test_exp2_matches_paper() -> None:
    p = load_protocol(PROTOCOLS / "exp2.yaml")
    assert isinstance(p, TargetsProtocol) and not p.pilot
    assert [c.id for c in p.conditions] == ["a", "b", "c", "d"]
    assert [p.peak_force_N(c.id) for c in p.conditions] == [6.25, 12.5, 25.0, 250.0]
    cons = p.resolved_constraints
    assert cons is not None and (cons.force_N, cons.velocity_mps, cons.acceleration_mps2) == (12.5, 0.6, 0.3)
    assert p.order.policy == "latin_square"
    assert p.questionnaires("a") == ["godspeed_v", "comfort_continuum"]
    assert p.targets.first_target == "random" and p.targets.direction == "random"


def test_controller_for_sets_condition_bounds_and_builds_a_chain() -> None:
    p = load_protocol(PROTOCOLS / "exp2.yaml")
    assert isinstance(p, TargetsProtocol)
    cfg = ChainConfig.from_dict(p.controller_for("c"))
    assert (cfg.mpc.u_min, cfg.mpc.u_max) == (-25.0, 25.0)
    assert (cfg.mpc.v_min, cfg.mpc.v_max, cfg.mpc.a_max) == (-0.6, 0.6, 0.3)
    assert "u_max" not in p.controller.get("mpc", {})  # the protocol's own dict is untouched


@pytest.mark.parametrize("name", ["exp1", "exp2"])
def test_pilot_variants_differ_only_in_pilot_settings(name: str) -> None:
    real, pilot = load_protocol(PROTOCOLS / f"{name}.yaml"), load_protocol(PROTOCOLS / f"{name}_pilot.yaml")
    assert pilot.pilot and not real.pilot
    assert [c.id for c in pilot.conditions] == [c.id for c in real.conditions]
    assert [pilot.peak_force_N(c.id) for c in pilot.conditions] == [real.peak_force_N(c.id) for c in real.conditions]
    assert pilot.order == real.order and pilot.seed == real.seed
    assert all(pilot.break_s(c.id) == 0 for c in pilot.conditions)


def test_sha256_is_of_the_exact_text() -> None:
    import hashlib

    path = PROTOCOLS / "exp2.yaml"
    p = load_protocol(path)
    assert p.text == path.read_text(encoding="utf-8")
    assert p.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


def _exp2_text() -> str:
    return (PROTOCOLS / "exp2.yaml").read_text(encoding="utf-8")


def test_error_names_file_line_and_field() -> None:
    text = _exp2_text().replace("  timeout_s: 10.0", "  timeout_s: -1.0")
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if ln.startswith("  timeout_s: -1.0"))
    with pytest.raises(UserError, match=rf"^some/dir/p\.yaml:{line}: targets\.timeout_s: Input should be greater"):
        parse_protocol(text, "some/dir/p.yaml")


def test_several_errors_report_the_earliest_line_and_count_the_rest() -> None:
    text = _exp2_text().replace("seed: 20130502", "seed: -1").replace("  timeout_s: 10.0", "  timeout_s: -1.0")
    with pytest.raises(UserError, match=r"p\.yaml:\d+: seed: .*\(and 1 more problem\)$"):
        parse_protocol(text, "p.yaml")


def test_constraints_file_relative_to_protocol(tmp_path: Path) -> None:
    text = _exp2_text().replace(
        "constraints: {force_N: 12.5, velocity_mps: 0.6, acceleration_mps2: 0.3}", "constraints_file: lim/c.json"
    )
    (tmp_path / "lim").mkdir()
    doc = {
        "format": "phri-constraints/1",
        "force_N": 10.0,
        "velocity_mps": 0.5,
        "acceleration_mps2": 0.2,
        "rule": {},
        "per_condition": [],
        "provenance": {"sessions": [], "software_version": "0.1.0", "created": "2024-01-01", "pilot": False},
    }
    (tmp_path / "lim" / "c.json").write_text(json.dumps(doc), encoding="utf-8")
    (tmp_path / "p.yaml").write_text(text, encoding="utf-8")
    p = load_protocol(tmp_path / "p.yaml")
    assert isinstance(p, TargetsProtocol)
    assert [p.peak_force_N(c.id) for c in p.conditions] == [5.0, 10.0, 20.0, 250.0]
    assert p.constraints_source["file"] == str((tmp_path / "lim" / "c.json").resolve())
    assert len(p.constraints_source["sha256"]) == 64


def test_constraints_file_with_wrong_format_names_both_files(tmp_path: Path) -> None:
    text = _exp2_text().replace(
        "constraints: {force_N: 12.5, velocity_mps: 0.6, acceleration_mps2: 0.3}", "constraints_file: c.json"
    )
    (tmp_path / "c.json").write_text('{"format": "something-else/1"}\n', encoding="utf-8")
    (tmp_path / "p.yaml").write_text(text, encoding="utf-8")
    with pytest.raises(UserError) as exc:
        load_protocol(tmp_path / "p.yaml")
    msg = str(exc.value)
    assert msg.startswith(f"{tmp_path / 'p.yaml'}:") and ": constraints_file: " in msg and "c.json" in msg


def test_condition_override_blocks_replace_defaults() -> None:
    text = _exp2_text().replace(
        '  - {id: d, label: "very high", force_N: 250}',
        '  - {id: d, label: "very high", force_N: 250, break_s: 5, targets: {n_targets: 4, timeout_s: 3}}',
    )
    p = parse_protocol(text, "p.yaml")
    assert isinstance(p, TargetsProtocol)
    assert p.targets_for("d").n_targets == 4 and p.targets_for("a").n_targets == 8
    assert p.break_s("d") == 5 and p.break_s("a") == 60


def test_yamlpos_follows_merge_keys_and_skips_union_tags() -> None:
    text = "base: &b\n  x: 1\n  y: 2\nitem:\n  <<: *b\n  z: 3\nlist:\n  - a\n  - b\n"
    assert line_of(text, ("item", "z")) == 6
    assert line_of(text, ("item", "y")) == 3  # inherited from the anchor
    assert line_of(text, ("list", 1)) == 9
    assert line_of(text, ("item", "missing")) == 4  # parent line
    assert format_loc(("conditions", 2, "function-after[x]", "force_N")) == "conditions[2].force_N"


def test_instruments_still_report_lines(tmp_path: Path) -> None:
    from experiment.protocol.instruments import load_instrument

    src = (ROOT / "questionnaires" / "godspeed_v.yaml").read_text(encoding="utf-8")
    bad = tmp_path / "g.yaml"
    bad.write_text(src.replace("{id: agitated_calm,", "{id: Agitated,"), encoding="utf-8")
    line = next(i for i, ln in enumerate(bad.read_text().splitlines(), 1) if "Agitated," in ln)
    with pytest.raises(UserError, match=rf"g\.yaml:{line}: items\[1\]\.id:"):
        load_instrument(bad)


def test_cli_check_prints_the_run_sheet(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["check", str(PROTOCOLS / "exp2.yaml"), "--participant", "P02"]) == 0
    out = capsys.readouterr().out
    assert "order      b c a d  (latin_square)" in out  # Williams row 2
    assert out.count("first target") == 4 and "peak force 250 N" in out
    assert cli_main(["check", str(PROTOCOLS / "exp1.yaml"), "--participant", "P02", "--json"]) == 0
    sheet = json.loads(capsys.readouterr().out)
    assert sheet["order"] == ["1", "2", "3"] and all(r["n_pulses"] == 16 for r in sheet["rows"])
    assert cli_main(["check", str(PROTOCOLS / "exp1_pilot.yaml")]) == 0
    assert "[PILOT]" in capsys.readouterr().out


def test_cli_check_rejects_bad_participant(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["check", str(PROTOCOLS / "exp2.yaml"), "--participant", "P07/../x"]) == 2
    err = capsys.readouterr().err
    assert "'P07/../x'" in err and len(err.strip().splitlines()) == 1
