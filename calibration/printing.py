"""Printable calibration targets at exact physical scale: PDF and PNG.

Every page is drawn in millimetres on a figure exactly the paper's size, so
the PDF prints at the stated size when printed at 100 % ("actual size", no
fit-to-page), and the PNG carries its resolution (dots per inch) so it prints
the same. Each page has a 100 mm ruler (across and down) to check the printer
before the target is used: measure it, and if it is not 100 mm, the square
size in the config must be the measured one.

Targets: a chessboard, a ChArUco board (current or legacy layout), and the
ArUco marker sheets for ``calibrate table`` with a placement sketch of where
each marker goes on the table.
"""
from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backends.backend_pdf import PdfPages  # noqa: E402
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from arena.atomic import atomic_write_many  # noqa: E402
from arena.errors import ConfigError  # noqa: E402

from .boardspec import describe_board, format_board, toml_lines  # noqa: E402
from .config import BoardConfig, MarkerPosition, TableCalConfig  # noqa: E402

PAPERS = {"A4": (210.0, 297.0), "A3": (297.0, 420.0), "A2": (420.0, 594.0), "letter": (215.9, 279.4),
          "tabloid": (279.4, 431.8)}
MARGIN_MM = 6.0           # printers do not print to the paper's edge
LEFT_MM = 11.0            # left of the target: the ruler down the page
BELOW_MM = 17.0           # below the target: the ruler across and three lines of text
_EPS = 0.01               # mm: black cells overlap their black neighbours so no seam shows


@dataclass(frozen=True)
class Page:
    """One page: its size (mm) and where the target's origin landed on it (mm from the top-left)."""
    width_mm: float
    height_mm: float
    origin_mm: tuple[float, float]


def _new_page(w_mm: float, h_mm: float):
    fig = plt.figure(figsize=(w_mm / 25.4, h_mm / 25.4))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, w_mm)
    ax.set_ylim(h_mm, 0)  # y down, like the printed page and an image
    ax.set_axis_off()
    ax._kb_rects, ax._kb_lines = [], []
    return fig, ax


def _rect(ax, x, y, w, h):
    """A black rectangle (mm); drawn with all the others in one collection by :func:`_ink`."""
    ax._kb_rects.append(((x, y), (x + w, y), (x + w, y + h), (x, y + h)))


def _ink(ax) -> None:
    ax.add_collection(PolyCollection(ax._kb_rects, facecolors="k", edgecolors="none", linewidths=0))
    ax.add_collection(LineCollection(ax._kb_lines, colors="k", linewidths=0.25))
    ax._kb_rects, ax._kb_lines = [], []


def _cells(ax, bits: np.ndarray, x0: float, y0: float, cell: float) -> None:
    """Black cells of a bit image (0 = black), each overlapping a black right / lower neighbour."""
    rows, cols = bits.shape
    for j in range(rows):
        for i in range(cols):
            if bits[j, i]:
                continue
            ex = _EPS if i + 1 < cols and not bits[j, i + 1] else 0.0
            ey = _EPS if j + 1 < rows and not bits[j + 1, i] else 0.0
            _rect(ax, x0 + i * cell, y0 + j * cell, cell + ex, cell + ey)


def _ruler(ax, x0: float, y0: float, vertical: bool = False, length: float = 100.0) -> None:
    """A ruler of ``length`` mm with 1, 5 and 10 mm ticks from (x0, y0), ticks away from the target
    (down for one across, left for one down the page)."""
    lw = 0.4
    if vertical:
        ax.plot([x0, x0], [y0, y0 + length], "k-", lw=lw)
    else:
        ax.plot([x0, x0 + length], [y0, y0], "k-", lw=lw)
    for mm in range(int(length) + 1):
        t = 3.0 if mm % 10 == 0 else (2.0 if mm % 5 == 0 else 1.2)
        if vertical:
            ax._kb_lines.append(((x0 - t, y0 + mm), (x0, y0 + mm)))
        else:
            ax._kb_lines.append(((x0 + mm, y0), (x0 + mm, y0 + t)))
        if mm % 10 == 0:
            if vertical:
                ax.text(x0 - 3.5, y0 + mm, str(mm), fontsize=3.5, va="center", ha="right")
            else:
                ax.text(x0 + mm, y0 + 3.5, str(mm), fontsize=3.5, ha="center", va="top")
    label = f"{length:g} mm: check with a ruler"
    if vertical:
        ax.text(x0 - 7.5, y0 + length / 2, label, fontsize=4, rotation=90, va="center", ha="center")
    else:
        ax.text(x0 + length + 2, y0 + 1, label, fontsize=4, va="center", ha="left")


