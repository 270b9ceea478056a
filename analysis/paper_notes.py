"""What the paper's printed Table II and text imply, computed: ``python -m analysis.paper_notes``.

Input: the F values, df and p labels as printed in the paper's Table II (transcribed below, checked against the
paper text by the tests when ``shared/paper`` is present) and the shared synthetic fixture. Output: Markdown.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from analysis.exp2 import analyze_study
from analysis.load import read_ratings_csv
from analysis.tables import format_F, format_p

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
FIXTURE = SHARED / "data" / "exp2_synth_seed101.csv"
CONTRASTS = ["a-b", "a-c", "a-d", "b-c", "b-d", "c-d"]
MEASURES = ["anxious_relaxed", "agitated_calm", "quiescent_surprised", "perceived_safety", "comfort"]
LABELS = ["Anxious-Relaxed", "Agitated-Calm", "Quiescent-Surprised", "Perceived Safety", "Comfort"]
#: Column headers as printed: (df1, df2).
PRINTED_DF = {"anxious_relaxed": (1, 15), "agitated_calm": (1, 15), "quiescent_surprised": (1, 15)}
PRINTED_DF |= {"perceived_safety": (3, 45), "comfort": (3, 39)}
#: Table II as printed: per contrast, (F, p label) for the five measures.
PRINTED = {
    "a-b": [(2.93, "n.s."), (0.041, "n.s."), (1.22, "n.s."), (0.12, "n.s."), (3.09, "n.s.")],
    "a-c": [(12.45, "< 0.01"), (0.63, "n.s."), (0.11, "n.s."), (2.77, "n.s."), (30.43, "< 0.001")],
    "a-d": [(11.80, "< 0.01"), (8.23, "< 0.05"), (5.42, "< 0.05"), (10.48, "< 0.01"), (33.44, "< 0.001")],
    "b-c": [(2.14, "n.s."), (0.79, "n.s."), (3.00, "n.s."), (2.99, "n.s."), (15.34, "< 0.01")],
    "b-d": [(1.90, "n.s."), (7.06, "< 0.05"), (7.74, "< 0.05"), (8.79, "= 0.01"), (26.85, "< 0.001")],
    "c-d": [(0.28, "n.s."), (4.09, "= 0.06"), (3.56, "= 0.08"), (5.00, "< 0.05"), (6.90, "< 0.05")],
}
#: Omnibus results quoted in the text (Sec. V.C.3): comfort and perceived safety.
TEXT_OMNIBUS = {"comfort": (3, 45, 5.88, "p < .01"), "perceived_safety": (3, 45, 5.88, "p < .01")}
#: Condition means given in the text (Sec. V.C.3); perceived safety gives none for (d).
TEXT_MEANS = {"comfort": (27.00, -0.64, -56.43, -80.07), "perceived_safety": (3.46, 3.38, 3.00)}
CONDITIONS = ("a", "b", "c", "d")


def pooled_error(means: dict[str, float], n: int, F: dict[str, float]) -> float:
    """The error mean square of a one-way RM-ANOVA implied by paired contrasts: each contrast x-y with
    F(1, n-1) = n (m_x - m_y)^2 / s^2 gives the variance of the differences s^2 = n D^2 / F; under sphericity
    s^2 = 2 MS_error, so MS_error is estimated as the mean of n D^2 / (2 F) over the contrasts."""
    return float(np.mean([n * (means[c[0]] - means[c[2]]) ** 2 / (2.0 * F[c]) for c in F]))


def implied_omnibus_F(means: dict[str, float], n: int, F: dict[str, float]) -> float:
    """Omnibus F(k-1, (k-1)(n-1)) = [n sum_j (m_j - m)^2 / (k-1)] / MS_error with MS_error from
    :func:`pooled_error`."""
    m = np.array([means[c] for c in CONDITIONS])
    ms_cond = n * float(((m - m.mean()) ** 2).sum()) / (len(m) - 1)
    return ms_cond / pooled_error(means, n, F)


def printed_F(measure: str) -> dict[str, float]:
    """The printed contrast F values of ``measure`` by contrast."""
    i = MEASURES.index(measure)
    return {c: PRINTED[c][i][0] for c in CONTRASTS}


def implied_mean_d() -> float:
    """The perceived-safety mean of (d) for which :func:`implied_omnibus_F` equals the text's F(3,45) = 5.88,
    given the text's means of (a)-(c) and the printed contrasts (n = 16)."""
    from scipy.optimize import brentq

    F = printed_F("perceived_safety")
    a, b, c = TEXT_MEANS["perceived_safety"]
    target = TEXT_OMNIBUS["perceived_safety"][2]

    def gap(d: float) -> float:
        return implied_omnibus_F({"a": a, "b": b, "c": c, "d": d}, 16, F) - target

    return float(brentq(gap, 1.0, c - 1e-6))


