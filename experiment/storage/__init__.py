"""Study storage: the study tree and sessions (append-only TSVs, session.json), pseudonymous ids, and the
crash-safe 1 kHz time series."""

from experiment.exports import lazy

__all__, __getattr__ = lazy(
    __name__,
    """
    session: StudyTree Session read_tsv
    timeseries: TimeseriesWriter read_timeseries read_timeseries_meta
    ids: validate_participant_id validate_condition_id
""",
)
