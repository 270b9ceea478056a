"""Table II / omnibus numbers on the shared fixture vs an independent computation (statsmodels AnovaRM, scipy
ttest_rel, a numpy Mauchly/GG/HF, statsmodels Holm) to 1e-6, and vs the printed expected values."""

from __future__ import annotations

import re
from itertools import combinations

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from statsmodels.stats.anova import AnovaRM
from statsmodels.stats.multitest import multipletests

from analysis.exp2 import analyze_study
from analysis.load import read_ratings_csv
from analysis.rm_anova import planned_comparisons, rm_anova
from analysis.tables import format_F, format_p
from experiment.errors import UserError
from tests.paths import EXPECTED_MD, FIXTURE_CSV, needs_shared

pytestmark = needs_shared

MEASURES = ["anxious_relaxed", "agitated_calm", "quiescent_surprised", "perceived_safety", "comfort"]
LABELS = ["Anxious-Relaxed", "Agitated-Calm", "Quiescent-Surprised", "Perceived Safety", "Comfort"]
CONDS = ["a", "b", "c", "d"]
TOL = {"rtol": 1e-6, "atol": 1e-12}


@pytest.fixture(scope="module")
def res() -> dict:
    return analyze_study(read_ratings_csv(FIXTURE_CSV))


@pytest.fixture(scope="module")
def raw() -> pd.DataFrame:
    """The fixture read with pandas alone; perceived safety by the schema's formula (independent of scoring)."""
    df = pd.read_csv(FIXTURE_CSV)
    df["perceived_safety"] = (df["anxious_relaxed"] + df["agitated_calm"] + (6 - df["quiescent_surprised"])) / 3
    return df


def _wide(raw: pd.DataFrame, m: str) -> pd.DataFrame:
    return raw.pivot(index="participant", columns="condition", values=m)[CONDS].dropna()


def _mauchly_gg_hf(Y: np.ndarray) -> tuple[float, float, float, float]:
    """Mauchly's W and p, GG and HF epsilon from the n x k data matrix (orthonormal Helmert contrasts)."""
    n, k = Y.shape
    p = k - 1
    C = np.zeros((k, p))
    for j in range(1, k):  # Helmert contrasts, then orthonormalised
        C[:j, j - 1] = 1.0
        C[j, j - 1] = -j
    C /= np.linalg.norm(C, axis=0)
    S = np.cov(Y @ C, rowvar=False)
    W = np.linalg.det(S) / (np.trace(S) / p) ** p
    # Anderson's expansion with the second-order term, as R's stats:::mauchly.test.SSD writes it (R puts the number
    # of conditions k, not p = k - 1, in the "3 k" term); a plain chi2 tail is off by ~1e-3
    rho = 1 - (2 * p**2 + p + 2) / (6 * p * (n - 1))
    z = -(n - 1) * rho * np.log(W)
    dof = p * (p + 1) / 2 - 1
    w2 = (p + 2) * (p - 1) * (p - 2) * (2 * p**3 + 6 * p**2 + 3 * k + 2) / (288 * ((n - 1) * p * rho) ** 2)
    pr1, pr2 = stats.chi2.cdf(z, dof), stats.chi2.cdf(z, dof + 4)
    pval = 1 - (pr1 + w2 * (pr2 - pr1))
    gg = np.trace(S) ** 2 / (p * np.trace(S @ S))
    hf = min(1.0, (n * p * gg - 2) / (p * (n - 1 - p * gg)))
    return W, pval, gg, hf


def test_omnibus_matches_statsmodels_and_numpy(res: dict, raw: pd.DataFrame) -> None:
    om = res["omnibus"].set_index("measure")
    for m in MEASURES:
        w = _wide(raw, m)
        long = w.reset_index().melt(id_vars="participant", var_name="condition", value_name="y")
        table = AnovaRM(long, "y", "participant", within=["condition"]).fit().anova_table
        F, df1, df2, p = (float(table.iloc[0][c]) for c in ("F Value", "Num DF", "Den DF", "Pr > F"))
        r = om.loc[m]
        assert (r["n"], r["df1"], r["df2"]) == (len(w), df1, df2)
        np.testing.assert_allclose([r["F"], r["p"]], [F, p], **TOL)
        W, pW, gg, hf = _mauchly_gg_hf(w.to_numpy())
        np.testing.assert_allclose([r["mauchly_W"], r["mauchly_p"], r["eps_gg"], r["eps_hf"]], [W, pW, gg, hf], **TOL)
        np.testing.assert_allclose(
            [r["p_gg"], r["p_hf"]], [stats.f.sf(F, df1 * gg, df2 * gg), stats.f.sf(F, df1 * hf, df2 * hf)], **TOL
        )
        Y = w.to_numpy()
        grand = Y.mean()
        ss_cond = len(w) * ((Y.mean(axis=0) - grand) ** 2).sum()
        ss_subj = 4 * ((Y.mean(axis=1) - grand) ** 2).sum()
        ss_err = ((Y - grand) ** 2).sum() - ss_cond - ss_subj
        np.testing.assert_allclose(
            [r["np2"], r["ges"]], [ss_cond / (ss_cond + ss_err), ss_cond / (ss_cond + ss_subj + ss_err)], **TOL
        )


