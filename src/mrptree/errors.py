"""Error hierarchy: one root, subclasses that also derive from the matching built-in."""

from __future__ import annotations


class MrptreeError(Exception):
    """Root of every error mrptree raises on purpose."""


class ScenarioError(MrptreeError, ValueError):
    """A scenario file is invalid. The message names the file, the field and what is allowed."""


class ModelDimensionError(MrptreeError, ValueError):
    """An array given to a model or controller has the wrong shape."""


class MessageError(MrptreeError, ValueError):
    """A network message was rejected (malformed, unauthenticated, stale, ...).

    ``reason`` is a short machine-readable tag used for counting rejections.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class PlannerError(MrptreeError, RuntimeError):
    """The planner reached a state it cannot continue from."""


class ConfigurationError(MrptreeError, ValueError):
    """Options that cannot go together or are out of range (e.g. of a runner or an agent)."""
