"""The tasks a condition runs inside the tick: the Task contract (base.py), Exp 1 pulses and Exp 2 targets."""

from experiment.exports import lazy

__all__, __getattr__ = lazy(
    __name__,
    """
    base: Task make_task
    exp1: PulseTask
    exp2: TargetTask
""",
)
