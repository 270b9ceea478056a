"""Ratings CSV validation, the session-tree loader (pilot refusal, incomplete participants) and phri analyze."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.exp2 import analyze_study
from analysis.load import load_sessions, read_ratings_csv
from experiment.cli import main
from experiment.errors import UserError
from experiment.storage.session import EVENT_COLUMNS
from tests.paths import FIXTURE_CSV, needs_shared
from tests.study_trees import exp2_tree_from_csv

pytestmark = needs_shared

LINES = FIXTURE_CSV.read_text().splitlines() if FIXTURE_CSV.exists() else []


def _csv(tmp_path: Path, lines: list[str]) -> Path:
    p = tmp_path / "ratings.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def _edit(line_no: int, column: str, value: str) -> list[str]:
    """The fixture with one cell changed (line numbers as in the file, 1 = header)."""
    header = LINES[0].split(",")
    out = list(LINES)
    cells = out[line_no - 1].split(",")
    cells[header.index(column)] = value
    out[line_no - 1] = ",".join(cells)
    return out


@pytest.mark.parametrize(
    ("line", "column", "value", "match"),
    [
        (3, "anxious_relaxed", "7", r":3: anxious_relaxed: 7 is not a valid answer"),
        (4, "comfort", "-150", r":4: comfort: -150 is not a valid answer"),
        (5, "agitated_calm", "x", r":5: agitated_calm: 'x' is not a number"),
        (6, "condition", "e", r":6: condition: 'e' is not one of a, b, c, d"),
        (2, "force_N", "12.5", r":2: force_N: 12.5 does not match condition a"),
        (2, "participant", "07", r":2: participant: '07' is not a participant id"),
        (2, "position", "3", r":2: position: condition a is at position 1"),
        (2, "sequence", "abcc", r":2: sequence: 'abcc' is not a permutation"),
        (2, "quiescent_surprised", "2.5", r":2: quiescent_surprised: 2.5 is not a valid answer"),
    ],
)
def test_bad_cells_name_file_line_column(tmp_path: Path, line: int, column: str, value: str, match: str) -> None:
    p = _csv(tmp_path, _edit(line, column, value))
    with pytest.raises(UserError, match=match) as exc:
        read_ratings_csv(p)
    assert str(exc.value).startswith(f"{p}:{line}: {column}:")


def test_wrong_columns(tmp_path: Path) -> None:
    lines = [LINES[0].replace("comfort", "comfrot")] + LINES[1:]
    with pytest.raises(UserError, match=r":1: header: missing column\(s\) comfort; unknown column\(s\) comfrot"):
        read_ratings_csv(_csv(tmp_path, lines))
    with pytest.raises(UserError, match=r":3: expected 9 fields, got 8"):
        read_ratings_csv(_csv(tmp_path, [LINES[0], LINES[1], LINES[2].rsplit(",", 1)[0]]))


def test_duplicated_cell_is_an_error(tmp_path: Path) -> None:
    p = _csv(tmp_path, LINES + [LINES[3]])
    with pytest.raises(
        UserError, match=rf"{p}:66: condition: duplicated cell participant P01 x condition c \(first at line 4\)"
    ):
        read_ratings_csv(p)


def test_unsorted_rows_and_missing_row(tmp_path: Path) -> None:
    rows = LINES[1:]
    rng = np.random.default_rng(3)
    shuffled = [LINES[0]] + [rows[i] for i in rng.permutation(len(rows))]
    a = read_ratings_csv(FIXTURE_CSV).ratings
    b = read_ratings_csv(_csv(tmp_path, shuffled)).ratings
    pd.testing.assert_frame_equal(a, b)
    dropped = [ln for ln in LINES if not ln.startswith("P03,b,")]
    st = read_ratings_csv(_csv(tmp_path, dropped))
    inc = st.incomplete.set_index("participant")
    assert inc.loc["P03", "missing"] == "b: all"
    assert inc.loc["P05", "missing"] == "d: comfort"
    assert inc.loc["P09", "missing"] == "a: comfort; c: comfort"
    om = analyze_study(st)["omnibus"].set_index("measure")
    assert om.loc["anxious_relaxed", "n"] == 15 and om.loc["comfort", "n"] == 13


@pytest.mark.slow
def test_session_tree_gives_the_csv_results(tmp_path: Path) -> None:
    tree = exp2_tree_from_csv(tmp_path / "data")
    st = load_sessions(tree)
    assert len(st.sessions) == 16 and st.condition_ids == ["a", "b", "c", "d"]
    assert list(st.incomplete["participant"]) == ["P05", "P09"]
    ref = analyze_study(read_ratings_csv(FIXTURE_CSV))
    got = analyze_study(st)
    for key in ("omnibus", "table2", "descriptives", "alpha"):
        pd.testing.assert_frame_equal(got[key], ref[key], check_exact=False, rtol=1e-12)
    pos = st.ratings.set_index(["participant", "condition"])["position"]
    assert pos.loc[("P01", "d")] == 3  # sequence abdc


def test_pilot_refused_unless_included(tmp_path: Path) -> None:
    tree = exp2_tree_from_csv(tmp_path / "pilot", pilot=True)
    with pytest.raises(UserError, match=r"dataset_description.json: PhriTree.pilot: .*--include-pilot"):
        load_sessions(tree)
    assert load_sessions(tree, include_pilot=True).pilot
    (tree / "dataset_description.json").unlink()  # still refused: session.json says pilot
    with pytest.raises(UserError, match=r"session.json: pilot"):
        load_sessions(tree)


def test_tree_errors(tmp_path: Path) -> None:
    tree = exp2_tree_from_csv(tmp_path / "data")
    tsv = tree / "sub-P02" / "ses-exp2" / "beh" / "sub-P02_ses-exp2_task-exp2_run-01_beh.tsv"
    lines = tsv.read_text().splitlines()
    tsv.write_text("\n".join(lines + [lines[1]]) + "\n")
    with pytest.raises(UserError, match=rf"{tsv}:3: expected a header and one row, got 3 lines"):
        load_sessions(tree)
    cells = lines[1].split("\t")
    cells[0] = "q"  # the condition column
    tsv.write_text("\n".join([lines[0], "\t".join(cells)]) + "\n")
    with pytest.raises(UserError, match=rf"{tsv}:2: condition: 'q', session.json says"):
        load_sessions(tree)
    tsv.write_text(lines[0].replace("comfort\t", "comfy\t") + "\n" + lines[1] + "\n")
    with pytest.raises(UserError, match=rf"{tsv}:1: comfy: not an item of"):
        load_sessions(tree)
    tsv.unlink()
    with pytest.raises(UserError, match=rf"{tsv}: missing \(a completed condition without its BIDS files"):
        load_sessions(tree)
    with pytest.raises(UserError, match="no sourcedata/sub-"):
        load_sessions(tmp_path / "data", experiment="exp1")


def test_a_session_folder_without_session_json_is_never_dropped_silently(tmp_path: Path) -> None:
    tree = exp2_tree_from_csv(tmp_path / "data")
    n = load_sessions(tree).ratings["participant"].nunique()
    left = tree / "sourcedata" / "sub-P99" / "ses-exp2"  # a start killed before anything ran: lock and header-only TSVs
    left.mkdir(parents=True)
    (left / ".lock").write_bytes(b"")
    (left / "events.tsv").write_text("\t".join(EVENT_COLUMNS) + "\n")
    assert load_sessions(tree).ratings["participant"].nunique() == n  # nothing ran there: skipped
    sj = tree / "sourcedata" / "sub-P02" / "ses-exp2" / "session.json"
    before = sj.read_bytes()
    sj.unlink()  # a participant's recorded session that lost its session.json
    with pytest.raises(UserError, match=rf"{sj}: missing, but the folder holds recorded files; left untouched"):
        load_sessions(tree)
    assert not sj.exists() and before


def test_aborted_session_listed_and_used_where_complete(tmp_path: Path) -> None:
    tree = exp2_tree_from_csv(tmp_path / "data")
    sj = tree / "sourcedata" / "sub-P16" / "ses-exp2" / "session.json"
    sj.write_text(sj.read_text().replace('"status": "completed",\n  "order"', '"status": "aborted",\n  "order"'))
    st = load_sessions(tree)
    assert st.incomplete.set_index("participant").loc["P16", "status"] == "aborted"


@pytest.mark.slow
def test_cli_analyze(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    assert main(["analyze", "--ratings", str(FIXTURE_CSV), "--out", str(out)]) == 0
    text = capsys.readouterr()
    assert "Comfort F(1,13)" in text.out and "F(3,39) = 28.11" in text.out
    assert "P09 [completed]: missing a: comfort; c: comfort" in text.err
    for name in ("table2.csv", "omnibus.csv", "descriptives.csv", "alpha.csv", "table2.md", "table2.tex"):
        assert (out / name).stat().st_size > 0
    for name in ("fig9.png", "fig9.pdf"):
        assert (out / name).stat().st_size > 1000
    t2 = pd.read_csv(out / "table2.csv")
    assert list(t2.columns) == ["measure", "contrast", "n", "df1", "df2", "F", "p", "p_holm"]
    assert len(t2) == 30
    om = pd.read_csv(out / "omnibus.csv")
    assert list(om.columns) == "measure n df1 df2 F p np2 ges mauchly_W mauchly_p eps_gg p_gg eps_hf p_hf".split()
    md = (out / "table2.md").read_text()
    assert "labelling error" in md and "Comfort F(1,13)" in md
    assert r"\textit{n.s.}" in (out / "table2.tex").read_text()
    # never overwrites; a bad file is one line on stderr and exit 2
    assert main(["analyze", "--ratings", str(FIXTURE_CSV), "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    bad = _csv(tmp_path, LINES + [LINES[3]])
    assert main(["analyze", "--ratings", str(bad), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"phri analyze: error: {bad}:66: condition:")


@pytest.mark.slow
def test_bench_analysis_times_a_16_participant_tree_against_its_io_baseline(tmp_path: Path, capsys) -> None:
    # the figure (issue 5: < 5 s) comes from the benchmark, not from a timed test: here only that it runs the
    # whole analysis of the tree and prints the median beside its same-run baseline
    tree = exp2_tree_from_csv(tmp_path / "data")
    assert main(["bench", "analysis", str(tree), "--repeat", "2"]) == 0
    out = capsys.readouterr().out
    assert out.count("  repeat ") == 2
    m = re.search(r"analysis of a 16-participant tree .*: median ([0-9.]+) s, first ([0-9.]+) s \(target < 5 s: ", out)
    assert m and float(m[1]) > 0 and "x the I/O floor" in out, out
    assert main(["bench", "analysis", str(tmp_path / "nope")]) == 2
    assert "no such study tree" in capsys.readouterr().err
