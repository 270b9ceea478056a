"""Simulated participants: drawn populations, the arm that holds the handle in Exp 1 / Exp 2, the response
models that answer the questionnaires, and the wiring into a session (participant.py)."""

from experiment.exports import lazy

__all__, __getattr__ = lazy(
    __name__,
    """
    participant: Participant BoundTask simulated make_human
    population: draw_participant participant_rng
    responses: ResponseConfig respond_exp1 respond_exp2 simulated_participant
""",
)
