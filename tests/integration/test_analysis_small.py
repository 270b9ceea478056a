"""`phri analyze` / `phri identify` as a lab uses them on small, pilot and mixed trees (issue 14): descriptives and
Fig. 9 always, the RM-ANOVA per measure that has enough complete participants, PILOT marks, simulated sessions
left out unless asked, the methods paragraph, paper-ready figures (rounded ticks, n, caption, Type 42 fonts) and
ratings files that concatenate with their dtypes."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from analysis.figures import cond_ticks
from analysis.load import load_sessions
from analysis.methods import methods_paragraph
from experiment.cli import main
from experiment.errors import UserError
from experiment.storage.session import RATING_COLUMNS, RATING_DTYPES, ratings_frame
from tests.study_trees import EXP2_CONDITIONS, write_dataset, write_session

GODSPEED = ("anxious_relaxed", "agitated_calm", "quiescent_surprised")


def _ratings(k: int, skip: tuple[str, str] | None = None) -> list[tuple[str, str, str, str]]:
    rows = []
    for j, c in enumerate("abcd"):
        for i, item in enumerate(GODSPEED):
            v = "" if skip == (c, item) else str(1 + (i + j * k + (j * j + k) % 3) % 5)
            rows.append((c, "godspeed_v", item, v))
        rows.append((c, "comfort_continuum", "comfort", str(60 - 30 * j + 7 * k + (j * k * 13) % 11)))
    return rows


def _tree(root: Path, n: int, pilot: bool, skip_first: tuple[str, str] | None = None, kinds=None) -> Path:  # noqa: ANN001
    write_dataset(root, pilot)
    lines = ["participant_id\tpilot\tcreated\tkind\tage\tsex\thandedness"]
    for k in range(n):
        pid = f"P{k + 1:02d}"
        d = write_session(root, pid, "exp2", EXP2_CONDITIONS, list("abcd"), _ratings(k, skip_first if k == 0 else None),
                          pilot=pilot)  # fmt: skip
        kind = (kinds or {}).get(pid)
        if kind is not None:
            meta = json.loads((d / "session.json").read_text())
            meta["participant_kind"] = kind
            (d / "session.json").write_text(json.dumps(meta))
        lines.append(
            f"{pid}\t{int(pilot)}\t2026\t{kind or 'person'}\t{20 + 2 * k}\t{'female' if k % 2 else 'male'}\tright"
        )
    (root / "participants.tsv").write_text("\n".join(lines) + "\n")
    return root


@pytest.mark.slow
def test_three_participant_pilot_writes_descriptives_and_fig9_and_names_what_needs_more(tmp_path, capsys) -> None:
    tree = _tree(tmp_path / "pilot", 3, pilot=True)
    out = tmp_path / "out"
    assert main(["analyze", str(tree), "--include-pilot", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    desc = pd.read_csv(out / "descriptives.csv")
    assert set(desc["measure"]) == {*GODSPEED, "perceived_safety", "comfort"} and (desc["n"] == 3).all()
    assert desc["pilot"].all()  # every CSV from a pilot tree says so
    assert (out / "fig9.png").stat().st_size > 0 and (out / "fig9.pdf").stat().st_size > 0
    assert "not tested" in text and "Comfort: n = 3 complete" in text and "the RM-ANOVA needs >= 4" in text
    assert (out / "table2.md").read_text().startswith("**PILOT DATA")
    assert "3 participants took part in Experiment 2 (sex: 1 female, 2 male; handedness: 3 right)" in text
    assert "aged M = 22.0 years (range 20-24)" in text


@pytest.mark.slow
def test_four_participants_one_skipped_item_tests_comfort_and_names_godspeed(tmp_path, capsys) -> None:
    tree = _tree(tmp_path / "pilot", 4, pilot=True, skip_first=("b", "agitated_calm"))
    out = tmp_path / "out"
    assert main(["analyze", str(tree), "--include-pilot", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    omni = pd.read_csv(out / "omnibus.csv")
    assert "comfort" in set(omni["measure"]) and "agitated_calm" not in set(omni["measure"])
    assert "Agitated-Calm: n = 3 complete" in text and "Table II" in text


def test_simulated_sessions_are_left_out_unless_asked(tmp_path, capsys) -> None:
    tree = _tree(tmp_path / "data", 5, pilot=False, kinds={"P02": "simulated_handle", "P05": "simulated_answers"})
    study = load_sessions(tree)
    assert sorted(study.ratings["participant"].unique()) == ["P01", "P03", "P04"]
    assert study.excluded == [("P02", "simulated_handle"), ("P05", "simulated_answers")]
    assert len(load_sessions(tree, include_simulated=True).ratings["participant"].unique()) == 5
    assert main(["analyze", str(tree), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "left out, simulated (2): P02 (simulated_handle), P05 (simulated_answers)" in err
    only = _tree(tmp_path / "sim", 1, pilot=False, kinds={"P01": "simulated"})
    with pytest.raises(UserError, match="only simulated sessions"):
        load_sessions(only)


def test_methods_paragraph_counts_what_was_given(tmp_path) -> None:
    (tmp_path / "participants.tsv").write_text(
        "participant_id\tpilot\tcreated\tkind\tage\tsex\thandedness\n"
        "P01\t0\tx\tperson\t23\tfemale\tright\nsub-P02\t0\tx\tperson\t\t\tleft\nP03\t0\tx\tperson\t31\tmale\t\n"
    )
    text = methods_paragraph(tmp_path, ["P01", "P02", "P03"], "Experiment 1")
    assert text == (
        "3 participants took part in Experiment 1 (sex: 1 female, 1 male, 1 not given; handedness: 1 left, 1 right, "
        "1 not given), aged M = 27.0 years (range 23-31; 1 did not give their age)."
    )


@pytest.mark.slow
def test_figures_round_ticks_state_n_and_embed_type42_fonts(tmp_path) -> None:
    assert cond_ticks([{"id": "a", "force_N": 2.60116}, {"id": "d", "force_N": 250}]) == ["(a)\n2.6 N", "(d)\n250 N"]
    tree = _tree(tmp_path / "pilot", 4, pilot=True)
    assert main(["analyze", str(tree), "--include-pilot", "--out", str(tmp_path / "o")]) == 0
    pdf = (tmp_path / "o" / "fig9.pdf").read_bytes()
    assert b"/Type3" not in pdf and b"/CIDFontType2" in pdf  # Type 42: TrueType outlines (CIDFontType2), no Type 3
    import matplotlib

    assert matplotlib.rcParams["pdf.fonttype"] == 42


def test_header_only_ratings_tsv_keeps_dtypes_in_a_concat(tmp_path) -> None:
    full, empty = tmp_path / "a.tsv", tmp_path / "b.tsv"
    header = "\t".join(RATING_COLUMNS) + "\n"
    full.write_text(header + "P01\texp2\t1\ta\t1\tgodspeed_v\tagitated_calm\t2\t{}\t1.25\t0\n"
                    "P01\texp2\t1\ta\t1\tgodspeed_v\tanxious_relaxed\t\t{}\t\t0\n")  # fmt: skip
    empty.write_text(header)
    df = pd.concat([ratings_frame(full), ratings_frame(empty)], ignore_index=True)
    assert {c: str(t) for c, t in df.dtypes.items()} == RATING_DTYPES
    assert df["value"].tolist()[0] == 2.0 and pd.isna(df["value"].tolist()[1])