def printed_table() -> pd.DataFrame:
    """The printed Table II as a tidy frame, with the p implied by F(1, n-1) (n from the header's df2)."""
    rows = []
    for m_i, m in enumerate(MEASURES):
        df1, df2 = PRINTED_DF[m]
        n = df2 // df1 + 1  # df2 = df1 (n - 1) for a one-way RM-ANOVA
        p_raw = []
        for c in CONTRASTS:
            F, label = PRINTED[c][m_i]
            p_raw.append(float(stats.f.sf(F, 1, n - 1)))
            rows.append({"measure": m, "contrast": c, "header_df": f"F({df1},{df2})", "n": n, "F": F, "label": label})
        holm = _holm(np.array(p_raw))
        for r, p, ph in zip(rows[-6:], p_raw, holm, strict=True):
            pb = min(1.0, 6 * p)
            r.update(p=p, p_holm=ph, p_bonf=pb, label_from_p=format_p(p), label_holm=format_p(ph))
    return pd.DataFrame(rows)


def _holm(p: np.ndarray) -> np.ndarray:
    order = np.argsort(p)
    adj = np.minimum(1.0, np.maximum.accumulate((len(p) - np.arange(len(p))) * p[order]))
    out = np.empty_like(adj)
    out[order] = adj
    return out


