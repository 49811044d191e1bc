"""Image size from the file header, read the way the decoders read it, before any decoding.

A decompression bomb is a small file whose pixels fill gigabytes. :func:`check_image_limits`
refuses one before OpenCV sees it, from the header alone:

- width x height over ``CHAINCAL_MAX_IMAGE_PIXELS`` (413), and
- the decoded size, width x height x channels x bytes per sample, over
  ``CHAINCAL_MAX_IMAGE_BYTES`` (413): a 16-bit RGBA image has 8 bytes a pixel;
- a header this parser cannot read is refused (422) instead of being handed to a decoder that
  might read it anyway.

The parsers follow the decoders' own rules so that a file cannot show one size here and another
to libjpeg/libpng: JPEG markers are scanned like libjpeg's ``next_marker`` (bytes before a
marker are skipped, the first SOFn frame header counts); PNG needs IHDR as its first chunk (libpng
refuses anything else); TIFF reads the first IFD (the page OpenCV decodes); BMP its info header.
Channels and sample sizes are upper bounds of what ``cv2.IMREAD_UNCHANGED`` returns. OpenCV's
``OPENCV_IO_MAX_IMAGE_PIXELS`` (set in :mod:`chaincal` before cv2 is imported) is the backstop,
and :func:`chaincal.service.images.inspect_image` compares the decoded size with the header's.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from .errors import Invalid, PayloadTooLarge

_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_PROGRESSIVE = {0xC2, 0xC6, 0xCA, 0xCE}
_NO_LENGTH = {0xD8, 0x01, *range(0xD0, 0xD8)}  # SOI, TEM, RST0-7


@dataclass(frozen=True)
class ImageHeader:
    """What a header declares: size in pixels, channels and bytes per sample (upper bounds)."""

    width: int
    height: int
    channels: int
    bytes_per_sample: int
    #: what the decoder holds besides the output: a progressive JPEG keeps every DCT coefficient
    #: of every component (2 bytes each) until its last scan
    working_bytes: int = 0

    @property
    def pixels(self) -> int:
        return self.width * self.height

    @property
    def decoded_bytes(self) -> int:
        """Bytes of the decoded array (width x height x channels x bytes per sample)."""
        return self.pixels * self.channels * self.bytes_per_sample

    @property
    def memory_bytes(self) -> int:
        """Bytes a decode needs at its peak: the decoded array and the decoder's own buffers."""
        return self.decoded_bytes + self.working_bytes


def _jpeg(d: bytes) -> ImageHeader | None:
    i, n = 2, len(d)
    while i < n:
        while i < n and d[i] != 0xFF:  # libjpeg skips extraneous bytes before a marker
            i += 1
        while i < n and d[i] == 0xFF:
            i += 1
        if i >= n:
            return None
        marker = d[i]
        i += 1
        if marker in _NO_LENGTH:
            continue
        if marker in (0xD9, 0xDA) or i + 2 > n:  # end of image / start of scan before a frame
            return None
        seg = struct.unpack(">H", d[i:i + 2])[0]
        if seg < 2:
            return None
        if marker in _SOF:
            if i + 8 > n:
                return None
            precision, h, w, comps = struct.unpack(">BHHB", d[i + 2:i + 8])
            coefficients = 2 * w * h * max(1, comps) if marker in _PROGRESSIVE else 0
            return ImageHeader(w, h, max(1, comps), 2 if precision > 8 else 1, coefficients)
        i += seg
    return None


def _png_has_trns(d: bytes) -> bool:
    """Whether a ``tRNS`` chunk comes before the first ``IDAT`` (where libpng reads it)."""
    i = 8
    while i + 8 <= len(d):
        length = struct.unpack(">I", d[i:i + 4])[0]
        kind = d[i + 4:i + 8]
        if kind == b"tRNS":
            return True
        if kind in (b"IDAT", b"IEND"):
            return False
        i += 12 + length
    return False


def _png(d: bytes) -> ImageHeader | None:
    """IHDR, with the channels OpenCV's ``IMREAD_UNCHANGED`` gives: grey 1; grey + alpha 4 (as
    BGRA); RGB and palette 3, or 4 with a ``tRNS`` chunk (transparency becomes alpha); RGBA 4.
    Samples of 16 bit are 2 bytes (a palette is 8 bit)."""
    if len(d) < 29 or d[12:16] != b"IHDR":
        return None
    w, h, depth, colour = struct.unpack(">IIBB", d[16:26])
    if colour not in (0, 2, 3, 4, 6):
        return None
    channels = {0: 1, 4: 4, 6: 4}.get(colour) or (4 if _png_has_trns(d) else 3)
    return ImageHeader(w, h, channels, 2 if depth > 8 and colour != 3 else 1)


