"""One exception hierarchy for the whole package.

Every error subclasses :class:`RateTableError` and a matching built-in, so
callers may catch either.  Raise with the offending name and value.
"""

from __future__ import annotations

__all__ = [
    "RateTableError",
    "ConfigError",
    "ModelicaError",
    "UnsupportedConstructError",
    "StructuralError",
    "FmuError",
    "SimulationError",
    "LifecycleError",
    "DriverError",
    "FusionError",
    "shown",
]


class RateTableError(Exception):
    """Base class of all ratetable errors."""


class ConfigError(RateTableError, ValueError):
    """Bad configuration or input data: names the file, line, key or value."""


class ModelicaError(RateTableError, ValueError):
    """A Modelica source could not be parsed or flattened (names file and line)."""


class UnsupportedConstructError(ModelicaError):
    """The Modelica source uses a construct our toolchain does not support."""


class StructuralError(RateTableError, ValueError):
    """The flattened model is structurally singular or not causalisable."""


class FmuError(RateTableError, RuntimeError):
    """An FMU could not be built, loaded, or returned a bad status."""


class SimulationError(RateTableError, RuntimeError):
    """A simulation failed (solver did not converge, non-finite state)."""


class LifecycleError(RateTableError, RuntimeError):
    """A table source was used in the wrong lifecycle state (e.g. a command while inactive)."""


class DriverError(RateTableError, IOError):
    """Communication with a (real or emulated) table controller failed."""


class FusionError(RateTableError, ValueError):
    """The fusion block was given inconsistent laws or readings."""


def shown(value, limit: int = 60) -> str:
    """``repr(value)`` for an error message, cut to about ``limit`` characters.

    Input files can hold megabyte-long fields; a message quotes the start
    and says how long the value was.
    """
    text = repr(value)
    if len(text) <= limit:
        return text
    if isinstance(value, (str, bytes)):
        return f"{text[:limit]}... ({len(value)} characters)"
    if isinstance(value, (list, tuple)):
        return f"{text[:limit]}... ({len(value)} items)"
    return f"{text[:limit]}..."
