"""The method package's error type (a ValueError: a front end reports it as one line)."""


class MethodError(ValueError):
    """A curriculum, rig or checkpoint that the method cannot use; the message names what and why."""