def test_n_and_df(res: dict) -> None:
    om = res["omnibus"].set_index("measure")
    for m in MEASURES[:4]:
        assert tuple(om.loc[m, ["n", "df1", "df2"]]) == (16, 3, 45)
    assert tuple(om.loc["comfort", ["n", "df1", "df2"]]) == (14, 3, 39)
    t2 = res["table2"]
    assert set(zip(t2["measure"], t2["df1"], t2["df2"], strict=True)) == {
        *((m, 1, 15) for m in MEASURES[:4]),
        ("comfort", 1, 13),
    }


def test_contrasts_match_scipy_and_holm(res: dict, raw: pd.DataFrame) -> None:
    t2 = res["table2"]
    for m in MEASURES:
        w = _wide(raw, m)
        sub = t2[t2["measure"] == m]
        assert list(sub["contrast"]) == ["a-b", "a-c", "a-d", "b-c", "b-d", "c-d"]
        tt = [stats.ttest_rel(w[a], w[b]) for a, b in combinations(CONDS, 2)]
        np.testing.assert_allclose(sub["F"], [t.statistic**2 for t in tt], **TOL)
        np.testing.assert_allclose(sub["p"], [t.pvalue for t in tt], **TOL)
        np.testing.assert_allclose(sub["p_holm"], multipletests([t.pvalue for t in tt], method="holm")[1], **TOL)
        assert not sub[["F", "p", "p_holm"]].isna().any().any()


def _md_tables(text: str) -> list[list[list[str]]]:
    """Markdown tables of a file as lists of rows of cells (separator rows dropped)."""
    tables, cur = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= {"-"} for c in cells):
                cur.append(cells)
        elif cur:
            tables.append(cur)
            cur = []
    if cur:
        tables.append(cur)
    return tables


def _sig(x: float, printed: str) -> str:
    """Format ``x`` with as many significant digits as ``printed`` shows."""
    mant = printed.split("e")[0].lstrip("-").replace(".", "").lstrip("0")
    return f"{x:.{len(mant)}g}"


def _dec(x: float, printed: str) -> str:
    return f"{x:.{len(printed.split('.')[1]) if '.' in printed else 0}f}"


def test_matches_printed_expected_values(res: dict) -> None:
    table2, omnibus, means = _md_tables(EXPECTED_MD.read_text())[:3]
    t2 = res["table2"].set_index(["measure", "contrast"])
    for row in table2[1:]:
        contrast = row[0].strip("()").replace(")-(", "-")
        for i, m in enumerate(MEASURES):
            F_txt, p_txt = row[1 + 2 * i], row[2 + 2 * i]
            r = t2.loc[(m, contrast)]
            assert format_F(r["F"]) == F_txt or _dec(r["F"], F_txt) == F_txt, (m, contrast)
            assert format_p(r["p"]) == p_txt, (m, contrast, r["p"])
    om = res["omnibus"].set_index("measure")
    for row in omnibus[1:]:
        m = MEASURES[LABELS.index(row[0])]
        r = om.loc[m]
        assert int(row[1]) == r["n"]
        df1, df2, F_txt = re.match(r"F\((\d+),(\d+)\) = ([\d.]+)", row[2]).groups()
        assert (int(df1), int(df2), _dec(r["F"], F_txt)) == (r["df1"], r["df2"], F_txt)
        W_txt, Wp_txt = re.match(r"([\d.]+) \(([\d.e-]+)\)", row[5]).groups()
        for val, txt in ((r["p"], row[3]), (r["p_gg"], row[7]), (r["p_hf"], row[9]), (r["mauchly_p"], Wp_txt)):
            assert _sig(val, txt) == f"{float(txt):.{len(txt.split('e')[0].replace('.', '').lstrip('0'))}g}"
        for val, txt in ((r["np2"], row[4]), (r["mauchly_W"], W_txt), (r["eps_gg"], row[6]), (r["eps_hf"], row[8])):
            assert _dec(val, txt) == txt, (m, val, txt)
    desc = res["descriptives"].set_index(["measure", "condition"])
    for row in means[1:]:
        m = MEASURES[LABELS.index(row[0])]
        for c, cell in zip(CONDS, row[1:], strict=True):
            mean_txt, sem_txt = re.match(r"(-?[\d.]+) \(SEM ([\d.]+)\)", cell).groups()
            assert _dec(desc.loc[(m, c), "mean"], mean_txt) == mean_txt
            assert _dec(desc.loc[(m, c), "sem"], sem_txt) == sem_txt
    line = next(ln for ln in EXPECTED_MD.read_text().splitlines() if ln.startswith("Cronbach"))
    printed = {k.strip(): v for k, v in re.findall(r"([a-z ]+):? ([\d.]+)", line.split(")", 1)[1])}
    al = res["alpha"].set_index(["scope", "condition"])["alpha"]
    for c in CONDS:
        assert f"{al.loc[('condition', c)]:.3f}" == printed[c]
    assert f"{al.loc[('mean', '')]:.3f}" == printed["mean"]
    assert f"{al.loc[('pooled', '')]:.3f}" == printed["pooled rows"]
    assert f"{al.loc[('participant_means', '')]:.3f}" == printed["participant means"]


