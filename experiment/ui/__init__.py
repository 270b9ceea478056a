"""What the participant sees: the display process (60 Hz, reads shared state only), on-screen and terminal
questionnaires and the answer types they produce."""

from experiment.exports import lazy

_EXPORTS = {
    "Display": "experiment.ui.display",
    "DisplayProcess": "experiment.ui.display",
    "Form": "experiment.ui.questionnaire",
    "ask_terminal": "experiment.ui.terminal",
    "Answer": "experiment.ui.answers",
    "Presentation": "experiment.ui.answers",
}
__all__ = list(_EXPORTS)
__getattr__ = lazy(__name__, _EXPORTS)
