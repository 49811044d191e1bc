"""Printable ChArUco boards at true scale: PNG with its resolution recorded, PDF at physical size.

:func:`render_board` draws the plate of a :class:`~chaincal.targets.PlateSpec` like
:func:`chaincal.targets.render_plate`, with the same layout (OpenCV's own marker corners,
``board.getObjPoints()``, and marker bit patterns), but places every square and marker-bit edge
at the pixel boundary nearest its true position: the printed board is true to scale to half a
pixel at any resolution, with no cumulative drift (OpenCV's ``generateImage`` rounds the square
size to whole pixels, which at 96 dpi makes a 280 mm board 0.3 mm short).

:func:`board_png` records the resolution in the PNG ``pHYs`` chunk (pixels per metre), so a
printer driver that honours it prints at true size. :func:`board_pdf` places the image at the
exact physical size on a page of the board size plus margins, with a caption (the spec, the
marker id range) and a 100 mm scale bar to check the print with a ruler.
"""

from __future__ import annotations

import io
import textwrap

import cv2
import numpy as np

from .errors import GeometryError
from .targets import PlateSpec, make_board

MM_PER_INCH = 25.4
MAX_BOARD_PIXELS = 150_000_000
CAPTION_MM = 32.0  # band below the board on the PDF page: caption and 100 mm scale bar
PDF_MIN_CONTENT_MM = 120.0  # the PDF page is at least this wide inside the margins (room for the bar)
PDF_MAX_PIXELS = 24_000_000
PDF_PX_PER_MM = 600 / MM_PER_INCH  # raster resolution embedded in the PDF (at most)
PDF_MAX_PAGE_MM = 5080.0  # 200 inches: the largest page PDF readers accept


def id_range_text(spec: PlateSpec) -> str:
    return f"marker ids {spec.first_marker_id}-{spec.last_marker_id} ({spec.n_markers} markers)"


def caption(spec: PlateSpec, name: str | None = None) -> str:
    """Caption of a printed board: name, geometry, dictionary, id range, corners, size."""
    w, h = spec.size_mm
    head = f"{name}: " if name else ""
    legacy = ", legacy pattern (OpenCV < 4.6)" if spec.legacy_pattern else ""
    return (f"{head}ChArUco {spec.squares[0]} x {spec.squares[1]} squares, square {spec.square_mm:g} mm, "
            f"marker {spec.marker_mm:g} mm, {spec.dictionary}, {id_range_text(spec)}, "
            f"{spec.n_corners} corners{legacy}; board {w:g} x {h:g} mm")


def board_pixels(spec: PlateSpec, px_per_mm: float, margin_mm: float = 0.0) -> tuple[int, int]:
    """Width and height in pixels of the rendered board with its margins."""
    w, h = spec.size_mm
    return (int(round((w + 2 * margin_mm) * px_per_mm)), int(round((h + 2 * margin_mm) * px_per_mm)))