def _tiff_value(d: bytes, e: str, typ: int, count: int, at: int) -> int | None:
    size = {3: 2, 4: 4}.get(typ)
    if size is None or count < 1:
        return None
    if size * count > 4:  # the values live elsewhere; the largest sample size is what counts
        off = struct.unpack(e + "I", d[at:at + 4])[0]
        vals = [struct.unpack(e + ("H" if size == 2 else "I"), d[off + size * k:off + size * (k + 1)])[0]
                for k in range(min(count, 16))]
        return max(vals)
    return struct.unpack(e + ("H" if size == 2 else "I"), d[at:at + size])[0]


def _tiff(d: bytes) -> ImageHeader | None:
    if len(d) < 8:
        return None
    e = "<" if d[:2] == b"II" else ">"
    off = struct.unpack(e + "I", d[4:8])[0]
    if off + 2 > len(d):
        return None
    count = struct.unpack(e + "H", d[off:off + 2])[0]
    tags: dict[int, int] = {}
    for k in range(count):
        p = off + 2 + 12 * k
        if p + 12 > len(d):
            return None
        tag, typ, cnt = struct.unpack(e + "HHI", d[p:p + 8])
        if tag in (256, 257, 258, 277):
            v = _tiff_value(d, e, typ, cnt, p + 8)
            if v is None:
                return None
            tags[tag] = v
    if 256 not in tags or 257 not in tags:
        return None
    spp, bits = tags.get(277, 1), tags.get(258, 1)
    return ImageHeader(tags[256], tags[257], max(spp, 1) if spp in (1, 3, 4) else max(spp, 4),
                       max(1, -(-bits // 8)))


def _bmp(d: bytes) -> ImageHeader | None:
    if len(d) < 30:
        return None
    hsize = struct.unpack("<I", d[14:18])[0]
    if hsize == 12:
        w, h, _planes, bpp = struct.unpack("<HHHH", d[18:26])
    elif hsize >= 40:
        w, h, _planes, bpp = struct.unpack("<iiHH", d[18:30])
    else:
        return None
    return ImageHeader(abs(w), abs(h), 4 if bpp == 32 else 3, 1)


_PARSERS = {"jpeg": _jpeg, "png": _png, "tiff": _tiff, "bmp": _bmp}


def read_header(data: bytes, fmt: str) -> ImageHeader | None:
    """The header of an image of type ``fmt`` (``png``, ``jpeg``, ``tiff``, ``bmp``), or None."""
    parse = _PARSERS.get(fmt)
    if parse is None:
        return None
    try:
        return parse(data)
    except (struct.error, IndexError):
        return None


def check_image_limits(data: bytes, fmt: str, max_pixels: int, max_bytes: int, *,
                       field: str = "file", name: str | None = None) -> ImageHeader:
    """Refuse an image by its header before it is decoded.

    Parameters
    ----------
    data : the file's bytes; fmt : its sniffed type.
    max_pixels : largest width x height (``CHAINCAL_MAX_IMAGE_PIXELS``).
    max_bytes : largest decoded size in bytes (``CHAINCAL_MAX_IMAGE_BYTES``).
    field, name : request field and file (inside a bundle) named in a refusal.

    Raises
    ------
    Invalid
        The header cannot be read, or declares a size of zero (422).
    PayloadTooLarge
        Over ``max_pixels`` or ``max_bytes`` (413); nothing was decoded.
    """
    hd = read_header(data, fmt)
    kind = fmt.upper()
    if hd is None:
        raise Invalid(f"the {kind} header cannot be read (no image size found where the format puts "
                      "it), so the image was not decoded; re-save it with a standard tool and upload "
                      "it again", field=field, file=name)
    if hd.width <= 0 or hd.height <= 0:
        raise Invalid(f"the {kind} header declares a size of {hd.width}x{hd.height} px; upload an "
                      "intact image", field=field, file=name)
    if hd.pixels > max_pixels:
        raise PayloadTooLarge(
            f"the {kind} image is {hd.width}x{hd.height} = {hd.pixels} px, over the limit of "
            f"{max_pixels} px (CHAINCAL_MAX_IMAGE_PIXELS); it was refused before decoding",
            field=field, file=name, limit=max_pixels, width=hd.width, height=hd.height)
    if hd.memory_bytes > max_bytes:
        extra = (f" and {hd.working_bytes} bytes of DCT coefficients a progressive JPEG keeps while "
                 "decoding" if hd.working_bytes else "")
        raise PayloadTooLarge(
            f"the {kind} image would decode to {hd.decoded_bytes} bytes ({hd.width}x{hd.height} px, "
            f"{hd.channels} channel(s) of {8 * hd.bytes_per_sample} bit){extra}, over the limit of "
            f"{max_bytes} bytes (CHAINCAL_MAX_IMAGE_BYTES); it was refused before decoding; send "
            "fewer channels, 8-bit samples" + (" or a baseline JPEG" if hd.working_bytes else ""),
            field=field, file=name, limit=max_bytes, width=hd.width, height=hd.height,
            decoded_bytes=hd.decoded_bytes, memory_bytes=hd.memory_bytes)
    return hd
