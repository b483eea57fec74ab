"""The CLI's own input error (bad flags and combinations), exit status 2."""


class InputError(ValueError):
    """Bad command-line input found by the CLI itself."""
