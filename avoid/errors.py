"""Typed exceptions of the library; the CLI turns each into one line and exit status 2."""


class RadarAvoidError(Exception):
    """Base of every error the library raises on bad input or configuration."""


class InputError(RadarAvoidError, ValueError):
    """An array, file or value that the computation cannot accept (shape, NaN, sign, length)."""


class SpecError(RadarAvoidError, ValueError):
    """An unknown detector name or parameter, or a parameter value out of its range."""


class DatasetError(InputError):
    """A dataset directory or file that is missing, malformed or inconsistent."""
