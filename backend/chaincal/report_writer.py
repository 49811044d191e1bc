"""A4 pages of flowing text, tables and figures (matplotlib's PDF backend, TrueType text)."""

from __future__ import annotations

import io
import textwrap
from typing import Any, Sequence

import numpy as np

from . import __version__
from .studies import figure_bytes

__all__ = ["ReportWriter", "A4", "MARGIN", "LINE", "fmt_num"]

A4 = (8.27, 11.69)
MARGIN = 0.6  # inch
LINE = 0.155  # inch per line at 7.5 pt monospace


def fmt_num(x: Any, nd: int = 3) -> str:
    """``x`` with ``nd`` decimals; ``-`` for None; integers as they are; text unchanged."""
    if x is None:
        return "-"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    try:
        return f"{float(x):.{nd}f}"
    except (TypeError, ValueError):
        return str(x)


HEADER_PT = 7.0


def text_width_pt(text: str, size_pt: float = HEADER_PT) -> float:
    """Width [pt] of ``text`` set in the report's font at ``size_pt``."""
    from matplotlib.font_manager import FontProperties  # deferred: matplotlib (~0.4 s) loads on the first figure
    from matplotlib.textpath import TextToPath  # deferred: as above

    w, _, _ = TextToPath().get_text_width_height_descent(text, FontProperties(size=size_pt), ismath=False)
    return float(w)


def header_title(title: str, page_label: str, size_pt: float = HEADER_PT) -> str:
    """The running title shortened with an ellipsis so that it ends 12 pt before ``page_label``
    on the header line (a long session name would otherwise run over the page number)."""
    room = (A4[0] - 2 * MARGIN) * 72.0 - text_width_pt(page_label, size_pt) - 12.0
    if text_width_pt(title, size_pt) <= room:
        return title
    lo, hi = 0, len(title)
    while lo < hi:  # the longest prefix that fits with the ellipsis
        mid = (lo + hi + 1) // 2
        if text_width_pt(title[:mid].rstrip() + "…", size_pt) <= room:
            lo = mid
        else:
            hi = mid - 1
    return title[:lo].rstrip() + "…"


