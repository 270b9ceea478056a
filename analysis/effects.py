"""Effect sizes of Experiment 2 per measure and planned contrast, and the paper's values beside them.

``d_z`` of a paired contrast x-y is the mean of the participants' differences ``score_x - score_y`` divided by
the SD of those differences (ddof 1), over the participants who have both scores. The paper's Table II gives
F(1, n-1) per contrast, and for a paired contrast F = t^2 = n d_z^2, so its ``|d_z| = sqrt(F / n)`` (n = 16 for
the three Godspeed items and perceived safety, 14 for comfort: the printed df). Directions (:data:`PAPER_SIGNS`,
+1 = x above y on the measure's own orientation) follow the paper's means for comfort and perceived safety and its
text / Fig. 9 for the items: relaxed and calm fall with the peak force, quiescent/surprised is lowest at (b) and
highest at (d) (the paper's "lowest rating at the identified peak force"; (a) above (b)).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from analysis.paper_notes import CONTRASTS, MEASURES, PRINTED, TEXT_MEANS, implied_mean_d
from analysis.scoring import add_scores

CONDITIONS = ("a", "b", "c", "d")
PAPER_N = {m: (14 if m == "comfort" else 16) for m in MEASURES}
PAPER_SIGNS: dict[str, tuple[int, ...]] = {
    "anxious_relaxed": (1, 1, 1, 1, 1, 1),
    "agitated_calm": (1, 1, 1, 1, 1, 1),
    "quiescent_surprised": (1, -1, -1, -1, -1, -1),
    "perceived_safety": (1, 1, 1, 1, 1, 1),
    "comfort": (1, 1, 1, 1, 1, 1),
}


def paper_means() -> dict[str, tuple[float | None, ...]]:
    """The paper's condition means per measure where it gives them (perceived safety (d): implied by its F)."""
    out: dict[str, tuple[float | None, ...]] = {m: (None, None, None, None) for m in MEASURES}
    out["comfort"] = TEXT_MEANS["comfort"]
    out["perceived_safety"] = (*TEXT_MEANS["perceived_safety"], implied_mean_d())
    return out


def paper_dz(measure: str, contrast: str) -> float:
    """The paper-implied signed d_z of ``measure`` and ``contrast`` (like ``a-b``)."""
    k = CONTRASTS.index(contrast)
    F = PRINTED[contrast][MEASURES.index(measure)][0]
    return PAPER_SIGNS[measure][k] * math.sqrt(F / PAPER_N[measure])


def effect_table(ratings: pd.DataFrame, instruments: dict[str, Any]) -> pd.DataFrame:
    """One row per measure x contrast: ``measure, contrast, n, mean_a, mean_b, sd_a, sd_b, mean_diff, sd_diff,
    dz_population`` (|d_z|), ``dz_signed``, the paper's ``dz_paper`` (|d_z|), ``direction_paper``, ``F_paper``,
    ``n_paper``, ``mean_a_paper``, ``mean_b_paper`` (None where the paper gives none), ``direction_agrees``.
    ``mean_a`` / ``mean_b`` are the means of the contrast's first / second condition over all participants with
    that score. ``ratings`` is the ``ratings`` frame of :class:`analysis.load.Study`."""
    scored = add_scores(ratings, instruments)
    pm = paper_means()
    rows = []
    for m in MEASURES:
        wide = scored.pivot(index="participant", columns="condition", values=m)
        wide = wide.reindex(columns=list(CONDITIONS))
        for c in CONTRASTS:
            x, y = c.split("-")
            d = (wide[x] - wide[y]).dropna().to_numpy(dtype=float)
            sd = float(d.std(ddof=1)) if len(d) > 1 else math.nan
            dz = float(d.mean() / sd) if len(d) > 1 and sd > 0 else math.nan
            pdz = paper_dz(m, c)
            rows.append(
                {
                    "measure": m,
                    "contrast": c,
                    "n": int(len(d)),
                    "mean_a": float(wide[x].mean()),
                    "mean_b": float(wide[y].mean()),
                    "sd_a": float(wide[x].std(ddof=1)),
                    "sd_b": float(wide[y].std(ddof=1)),
                    "mean_diff": float(d.mean()) if len(d) else math.nan,
                    "sd_diff": sd,
                    "dz_population": abs(dz),
                    "dz_signed": dz,
                    "dz_paper": abs(pdz),
                    "direction_paper": int(np.sign(pdz)),
                    "F_paper": PRINTED[c][MEASURES.index(m)][0],
                    "n_paper": PAPER_N[m],
                    "mean_a_paper": pm[m][CONDITIONS.index(x)],
                    "mean_b_paper": pm[m][CONDITIONS.index(y)],
                    "direction_agrees": bool(np.sign(dz) == np.sign(pdz)),
                }
            )
    return pd.DataFrame(rows)


def condition_means(ratings: pd.DataFrame, instruments: dict[str, Any]) -> pd.DataFrame:
    """Mean and SD per measure and condition: ``measure, condition, n, mean, sd, mean_paper``."""
    scored = add_scores(ratings, instruments)
    pm = paper_means()
    rows = []
    for m in MEASURES:
        for i, c in enumerate(CONDITIONS):
            v = scored.loc[scored["condition"] == c, m].dropna()
            rows.append(
                {
                    "measure": m,
                    "condition": c,
                    "n": int(len(v)),
                    "mean": float(v.mean()),
                    "sd": float(v.std(ddof=1)),
                    "mean_paper": pm[m][i],
                }
            )
    return pd.DataFrame(rows)
