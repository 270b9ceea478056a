"""Simulation-based power of the Experiment 2 analysis (``phri power``), vectorised over many simulated studies.

:func:`study_stats` is :func:`analysis.rm_anova.analyze_measures` for a whole batch of studies at once: per study
and measure the listwise-complete participants, the one-way RM-ANOVA F (uncorrected and Greenhouse-Geisser p)
and the paired-t planned comparisons of every pair of conditions in protocol order (F = t^2, two-sided p, Holm
and Bonferroni over the pairs of the measure, as ``table2.csv``'s ``p_holm``).
``tests/integration/test_power.py`` checks it equals ``analyze_measures`` on random studies. Where ``phri analyze``
would refuse a study (fewer complete participants than conditions, no within-participant error variance, constant
paired differences) the test is *undefined*: its p is NaN, it counts as not significant, and :func:`summarize`
reports how many there were.

:func:`power_table` turns the per-study p values of every sample size into power (share of studies with
p < alpha), and :func:`needed_n` into the smallest n of the grid that reaches 80 % and 90 %.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pandas as pd
from scipy import stats

CORRECTIONS = ("none", "holm", "bonferroni")
POWER_COLUMNS = ["measure", "contrast", "n", "power", "power_holm", "power_bonferroni", "median_F"]
OMNIBUS = "omnibus"  # contrast label of the omnibus RM-ANOVA row (sphericity assumed)
OMNIBUS_GG = "omnibus_gg"  # ... with the Greenhouse-Geisser correction
TARGETS = (0.8, 0.9)


def pair_labels(conditions: list[str]) -> list[str]:
    """``a-b, a-c, ...`` in the order of :func:`analysis.rm_anova.planned_comparisons`."""
    return [f"{a}-{b}" for a, b in combinations(conditions, 2)]


def holm(p: np.ndarray) -> np.ndarray:
    """Holm-adjusted p over the last axis (NaN treated as 1, as a test that cannot reject)."""
    p = np.where(np.isnan(p), 1.0, p)
    m = p.shape[-1]
    order = np.argsort(p, axis=-1, kind="stable")
    ps = np.take_along_axis(p, order, axis=-1)
    adj = np.minimum(1.0, np.maximum.accumulate(ps * (m - np.arange(m)), axis=-1))
    out = np.empty_like(adj)
    np.put_along_axis(out, order, adj, axis=-1)
    return out


def bonferroni(p: np.ndarray) -> np.ndarray:
    """Bonferroni-adjusted p over the last axis (NaN treated as 1)."""
    return np.minimum(1.0, np.where(np.isnan(p), 1.0, p) * p.shape[-1])


def study_stats(Y: np.ndarray) -> dict[str, np.ndarray]:
    """RM-ANOVA and planned comparisons of ``Y`` (studies S x participants n x conditions k; NaN = missing).

    Per study only the participants with every condition are used (listwise deletion). Returns arrays:
    ``n`` (S,) complete participants; ``F``, ``p``, ``eps_gg``, ``p_gg`` (S,) of the omnibus test, df
    (k - 1, (k - 1)(n - 1)); ``t``, ``F_pairs``, ``p_pairs``, ``p_holm``, ``p_bonferroni`` (S, k(k-1)/2) of the
    pairs in :func:`pair_labels` order. Undefined results are NaN (see the module docstring).
    """
    Y = np.asarray(Y, dtype=float)
    S, _, k = Y.shape
    mask = np.isfinite(Y).all(axis=2)
    n = mask.sum(axis=1).astype(float)
    Y0 = np.where(mask[..., None], Y, 0.0)
    m = mask[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        col = Y0.sum(axis=1) / n[:, None]  # (S, k) condition means
        grand = col.mean(axis=1)  # (S,)
        row = Y0.mean(axis=2)  # (S, n) participant means (0 for dropped rows)
        ss_cond = n * ((col - grand[:, None]) ** 2).sum(axis=1)
        ss_subj = k * (mask * (row - grand[:, None]) ** 2).sum(axis=1)
        ss_tot = (m * (Y0 - grand[:, None, None]) ** 2).sum(axis=(1, 2))
        ss_err = ss_tot - ss_cond - ss_subj
        df1, df2 = k - 1.0, (k - 1.0) * (n - 1.0)
        F = (ss_cond / df1) / (ss_err / df2)
        ok = (n >= k) & (ss_err > 1e-12 * np.maximum(1.0, ss_tot))
        F = np.where(ok, F, np.nan)
        p = np.where(ok, stats.f.sf(F, df1, df2), np.nan)
        # Greenhouse-Geisser epsilon from the double-centred covariance of the complete participants
        Yc = m * (Y0 - col[:, None, :])
        cov = np.einsum("sni,snj->sij", Yc, Yc) / (n - 1.0)[:, None, None]
        dc = cov - cov.mean(axis=1, keepdims=True) - cov.mean(axis=2, keepdims=True)
        dc = dc + cov.mean(axis=(1, 2), keepdims=True)
        eps = np.trace(dc, axis1=1, axis2=2) ** 2 / (df1 * (dc**2).sum(axis=(1, 2)))
        eps = np.where(ok, np.clip(eps, 1.0 / df1, 1.0), np.nan)
        p_gg = np.where(ok, stats.f.sf(F, df1 * eps, df2 * eps), np.nan)
        pairs = list(combinations(range(k), 2))
        D = np.stack([Y0[:, :, a] - Y0[:, :, b] for a, b in pairs], axis=2)  # (S, n, P)
        md = D.sum(axis=1) / n[:, None]
        var = (m * (D - md[:, None, :]) ** 2).sum(axis=1) / (n - 1.0)[:, None]
        big = np.where(m, D, -np.inf).max(axis=1)
        small = np.where(m, D, np.inf).min(axis=1)
        ok_t = (n[:, None] >= 2) & (big > small)
        t = np.where(ok_t, md / np.sqrt(var / n[:, None]), np.nan)
        p_pairs = np.where(ok_t, 2.0 * stats.t.sf(np.abs(t), (n - 1.0)[:, None]), np.nan)
    return {
        "n": n,
        "F": F,
        "p": p,
        "eps_gg": eps,
        "p_gg": p_gg,
        "t": t,
        "F_pairs": t * t,
        "p_pairs": p_pairs,
        "p_holm": holm(p_pairs),
        "p_bonferroni": bonferroni(p_pairs),
    }


def grid_stats(arrays: dict[str, np.ndarray], ns: list[int]) -> dict[str, dict[str, np.ndarray]]:
    """:func:`study_stats` of the first ``n`` participants of every study for each ``n`` of ``ns``: per measure
    and key an array (len(ns), S, ...)."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for mname, Y in arrays.items():
        per_n = [study_stats(Y[:, :n, :]) for n in ns]
        out[mname] = {key: np.stack([r[key] for r in per_n]) for key in per_n[0]}
    return out


