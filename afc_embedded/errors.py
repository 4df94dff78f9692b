"""The package's exception types: one place, so callers can catch by meaning."""


class AfcError(Exception):
    """Base of every error this package raises on purpose."""


class ConfigError(AfcError, ValueError):
    """Bad configuration or command-line input; the message names the file and field."""


class BusOpenError(AfcError):
    """The CAN interface could not be opened; the message says which and why."""