def _paper(paper: str, need_w: float, need_h: float) -> tuple[float, float]:
    """Paper size (w, h) mm, turned to fit ``need`` mm; ``fit`` makes a page just that big."""
    if paper == "fit":
        return need_w, need_h
    key = next((k for k in PAPERS if k.lower() == paper.lower()), None)
    if key is None:
        raise ConfigError(None, "--paper", f"must be one of {', '.join(PAPERS)}, fit; got {paper!r}")
    a, b = PAPERS[key]
    for w, h in ((a, b), (b, a)):
        if need_w <= w and need_h <= h:
            return w, h
    raise ConfigError(None, "--paper", f"the target needs {need_w:.0f} x {need_h:.0f} mm with margins and "
                                       f"rulers; {key} is {a:g} x {b:g} mm. Use a larger paper or --paper fit "
                                       "(a page just that size, for a print shop)")


def _frame(ax, x0: float, y0: float, tw: float, th: float, lines: Sequence[str]) -> None:
    """Rulers just below and left of the target (x0, y0, tw, th: mm), the description under it."""
    ry = y0 + th + 3.0
    _ruler(ax, x0, ry, length=min(100.0, float(int(tw))))
    _ruler(ax, x0 - 2.0, y0, vertical=True, length=min(100.0, float(int(th))))
    ax.text(x0, ry + 6.0, "\n".join(lines), fontsize=4.5, va="top", ha="left", family="monospace")


# --------------------------------------------------------------------------- boards

def _charuco(b: BoardConfig):
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, b.dictionary))
    board = cv2.aruco.CharucoBoard((b.cols, b.rows), b.square, b.marker, d)
    board.setLegacyPattern(bool(b.legacy))
    return board, d


def _draw_board(ax, b: BoardConfig, x0: float, y0: float) -> tuple[float, float]:
    """Draw the board with its top-left outer corner at (x0, y0) mm; returns its size (mm)."""
    sq = b.square * 1000.0
    if b.type == "chessboard":
        nx, ny = b.cols + 1, b.rows + 1
        for j in range(ny):
            for i in range(nx):
                if (i + j) % 2 == 0:
                    _rect(ax, x0 + i * sq, y0 + j * sq, sq, sq)
        return nx * sq, ny * sq
    board, d = _charuco(b)
    # Squares holding a marker are white; the others black (OpenCV's own layout, legacy or not).
    px = 40
    img = board.generateImage((b.cols * px, b.rows * px), marginSize=0, borderBits=1)
    for j in range(b.rows):
        for i in range(b.cols):
            if img[j * px + 2, i * px + 2] < 128:
                _rect(ax, x0 + i * sq, y0 + j * sq, sq, sq)
    cells = d.markerSize + 2
    for mid, corners in zip(np.asarray(board.getIds()).ravel(), board.getObjPoints()):
        c = np.asarray(corners).reshape(4, 3) * 1000.0
        bits = cv2.aruco.generateImageMarker(d, int(mid), cells, borderBits=1) > 127
        _cells(ax, bits, x0 + c[0, 0], y0 + c[0, 1], (c[1, 0] - c[0, 0]) / cells)
    return b.cols * sq, b.rows * sq


def board_origin_mm(b: BoardConfig) -> tuple[float, float]:
    """Where the board's object-point origin is, from its top-left outer corner (mm).

    A chessboard's origin is its first inner corner; a ChArUco board's is its outer corner.
    """
    sq = b.square * 1000.0
    return (sq, sq) if b.type == "chessboard" else (0.0, 0.0)


def _figure_bytes(fig, dpi: int) -> tuple[bytes, bytes]:
    for ax in fig.axes:
        _ink(ax)
    pdf, png = io.BytesIO(), io.BytesIO()
    fig.savefig(pdf, format="pdf")
    fig.savefig(png, format="png", dpi=dpi)
    plt.close(fig)
    return pdf.getvalue(), png.getvalue()


