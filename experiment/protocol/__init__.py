"""The protocol process: protocol schema and loader, order draws, run sheet, instruments, the session walker,
its executors, signals, answers files, replay and the CLI modules (cmd_*)."""

from experiment.exports import lazy

_EXPORTS = {
    "load_protocol": "experiment.protocol.loader",
    "parse_protocol": "experiment.protocol.loader",
    "draw": "experiment.protocol.ordering",
    "Draws": "experiment.protocol.ordering",
    "ConditionDraw": "experiment.protocol.ordering",
    "build_runsheet": "experiment.protocol.runsheet",
    "format_runsheet": "experiment.protocol.runsheet",
    "Instrument": "experiment.protocol.instruments",
    "load_instrument": "experiment.protocol.instruments",
    "SessionRunner": "experiment.protocol.runner",
    "RTExecutor": "experiment.protocol.executors",
    "VirtualExecutor": "experiment.protocol.executors",
    "device_settings": "experiment.protocol.executors",
    "Signals": "experiment.protocol.signals",
    "Interrupted": "experiment.protocol.signals",
    "ScriptedAnswers": "experiment.protocol.answers_file",
    "load_constraints": "experiment.protocol.constraints",
    "write_constraints": "experiment.protocol.constraints",
    "replay_trace": "experiment.protocol.replay",
}
__all__ = list(_EXPORTS)
__getattr__ = lazy(__name__, _EXPORTS)
