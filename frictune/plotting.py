"""Figures: one way to open and to save them, for every ``.plot()`` of the project."""

from __future__ import annotations


def subplots(*args, path=None, **kwargs):
    """``plt.subplots``; with a file to write, the non-interactive Agg backend is used (no
    display needed), otherwise the current one (inline figures in notebooks stay inline)."""
    import matplotlib

    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kwargs)


def stacked(nrows: int = 2, path=None):
    """``nrows`` panels over a shared time axis (the simulators' and studies' layout)."""
    return subplots(nrows, 1, path=path, sharex=True, figsize=(8, 2.6 * nrows), constrained_layout=True)


def finish(fig, path=None, dpi: float | None = 120):
    """Save ``fig`` to ``path`` (format from the suffix) and close it; return the figure."""
    if path is not None:
        import matplotlib.pyplot as plt

        fig.savefig(path, dpi=dpi)
        plt.close(fig)
    return fig
