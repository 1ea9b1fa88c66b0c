"""Errors of the apps that the command reports in one line (exit 2), kept apart from the modules
that raise them so that `flex-instrument-sim` starts without importing Dask."""


class SweepError(RuntimeError):
    """Cases that cannot be run: the scheduler cannot be reached, or (for a caller that needs them
    all, like the paper study) some of them failed; the message names which and why."""


class IdentifyError(ValueError):
    """An identification that cannot be set up: a key it cannot fit, bounds that are not a range,
    a MEASURED without what it needs; the message names the key, the value or the file."""


class BenchError(ValueError):
    """A benchmark asked for that does not exist; the message names it and the ones that do."""
