"""The real-time layer: the Rig that runs one condition, the 1 kHz loop and its clocks, the supervisor and
limiter, the recorder, shared state and the real-time process."""

from experiment.exports import lazy

__all__, __getattr__ = lazy(
    __name__,
    """
    rig: Rig RigConfig ConditionSpec build_task
    loop: LoopCore TimingStats run
    clock: PERIOD_S RealClock VirtualClock
    supervisor: Fault Supervisor SupervisorConfig fault_name
    recorder: Recorder TRACE_COLUMNS COL MAX_LOST_S
    shared_state: SharedState FIELDS INDEX
    process: RTProcess RTConfig RTError
""",
)
