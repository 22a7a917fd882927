"""Legends that name every mark and sit off the data, shared by every figure the package draws (issue 29).

- :func:`legend_right`: one axes' legend, each label once, outside the axes on its right (``tight_layout`` and
  a tight save make room for it);
- :func:`legend_below`: one legend for a figure of several panels, below them, each label once (the marks of
  every panel: a panel with the same marks as another adds nothing);
- :func:`save_figure`: ``savefig`` with a tight box, so a legend outside the axes is kept in the file.

Every artist that carries data gets a label (artists of one kind share it: the legend shows the first), and a
drawn truth has "truth" in its label.  Nothing here imports matplotlib at import time.
"""

from __future__ import annotations

__all__ = ["DRAWS_LABEL", "unique_handles", "legend_right", "legend_below", "save_figure"]

DRAWS_LABEL = "posterior draws (one colour per sensor)"  # the one entry of many per-sensor clouds


def unique_handles(axes) -> tuple[list, list]:
    """(handles, labels) of the labelled artists of ``axes``, each label once (its first artist)."""
    seen: dict = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    return list(seen.values()), list(seen)


def legend_right(ax, handles=None, labels=None, fontsize: float = 7, **kw):
    """The legend of ``ax`` outside the axes, its top left corner at the axes' top right; ``handles`` and
    ``labels`` default to the axes' labelled artists, each label once."""
    if handles is None:
        handles, labels = unique_handles([ax])
    return ax.legend(
        handles, labels, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=fontsize, **kw
    )


def legend_below(fig, axes=None, ncol: int | None = None, fontsize: float = 8, handles=None, labels=None):
    """One legend for ``fig`` (the labelled artists of ``axes``, default all of its axes, each label once),
    centred below the figure's bottom edge: call it after ``tight_layout`` and save with :func:`save_figure`."""
    if handles is None:
        handles, labels = unique_handles(fig.axes if axes is None else axes)
    ncol = ncol or max(1, min(len(labels), 4))
    return fig.legend(
        handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=ncol, fontsize=fontsize, frameon=False
    )


def save_figure(fig, path, dpi: int = 110, close: bool = False) -> None:
    """``fig`` as an image file at ``path``, its box tight around everything drawn (legends outside included);
    ``close``: then close it in pyplot (the figure object stays readable)."""
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    if close:
        import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only a pyplot figure closes

        plt.close(fig)
