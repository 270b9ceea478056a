"""One-way repeated-measures ANOVA and planned comparisons (pingouin underneath, its traps guarded).

pingouin's ``rm_anova`` pivots with ``aggfunc='mean'`` (a duplicated subject x condition cell is silently
averaged), drops incomplete subjects without saying so, and ``pairwise_tests`` orders pairs by its own rules. So
every function here first builds the listwise-complete subject x condition matrix itself
(:func:`complete_matrix`: duplicates are an error, missing cells drop the subject for this measure only, columns
in the given condition order) and only then calls pingouin. Non-finite results raise instead of being returned.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pandas as pd
import pingouin as pg
from scipy import stats

from experiment.errors import UserError

OMNIBUS_COLUMNS = [
    "n",
    "df1",
    "df2",
    "F",
    "p",
    "np2",
    "ges",
    "mauchly_W",
    "mauchly_p",
    "eps_gg",
    "p_gg",
    "eps_hf",
    "p_hf",
]
CONTRAST_COLUMNS = ["contrast", "n", "df1", "df2", "t", "F", "p", "p_holm"]


def _levels(data: pd.DataFrame, within: str, order: list[str] | None) -> list[str]:
    if order is not None:
        return [str(o) for o in order]
    col = data[within]
    if isinstance(col.dtype, pd.CategoricalDtype):
        return [str(c) for c in col.cat.categories]
    return list(dict.fromkeys(str(v) for v in col))  # order of first appearance, never sorted


def complete_matrix(
    data: pd.DataFrame, dv: str, within: str, subject: str, order: list[str] | None = None
) -> pd.DataFrame:
    """Subjects x conditions matrix of ``dv`` with listwise deletion (columns in ``order``).

    ``order`` defaults to the within column's categories (if Categorical) or order of first appearance.
    Raises UserError on a duplicated subject x condition cell or on a condition not in ``order``.
    """
    levels = _levels(data, within, order)
    d = data[[subject, within, dv]].copy()
    d[within] = d[within].astype(str)
    unknown = sorted(set(d[within]) - set(levels))
    if unknown:
        raise UserError(f"{dv}: condition(s) {', '.join(unknown)} not in the condition order {levels}")
    dup = d[d.duplicated([subject, within], keep=False)]
    if len(dup):
        s, c = dup.iloc[0][subject], dup.iloc[0][within]
        raise UserError(f"{dv}: duplicated cell {subject} {s} x {within} {c}; refusing to average")
    wide = d.pivot(index=subject, columns=within, values=dv).reindex(columns=levels)
    wide = wide.astype(float).dropna(axis=0, how="any")
    wide.columns.name = within
    return wide


def _long(wide: pd.DataFrame, dv: str, within: str, subject: str) -> pd.DataFrame:
    return wide.reset_index().melt(id_vars=subject, var_name=within, value_name=dv)


def rm_anova(data: pd.DataFrame, dv: str, within: str, subject: str, order: list[str] | None = None) -> pd.DataFrame:
    """One-way RM-ANOVA of ``dv`` over ``within`` on the listwise-complete subjects.

    Returns one row with the columns of :data:`OMNIBUS_COLUMNS`: ``n`` subjects, ``F(df1, df2)``, uncorrected
    ``p``, partial eta squared ``np2`` (what SPSS prints), generalized eta squared ``ges``, Mauchly's W and p,
    Greenhouse-Geisser and Huynh-Feldt epsilon with their corrected p.
    """
    wide = complete_matrix(data, dv, within, subject, order)
    n, k = wide.shape
    if k < 2:
        raise UserError(f"{dv}: need at least 2 conditions, got {k}")
    if n < k:
        raise UserError(f"{dv}: only {n} complete participant(s) for {k} conditions; the RM-ANOVA needs >= {k}")
    Y = wide.to_numpy()
    resid = Y - Y.mean(axis=1, keepdims=True) - Y.mean(axis=0, keepdims=True) + Y.mean()
    if not np.sum(resid**2) > 1e-12 * max(1.0, float(np.sum((Y - Y.mean()) ** 2))):
        raise UserError(f"{dv}: no within-participant error variance (all differences constant); F is undefined")
    long = _long(wide, dv, within, subject)
    aov = pg.rm_anova(long, dv=dv, within=within, subject=subject, correction=True, detailed=True, effsize="np2")
    ges = pg.rm_anova(long, dv=dv, within=within, subject=subject, effsize="ng2")["ng2"].iloc[0]
    row = aov.iloc[0]
    df1, df2 = int(row["DF"]), int(aov.iloc[1]["DF"])
    spher = pg.sphericity(long, dv=dv, within=within, subject=subject)
    eps_gg = float(pg.epsilon(long, dv=dv, within=within, subject=subject, correction="gg"))
    eps_hf = float(pg.epsilon(long, dv=dv, within=within, subject=subject, correction="hf"))
    F = float(row["F"])
    out = {
        "n": n,
        "df1": df1,
        "df2": df2,
        "F": F,
        "p": float(row["p_unc"]),
        "np2": float(row["np2"]),
        "ges": float(ges),
        "mauchly_W": float(spher.W),
        "mauchly_p": float(spher.pval),
        "eps_gg": eps_gg,
        "p_gg": float(stats.f.sf(F, df1 * eps_gg, df2 * eps_gg)),
        "eps_hf": eps_hf,
        "p_hf": float(stats.f.sf(F, df1 * eps_hf, df2 * eps_hf)),
    }
    bad = [k for k, v in out.items() if not np.isfinite(v)]
    if bad:
        raise UserError(f"{dv}: non-finite {', '.join(bad)} (n = {n}); check the data for constant ratings")
    return pd.DataFrame([out], columns=OMNIBUS_COLUMNS)


def planned_comparisons(
    data: pd.DataFrame, dv: str, within: str, subject: str, order: list[str] | None = None
) -> pd.DataFrame:
    """Paired t-tests of every pair of conditions, in ``order`` (a-b, a-c, a-d, b-c, b-d, c-d for a..d).

    Uses the same listwise-complete subjects as :func:`rm_anova`; reports ``F(1, n-1) = t^2``, the uncorrected
    two-sided p and the Holm-adjusted p over the pairs of this measure.
    """
    wide = complete_matrix(data, dv, within, subject, order)
    n = len(wide)
    if n < 2:
        raise UserError(f"{dv}: only {n} complete participant(s); paired comparisons need >= 2")
    rows = []
    for a, b in combinations(list(wide.columns), 2):
        diff = wide[a].to_numpy() - wide[b].to_numpy()
        if np.all(diff == diff[0]):
            raise UserError(f"{dv}: {a}-{b}: the paired differences are constant; t is undefined")
        res = pg.ttest(wide[a].to_numpy(), wide[b].to_numpy(), paired=True)
        t = float(res["T"].iloc[0])
        rows.append(
            {
                "contrast": f"{a}-{b}",
                "n": n,
                "df1": 1,
                "df2": n - 1,
                "t": t,
                "F": t * t,
                "p": float(res["p_val"].iloc[0]),
            }
        )
    out = pd.DataFrame(rows)
    out["p_holm"] = pg.multicomp(out["p"].to_numpy(), method="holm")[1]
    return out[CONTRAST_COLUMNS]


def descriptives(
    data: pd.DataFrame, dv: str, within: str, subject: str, order: list[str] | None = None
) -> pd.DataFrame:
    """Per-condition ``n, mean, sd`` (ddof 1) and ``sem`` of ``dv`` on the listwise-complete subjects."""
    wide = complete_matrix(data, dv, within, subject, order)
    n = len(wide)
    sd = wide.std(ddof=1) if n > 1 else wide.mean() * np.nan
    return pd.DataFrame(
        {
            "condition": list(wide.columns),
            "n": n,
            "mean": wide.mean().to_numpy(),
            "sd": sd.to_numpy(),
            "sem": (sd / np.sqrt(n)).to_numpy() if n > 0 else np.nan,
        }
    )


def analyze_measures(
    long: pd.DataFrame,
    measures: list[str],
    within: str = "condition",
    subject: str = "participant",
    order: list[str] | None = None,
    value: str = "value",
    measure_col: str = "measure",
) -> dict[str, pd.DataFrame]:
    """Run :func:`rm_anova`, :func:`planned_comparisons` and :func:`descriptives` for each measure of a long table.

    Returns ``{"omnibus", "table2", "descriptives", "untested"}`` tidy DataFrames with a leading ``measure``
    column, measures in the given order. Descriptives are computed for every measure with ratings; a measure
    whose tests cannot run (too few complete participants, no error variance) is left out of ``omnibus`` and
    ``table2`` and named in ``untested`` (``measure, n, reason``) instead of stopping the analysis.
    """
    omni, pairs, desc, untested = [], [], [], []
    for m in measures:
        d = long[long[measure_col].astype(str) == m]
        if d.empty:
            untested.append({"measure": m, "n": 0, "reason": "no ratings for this measure"})
            continue
        r = descriptives(d, value, within, subject, order)
        r.insert(0, "measure", m)
        desc.append(r)
        try:
            tests = [(omni, rm_anova(d, value, within, subject, order))]
            tests.append((pairs, planned_comparisons(d, value, within, subject, order)))
        except UserError as exc:
            untested.append({"measure": m, "n": int(r["n"].iloc[0]) if len(r) else 0, "reason": str(exc)})
            continue
        for frame, t in tests:
            t.insert(0, "measure", m)
            frame.append(t)
    return {
        "omnibus": pd.concat(omni, ignore_index=True) if omni else pd.DataFrame(columns=["measure", *OMNIBUS_COLUMNS]),
        "table2": pd.concat(pairs, ignore_index=True)
        if pairs
        else pd.DataFrame(columns=["measure", *CONTRAST_COLUMNS]),
        "descriptives": pd.concat(desc, ignore_index=True)
        if desc
        else pd.DataFrame(columns=["measure", "condition", "n", "mean", "sd", "sem"]),
        "untested": pd.DataFrame(untested, columns=["measure", "n", "reason"]),
    }
