"""Content checks of the figures the commands write (not only that a file exists)."""

from __future__ import annotations

import numpy as np


def assert_png(path, figsize: tuple[float, float], dpi: float, *, min_coloured: float = 1e-3) -> np.ndarray:
    """The PNG at ``path`` is the figure ``figsize`` [in] at ``dpi``, and shows plotted data.

    Axes, ticks and text are drawn in greys; data (lines, markers, bars, patches) in the colour
    cycle's colours. So a share of strongly coloured pixels (chroma = max - min of RGB above
    0.25) of at least ``min_coloured`` means data were drawn: an empty or all-grey canvas fails.
    Returns the image (height, width, channels), floats in [0, 1].
    """
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    want = (round(figsize[1] * dpi), round(figsize[0] * dpi))
    assert img.shape[:2] == want, f"{path}: {img.shape[:2]} pixels, expected {want}"
    rgb = img[..., :3]
    coloured = float(np.mean(rgb.max(axis=-1) - rgb.min(axis=-1) > 0.25))
    assert coloured >= min_coloured, f"{path}: {coloured:.2e} of the pixels coloured, no data drawn?"
    return img
