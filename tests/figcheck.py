"""Checks on figures that can fail: what a PNG decodes to, a legend's entries, and pyplot's
open figures (imported by the plot tests; not a test module)."""

from __future__ import annotations

from contextlib import contextmanager


def png_shape(path) -> tuple[int, int]:
    """(height, width) in pixels of the PNG at ``path``, decoded (not just its header)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(path, format="png")
    assert img.ndim == 3 and img.shape[2] in (3, 4), img.shape
    assert img[..., :3].std() > 0.01, "a blank canvas"
    return img.shape[:2]


def assert_png_size(path, width_in: float, height_in: float, dpi: float) -> None:
    """The PNG at ``path`` decodes to a figure of width_in x height_in inches at ``dpi``."""
    h, w = png_shape(path)
    assert abs(w - width_in * dpi) <= 1 and abs(h - height_in * dpi) <= 1, ((w, h), (width_in * dpi, height_in * dpi))


def legend_texts(ax) -> list[str]:
    leg = ax.get_legend()
    assert leg is not None, f"no legend on {ax.get_title()!r}"
    return [t.get_text() for t in leg.get_texts()]


@contextmanager
def no_new_pyplot_figures():
    """Fail if the block leaves a new figure open in pyplot."""
    import matplotlib.pyplot as plt

    before = set(plt.get_fignums())
    yield
    assert set(plt.get_fignums()) <= before, "a figure was left open"


def close_all():
    import matplotlib.pyplot as plt

    plt.close("all")
