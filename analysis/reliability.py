"""Internal consistency (Cronbach's alpha) of a multi-item scale, with the instrument's reverse keying applied."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pingouin as pg

from experiment.errors import UserError
from experiment.protocol.instruments import Instrument

ALPHA_COLUMNS = ["scope", "condition", "n", "k", "alpha"]


def _alpha(frame: pd.DataFrame, label: str) -> tuple[int, float]:
    """Alpha of the complete rows of an items frame (pingouin, listwise)."""
    complete = frame.dropna(axis=0, how="any")
    n, k = complete.shape
    if n < 2 or k < 2:
        raise UserError(f"alpha {label}: needs >= 2 complete rows and >= 2 items, got {n} x {k}")
    if not (complete.var(ddof=1).sum() > 0 and complete.sum(axis=1).var(ddof=1) > 0):
        raise UserError(f"alpha {label}: items without variance; alpha is undefined")
    a, _ci = pg.cronbach_alpha(data=complete, nan_policy="listwise")
    return n, float(a)


def cronbach_alpha(
    ratings: pd.DataFrame,
    instrument: Instrument,
    within: str = "condition",
    subject: str = "participant",
    order: list[str] | None = None,
) -> pd.DataFrame:
    """Cronbach's alpha of ``instrument``'s items (reverse items reversed as the instrument file says).

    ``ratings``: one row per subject x condition, one column per item. Rows (``scope``):
    ``condition`` (one per condition), ``mean`` (mean of the per-condition alphas), ``pooled`` (all
    subject x condition rows as observations), ``participant_means`` (items averaged over each subject's
    conditions first). Incomplete rows are dropped (listwise) within each scope.
    """
    items = [it.id for it in instrument.items]
    rev = ratings[[subject, within, *items]].copy()
    for it in items:
        rev[it] = np.array([instrument.reversed_value(it, v) for v in rev[it].astype(float)], dtype=float)
    if order is None:
        col = rev[within]
        order = list(col.cat.categories) if isinstance(col.dtype, pd.CategoricalDtype) else list(dict.fromkeys(col))
    rows = []
    for c in order:
        n, a = _alpha(rev.loc[rev[within].astype(str) == str(c), items], f"condition {c}")
        rows.append({"scope": "condition", "condition": str(c), "n": n, "k": len(items), "alpha": a})
    rows.append(
        {
            "scope": "mean",
            "condition": "",
            "n": min(r["n"] for r in rows),
            "k": len(items),
            "alpha": float(np.mean([r["alpha"] for r in rows])),
        }
    )
    n, a = _alpha(rev[items], "pooled")
    rows.append({"scope": "pooled", "condition": "", "n": n, "k": len(items), "alpha": a})
    complete = rev.dropna(subset=items)
    means = complete.groupby(subject, observed=True)[items].mean()
    n, a = _alpha(means, "participant means")
    rows.append({"scope": "participant_means", "condition": "", "n": n, "k": len(items), "alpha": a})
    return pd.DataFrame(rows, columns=ALPHA_COLUMNS)
