"""Tidy tables in, tidy tables out (pingouin's style): load sessions, score, RM-ANOVA with the planned
comparisons, reliability, Exp 1 identification, Table II and figures."""

from experiment.exports import lazy

__all__, __getattr__ = lazy(
    __name__,
    """
    load: Study load_sessions read_ratings_csv
    scoring: add_scores to_long
    rm_anova: rm_anova planned_comparisons descriptives
    reliability: cronbach_alpha
    identify: identify constraints_document
    tables: table2_text omnibus_text write_tables
    figures: fig8 fig9
    exp2: analyze_study write_results
""",
)
