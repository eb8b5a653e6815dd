"""Errors the command line reports as one line (exit status 2), never as a traceback."""


class UsageError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""
