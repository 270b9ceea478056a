"""Tidy tables in, tidy tables out (pingouin's style): load sessions, score, RM-ANOVA with the planned
comparisons, reliability, Exp 1 identification, Table II and figures."""

from experiment.exports import lazy

_EXPORTS = {
    "Study": "analysis.load",
    "load_sessions": "analysis.load",
    "read_ratings_csv": "analysis.load",
    "add_scores": "analysis.scoring",
    "to_long": "analysis.scoring",
    "rm_anova": "analysis.rm_anova",
    "planned_comparisons": "analysis.rm_anova",
    "descriptives": "analysis.rm_anova",
    "cronbach_alpha": "analysis.reliability",
    "identify": "analysis.identify",
    "constraints_document": "analysis.identify",
    "table2_text": "analysis.tables",
    "omnibus_text": "analysis.tables",
    "write_tables": "analysis.tables",
    "fig8": "analysis.figures",
    "fig9": "analysis.figures",
    "analyze_study": "analysis.exp2",
    "write_results": "analysis.exp2",
}
__all__ = list(_EXPORTS)
__getattr__ = lazy(__name__, _EXPORTS)
