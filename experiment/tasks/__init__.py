"""The tasks a condition runs inside the tick: the Task contract (base.py), Exp 1 pulses and Exp 2 targets."""

from experiment.exports import lazy

_EXPORTS = {
    "Task": "experiment.tasks.base",
    "make_task": "experiment.tasks.base",
    "PulseTask": "experiment.tasks.exp1",
    "TargetTask": "experiment.tasks.exp2",
}
__all__ = list(_EXPORTS)
__getattr__ = lazy(__name__, _EXPORTS)
