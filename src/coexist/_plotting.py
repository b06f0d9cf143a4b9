"""Matplotlib without a display, and the grid of image panels the snapshot figures share."""

from __future__ import annotations

from typing import Any


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (files only: no display is needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def panel_grid(n: int, cols: int = 3) -> tuple[Any, list[Any]]:
    """A figure of ``n`` image panels, ``cols`` to a row, axes off: ``(figure, axes)``, the
    axes in reading order (``n`` of them; any spare ones of the last row stay blank)."""
    plt = pyplot()
    cols = min(cols, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.7 * rows), squeeze=False)
    flat = list(axes.ravel())
    for ax in flat:
        ax.axis("off")
    return fig, flat[:n]
