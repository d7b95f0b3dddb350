"""Errors the ``lander`` CLI reports as one line, without a traceback."""


class StudyError(RuntimeError):
    """A study that cannot start or continue; the message is one line for the user."""
