"""The one way plotting functions get matplotlib: pyplot on the Agg backend for figures they
make, nothing touched for axes or figures they are given."""

from __future__ import annotations


def pyplot():
    """matplotlib.pyplot, on the non-interactive Agg backend (the figures are written to files)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def axes(ax=None, **subplots_kw):
    """(figure, axes): a new single-axes figure (``plt.subplots(**subplots_kw)``) when ``ax`` is
    None, else ``ax`` and its figure."""
    if ax is None:
        return pyplot().subplots(**subplots_kw)
    return ax.figure, ax


def figure(fig=None, **figure_kw):
    """A new figure (``plt.figure(**figure_kw)``) when ``fig`` is None, else ``fig``."""
    if fig is None:
        return pyplot().figure(**figure_kw)
    return fig
