"""The real-time layer: the Rig that runs one condition, the 1 kHz loop and its clocks, the supervisor and
limiter, the recorder, shared state and the real-time process."""

from experiment.exports import lazy

_EXPORTS = {
    "Rig": "experiment.rt.rig",
    "RigConfig": "experiment.rt.rig",
    "ConditionSpec": "experiment.rt.rig",
    "build_task": "experiment.rt.rig",
    "LoopCore": "experiment.rt.loop",
    "TimingStats": "experiment.rt.loop",
    "run": "experiment.rt.loop",
    "PERIOD_S": "experiment.rt.clock",
    "RealClock": "experiment.rt.clock",
    "VirtualClock": "experiment.rt.clock",
    "Fault": "experiment.rt.supervisor",
    "Supervisor": "experiment.rt.supervisor",
    "SupervisorConfig": "experiment.rt.supervisor",
    "fault_name": "experiment.rt.supervisor",
    "Recorder": "experiment.rt.recorder",
    "TRACE_COLUMNS": "experiment.rt.recorder",
    "COL": "experiment.rt.recorder",
    "MAX_LOST_S": "experiment.rt.recorder",
    "SharedState": "experiment.rt.shared_state",
    "FIELDS": "experiment.rt.shared_state",
    "INDEX": "experiment.rt.shared_state",
    "RTProcess": "experiment.rt.process",
    "RTConfig": "experiment.rt.process",
    "RTError": "experiment.rt.process",
}
__all__ = list(_EXPORTS)
__getattr__ = lazy(__name__, _EXPORTS)
