"""The one exception type the CLI turns into a one-line error and a non-zero exit."""


class TwopointError(Exception):
    """Bad input or an unmet precondition; the message names the file, topic or field."""
