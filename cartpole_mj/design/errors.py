"""Errors raised by the design code."""

from __future__ import annotations

__all__ = ["DesignError"]


class DesignError(ValueError):
    """A design condition failed; ``condition`` names it (an equation number or a gain)."""

    def __init__(self, condition: str, message: str) -> None:
        super().__init__(f"{condition}: {message}")
        self.condition = condition