def power_table(
    res: dict[str, dict[str, np.ndarray]], ns: list[int], conditions: list[str], alpha: float
) -> pd.DataFrame:
    """Tidy power per measure, contrast (pairs, then ``omnibus`` and ``omnibus_gg``) and n (:data:`POWER_COLUMNS`)."""
    labels = pair_labels(conditions)
    rows = []
    for mname, r in res.items():
        for i, n in enumerate(ns):
            for j, lab in enumerate(labels):
                Fj = r["F_pairs"][i, :, j]
                rows.append(
                    {
                        "measure": mname,
                        "contrast": lab,
                        "n": n,
                        "power": float(np.mean(r["p_pairs"][i, :, j] < alpha)),
                        "power_holm": float(np.mean(r["p_holm"][i, :, j] < alpha)),
                        "power_bonferroni": float(np.mean(r["p_bonferroni"][i, :, j] < alpha)),
                        "median_F": float(np.nanmedian(Fj)) if np.isfinite(Fj).any() else np.nan,
                    }
                )
            Fo = r["F"][i]
            med = float(np.nanmedian(Fo)) if np.isfinite(Fo).any() else np.nan
            for lab, key in ((OMNIBUS, "p"), (OMNIBUS_GG, "p_gg")):
                rows.append(
                    {
                        "measure": mname,
                        "contrast": lab,
                        "n": n,
                        "power": float(np.mean(r[key][i] < alpha)),
                        "power_holm": np.nan,  # one omnibus test per measure: no family to correct over
                        "power_bonferroni": np.nan,
                        "median_F": med,
                    }
                )
    return pd.DataFrame(rows, columns=POWER_COLUMNS)


def power_column(correction: str) -> str:
    """The power.csv column of a ``--correction`` (omnibus rows use ``power`` whatever the correction)."""
    return {"none": "power", "holm": "power_holm", "bonferroni": "power_bonferroni"}[correction]


def needed_n(power: pd.DataFrame) -> pd.DataFrame:
    """Smallest n of the grid reaching 80 % and 90 % power, per measure, contrast and correction (``n_80``,
    ``n_90``; NaN when the grid never reaches it). Omnibus rows have correction ``none`` only."""
    rows = []
    for (mname, lab), g in power.groupby(["measure", "contrast"], sort=False):
        g = g.sort_values("n")
        corrections = ("none",) if lab in (OMNIBUS, OMNIBUS_GG) else CORRECTIONS
        for corr in corrections:
            col = g[power_column(corr)].to_numpy()
            row = {"measure": mname, "contrast": lab, "correction": corr}
            for target in TARGETS:
                hit = np.nonzero(col >= target)[0]
                row[f"n_{round(target * 100)}"] = float(g["n"].iloc[hit[0]]) if len(hit) else np.nan
            rows.append(row)
    out = pd.DataFrame(rows, columns=["measure", "contrast", "correction", "n_80", "n_90"])
    return out.astype({"n_80": "Int64", "n_90": "Int64"}, errors="ignore")


def undefined_counts(res: dict[str, dict[str, np.ndarray]], ns: list[int], conditions: list[str]) -> list[dict]:
    """Per measure and n: studies whose omnibus test / each pair was undefined (``phri analyze`` would refuse)."""
    labels = pair_labels(conditions)
    out = []
    for mname, r in res.items():
        for i, n in enumerate(ns):
            pairs = {lab: int(np.isnan(r["p_pairs"][i, :, j]).sum()) for j, lab in enumerate(labels)}
            out.append({"measure": mname, "n": n, OMNIBUS: int(np.isnan(r["p"][i]).sum()), **pairs})
    return out
