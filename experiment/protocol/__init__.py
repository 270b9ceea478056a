"""The protocol process: protocol schema and loader, order draws, run sheet, instruments, the session walker,
its executors, signals, answers files, replay, the ratings fast path, the screenshots and the CLI modules (cmd_*)."""

from experiment.exports import lazy

__all__, __getattr__ = lazy(
    __name__,
    """
    loader: load_protocol parse_protocol
    ordering: draw Draws ConditionDraw
    runsheet: build_runsheet format_runsheet
    instruments: Instrument load_instrument
    runner: SessionRunner
    executors: RTExecutor VirtualExecutor device_settings
    signals: Signals Interrupted
    answers_file: ScriptedAnswers
    constraints: load_constraints write_constraints
    replay: replay_trace
    fastpath: SummaryCache build_cache load_cache closed_loop_participant simulate_ratings
    screens: render_examples
""",
)
