"""Image files of a bundle folder: safe paths, decoding, digests and the size from a header.

No pydantic here (``chaincal run`` reads and decodes the images while the bundle's models are
built); :mod:`chaincal.bundle` re-exports :func:`decode_image` and :func:`sha256`.
"""

from __future__ import annotations

import hashlib
import struct
from pathlib import Path, PurePosixPath
from typing import Callable

import cv2
import numpy as np

from .errors import BundleError, ImageError, UnreadableImage


def decode_image(data: bytes, name: str) -> np.ndarray:
    """Decode image bytes (PNG/JPEG/TIFF/BMP, 8/16 bit, grey/colour) or raise ImageError."""
    if not data:
        raise ImageError("file is empty", file=name)
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if arr is None or arr.size == 0:
        raise UnreadableImage("not a readable PNG, JPEG, TIFF or BMP image (corrupt or truncated?)", file=name)
    return arr


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def safe_member(name: str) -> str:
    """A bundle path as a relative POSIX path; BundleError if it leaves the bundle folder."""
    p = PurePosixPath(name.replace("\\", "/"))
    if p.is_absolute() or ".." in p.parts or (p.parts and ":" in p.parts[0]):
        raise BundleError(f"path {name!r} escapes the bundle folder; use relative paths inside it",
                          field="image")
    return str(p)


def folder_fetch(folder: str | Path) -> Callable[[str], bytes]:
    """``name -> bytes`` of the images of a bundle folder (FileNotFoundError when missing;
    BundleError for a path that leaves the folder, also through a link)."""
    root = Path(folder).resolve()

    def fetch(name: str) -> bytes:
        f = (root / safe_member(name)).resolve()
        if root not in f.parents:
            raise BundleError(f"path {name!r} escapes the bundle folder", field="image")
        return f.read_bytes()

    return fetch


_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x01, 0xD8) or 0xD0 <= marker <= 0xD7:  # no length field
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if marker in _JPEG_SOF:
            if i + 9 > n:
                return None
            h, w = struct.unpack(">HH", data[i + 5:i + 9])
            return int(w), int(h)
        if marker == 0xDA or length < 2:  # scan data before any frame header
            return None
        i += 2 + length
    return None


def header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) [px] from an image file's first bytes (no decoding), or None if unknown.

    PNG (IHDR), BMP (BITMAPINFOHEADER and later) and JPEG (the frame header) are read from the
    bytes; other formats (TIFF ...) through PIL, imported only then.
    """
    if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and len(data) >= 24:
        w, h = struct.unpack(">II", data[16:24])
        return int(w), int(h)
    if data[:2] == b"BM" and len(data) >= 26:
        (hdr,) = struct.unpack("<I", data[14:18])
        if hdr >= 40:
            w, h = struct.unpack("<ii", data[18:26])
            return abs(int(w)), abs(int(h))  # a negative height: rows stored top-down
    if data[:2] == b"\xff\xd8":
        size = _jpeg_size(data)
        if size is not None:
            return size
    return _pil_size(data)


def _pil_size(data: bytes) -> tuple[int, int] | None:
    import io  # deferred: only for formats the header reader above does not know

    from PIL import Image, UnidentifiedImageError  # deferred: PIL costs start-up; rare formats only

    try:
        with Image.open(io.BytesIO(data)) as im:
            return int(im.size[0]), int(im.size[1])
    except (UnidentifiedImageError, OSError, ValueError):
        return None
