"""Images and animations as bytes, encoded by Pillow: PNG (8-bit RGB, 16-bit depth) and looping GIFs.

PNGs are written at zlib level 1 (``PNG_LEVEL``): a replay writes many
flat-shaded frames, and level 1 is the fastest that still compresses them.
bench/bench_media.py prints the figures: on a 640 x 480 frame Pillow takes
about 4 ms (RGB) and 8 ms (depth), where zlib alone over the raw bytes takes
1.4 and 2.2 ms, so a hand-written encoder could save at most a few ms per
frame, spread over the render workers; the maintained one is kept.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

PNG_LEVEL = 1
"""zlib level of every PNG (0 none .. 9 smallest)."""


def png(array: np.ndarray) -> bytes:
    """PNG bytes of an RGB image (H, W, 3) uint8 or a 16-bit grayscale image (H, W) uint16."""
    a = np.ascontiguousarray(array)
    if not ((a.dtype == np.uint16 and a.ndim == 2) or (a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3)):
        raise ValueError(f"png takes (H, W, 3) uint8 or (H, W) uint16, not {a.shape} {a.dtype}")
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG", compress_level=PNG_LEVEL)
    return buf.getvalue()


def depth_png(depth: np.ndarray) -> bytes:
    """A RealSense-style depth PNG of depth (H, W) metres along the optical axis: 16-bit millimetres, 0 where
    there is no return (inf), truncated to the millimetre, at most 65535."""
    mm = depth * 1000.0
    mm[~np.isfinite(mm)] = 0.0
    np.minimum(mm, 65535.0, out=mm)
    return png(mm.astype(np.uint16))


def gif_frame(rgb: np.ndarray) -> Image.Image:
    """An RGB frame (H, W, 3) uint8 as a GIF frame: a palette image of its own 256 colours, by Pillow's fast
    octree (the default median cut took most of the stage's encoding time). Made where the frame is rendered, so
    render workers quantise their own frames and send a third of the bytes."""
    return Image.fromarray(rgb).quantize(256, method=Image.Quantize.FASTOCTREE)


def gif(frames: list[Image.Image], fps: float = 8.0) -> bytes:
    """A looping GIF of ``gif_frame`` images at ``fps`` frames per second."""
    buf = io.BytesIO()
    frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return buf.getvalue()
