"""Errors the command line turns into one line on stderr and exit code 2."""


class UsageError(Exception):
    """Bad input on the command line or in a file."""
