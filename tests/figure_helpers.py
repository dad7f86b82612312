"""What the figure tests measure on a drawn figure: its renderer, overlapping boxes."""

from __future__ import annotations


def rendered(fig):
    """The renderer of ``fig`` (an Agg canvas), after drawing it."""
    fig.canvas.draw() if hasattr(fig.canvas, "draw") else None
    return fig.canvas.get_renderer()


def overlaps(a, b) -> bool:
    """Whether the boxes ``a`` and ``b`` (matplotlib Bbox) overlap."""
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1
