"""Typed refusals of the service and their mapping onto HTTP responses.

Every refusal becomes a 4xx response with the body
``{"detail": {"message": ..., "field": ..., ...}}``: ``message`` says what is wrong and what would
be accepted, ``field`` names the offending field (request field, bundle field path or upload
field), ``file`` the file inside a bundle where there is one. Errors of the calibration core
(:class:`chaincal.errors.ChaincalError`) map onto 422, except unreadable images (415/422).
"""

from __future__ import annotations

from typing import Any

from ..errors import BundleError, ChaincalError, ImageError, UnreadableImage


class ServiceError(Exception):
    """A refusal with an HTTP status.

    Parameters
    ----------
    message : what is wrong and what would be accepted.
    field : the offending field.
    file : a file inside an uploaded bundle.
    extra : more members of the ``detail`` object (e.g. ``missing``).
    """

    status_code = 400

    def __init__(self, message: str, *, field: str | None = None, file: str | None = None,
                 **extra: Any):
        super().__init__(message)
        self.message = message
        self.field = field
        self.file = file
        self.extra = extra

    def detail(self) -> dict[str, Any]:
        d: dict[str, Any] = {"message": self.message, "field": self.field}
        if self.file is not None:
            d["file"] = self.file
        d.update(self.extra)
        return d


class NotFound(ServiceError):
    """An id that does not exist (404)."""

    status_code = 404


class Conflict(ServiceError):
    """The request conflicts with the state (409): incomplete session, finalised session..."""

    status_code = 409


class PayloadTooLarge(ServiceError):
    """A request body or an inflated zip over the configured limit (413)."""

    status_code = 413


class UnsupportedMedia(ServiceError):
    """An upload that is not an image (or not a zip) of an accepted type (415)."""

    status_code = 415


class Invalid(ServiceError):
    """A value that is well-formed but not acceptable (422)."""

    status_code = 422


def from_core(err: ChaincalError) -> ServiceError:
    """Map an error of the calibration core onto a service refusal."""
    if isinstance(err, UnreadableImage):
        return UnsupportedMedia(err.message, field="file", file=err.file)
    field = err.field
    if field is None and isinstance(err, (BundleError, ImageError)) and err.file:
        field = "file"
    return Invalid(err.message, field=field, file=err.file, kind=type(err).__name__)
