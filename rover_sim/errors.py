"""Errors that mean the user asked for something wrong, as opposed to a bug."""

from __future__ import annotations

from models.base import ModelError
from strategies.base import StrategyError
from terrains.base import TerrainError

__all__ = ["UserError", "USER_ERRORS"]


class UserError(ValueError):
    """Bad input from the user: reported as one line, exit status 2, no traceback."""


#: Every exception type that reports a user mistake rather than a defect.
USER_ERRORS: tuple[type[Exception], ...] = (UserError, TerrainError, ModelError, StrategyError)
