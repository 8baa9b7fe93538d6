"""Typed errors of the mesher. Each maps onto one problem type of the HTTP API and a one-line
CLI message; none of them ever carries a traceback or a server path to the user."""
from __future__ import annotations


class MesherError(Exception):
    """Base of every error the mesher raises on purpose."""

    #: error_class reported by the service (docs/design.md §4)
    error_class = "input"


class InputError(MesherError, ValueError):
    """The input (file, array, CSG spec or options) cannot be meshed. The message names the
    field or the file and what is wrong with it."""

    def __init__(self, message: str, *, field: str | None = None, source: str | None = None):
        self.field = field
        self.source = source
        prefix = ""
        if source:
            prefix += f"{source}: "
        if field:
            prefix += f"{field}: "
        super().__init__(prefix + message)
        self.detail = message


class LimitError(InputError):
    """A configured limit (voxels, bytes, tets) would be exceeded. Names the limit and its value."""

    def __init__(self, message: str, *, limit: str, value: int | float, **kw):
        self.limit = limit
        self.value = value
        super().__init__(message, **kw)


class Canceled(MesherError):
    """The progress callback asked the core to stop."""

    error_class = "canceled"
