"""The report's figures: matplotlib off-screen, and a figure saved as PNG and SVG at once."""

from __future__ import annotations

import io
from pathlib import Path

from viewsel.io.files import atomic_write_bytes


def mpl():
    """matplotlib's pyplot, off-screen, its SVG ids from a fixed salt."""
    import matplotlib

    matplotlib.use("Agg")
    # the SVGs' element ids from a fixed salt (not random), so the same run draws the same bytes
    matplotlib.rcParams["svg.hashsalt"] = "viewsel"
    import matplotlib.pyplot as plt

    return plt


PNG_DPI = 150
"""Resolution of the PNG pictures; each also comes as SVG beside it (the same name, .svg)."""


def save_figure(fig, path: Path, dpi: int = PNG_DPI, svg: bool = True) -> Path:
    """Save a figure atomically as PNG at ``dpi`` and, with ``svg``, as SVG beside it (rendered to memory, then
    renamed); returns the PNG's path."""

    targets = ([("svg", path.with_suffix(".svg"))] if svg else []) + [("png", path)]
    for fmt, target in targets:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=PNG_DPI, bbox_inches="tight", metadata={"Date": None} if fmt == "svg"
                    else None)
        atomic_write_bytes(target, buf.getvalue())
    return path
