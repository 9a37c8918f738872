"""The exceptions of pkm: one base class, bad input vs. a failure while running."""


class Error(Exception):
    """Base class of pkm's errors. The message is the one the command line prints."""


class InputError(Error, ValueError):
    """Bad input: an unknown name, a value out of range, an unreachable pose, a scenario key
    that does not exist. Nothing ran (the command line exits with code 2)."""


class RunError(Error, RuntimeError):
    """A failure while running or writing: a controller step or the plant failed, a file
    could not be written (the command line exits with code 1)."""