def render_board(spec: PlateSpec, px_per_mm: float, margin_mm: float = 0.0,
                 max_pixels: int = MAX_BOARD_PIXELS) -> np.ndarray:
    """The plate as an 8-bit black-and-white image, every edge within half a pixel of its true place.

    Parameters
    ----------
    spec : the plate.
    px_per_mm : resolution (``dpi / 25.4``).
    margin_mm : white quiet zone around the board [mm].
    max_pixels : refuse images larger than this (width x height).
    """
    if not (px_per_mm > 0 and np.isfinite(px_per_mm)):
        raise GeometryError(f"the resolution must be positive, got {px_per_mm} px/mm", field="dpi")
    if margin_mm < 0:
        raise GeometryError(f"the margin must not be negative, got {margin_mm} mm", field="margin_mm")
    fw, fh = ((v + 2 * margin_mm) * px_per_mm for v in spec.size_mm)
    if not (np.isfinite(fw) and np.isfinite(fh)) or fw * fh > max_pixels:
        raise GeometryError(f"the board would be {fw:.4g} x {fh:.4g} px, over the limit of {max_pixels} "
                            "pixels; choose a lower dpi", field="dpi")
    W, H = board_pixels(spec, px_per_mm, margin_mm)
    if W * H > max_pixels:
        raise GeometryError(f"the board would be {W} x {H} px, over the limit of {max_pixels} pixels; "
                            "choose a lower dpi", field="dpi")
    img = np.full((H, W), 255, np.uint8)
    board = make_board(spec)

    def edge(v_mm: float) -> int:  # pixel boundary nearest a position [mm from the board origin]
        return int(round((v_mm + margin_mm) * px_per_mm))

    def fill(x0, y0, x1, y1, value):
        img[edge(y0):edge(y1), edge(x0):edge(x1)] = value

    marker_squares = set()
    objs = [np.asarray(o, float).reshape(4, 3) for o in board.getObjPoints()]
    s = spec.square_mm
    for o in objs:
        marker_squares.add((int(o[:, 0].mean() // s), int(o[:, 1].mean() // s)))
    for j in range(spec.squares[1]):
        for i in range(spec.squares[0]):
            if (i, j) not in marker_squares:
                fill(i * s, j * s, (i + 1) * s, (j + 1) * s, 0)
    dictionary = board.getDictionary()
    cells = dictionary.markerSize + 2  # one border bit on each side, as OpenCV draws it
    for o, mid in zip(objs, np.asarray(board.getIds()).reshape(-1)):
        bits = cv2.aruco.generateImageMarker(dictionary, int(mid), cells, borderBits=1)
        x0, y0 = o[0, 0], o[0, 1]
        step = (o[1, 0] - o[0, 0]) / cells
        for r in range(cells):
            for c in range(cells):
                fill(x0 + c * step, y0 + r * step, x0 + (c + 1) * step, y0 + (r + 1) * step, bits[r, c])
    return img


def board_png(spec: PlateSpec, dpi: float, margin_mm: float = 10.0) -> bytes:
    """PNG of the board at ``dpi`` with a ``pHYs`` chunk of ``round(dpi / 0.0254)`` pixels per metre."""
    from PIL import Image  # deferred: Pillow only for the PNG board

    img = render_board(spec, dpi / MM_PER_INCH, margin_mm)
    buf = io.BytesIO()
    Image.fromarray(img, mode="L").save(buf, format="PNG", dpi=(float(dpi), float(dpi)), optimize=False)
    return buf.getvalue()


def pdf_page_mm(spec: PlateSpec, margin_mm: float = 10.0) -> tuple[float, float]:
    """Page size of :func:`board_pdf` [mm]: board plus margins, plus the caption band below."""
    w, h = spec.size_mm
    return (max(w, PDF_MIN_CONTENT_MM) + 2 * margin_mm, h + 2 * margin_mm + CAPTION_MM)


def board_pdf(spec: PlateSpec, margin_mm: float = 10.0, name: str | None = None) -> bytes:
    """One-page PDF with the board at exact physical size, its caption and a 100 mm scale bar.

    The page is :func:`pdf_page_mm` (board + ``margin_mm`` on every side, at least
    ``PDF_MIN_CONTENT_MM`` wide, plus ``CAPTION_MM`` below). Print at 100 % ("actual size").
    """
    import matplotlib  # deferred: matplotlib (~0.4 s) loads on the first figure

    matplotlib.use("Agg")
    from matplotlib.figure import Figure  # deferred: matplotlib (~0.4 s) loads on the first figure

    w, h = spec.size_mm
    pw, ph = pdf_page_mm(spec, margin_mm)
    if not (pw <= PDF_MAX_PAGE_MM and ph <= PDF_MAX_PAGE_MM):
        raise GeometryError(f"the PDF page would be {pw:.6g} x {ph:.6g} mm; PDF pages are at most "
                            f"{PDF_MAX_PAGE_MM:g} mm (200 in) on a side", field="square_mm")
    ppm = min(PDF_PX_PER_MM, float(np.sqrt(PDF_MAX_PIXELS / (w * h))))
    img = render_board(spec, ppm, 0.0)
    fig = Figure(figsize=(pw / MM_PER_INCH, ph / MM_PER_INCH))
    x0 = (pw - w) / 2  # centred across; margin_mm from the top
    y0 = ph - margin_mm - h  # from the bottom of the page
    ax = fig.add_axes((x0 / pw, y0 / ph, w / pw, h / ph))
    ax.imshow(img, cmap="gray", vmin=0, vmax=255, interpolation="none", aspect="auto",
              extent=(0, w, h, 0), resample=False)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_axis_off()

    # page overlay in mm (origin bottom-left of the page)
    ov = fig.add_axes((0, 0, 1, 1), facecolor="none")
    ov.set_xlim(0, pw)
    ov.set_ylim(0, ph)
    ov.set_axis_off()
    crop, gap = 4.0, 1.5  # crop marks outside the board corners
    for cx, cy, sx, sy in ((x0, y0 + h, -1, 1), (x0 + w, y0 + h, 1, 1), (x0, y0, -1, -1), (x0 + w, y0, 1, -1)):
        ov.plot([cx + sx * gap, cx + sx * (gap + crop)], [cy, cy], color="0.5", lw=0.3)
        ov.plot([cx, cx], [cy + sy * gap, cy + sy * (gap + crop)], color="0.5", lw=0.3)
    text_top = y0 - 5.0
    chars = max(40, int((pw - 2 * margin_mm) / 1.25))  # DejaVu Sans at 6.5 pt: about 1.2 mm a character
    lines = textwrap.wrap(caption(spec, name), chars)[:2]
    ov.text(margin_mm, text_top, "\n".join(lines), fontsize=6.5, va="top", ha="left", family="DejaVu Sans",
            linespacing=1.3)
    note = textwrap.wrap("Print at 100 % (actual size, no 'fit to page'). The bar below must measure 100 mm; "
                         f"each square {spec.square_mm:g} mm.", int(chars * 1.15))[:2]
    ov.text(margin_mm, text_top - 8.5, "\n".join(note), fontsize=5.5, va="top", ha="left", color="0.25",
            family="DejaVu Sans", linespacing=1.3)
    bar_y = text_top - 21.0
    ov.plot([margin_mm, margin_mm + 100], [bar_y, bar_y], color="k", lw=0.8, solid_capstyle="butt")
    for k in range(11):
        t = 2.5 if k % 5 == 0 else 1.5
        ov.plot([margin_mm + 10 * k] * 2, [bar_y, bar_y + t], color="k", lw=0.4)
    ov.text(margin_mm, bar_y - 1.2, "0", fontsize=5, va="top", ha="center", family="DejaVu Sans")
    ov.text(margin_mm + 100, bar_y - 1.2, "100 mm", fontsize=5, va="top", ha="center", family="DejaVu Sans")
    buf = io.BytesIO()
    fig.savefig(buf, format="pdf", dpi=ppm * MM_PER_INCH, metadata={
        "Title": f"ChArUco board{' ' + name if name else ''}", "Subject": caption(spec, name),
        "Creator": "chaincal"})
    return buf.getvalue()
