"""The one exception type for bad user input: printed as one line, exit code 2, no traceback."""


class UserError(Exception):
    """Bad input from the user: the message names the input and what was expected."""
