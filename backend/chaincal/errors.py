"""Typed errors of the calibration core.

Every error names *where* the problem is (a file, a field path, an image, a plate) and, where
possible, what would be accepted. The CLI prints ``str(error)`` on one line and exits 2; the
service maps these errors onto 4xx responses.
"""

from __future__ import annotations


class DescribedError(Exception):
    """An error told as one line: a message with the fix, and the file and field it is about.

    Parameters
    ----------
    message : str
        Human-readable explanation, including the fix where one is known.
    field : str, optional
        Dotted/bracketed path of the offending field, e.g. ``"captures[0].robot_pose.yaw_deg"``.
    file : str, optional
        File the field belongs to (``session.json``, an image path).
    """

    def __init__(self, message: str, *, field: str | None = None, file: str | None = None):
        self.message = message
        self.field = field
        self.file = file
        super().__init__(self.__str__())

    def __str__(self) -> str:  # one line, file and field first
        where = ""
        if self.file and self.field:
            where = f"{self.file}: {self.field}: "
        elif self.file:
            where = f"{self.file}: "
        elif self.field:
            where = f"{self.field}: "
        return f"{where}{self.message}"

    def to_dict(self) -> dict:
        return {"message": self.message, "field": self.field, "file": self.file}


class ChaincalError(DescribedError):
    """Base class of all errors raised on bad input by the core (the service answers them 4xx)."""


class CommandError(DescribedError):
    """A command of the ``chaincal`` command line that cannot proceed (no store, a held lock, a
    full disk, a refused option). Not bad input to the core: the service never answers it; the
    command line prints it as one line and exits 2."""


class BundleError(ChaincalError):
    """The bundle (session.json or its layout) is malformed or inconsistent."""


class ImageError(ChaincalError):
    """An image is missing, unreadable, or of an unsupported format."""


class UnreadableImage(ImageError):
    """The bytes are not an image the decoder reads (a wrong file type, or corrupt/truncated)."""


class DetectionError(ChaincalError):
    """A plate was not found, or its pose is not trustworthy (too few corners, ambiguous, ...).

    ``camera_fit`` is True when the likely cause is the camera's intrinsics (or the plate's
    specification) not fitting the image: the caller names the camera as the field.
    """

    def __init__(self, message: str, *, camera_fit: bool = False, **kw):
        super().__init__(message, **kw)
        self.camera_fit = camera_fit


class GeometryError(ChaincalError):
    """A geometric computation is ill-posed (collinear points, degenerate configuration)."""


class ConsistencyError(ChaincalError):
    """Inputs disagree with each other (chain broken, nest names or distances differ)."""
