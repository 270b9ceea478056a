"""Study storage: the study tree and sessions (append-only TSVs, session.json), pseudonymous ids, and the
crash-safe 1 kHz time series."""

from experiment.exports import lazy

_EXPORTS = {
    "StudyTree": "experiment.storage.session",
    "Session": "experiment.storage.session",
    "read_tsv": "experiment.storage.session",
    "TimeseriesWriter": "experiment.storage.timeseries",
    "read_timeseries": "experiment.storage.timeseries",
    "read_timeseries_meta": "experiment.storage.timeseries",
    "validate_participant_id": "experiment.storage.ids",
    "validate_condition_id": "experiment.storage.ids",
}
__all__ = list(_EXPORTS)
__getattr__ = lazy(__name__, _EXPORTS)
