"""Small files that inflate to huge ones, made on the fly for the hardening tests (never an array
of their full size): PNGs of zeros, a JPEG whose frame header is enlarged, zips of repeated
blocks. Not a test module itself."""

from __future__ import annotations

import struct
import zlib


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _repeated_deflate(block: bytes, reps: int, wbits: int) -> bytes:
    """``block * reps`` deflated: the block compressed once after a full flush, then repeated."""
    c = zlib.compressobj(9, zlib.DEFLATED, wbits)
    first = c.compress(block) + c.flush(zlib.Z_FULL_FLUSH)
    rep = c.compress(block) + c.flush(zlib.Z_FULL_FLUSH) if reps > 1 else b""
    return first + rep * (reps - 1) + c.flush(zlib.Z_FINISH)


def zero_png(w: int, h: int, depth: int = 8, colour: int = 0, rows_per_block: int = 100) -> bytes:
    """A valid PNG of w x h zero pixels (``colour``: 0 grey, 2 RGB, 4 grey+alpha, 6 RGBA) that
    decodes fully (correct CRCs and Adler-32), a few hundred KB for 10 000 x 10 000."""
    chan = {0: 1, 2: 3, 4: 2, 6: 4}[colour]
    block = (b"\x00" * (1 + w * chan * depth // 8)) * rows_per_block
    reps = h // rows_per_block
    assert reps * rows_per_block == h
    adler = 1
    for _ in range(reps):
        adler = zlib.adler32(block, adler)
    idat = _repeated_deflate(block, reps, 15)[:-4] + struct.pack(">I", adler & 0xFFFFFFFF)
    return (b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))
            + png_chunk(b"IDAT", idat) + png_chunk(b"IEND", b""))


def big_jpeg(w: int, h: int, junk_after_app0: bool = True) -> bytes:
    """A 16 x 16 grey JPEG whose frame header (SOF0) is rewritten to declare w x h; libjpeg decodes
    it to w x h (the missing data as grey). With ``junk_after_app0`` one stray byte follows the
    APP0 segment: libjpeg skips it with a warning, a strict header reader gives up."""
    import cv2
    import numpy as np

    d = bytearray(cv2.imencode(".jpg", np.full((16, 16), 128, np.uint8))[1].tobytes())
    i = d.find(b"\xff\xc0")
    d[i + 5:i + 9] = struct.pack(">HH", h, w)
    out = bytes(d)
    if junk_after_app0:
        app0 = out.find(b"\xff\xe0")
        end = app0 + 2 + struct.unpack(">H", out[app0 + 2:app0 + 4])[0]
        out = out[:end] + b"\x00" + out[end:]
    return out


def repeated_member_zip(members: dict) -> bytes:
    """A zip built by hand whose members are ``block * repeats``, so that a 900 MB member costs a
    second, not a minute.

    Parameters
    ----------
    members : ``{name: bytes}``, ``{name: (block, repeats)}`` or ``{name: (block, repeats,
        declared_size)}`` (a header that lies about the inflated size).
    """
    out, central = bytearray(), bytearray()
    for name, spec in members.items():
        block, reps, declared = (spec + (None,))[:3] if isinstance(spec, tuple) else (spec, 1, None)
        data = _repeated_deflate(block, reps, -15)
        crc = 0
        for _ in range(reps):
            crc = zlib.crc32(block, crc)
        size = len(block) * reps if declared is None else declared
        fn = name.encode()
        head = struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0, crc, len(data), size, len(fn), 0)
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, 8, 0, 0, crc, len(data), size,
                               len(fn), 0, 0, 0, 0, 0, len(out)) + fn
        out += head + fn + data
    end = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(central), len(out), 0)
    return bytes(out + central + end)
