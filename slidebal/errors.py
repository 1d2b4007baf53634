"""The one exception for bad user input (configs, paths, options): the CLI maps it to exit code 2.

Its message is the whole story for the user: where (file and key), what is wrong, and the fix.
"""


class InputError(Exception):
    """Bad user input; the message names where it is, what is wrong and how to fix it."""


def first_line(error: BaseException) -> str:
    """An exception's message in a phrase for an InputError: its first line, no final period."""
    text = str(error).strip()
    return text.splitlines()[0].rstrip(".") if text else type(error).__name__
