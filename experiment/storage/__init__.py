"""Study storage: the study tree and sessions (append-only TSVs, session.json), pseudonymous ids, and the
crash-safe 1 kHz time series, the BIDS run files derived from them."""

from experiment.exports import lazy

__all__, __getattr__ = lazy(
    __name__,
    """
    session: StudyTree Session read_tsv
    timeseries: TimeseriesWriter read_timeseries read_timeseries_meta
    ids: validate_participant_id validate_condition_id
    bids: write_run read_motion read_beh
    layout: trace_name channels_of
    textfile: read_utf8
""",
)
