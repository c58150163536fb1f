"""A print of the board at exact scale (PDF, SVG or PNG), with a ruler to check the print."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
from matplotlib.patches import Rectangle

from aerobridge.vision.board import Board, marker_image
from aerobridge.vision.errors import BoardError

MM_PER_INCH = 25.4
PAGE_MARGIN_MM = 15.0
RULER_MM = 100
SIDE_NAMES = {
    "front": "FRONT (+y)",
    "back": "BACK (-y)",
    "left": "LEFT (-x)",
    "right": "RIGHT (+x)",
}


def render_board_print(board: Board, out: Path, dpi: int = 300) -> None:
    """Write the board to ``out`` (.pdf, .svg or .png) at 1:1 scale.

    The page is the plate plus margins; markers are drawn cell by cell as vector squares; a
    100 mm ruler with millimetre ticks sits under the plate so the print scale can be checked.
    """
    suffix = out.suffix.lower()
    if suffix not in (".pdf", ".svg", ".png"):
        raise BoardError(f"{out}: output must be .pdf, .svg or .png")
    pw_mm, ph_mm = (v * 1e3 for v in board.plate_size_m)
    page_w = pw_mm + 2 * PAGE_MARGIN_MM
    page_h = ph_mm + 2 * PAGE_MARGIN_MM + 25.0  # room for the ruler and caption
    fig = plt.figure(figsize=(page_w / MM_PER_INCH, page_h / MM_PER_INCH), dpi=dpi)
    # One axes covering the page exactly, in millimetres: data units are print millimetres.
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0, page_w)
    ax.set_ylim(0, page_h)
    ax.set_aspect("equal")
    ax.axis("off")
    ox = PAGE_MARGIN_MM + pw_mm / 2  # plate centre on the page
    oy = PAGE_MARGIN_MM + 25.0 + ph_mm / 2
    ax.add_patch(
        Rectangle((ox - pw_mm / 2, oy - ph_mm / 2), pw_mm, ph_mm, fill=False, lw=0.3, ec="0.6")
    )
    cells = board.marker_bits + 2
    for m in board.markers:
        bits = marker_image(board, m.id, 1) > 127
        s = m.size_m * 1e3
        cell = s / cells
        x0 = ox + m.centre_m[0] * 1e3 - s / 2
        y_top = oy + m.centre_m[1] * 1e3 + s / 2
        for r in range(cells):
            for c in range(cells):
                if not bits[r, c]:
                    ax.add_patch(
                        Rectangle(
                            (x0 + c * cell, y_top - (r + 1) * cell), cell, cell, lw=0, fc="black"
                        )
                    )
        label = f"id {m.id}" + (f" {m.name}" if m.name else "") + f" {s:g} mm"
        ax.text(x0, y_top + 1.5, label, fontsize=5, ha="left", va="bottom", color="0.3")
    for name, text in SIDE_NAMES.items():
        if name == "front":
            ax.text(ox, oy + ph_mm / 2 - 3, text, fontsize=6, ha="center", va="top", color="0.4")
        elif name == "back":
            ax.text(ox, oy - ph_mm / 2 + 3, text, fontsize=6, ha="center", va="bottom", color="0.4")
        elif name == "left":
            ax.text(
                ox - pw_mm / 2 + 3,
                oy,
                text,
                fontsize=6,
                ha="left",
                va="center",
                rotation=90,
                color="0.4",
            )
        else:
            ax.text(
                ox + pw_mm / 2 - 3,
                oy,
                text,
                fontsize=6,
                ha="right",
                va="center",
                rotation=-90,
                color="0.4",
            )
    # Ruler: 100 mm, ticks every mm, long ticks every 10 mm.
    rx, ry = PAGE_MARGIN_MM, PAGE_MARGIN_MM + 8.0
    ax.plot([rx, rx + RULER_MM], [ry, ry], color="black", lw=0.4)
    for i in range(RULER_MM + 1):
        h = 4.0 if i % 10 == 0 else (2.5 if i % 5 == 0 else 1.5)
        ax.plot([rx + i, rx + i], [ry, ry + h], color="black", lw=0.25)
        if i % 10 == 0:
            ax.text(rx + i, ry - 1.0, str(i), fontsize=4, ha="center", va="top")
    ax.text(
        rx,
        PAGE_MARGIN_MM - 2,
        f"{board.dictionary_name}; print at 100 % scale: the ruler "
        f"must measure {RULER_MM} mm. Board x right, y front, z up.",
        fontsize=5,
        ha="left",
        va="top",
    )
    try:
        fig.savefig(str(out), dpi=dpi)
    except OSError as err:
        raise BoardError(f"{out}: cannot write: {err}") from err
    finally:
        plt.close(fig)
