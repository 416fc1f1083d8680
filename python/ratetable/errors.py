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
