"""The replay's image files: milliseconds and bytes per frame for the PNG and GIF encoding simulate does.

Frames like simulate's (640 x 480, flat-shaded boxes; a smooth depth map with
holes) are encoded by src/viewsel/io/media.py (Pillow at zlib level
``media.PNG_LEVEL``), beside Pillow at its default level 6 and, as the floor any
encoder pays, zlib level 1 over the raw pixel bytes alone.
"""

from __future__ import annotations

import io
import time
import zlib

import numpy as np
from PIL import Image

from viewsel.io import media


def _frames(h: int = 480, w: int = 640) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    rgb = np.full((h, w, 3), 200, np.uint8)
    for _ in range(40):
        y, x = rng.integers(0, h - 60), rng.integers(0, w - 80)
        rgb[y:y + 60, x:x + 80] = rng.integers(0, 255, 3)
    yy, xx = np.mgrid[0:h, 0:w]
    depth = 1.5 + 0.002 * xx + 0.001 * yy
    depth[100:200, 100:300] = np.inf
    return rgb, depth


def _time(fn, n: int = 40) -> tuple[float, int]:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        data = fn()
    return (time.perf_counter() - t0) / n * 1000.0, len(data)


def _pil_png(a: np.ndarray, level: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG", compress_level=level)
    return buf.getvalue()


def main() -> None:
    rgb, depth = _frames()
    mm = (np.minimum(np.where(np.isfinite(depth), depth * 1000.0, 0.0), 65535.0)).astype(np.uint16)
    rows = [
        ("RGB PNG, media.png", lambda: media.png(rgb)),
        ("RGB PNG, Pillow level 6", lambda: _pil_png(rgb, 6)),
        ("RGB, zlib level 1 of the raw bytes", lambda: zlib.compress(rgb.tobytes(), 1)),
        ("depth PNG, media.depth_png", lambda: media.depth_png(depth.copy())),
        ("depth PNG, Pillow level 6", lambda: _pil_png(mm, 6)),
        ("depth, zlib level 1 of the raw bytes", lambda: zlib.compress(mm.tobytes(), 1)),
    ]
    frames = [media.gif_frame(rgb) for _ in range(10)]
    rows.append(("GIF of 10 frames, media.gif (per frame)", lambda: media.gif(frames)))
    print(f"{'encoding (640 x 480)':<42}{'ms':>8}{'bytes':>10}")
    for name, fn in rows:
        ms, n = _time(fn)
        if name.startswith("GIF"):
            ms, n = ms / 10, n // 10
        print(f"{name:<42}{ms:>8.2f}{n:>10,}")


if __name__ == "__main__":
    main()