def _alpha(X: np.ndarray) -> float:
    k = X.shape[1]
    return k / (k - 1) * (1 - X.var(axis=0, ddof=1).sum() / X.sum(axis=1).var(ddof=1))


def test_alpha_matches_numpy(res: dict, raw: pd.DataFrame) -> None:
    items = raw[["anxious_relaxed", "agitated_calm", "quiescent_surprised"]].copy()
    items["quiescent_surprised"] = 6 - items["quiescent_surprised"]
    al = res["alpha"].set_index(["scope", "condition"])["alpha"]
    per = [_alpha(items[raw["condition"] == c].to_numpy()) for c in CONDS]
    np.testing.assert_allclose([al.loc[("condition", c)] for c in CONDS], per, **TOL)
    np.testing.assert_allclose(al.loc[("mean", "")], np.mean(per), **TOL)
    np.testing.assert_allclose(al.loc[("pooled", "")], _alpha(items.to_numpy()), **TOL)
    pm = items.groupby(raw["participant"]).mean().to_numpy()
    np.testing.assert_allclose(al.loc[("participant_means", "")], _alpha(pm), **TOL)


# ------------------------------------------------------------------------------------------------------ traps
def test_duplicated_cell_is_an_error_not_an_average(raw: pd.DataFrame) -> None:
    d = raw[["participant", "condition", "comfort"]]
    dup = pd.concat([d, d.iloc[[0]].assign(comfort=-100)], ignore_index=True)
    with pytest.raises(UserError, match="duplicated cell"):
        rm_anova(dup, "comfort", "condition", "participant", CONDS)
    with pytest.raises(UserError, match="duplicated cell"):
        planned_comparisons(dup, "comfort", "condition", "participant", CONDS)


def test_nan_cells_are_listwise_deleted_per_measure(raw: pd.DataFrame) -> None:
    d = raw[["participant", "condition", "comfort", "anxious_relaxed"]].copy()
    d.loc[(d["participant"] == "P01") & (d["condition"] == "b"), "anxious_relaxed"] = np.nan
    ar = rm_anova(d, "anxious_relaxed", "condition", "participant", CONDS)
    assert ar["n"].iloc[0] == 15 and ar["df2"].iloc[0] == 42
    assert not ar.isna().any().any()
    ref = rm_anova(d[d["participant"] != "P01"], "anxious_relaxed", "condition", "participant", CONDS)
    pd.testing.assert_frame_equal(ar, ref)
    co = rm_anova(d, "comfort", "condition", "participant", CONDS)  # P01 still counts for comfort
    assert co["n"].iloc[0] == 14
    pc = planned_comparisons(d, "anxious_relaxed", "condition", "participant", CONDS)
    assert (pc["n"] == 15).all() and not pc.isna().any().any()


def test_contrast_order_follows_condition_order_not_string_sorting(raw: pd.DataFrame) -> None:
    rename = {"a": "z_low", "b": "y_identified", "c": "x_high", "d": "w_very_high"}
    d = raw.assign(condition=raw["condition"].map(rename))
    order = list(rename.values())
    pc = planned_comparisons(d, "comfort", "condition", "participant", order)
    assert list(pc["contrast"]) == [f"{rename[a]}-{rename[b]}" for a, b in combinations(CONDS, 2)]
    ref = planned_comparisons(raw, "comfort", "condition", "participant", CONDS)
    np.testing.assert_allclose(pc[["t", "F", "p", "p_holm"]], ref[["t", "F", "p", "p_holm"]], rtol=1e-12)
    assert pc["t"].iloc[2] > 0  # z_low - w_very_high: low force more comfortable, sign kept
    # a Categorical column carries the order too
    cat = d.assign(condition=pd.Categorical(d["condition"], categories=order, ordered=True))
    assert list(planned_comparisons(cat, "comfort", "condition", "participant")["contrast"]) == list(pc["contrast"])


def test_degenerate_inputs_raise_instead_of_nan(raw: pd.DataFrame) -> None:
    d = raw[["participant", "condition"]].assign(y=1.0)
    with pytest.raises(UserError, match="error variance|constant"):
        rm_anova(d, "y", "condition", "participant", CONDS)
    few = raw[raw["participant"].isin(["P01", "P02", "P03"])]
    with pytest.raises(UserError, match="complete participant"):
        rm_anova(few, "comfort", "condition", "participant", CONDS)


def test_format_p_paper_style() -> None:
    assert [format_p(p) for p in (0.0004, 0.004, 0.03, 0.0612, 0.0938, 0.2)] == [
        "< 0.001",
        "< 0.01",
        "< 0.05",
        "= 0.06",
        "= 0.09",
        "n.s.",
    ]
