"""Errors the command line turns into one line on stderr and exit code 2, and the one line they become."""


class UsageError(Exception):
    """Bad input on the command line or in a file."""


def one_line(message, limit=300):
    """`message` on one line of at most `limit` characters: argparse quotes what it was given, however long."""
    text = ' '.join(str(message).split())
    return text if len(text) <= limit else text[:limit - 3] + '...'
