"""Exceptions of the navigation area (``stylepredict.nav``)."""

from __future__ import annotations

from stylepredict.errors import ConfigError, StylePredictError


class NavError(StylePredictError):
    """Base class of every error the navigation area raises on purpose."""


class NavConfigError(NavError, ConfigError):
    """A navigation option (policy, traffic, vehicles, preset, device...) is out of range."""


class PolicyFileError(NavError):
    """A saved policy (state_dict + JSON metadata) is missing, corrupt or inconsistent.

    Args:
        message: what is wrong.
        path: the file concerned.
        field: the metadata field concerned, if one.
    """

    def __init__(self, message: str, *, path: str | None = None, field: str | None = None) -> None:
        self.path = path
        self.field = field
        where = []
        if path:
            where.append(str(path))
        if field:
            where.append(f"field {field!r}")
        prefix = (": ".join(where) + ": ") if where else ""
        super().__init__(prefix + message)


class NavTrackingError(NavError):
    """The MLflow tracking store cannot be reached or refuses a write."""
