"""What the participant sees: the display process (60 Hz, reads shared state only), on-screen and terminal
questionnaires and the answer types they produce."""

from experiment.exports import lazy

__all__, __getattr__ = lazy(
    __name__,
    """
    display: Display DisplayProcess
    questionnaire: Form
    terminal: ask_terminal
    answers: Answer Presentation
    render: Renderer DisplayConfig load_display_config
""",
)
