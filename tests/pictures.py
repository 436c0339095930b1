"""Checks on a written PNG: its size in pixels, and that something is drawn on it."""
from pathlib import Path

import numpy as np


def drawn_png(path: Path) -> tuple[int, int]:
    """(height, width) of a PNG that is not blank: at least 1 % of its pixels differ from its most common colour
    (the background) and they take more than a few colours (lines, bars, text). Fails the test otherwise."""
    from matplotlib.image import imread

    path = Path(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{path}: not a PNG"
    rgb = np.asarray(imread(path))[..., :3]
    pixels = (np.round(rgb.reshape(-1, 3) * 255).astype(np.int64) * (1, 256, 65536)).sum(axis=1)
    colours, counts = np.unique(pixels, return_counts=True)
    assert 1 - counts.max() / pixels.size >= 0.01, f"{path}: blank (one colour covers nearly all of it)"
    assert len(colours) > 8, f"{path}: only {len(colours)} colours"
    return rgb.shape[0], rgb.shape[1]
