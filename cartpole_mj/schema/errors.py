"""The schema's error type, without pydantic: :class:`ParameterError` ``(field, message)``.

Here, not in :mod:`cartpole_mj.schema.core`, so that the command line can catch it (and
:mod:`cartpole_mj` can name it) without importing pydantic and the records (issue 25: a light command
starts in < 0.5 s). :mod:`cartpole_mj.schema.core` re-exports it: one class.
"""

from __future__ import annotations

__all__ = ["ParameterError", "located"]


class ParameterError(ValueError):
    """A parameter is out of range or of the wrong type; ``field`` names it, ``message`` says why."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}" if field else message)
        self.field = field
        self.message = message


def located(exc: ParameterError, prefix: str, field: str | None = None) -> ParameterError:
    """``exc`` re-addressed as ``prefix + (field or exc.field)`` (same message)."""
    return ParameterError(f"{prefix}{exc.field if field is None else field}", exc.message)
