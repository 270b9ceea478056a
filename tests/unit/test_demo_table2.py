"""`phri demo`'s comparison of the paper's Table II with ours (analysis.cmd_demo.compare_table2)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from analysis.cmd_demo import compare_table2
from analysis.paper_notes import CONTRASTS, MEASURES, PRINTED


def test_the_paper_against_itself_agrees_everywhere_but_the_one_misprinted_label(tmp_path: Path) -> None:
    # a table2.csv whose F are the paper's own, with the p they imply under F(1, n-1)
    from scipy import stats

    rows = []
    for i, m in enumerate(MEASURES):
        n = 14 if m == "comfort" else 16
        for c in CONTRASTS:
            F = PRINTED[c][i][0]
            rows.append({"measure": m, "contrast": c, "n": n, "df1": 1, "df2": n - 1, "F": F,
                         "p": float(stats.f.sf(F, 1, n - 1)), "p_holm": 1.0})  # fmt: skip
    path = tmp_path / "table2.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    text = compare_table2(path)
    assert "significance (p < 0.05 or not) agrees in 30 of 30 cells; identical p label in 29 of 30" in text
    assert "F(1,13) 33.44" in text and "F(3,39) 33.44" in text  # ours with the corrected df beside the paper's


def test_disagreement_is_counted(tmp_path: Path) -> None:
    rows = [{"measure": "comfort", "contrast": "a-b", "n": 14, "df1": 1, "df2": 13, "F": 20.0, "p": 0.0006,
             "p_holm": 0.001}]  # fmt: skip
    path = tmp_path / "table2.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    text = compare_table2(path)
    assert "DIFFER" in text and "agrees in 0 of 1 cells" in text
