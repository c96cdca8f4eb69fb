"""User-facing errors: the CLI prints these as one line and exits non-zero, without a traceback."""


class EdgeNavError(Exception):
    """A problem the user can fix (bad input, unknown name, missing file). The message says how."""


class UnknownModelError(EdgeNavError, KeyError):
    """A model name that is not in the registry."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class InputShapeError(EdgeNavError, ValueError):
    """An input tensor whose shape the model cannot take."""
