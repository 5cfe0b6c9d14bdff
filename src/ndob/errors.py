"""Exception hierarchy.

Every error that ndob raises on purpose derives from :class:`NdobError` and from the
matching built-in exception, so ``except ValueError`` keeps working for callers that do
not know about ndob, and ``except ndob.NdobError`` catches everything ndob says.
Messages state what was expected and what was received.
"""

from __future__ import annotations


class NdobError(Exception):
    """Root of all ndob errors."""


class InputError(NdobError, ValueError):
    """An argument has the wrong shape, a non-finite value or an invalid range."""


class ShapeError(InputError):
    """An array argument has the wrong shape."""


class NonFiniteError(InputError):
    """An array argument contains NaN or inf."""

    #: the first row (of a log or trajectory) whose estimate is not finite, where known
    row: int | None = None


class TimeStepError(InputError):
    """A time step is not a finite positive number."""


class ModelError(NdobError, ValueError):
    """A robot model is invalid, e.g. its inertia matrix is not symmetric positive definite."""


class GainError(NdobError, ValueError):
    """Observer gains that violate the paper's stability conditions."""


class UnknownNameError(NdobError, ValueError):
    """A model, observer or scenario name that ndob does not know."""


class LogFormatError(NdobError, ValueError):
    """A recorded log that cannot be replayed (missing columns, bad timestamps...)."""


class MissingDependencyError(NdobError, ImportError):
    """An optional dependency needed for this feature is not installed."""


class SimulationError(NdobError, RuntimeError):
    """A simulation failed or ended without the outcome it exists for: a non-finite state,
    a step whose solve did not converge, a scenario whose contact never happened."""
