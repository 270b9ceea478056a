"""Scores from the instrument definitions in ``questionnaires/`` (never hard-coded formulas).

For Experiment 2 the measures are the three Godspeed V items (raw, on their own orientation), the Godspeed
``perceived_safety`` score (mean of the items after the file's reverse keying, missing when any item is missing)
and the comfort continuum score.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from experiment.protocol.instruments import Instrument


def measure_names(instruments: dict[str, Instrument]) -> list[str]:
    """Analysed measures in order: each instrument's items, then its scores not already named by an item."""
    out: list[str] = []
    for inst in instruments.values():
        for it in inst.items:
            if it.id not in out:
                out.append(it.id)
        for name in inst.scores:
            if name not in out:
                out.append(name)
    return out


def add_scores(ratings: pd.DataFrame, instruments: dict[str, Instrument]) -> pd.DataFrame:
    """Return a copy of ``ratings`` (one row per participant x condition, one column per item) with one column per
    instrument score, computed by :meth:`Instrument.score` (NaN when any of the score's items is missing)."""
    out = ratings.copy()
    for inst in instruments.values():
        item_ids = [it.id for it in inst.items]
        answers = out[item_ids].to_dict("records")
        for name in inst.scores:
            out[name] = np.array([inst.score(name, a) for a in answers], dtype=float)
    return out


def to_long(
    scored: pd.DataFrame, measures: list[str], subject: str = "participant", within: str = "condition"
) -> pd.DataFrame:
    """Tidy long table ``subject, within, measure, value`` (measure as an ordered Categorical in ``measures``
    order; the within column keeps its ordered Categorical)."""
    long = scored.melt(id_vars=[subject, within], value_vars=measures, var_name="measure", value_name="value")
    long["measure"] = pd.Categorical(long["measure"], categories=measures, ordered=True)
    return long.sort_values(["measure", subject, within], kind="stable").reset_index(drop=True)
