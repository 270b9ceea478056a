"""Simulated participants: drawn populations, the arm that holds the handle in Exp 1 / Exp 2, the response
models that answer the questionnaires, and the wiring into a session (participant.py)."""

from experiment.exports import lazy

_EXPORTS = {
    "Participant": "experiment.humans.participant",
    "BoundTask": "experiment.humans.participant",
    "simulated": "experiment.humans.participant",
    "make_human": "experiment.humans.participant",
    "draw_participant": "experiment.humans.population",
    "participant_rng": "experiment.humans.population",
    "ResponseConfig": "experiment.humans.responses",
    "respond_exp1": "experiment.humans.responses",
    "respond_exp2": "experiment.humans.responses",
    "simulated_participant": "experiment.humans.responses",
}
__all__ = list(_EXPORTS)
__getattr__ = lazy(__name__, _EXPORTS)