def board_target(b: BoardConfig, out_stem: str | Path, *, paper: str = "A4", dpi: int = 300) -> tuple[list[Path], Page]:
    """Write ``<stem>.pdf`` and ``<stem>.png`` of a board at exact scale.

    Returns
    -------
    (files written, Page)
        The page's size and where the board's origin is on it (mm), to check a print or its PNG.
    """
    sq = b.square * 1000.0
    tw, th = (b.cols + 1) * sq, (b.rows + 1) * sq
    if b.type == "charuco":
        tw, th = b.cols * sq, b.rows * sq
    # A white quiet zone keeps the markers in the outer squares findable.
    quiet = min(0.25 * sq, 10.0) if b.type == "charuco" else 0.0
    need_w = 2 * MARGIN_MM + LEFT_MM + tw + 2 * quiet
    need_h = 2 * MARGIN_MM + BELOW_MM + th + 2 * quiet
    w_mm, h_mm = _paper(paper, max(need_w, 150.0), max(need_h, 120.0))
    fig, ax = _new_page(w_mm, h_mm)
    x0 = max(MARGIN_MM + LEFT_MM + quiet, (w_mm - tw) / 2)
    y0 = max(MARGIN_MM + quiet, (h_mm - BELOW_MM - th) / 2)
    _draw_board(ax, b, x0, y0)
    lines = [describe_board(b), f"--board {format_board(b)}",
             "print at 100 % (actual size, no fit to page); a ruler that is not 100 mm: measure the squares"]
    _frame(ax, x0 - quiet, y0, tw + 2 * quiet, th + quiet, lines)
    pdf, png = _figure_bytes(fig, dpi)
    stem = Path(out_stem)
    written = atomic_write_many({stem.with_suffix(".pdf"): pdf, stem.with_suffix(".png"): png})
    ox, oy = board_origin_mm(b)
    return written, Page(w_mm, h_mm, (x0 + ox, y0 + oy))


# --------------------------------------------------------------------------- table markers

