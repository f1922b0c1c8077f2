"""Errors the command line reports as one line (exit 2)."""


class UserError(Exception):
    """A mistake in what the user asked for: printed as one line, no traceback, exit 2."""
