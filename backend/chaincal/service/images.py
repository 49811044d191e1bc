"""Image ingest (type sniffing, truncation checks, dimensions), previews and crops.

Uploads are recognised by their leading bytes, not their name: PNG, JPEG, TIFF and BMP are
accepted (8 or 16 bit, grey or colour). Anything else is refused with 415; a file of an accepted
type that does not decode completely (truncated, corrupt) with 422. Decoded pixels are kept in a
small in-process cache so the detection that follows an upload does not decode again.
"""

from __future__ import annotations

import contextlib
import hashlib
import threading
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from .errors import Invalid, PayloadTooLarge, ServiceError, UnsupportedMedia
from .imageheader import check_image_limits, read_header
from .settings import Settings

ACCEPTED = "PNG, JPEG, TIFF or BMP (8 or 16 bit, grey or colour)"
EXTENSIONS = {"png": "png", "jpeg": "jpg", "tiff": "tif", "bmp": "bmp"}
MEDIA_TYPES = {"png": "image/png", "jpeg": "image/jpeg", "tiff": "image/tiff", "bmp": "image/bmp"}


def sniff_format(data: bytes) -> str | None:
    """Image type from the leading bytes: ``png``, ``jpeg``, ``tiff``, ``bmp`` or None."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if data.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    if data.startswith((b"II*\x00", b"MM\x00*")):
        return "tiff"
    if data.startswith(b"BM") and len(data) > 26:
        return "bmp"
    return None


def _looks_truncated(fmt: str, data: bytes) -> bool:
    if fmt == "png":
        return b"IEND" not in data[-32:]
    if fmt == "jpeg":
        return not data.rstrip(b"\x00\r\n ").endswith(b"\xff\xd9")
    if fmt == "bmp":
        declared = int.from_bytes(data[2:6], "little")
        return declared > len(data)
    return False


def _limits() -> tuple[int, int]:
    st = Settings()
    return st.max_image_pixels, st.max_image_bytes


def _imdecode(data: bytes, fmt: str, field: str, name: str | None) -> np.ndarray | None:
    """``cv2.imdecode``; OpenCV's own size bound (``OPENCV_IO_MAX_IMAGE_PIXELS``) raising
    cv2.error becomes a 413, never a 500."""
    try:
        return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as e:
        if "CV_IO_MAX_IMAGE" in str(e):
            raise PayloadTooLarge(f"the {fmt.upper()} image is larger than OpenCV's bound "
                                  "(OPENCV_IO_MAX_IMAGE_PIXELS); it was not decoded",
                                  field=field, file=name) from None
        return None


@dataclass
class ImageInfo:
    """An image checked for ingest."""

    sha256: str
    format: str
    byte_size: int
    width: int
    height: int
    channels: int
    bit_depth: int
    pixels: np.ndarray


def inspect_image(data: bytes, field: str = "file", name: str | None = None,
                  max_pixels: int | None = None, max_bytes: int | None = None) -> ImageInfo:
    """Check that ``data`` is a complete image of an accepted type and describe it.

    Parameters
    ----------
    data : the uploaded bytes.
    field : request field named in a refusal.
    name : file name (inside a bundle) named in a refusal.
    max_pixels : largest width x height, checked on the header before decoding (default
        ``CHAINCAL_MAX_IMAGE_PIXELS``).
    max_bytes : largest decoded size, width x height x channels x bytes per sample, checked on
        the header before decoding (default ``CHAINCAL_MAX_IMAGE_BYTES``).

    Raises
    ------
    UnsupportedMedia
        Not a PNG, JPEG, TIFF or BMP file (415).
    Invalid
        Empty, truncated or corrupt (422).
    PayloadTooLarge
        The header declares more than ``max_pixels`` pixels or ``max_bytes`` decoded bytes
        (413; nothing is decoded).
    """
    if not data:
        raise Invalid(f"the file is empty; send a {ACCEPTED} image", field=field, file=name)
    fmt = sniff_format(data)
    if fmt is None:
        raise UnsupportedMedia(f"not an image of an accepted type; send a {ACCEPTED} file",
                               field=field, file=name, accepted=list(MEDIA_TYPES.values()))
    if _looks_truncated(fmt, data):
        raise Invalid(f"the {fmt.upper()} file is truncated (its end marker is missing); "
                      "upload the complete file", field=field, file=name)
    px, nbytes = _limits() if max_pixels is None or max_bytes is None else (0, 0)
    hd = check_image_limits(data, fmt, max_pixels or px, max_bytes or nbytes, field=field, name=name)
    arr = _imdecode(data, fmt, field, name)
    if arr is None or arr.size == 0:
        raise Invalid(f"the {fmt.upper()} file is corrupt and cannot be decoded; upload an intact file",
                      field=field, file=name)
    if (arr.shape[1], arr.shape[0]) != (hd.width, hd.height):
        raise Invalid(f"the {fmt.upper()} header declares {hd.width}x{hd.height} px but the image "
                      f"decodes to {arr.shape[1]}x{arr.shape[0]} px; upload an intact file",
                      field=field, file=name)
    if arr.dtype not in (np.uint8, np.uint16):
        raise UnsupportedMedia(f"pixel type {arr.dtype} is not accepted; send {ACCEPTED}",
                               field=field, file=name)
    channels = 1 if arr.ndim == 2 else int(arr.shape[2])
    return ImageInfo(sha256=hashlib.sha256(data).hexdigest(), format=fmt, byte_size=len(data),
                     width=int(arr.shape[1]), height=int(arr.shape[0]), channels=channels,
                     bit_depth=8 * arr.dtype.itemsize, pixels=arr)


# ------------------------------------------------------------------------------------------
# How many bytes of pixels are decoded at once
# ------------------------------------------------------------------------------------------
class Busy(ServiceError):
    """The service is busy decoding other images for longer than a request waits (503)."""

    status_code = 503


class MemoryBudget:
    """A semaphore counted in bytes: the pixels being decoded (and the file bytes held for them)
    at any one time stay within ``limit``.

    Every decode of an upload, a bundle member, a stored image or a printable board holds
    :meth:`hold` for its estimated size (read from the header) while the pixels exist outside the
    bounded caches; more requests wait their turn (up to ``wait`` seconds, then 503). One
    request larger than the whole budget runs alone. A thread that holds the budget already does
    not wait for it again (no self-deadlock).
    """

    def __init__(self, limit: int, wait: float = 120.0):
        self.limit, self.wait = int(limit), wait
        self.used = 0
        self.peak = 0
        self._cond = threading.Condition()
        self._mine = threading.local()

    @contextlib.contextmanager
    def hold(self, nbytes: int):
        if getattr(self._mine, "depth", 0):
            self._mine.depth += 1
            try:
                yield
            finally:
                self._mine.depth -= 1
            return
        n = max(0, min(int(nbytes), self.limit))
        with self._cond:
            if not self._cond.wait_for(lambda: self.used + n <= self.limit, timeout=self.wait):
                raise Busy(f"the service is busy decoding other images (CHAINCAL_MAX_IMAGE_BYTES = "
                           f"{self.limit} bytes at once) for more than {self.wait:g} s; retry",
                           field="file", retry_after=30)
            self.used += n
            self.peak = max(self.peak, self.used)
        self._mine.depth = 1
        try:
            yield
        finally:
            self._mine.depth = 0
            with self._cond:
                self.used -= n
                self._cond.notify_all()


_budgets: dict[int, MemoryBudget] = {}
_budgets_lock = threading.Lock()


def memory_budget() -> MemoryBudget:
    """The process's decode budget, sized from ``CHAINCAL_MAX_IMAGE_BYTES`` (the largest image
    the service decodes: one such image at a time, or several smaller ones)."""
    limit = _limits()[1]
    with _budgets_lock:
        if limit not in _budgets:
            _budgets[limit] = MemoryBudget(limit)
        return _budgets[limit]


def decode_cost(data: bytes | memoryview, fmt: str | None = None) -> int:
    """Bytes a decode of ``data`` holds: the file plus its pixels as the header declares them
    (the budget's whole limit when the header cannot be read: the decode then runs alone)."""
    fmt = fmt or sniff_format(bytes(data[:32]))
    hd = read_header(bytes(data[:1 << 20]) if len(data) > 1 << 20 else bytes(data), fmt) if fmt else None
    return len(data) + (hd.memory_bytes if hd is not None else _limits()[1])


# ------------------------------------------------------------------------------------------
# Caches
# ------------------------------------------------------------------------------------------
class ByteBudgetCache:
    """A thread-safe LRU cache bounded by the total size of its values (bytes)."""

    def __init__(self, max_bytes: int, max_item: int | None = None):
        self.max_bytes = max_bytes
        self.max_item = max_bytes if max_item is None else max_item  # larger values are not kept
        self._items: OrderedDict = OrderedDict()
        self._size = 0
        self._lock = threading.Lock()

    @staticmethod
    def _nbytes(v) -> int:
        return int(v.nbytes) if isinstance(v, np.ndarray) else len(v)

    def get(self, key):
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        return None

    def put(self, key, value) -> None:
        n = self._nbytes(value)
        if n > self.max_item:
            return
        with self._lock:
            if key in self._items:
                self._size -= self._nbytes(self._items.pop(key))
            self._items[key] = value
            self._size += n
            while self._size > self.max_bytes:
                _, old = self._items.popitem(last=False)
                self._size -= self._nbytes(old)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._size = 0


#: pixels decoded at upload, kept for the detection that follows. Bounded, and an image over 64 MB
#: of pixels is decoded again when needed instead of kept: with the decode budget of
#: :func:`memory_budget` this keeps the server's peak under 1 GB (bench/memory.py)
decoded_cache = ByteBudgetCache(256 * 1024**2, max_item=64 * 1024**2)
preview_cache = ByteBudgetCache(64 * 1024**2)


def decode(sha256: str, data_loader) -> np.ndarray:
    """Pixels of an image, decoded once and cached by SHA-256.

    Parameters
    ----------
    sha256 : content hash (cache key).
    data_loader : callable returning the image bytes if they are not cached.
    """
    arr = decoded_cache.get(sha256)
    if arr is None:
        data = data_loader()
        with memory_budget().hold(decode_cost(data)):
            arr = _imdecode(data, "stored", "image_id", None)
            del data
            if arr is None:
                raise Invalid("stored image cannot be decoded", field="image_id")
            decoded_cache.put(sha256, arr)
    return arr


def to_display8(arr: np.ndarray) -> np.ndarray:
    """8-bit grey or BGR version of an image (alpha dropped) for display."""
    img = arr
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    return np.ascontiguousarray(img)


def preview_jpeg(arr: np.ndarray, max_side: int, quality: int = 85) -> bytes:
    """JPEG of the image scaled down so that its longer side is at most ``max_side``."""
    img = to_display8(arr)
    h, w = img.shape[:2]
    f = min(1.0, max_side / max(h, w))
    if f < 1.0:
        img = cv2.resize(img, (max(1, round(w * f)), max(1, round(h * f))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover - OpenCV always encodes 8-bit images
        raise Invalid("preview could not be encoded", field="image_id")
    return buf.tobytes()


def crop_png(arr: np.ndarray, x: int, y: int, w: int, h: int, scale: float, max_pixels: int) -> bytes:
    """A PNG of the region ``[x, x+w) x [y, y+h)`` (full-resolution pixels) scaled by ``scale``.

    Enlarging uses nearest-neighbour interpolation so every source pixel stays a sharp block:
    output pixel ``(u, v)`` shows source pixel ``(x + floor(u / scale), y + floor(v / scale))``.

    Raises
    ------
    Invalid
        A region outside the image or an output over ``max_pixels``; names the field.
    """
    H, W = arr.shape[:2]
    for name, v, lim in (("x", x, W), ("y", y, H)):
        if not 0 <= v < lim:
            raise Invalid(f"{name}={v} is outside the image; accepted 0..{lim - 1}", field=name)
    if x + w > W:
        raise Invalid(f"x+w={x + w} exceeds the image width {W}; accepted w <= {W - x}", field="w")
    if y + h > H:
        raise Invalid(f"y+h={y + h} exceeds the image height {H}; accepted h <= {H - y}", field="h")
    out_w, out_h = max(1, round(w * scale)), max(1, round(h * scale))
    if out_w * out_h > max_pixels:
        raise Invalid(f"the crop would be {out_w}x{out_h} px, more than {max_pixels} px; "
                      "lower scale or the region", field="scale")
    img = to_display8(arr[y:y + h, x:x + w])
    if (out_w, out_h) != (w, h):
        interp = cv2.INTER_NEAREST if scale >= 1 else cv2.INTER_AREA
        img = cv2.resize(img, (out_w, out_h), interpolation=interp)
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:  # pragma: no cover
        raise Invalid("crop could not be encoded", field="image_id")
    return buf.tobytes()
