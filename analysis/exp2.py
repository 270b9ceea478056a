"""Experiment 2 pipeline: a :class:`~analysis.load.Study` in, every Table II / omnibus / alpha table out."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from analysis.load import Study
from analysis.reliability import cronbach_alpha
from analysis.rm_anova import analyze_measures
from analysis.scoring import add_scores, measure_names, to_long
from analysis.tables import measure_labels, write_tables


def analyze_study(study: Study) -> dict:
    """Score, then per measure RM-ANOVA + planned comparisons + descriptives, and Cronbach's alpha.

    Returns ``{"scored", "long", "omnibus", "table2", "descriptives", "untested", "alpha", "measures", "tested",
    "labels", "conditions", "pilot"}``; conditions in protocol order; ``tested`` are the measures with enough
    complete participants for the RM-ANOVA (the others are in ``untested`` with the reason).
    """
    scored = add_scores(study.ratings, study.instruments)
    measures = measure_names(study.instruments)
    long = to_long(scored, measures)
    res: dict = analyze_measures(long, measures, order=study.condition_ids)
    multi = [inst for inst in study.instruments.values() if len(inst.items) > 1]
    res["alpha"] = (
        pd.concat(
            [cronbach_alpha(scored, inst, order=study.condition_ids).assign(instrument=inst.id) for inst in multi],
            ignore_index=True,
        )[["instrument", "scope", "condition", "n", "k", "alpha"]]
        if multi
        else pd.DataFrame(columns=["instrument", "scope", "condition", "n", "k", "alpha"])
    )
    tested = set(res["omnibus"]["measure"])
    res.update(
        scored=scored,
        long=long,
        measures=measures,
        tested=[m for m in measures if m in tested],
        pilot=bool(study.pilot),
        labels=measure_labels(study.instruments, measures),
        conditions=study.conditions,
    )
    return res


def write_results(res: dict, out: Path, overwrite: bool = False, figures: bool = True) -> list[Path]:
    """Write the tables (and Fig. 9 as PNG + PDF) into ``out``; refuses to replace files unless ``overwrite``."""
    from analysis.tables import check_writable

    out = Path(out)
    fig_paths = [out / "fig9.png", out / "fig9.pdf"] if figures else []
    check_writable(fig_paths, overwrite)
    paths = write_tables(out, res, res["tested"], res["labels"], overwrite=overwrite, pilot=res.get("pilot", False))
    if figures:
        from analysis.figures import fig9

        paths += fig9(
            res["descriptives"],
            res["labels"],
            out / "fig9",
            conditions=res["conditions"],
            pilot=res.get("pilot", False),
        )
    return paths
