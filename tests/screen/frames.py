"""Reading the participant's window back: X framebuffer files and the share of the window the scene fills."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from study.screen.hud import band_heights


def read_xwd(path: Path) -> np.ndarray:
    """An XWD file (Xvfb's -fbdir framebuffer, or ``xwd -root``) as an (H, W, 3) uint8 RGB image; 24/32-bit."""
    data = path.read_bytes()
    header = np.frombuffer(data[:100], dtype=">u4")
    size, width, height = int(header[0]), int(header[4]), int(header[5])
    byte_order, bpp, stride, ncolors = int(header[7]), int(header[11]), int(header[12]), int(header[19])
    masks = [int(m) for m in header[14:17]]
    assert bpp == 32, f"{bpp} bits per pixel"
    start = size + 12 * ncolors
    rows = np.frombuffer(data[start:start + stride * height], dtype="<u4" if byte_order == 0 else ">u4")
    pixels = rows.reshape(height, stride // 4)[:, :width]
    shifts = [(m & -m).bit_length() - 1 for m in masks]
    return np.stack([(pixels & m) >> s for m, s in zip(masks, shifts, strict=True)], axis=-1).astype(np.uint8)


def window_scene_fraction(window: np.ndarray) -> float:
    """Fraction of a participant's window (H, W, 3) that shows the scene: the view's pixels that are not sky
    (the view's top-left corner is sky from the default viewer)."""
    top, bottom = band_heights(window.shape[0])
    view = window[top : window.shape[0] - bottom].astype(int)
    sky = view[2, 2]
    scene = np.abs(view - sky).sum(axis=-1) > 12
    return float(scene.sum() / (window.shape[0] * window.shape[1]))
