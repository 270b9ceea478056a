"""Simulated-participant wiring: who a simulated participant is (:func:`simulated`), the human that holds the handle
in a condition (:func:`make_human`) and the task factory that binds it to the task (:class:`BoundTask`).

Used by ``phri pilot`` and ``phri run --simulate-participant``; ``protocol`` is a loaded protocol (its
``simulated_participant`` block, ``experiment``, ``task`` and ``path``), ``dt`` the loop period (s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from experiment.tasks.base import make_task


class BoundTask:
    """Picklable task factory that binds a simulated human to the task it builds (in the RT process the
    human is attached to the device separately; one pickle keeps both references to the same human)."""

    def __init__(self, experiment: str, params: dict[str, Any], human: Any = None, where: str = "") -> None:
        self.experiment, self.params, self.human, self.where = experiment, params, human, where

    def __call__(self) -> Any:
        task = make_task(self.experiment, self.params, None, self.where)
        if self.human is not None and hasattr(self.human, "bind"):
            self.human.bind(task)
        return task


@dataclass
class Participant:
    """A simulated participant (pilot, --simulate-participant): drawn parameters and the response config."""

    params: Any  # experiment.humans.population.Participant
    config: Any  # experiment.humans.responses.ResponseConfig
    seed: int  # the study seed the draws come from


def simulated(protocol: Any, seed: int, participant: str) -> Participant:
    """Draw the simulated participant of ``participant`` under ``seed`` (protocol's simulated_participant)."""
    from experiment.humans.responses import simulated_participant

    part, cfg = simulated_participant(protocol.simulated_participant, seed, participant, where=protocol.path)
    return Participant(part, cfg, seed)


def make_human(protocol: Any, sp: Participant, cid: str, dt: float) -> Any:
    """The task's simulated human for condition ``cid`` (motor noise seeded per participant and condition)."""
    from experiment.humans.population import participant_rng

    rng = participant_rng(sp.seed, sp.params.participant_id, protocol.experiment, cid, "human")
    if protocol.task == "pulses":
        from experiment.humans.exp1 import Exp1Human

        return Exp1Human.from_participant(sp.params, dt=dt, rng=rng)
    from experiment.humans.exp2 import Exp2Human

    return Exp2Human.from_participant(sp.params, None, dt=dt, rng=rng)
