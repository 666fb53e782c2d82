"""Error hierarchy: one root, subclasses that also derive from the matching built-in.

Every error mrptree raises on purpose is a :class:`MrptreeError`, so ``except
MrptreeError`` catches them all, and each one also derives from the built-in a caller
would expect (``ValueError`` for a bad value, ``RuntimeError`` for a failed run, ...), so
existing ``except ValueError`` handlers keep working.
"""

from __future__ import annotations


class MrptreeError(Exception):
    """Root of every error mrptree raises on purpose."""


class ScenarioError(MrptreeError, ValueError):
    """A scenario file is invalid. The message names the file, the field and what is allowed."""


class ConfigurationError(MrptreeError, ValueError):
    """An argument or setting (not in a scenario file) has a value that is not allowed."""


class ConfigurationTypeError(MrptreeError, TypeError):
    """An argument or setting has the wrong type."""


class DataError(MrptreeError, ValueError):
    """Recorded data (a run log, the agents' logs, snapshots) is missing or inconsistent."""


class ModelDimensionError(MrptreeError, ValueError):
    """An array given to a model or controller has the wrong shape."""


class NotFoundError(MrptreeError, KeyError):
    """A name, robot or slot that was asked for does not exist."""


class MessageError(MrptreeError, ValueError):
    """A network message was rejected (malformed, unauthenticated, stale, ...).

    ``reason`` is a short machine-readable tag used for counting rejections.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class TransportError(MrptreeError, RuntimeError):
    """A transport was used in a state that does not allow it (closed, recorder only)."""


class PlannerError(MrptreeError, RuntimeError):
    """The planner reached a state it cannot continue from."""


class ExperimentError(MrptreeError, RuntimeError):
    """A study cannot run (bad options, missing optional dependency)."""


class BenchmarkError(MrptreeError, RuntimeError):
    """A benchmark (or its subprocess) failed."""


class MissingDependencyError(MrptreeError, ImportError):
    """An optional dependency needed for the requested feature is not installed."""


__all__ = [
    "BenchmarkError",
    "ConfigurationError",
    "ConfigurationTypeError",
    "DataError",
    "ExperimentError",
    "MessageError",
    "MissingDependencyError",
    "ModelDimensionError",
    "MrptreeError",
    "NotFoundError",
    "PlannerError",
    "ScenarioError",
    "TransportError",
]