def notes() -> str:
    """The Markdown of docs/table2-notes.md."""
    pt = printed_table()
    out = [
        "# Table II of the paper: what the printed numbers imply",
        "",
        "Generated by `python -m analysis.paper_notes` (do not edit by hand). Inputs: Table II and the text of",
        "Sec. V.C.3 as printed, and the shared fixture `shared/data/exp2_synth_seed101.csv`.",
        "",
        "## 1. The df reveal n",
        "",
        "In a one-way repeated-measures design with k = 4 conditions, the omnibus error df is (k - 1)(n - 1) and",
        "a planned paired contrast has df (1, n - 1). The printed headers therefore give:",
        "",
        "| Column | printed header | implied n |",
        "|---|---|---|",
    ]
    for m, lab in zip(MEASURES, LABELS, strict=True):
        df1, df2 = PRINTED_DF[m]
        out.append(f"| {lab} | F({df1},{df2}) | {df2 // df1 + 1} |")
    out += [
        "",
        "So the three item columns and perceived safety used all 16 participants, and comfort only 14: two",
        "participants' comfort ratings were missing (listwise deletion within the measure). The F(3,45) and F(3,39)",
        "headers over the Perceived Safety and Comfort contrast columns are the omnibus df: a labelling error,",
        "since each contrast is F(1, n-1) (F(1,15) and F(1,13)). Our tables print the correct df and a footnote.",
        "",
        "## 2. The comfort omnibus F in the text is the perceived-safety one",
        "",
        "The text reports, for comfort, F(3, 45) = 5.88, p < .01, and for perceived safety F(3,45) = 5.88,",
        "p < .01: the same numbers. Comfort has n = 14 (Table II's own header says 39 = 3 x 13), so its omnibus",
        "F must carry df (3, 39), not (3, 45); the comfort sentence repeats the perceived-safety result. With",
        "comfort contrasts as large as those printed (F(1,13) from 6.90 to 33.44 for the three contrasts against",
        "(d)), an omnibus F of 5.88 for comfort would also be surprisingly small.",
        "",
    ]
    cm = dict(zip(CONDITIONS, TEXT_MEANS["comfort"], strict=True))
    f_c = implied_omnibus_F(cm, 14, printed_F("comfort"))
    d_ps = implied_mean_d()
    ps = dict(zip(CONDITIONS, (*TEXT_MEANS["perceived_safety"], d_ps), strict=True))
    ms_ps = pooled_error(ps, 16, printed_F("perceived_safety"))
    out += [
        "What the printed contrasts imply instead. Each contrast x-y with F(1, n-1) = n D^2 / s^2 gives the",
        "variance of its differences, s^2 = n D^2 / F (D the difference of the text's means); under sphericity",
        "s^2 = 2 MS_error, so the mean of n D^2 / (2 F) over the six contrasts estimates the omnibus error term, and",
        "F(3, 3(n-1)) = [n sum_j (m_j - m)^2 / 3] / MS_error:",
        "",
        f"- **comfort** (means 27.00, -0.64, -56.43, -80.07; n = 14): MS_error = "
        f"{pooled_error(cm, 14, printed_F('comfort')):.0f},",
        f"  implied omnibus **F(3,39) = {f_c:.1f}** (p = {stats.f.sf(f_c, 3, 39):.1e}), not 5.88;",
        "- **perceived safety**: the text gives no mean for (d); with the same estimate, the (d) mean for which",
        f"  the omnibus F is the text's 5.88 is **{d_ps:.2f}** (MS_error {ms_ps:.3f}), below the scale midpoint 3, as",
        '  the text says ("significantly lower perceived safety compared to all the others").',
        "",
    ]
    res = analyze_study(read_ratings_csv(FIXTURE)) if FIXTURE.exists() else None
    if res is not None:
        out += ["On the shared fixture the pipeline gives:", ""]
        om = res["omnibus"].set_index("measure")
        out += ["| Measure | n | omnibus |", "|---|---|---|"]
        for m, lab in zip(MEASURES, LABELS, strict=True):
            r = om.loc[m]
            out.append(
                f"| {lab} | {int(r['n'])} | F({int(r['df1'])},{int(r['df2'])}) = {r['F']:.2f}, p = {r['p']:.3g} |"
            )
        out += ["", "(fixture: synthetic data, so only the structure, not the values, is comparable to the paper.)", ""]
    out += [
        "## 3. The printed p labels against the printed F, and what Holm and Bonferroni change",
        "",
        "p recomputed from each printed F with df (1, n - 1), n from the header; Holm over the six contrasts of",
        "each measure. `label` is as printed; `from F` is the paper's notation for the recomputed p.",
        "",
        "| Measure | Contrast | F printed | n | p from F | label | from F | p Holm | Holm label |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in pt.itertuples():
        lab = LABELS[MEASURES.index(r.measure)]
        out.append(
            f"| {lab} | ({r.contrast.replace('-', ')-(')}) | {format_F(r.F)} | {r.n} | {r.p:.4f} | {r.label} | "
            f"{r.label_from_p} | {r.p_holm:.4f} | {r.label_holm} |"
        )
    mismatch = pt[pt["label"] != pt["label_from_p"]]
    sig = pt["p"] < 0.05
    lost = pt[sig & (pt["p_holm"] >= 0.05)]
    out += ["", f"Printed labels that differ from the p implied by the printed F ({len(mismatch)}):", ""]
    out += [
        f"- {LABELS[MEASURES.index(r.measure)]} ({r.contrast}): printed {r.label}, F = {format_F(r.F)} gives "
        f"p = {r.p:.4f} ({r.label_from_p})"
        for r in mismatch.itertuples()
    ] or ["- none"]
    out += [
        "",
        f"Under Holm, {int(sig.sum())} of the 30 printed contrasts are significant uncorrected and "
        f"{int((pt['p_holm'] < 0.05).sum())} remain so; these lose significance:",
        "",
    ]
    out += [
        f"- {LABELS[MEASURES.index(r.measure)]} ({r.contrast}): p = {r.p:.4f} -> Holm {r.p_holm:.4f}"
        for r in lost.itertuples()
    ] or ["- none"]
    lost_b = pt[sig & (pt["p_bonf"] >= 0.05)]
    out += [
        "",
        f"Under Bonferroni (p x 6 within each measure), {int((pt['p_bonf'] < 0.05).sum())} remain significant; "
        "these lose significance:",
        "",
    ]
    out += [
        f"- {LABELS[MEASURES.index(r.measure)]} ({r.contrast}): p = {r.p:.4f} -> Bonferroni {r.p_bonf:.4f}"
        + ("" if r.p_holm >= 0.05 else " (Holm keeps it)")
        for r in lost_b.itertuples()
    ] or ["- none"]
    if res is not None:
        t2 = res["table2"]
        fl = t2[(t2["p"] < 0.05) & (t2["p_holm"] >= 0.05)]
        out += [
            "",
            f"On the fixture, {int((t2['p'] < 0.05).sum())} contrasts are significant uncorrected and "
            f"{int((t2['p_holm'] < 0.05).sum())} after Holm; lost: "
            + ", ".join(f"{LABELS[MEASURES.index(r.measure)]} ({r.contrast})" for r in fl.itertuples())
            + ".",
        ]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    sys.stdout.write(notes())
