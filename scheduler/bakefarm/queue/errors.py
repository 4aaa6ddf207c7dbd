"""What the state machine refuses: each error carries its HTTP status and the field it names."""

from __future__ import annotations

__all__ = ["FarmError", "NotFound", "Forbidden", "Conflict", "Invalid"]


class FarmError(Exception):
    """A request the state machine refuses; ``status`` is the HTTP answer."""

    status = 400

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


class NotFound(FarmError):
    status = 404


class Forbidden(FarmError):
    status = 403


class Conflict(FarmError):
    """The caller no longer holds the lease (or the bake is not in a state for it)."""

    status = 409


class Invalid(FarmError):
    status = 422


class _Deferred(Exception):
    """Raised inside a transaction to commit what was done and then raise ``error``."""

    def __init__(self, error: FarmError):
        super().__init__(str(error))
        self.error = error