class ReportWriter:
    """Flowing text, tables and figures on A4 pages of a matplotlib ``PdfPages`` document.

    Parameters
    ----------
    title : running title printed in every page header.
    """

    def __init__(self, title: str):
        import matplotlib  # deferred: matplotlib (~0.4 s) loads on the first figure

        matplotlib.rcParams["pdf.fonttype"] = 42  # TrueType: extractable text
        from matplotlib.backends.backend_pdf import PdfPages  # deferred: matplotlib (~0.4 s) loads on the first figure

        self.title = title
        self.buf = io.BytesIO()
        self.pdf = PdfPages(self.buf, metadata={"Title": title, "Creator": f"chaincal {__version__}"})
        self.page_no = 0
        self.fig = None
        self.y = 0.0
        self.pending: list[tuple[str, float, float]] = []  # headings waiting for what follows them
        self.new_page()

    # ---- pages
    def new_page(self) -> None:
        from matplotlib.figure import Figure  # deferred: matplotlib (~0.4 s) loads on the first figure

        if self.fig is not None:
            self._finish_page()
        self.fig = Figure(figsize=A4)
        self.page_no += 1
        self.y = A4[1] - MARGIN
        page = f"page {self.page_no}"
        self.fig.text(MARGIN / A4[0], (A4[1] - 0.35) / A4[1], header_title(self.title, page), fontsize=7,
                      color="0.35", parse_math=False)
        self.fig.text(1 - MARGIN / A4[0], (A4[1] - 0.35) / A4[1], page, fontsize=7,
                      color="0.35", ha="right")

    def _finish_page(self) -> None:
        self.fig.text(MARGIN / A4[0], 0.3 / A4[1], f"chaincal {__version__}", fontsize=6, color="0.5",
                      parse_math=False)
        self.pdf.savefig(self.fig)

    def _need(self, inches: float) -> None:
        """Room for ``inches`` of content and the headings before it (a heading is never left at
        the foot of a page: it is drawn with the first thing that follows it)."""
        head = sum(gap + size / 72 * 1.5 for _, size, gap in self.pending)
        if self.y - inches - head < MARGIN:
            self.new_page()
        pending, self.pending = self.pending, []
        for s, size, gap in pending:
            self.y -= gap if self.y < A4[1] - MARGIN else 0.0
            self._text(s, size=size, weight="bold", family="sans-serif")
            self.y -= size / 72 * 1.5

    def _text(self, s: str, size: float = 7.5, weight: str = "normal", family: str = "monospace",
              color: str = "black", indent: float = 0.0) -> None:
        # parse_math=False: user text (a session name with "$...$") is printed as it is, never as mathtext
        self.fig.text((MARGIN + indent) / A4[0], self.y / A4[1], s, fontsize=size, weight=weight, parse_math=False,
                      family=family, color=color, va="top")

    # ---- flow
    def heading(self, s: str, level: int = 1) -> None:
        """A heading, kept on the page of the first line, table or figure after it."""
        size = {0: 15, 1: 11.5, 2: 9}[level]
        self.pending.append((s, size, 0.12 if level else 0.0))

    def banner(self, s: str, colour: str) -> None:
        """One line of bold white text on a full-width coloured band (the verdict)."""
        h = 0.32
        self._need(h + 0.08)
        from matplotlib.patches import Rectangle  # deferred: matplotlib (~0.4 s) loads on the first figure

        self.fig.patches.append(Rectangle((MARGIN / A4[0], (self.y - h) / A4[1]), (A4[0] - 2 * MARGIN) / A4[0],
                                          h / A4[1], transform=self.fig.transFigure, facecolor=colour,
                                          edgecolor="none"))
        self.fig.text((MARGIN + 0.12) / A4[0], (self.y - h / 2) / A4[1], s, fontsize=10, weight="bold",
                      family="sans-serif", color="white", va="center", parse_math=False)
        self.y -= h + 0.1

    def para(self, s: str, width: int = 110, color: str = "black") -> None:
        for line in textwrap.wrap(s, width) or [""]:
            self._need(LINE)
            self._text(line, family="sans-serif", size=8, color=color)
            self.y -= LINE * 1.05
        self.y -= 0.04

    def lines(self, rows: Sequence[str], color: str = "black") -> None:
        for r in rows:
            self._need(LINE)
            self._text(r, color=color)
            self.y -= LINE

    def kv(self, pairs: Sequence[tuple[str, Any]]) -> None:
        w = max((len(k) for k, _ in pairs), default=0)
        self.lines([f"{k.ljust(w)}  {v}" for k, v in pairs])
        self.y -= 0.05

    def table(self, header: Sequence[str], rows: Sequence[Sequence[Any]], align: str | None = None) -> None:
        """Monospace table; ``align`` per column ``l``/``r`` (default: first left, rest right)."""
        cells = [[str(c) for c in header]] + [[str(c) for c in r] for r in rows]
        n = len(header)
        align = align or ("l" + "r" * (n - 1))
        widths = [max(len(r[i]) for r in cells) for i in range(n)]

        def fmt(r):
            return "  ".join(c.ljust(w) if a == "l" else c.rjust(w) for c, w, a in zip(r, widths, align))

        self._need(LINE * min(len(cells) + 1, 6))
        self._text(fmt(cells[0]), weight="bold")
        self.y -= LINE
        self.lines(["-" * len(fmt(cells[0]))])
        self.lines([fmt(r) for r in cells[1:]])
        self.y -= 0.08

    def figure(self, src_fig, height_in: float | None = None, dpi: int = 200) -> None:
        """Place a matplotlib figure (rasterised at ``dpi``) at the current position."""
        import matplotlib.image as mpimg  # deferred: matplotlib (~0.4 s) loads on the first figure

        w_in, h_in = src_fig.get_size_inches()
        width = A4[0] - 2 * MARGIN
        height = height_in or width * h_in / w_in
        self._need(height + 0.1)
        img = mpimg.imread(io.BytesIO(figure_bytes(src_fig, "png", dpi=dpi)), format="png")
        ax = self.fig.add_axes([MARGIN / A4[0], (self.y - height) / A4[1], width / A4[0], height / A4[1]])
        ax.imshow(img)
        ax.set_axis_off()
        self.y -= height + 0.12

    def matrix(self, name: str, H: Any, nd: int = 6, nd_last: int | None = None) -> None:
        """A matrix, ``nd`` decimals; ``nd_last`` for the last column (the mm of a 4x4 transform)."""
        H = np.asarray(H, float)
        n = H.shape[1]
        nl = nd if nd_last is None else nd_last

        def cell(j, v):
            return f"{v:14.{nl if j == n - 1 else nd}f}"

        rows = [f"{name} = [" if i == 0 else " " * (len(name) + 4) for i in range(H.shape[0])]
        self.lines([r + "  ".join(cell(j, v) for j, v in enumerate(H[i])) + (" ]" if i == H.shape[0] - 1 else "")
                    for i, r in enumerate(rows)])
        self.y -= 0.06

    def close(self) -> bytes:
        if self.pending:
            self._need(0.0)
        self._finish_page()
        self.pdf.close()
        return self.buf.getvalue()


