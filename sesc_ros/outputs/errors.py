"""The outputs package's error type (a ValueError: a front end reports it as one line)."""


class OutputError(ValueError):
    """A calibration, prior or ground-truth file that cannot be read or does not fit the rig."""