def _marker_cell(ax, dictionary, mid: int, x0: float, y0: float, side: float, label: str) -> None:
    """One marker (black border side ``side`` mm) with its quiet zone, centre ticks and label."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    cells = d.markerSize + 2
    bits = cv2.aruco.generateImageMarker(d, int(mid), cells, borderBits=1) > 127
    _cells(ax, bits, x0, y0, side / cells)
    cx, cy = x0 + side / 2, y0 + side / 2
    q = side / cells  # quiet zone of one cell, then the ticks
    for s in (-1, 1):
        ax.plot([cx, cx], [cy + s * (side / 2 + q), cy + s * (side / 2 + q + 5)], "k-", lw=0.3)
        ax.plot([cx + s * (side / 2 + q), cx + s * (side / 2 + q + 5)], [cy, cy], "k-", lw=0.3)
    ax.annotate("", (cx, y0 - q - 7), (cx, y0 - q - 1.5), arrowprops=dict(arrowstyle="->", lw=0.4))
    ax.text(cx + 1.5, y0 - q - 5, "table +y", fontsize=4, va="center")
    ax.text(cx, y0 + side + q + 7, label, fontsize=6, ha="center", va="top")


def _sketch(ax, w_mm, h_mm, markers: Sequence[MarkerPosition], table_w: float, table_h: float, size: float,
            lines: Sequence[str]) -> None:
    """The table from above (to scale on the page, not life size) with each marker where it goes."""
    avail_w, avail_h = w_mm - 2 * MARGIN_MM - 20, h_mm - 2 * MARGIN_MM - 70
    s = min(avail_w / (table_w * 1000), avail_h / (table_h * 1000))
    tw, th = table_w * 1000 * s, table_h * 1000 * s
    x0, y0 = (w_mm - tw) / 2, MARGIN_MM + 20

    def page(x, y):  # table metres (origin centre, y up) -> page mm
        return x0 + tw / 2 + x * 1000 * s, y0 + th / 2 - y * 1000 * s

    ax.add_patch(Rectangle((x0, y0), tw, th, fill=False, lw=0.8, edgecolor="k"))
    ax.text(w_mm / 2, MARGIN_MM + 6, "Where the markers go (table seen from above, from the camera)",
            fontsize=9, ha="center")
    ax.text(w_mm / 2, MARGIN_MM + 12, f"table {table_w:g} x {table_h:g} m; origin at the centre, x right, y up; "
            f"markers {size * 1000:g} mm, their arrow towards +y", fontsize=6, ha="center")
    ox, oy = page(0, 0)
    ax.annotate("", page(0.12 * table_w, 0), (ox, oy), arrowprops=dict(arrowstyle="->", lw=0.6, color="tab:red"))
    ax.annotate("", page(0, 0.12 * table_w), (ox, oy), arrowprops=dict(arrowstyle="->", lw=0.6, color="tab:green"))
    ax.text(*page(0.13 * table_w, 0), "x", fontsize=6, color="tab:red", va="center")
    ax.text(*page(0, 0.13 * table_w), "y", fontsize=6, color="tab:green", ha="center", va="bottom")
    half = max(size * 1000 * s / 2, 1.5)
    for m in markers:
        px, py = page(m.x, m.y)
        ax.add_patch(Rectangle((px - half, py - half), 2 * half, 2 * half, facecolor="0.2", edgecolor="none"))
        ax.text(px, py + half + 1.5, f"id {m.id}\n({m.x:+.3f}, {m.y:+.3f}) m", fontsize=5, ha="center", va="top")
    ax.text(MARGIN_MM, y0 + th + 14, "\n".join(lines), fontsize=5, va="top", ha="left", family="monospace")


def table_markers_toml(cfg: TableCalConfig, markers: Sequence[MarkerPosition]) -> str:
    """The ``[calibration.table]`` lines for the marker sheet (positions to be measured and corrected)."""
    rows = ",\n".join(f"    {{id = {m.id}, x = {m.x:.4f}, y = {m.y:.4f}}}" for m in markers)
    return (f'[calibration.table]\ndictionary = "{cfg.dictionary}"\nmarker_size = {cfg.marker_size:.10g}'
            f"             # m, black border side\nmarkers = [\n{rows},\n]\n")


def marker_sheets(cfg: TableCalConfig, markers: Sequence[MarkerPosition], table_w: float, table_h: float,
                  out_stem: str | Path, *, paper: str = "A4", dpi: int = 300) -> list[Path]:
    """The table's marker sheets.

    Parameters
    ----------
    cfg : dictionary and marker size (m) of ``[calibration.table]``
    markers : ids and table positions (m) for the placement sketch and labels
    table_w, table_h : table size, m
    out_stem : ``<stem>.pdf`` and ``<stem>_pN.png`` are written
    paper, dpi : paper name (or ``fit``) and the PNGs' resolution

    Returns
    -------
    list of Path
        The PDF (placement sketch, then the markers at exact size) and one PNG per page.
    """
    side = cfg.marker_size * 1000.0
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, cfg.dictionary))
    cells = d.markerSize + 2
    if max((m.id for m in markers), default=0) >= d.bytesList.shape[0]:
        raise ConfigError(None, "calibration.table.markers", f"ids must be below {d.bytesList.shape[0]} for "
                                                             f"{cfg.dictionary}")
    pitch_x = side + 2 * side / cells + 24.0
    pitch_y = side + 2 * side / cells + 30.0
    w_mm, h_mm = _paper(paper, 2 * MARGIN_MM + BELOW_MM + pitch_x,
                        2 * MARGIN_MM + BELOW_MM + 20 + pitch_y)
    nx = max(1, int((w_mm - 2 * MARGIN_MM) // pitch_x))
    ny = max(1, int((h_mm - 2 * MARGIN_MM - 30) // pitch_y))
    lines = table_markers_toml(cfg, markers).splitlines()
    figs = []
    fig, ax = _new_page(*PAPERS["A4"] if paper == "fit" else (w_mm, h_mm))
    sw, sh = (PAPERS["A4"] if paper == "fit" else (w_mm, h_mm))
    _sketch(ax, sw, sh, markers, table_w, table_h, cfg.marker_size, lines)
    figs.append(fig)
    per = nx * ny
    for start in range(0, len(markers), per):
        fig, ax = _new_page(w_mm, h_mm)
        chunk = markers[start:start + per]
        x_left = (w_mm - nx * pitch_x) / 2
        for k, m in enumerate(chunk):
            i, j = k % nx, k // nx
            x0 = x_left + i * pitch_x + (pitch_x - side) / 2
            y0 = MARGIN_MM + 12 + j * pitch_y + side / cells
            _marker_cell(ax, cfg.dictionary, m.id, x0, y0, side,
                         f"id {m.id} at ({m.x:+.3f}, {m.y:+.3f}) m  {cfg.dictionary}, {side:g} mm")
        ry = h_mm - MARGIN_MM - 14
        _ruler(ax, MARGIN_MM + LEFT_MM, ry)
        ax.text(MARGIN_MM + LEFT_MM, ry - 3, "print at 100 % (actual size); cut along the quiet "
                "zone, lay each marker with its centre on the measured point and its arrow towards table +y",
                fontsize=5, va="bottom")
        figs.append(fig)
    for f in figs:
        _ink(f.axes[0])
    pdf = io.BytesIO()
    with PdfPages(pdf) as pp:
        for f in figs:
            pp.savefig(f)
    stem = Path(out_stem)
    files = {stem.with_suffix(".pdf"): pdf.getvalue()}
    for k, f in enumerate(figs):
        png = io.BytesIO()
        f.savefig(png, format="png", dpi=dpi if k else 150)
        plt.close(f)
        files[stem.parent / f"{stem.name}_p{k + 1}.png"] = png.getvalue()
    return atomic_write_many(files)
