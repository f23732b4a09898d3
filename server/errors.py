"""Errors of the server layer and the mapping of every ``DittoError`` to an HTTP status.

The API answers ``{"detail": str(error)}``: the same message the CLI prints.
"""

from __future__ import annotations

from ditto_core import errors as core

__all__ = [
    "NotFound",
    "Conflict",
    "BadUpload",
    "PayloadTooLarge",
    "UnsupportedMediaType",
    "JobCancelled",
    "RequestInvalid",
    "Unauthorized",
    "status_for",
]


class NotFound(core.DittoError):
    """The addressed resource does not exist."""


class Conflict(core.DittoError):
    """The request conflicts with the resource's state (e.g. retrying a job that succeeded)."""


class BadUpload(core.DittoError):
    """The uploaded file is not a readable, safe archive."""


class PayloadTooLarge(core.DittoError):
    """The upload exceeds the configured size limit."""


class UnsupportedMediaType(core.DittoError):
    """The upload is neither a .zip nor an .npz (or the request is not multipart)."""


class RequestInvalid(core.DittoError):
    """The request is well-formed HTTP but misses or misuses a field."""


class Unauthorized(core.DittoError):
    """A bearer token is configured and the request does not carry it."""


class JobCancelled(core.DittoError):
    """Raised inside a job when cancellation was requested."""


_STATUS: tuple[tuple[type[core.DittoError], int], ...] = (
    (NotFound, 404),
    (Unauthorized, 401),
    (RequestInvalid, 422),
    (Conflict, 409),
    (BadUpload, 400),
    (PayloadTooLarge, 413),
    (UnsupportedMediaType, 415),
    (JobCancelled, 409),
    (core.MissingWeights, 409),
    (core.InvalidRecording, 422),
    (core.InvalidConfig, 422),
)


def status_for(exc: core.DittoError) -> int:
    """HTTP status of a typed error: specific classes first, then 422 for pipeline failures."""
    for cls, code in _STATUS:
        if isinstance(exc, cls):
            return code
    return 422
