"""matplotlib for the PNGs of ``avoid review``, ``roc`` and ``locate``: an optional dependency
(the ``plot`` extra), imported when a plot is drawn, with the file-only Agg backend."""

from __future__ import annotations

from avoid.errors import InputError


def pyplot(need: str = "the plots need"):
    """``matplotlib.pyplot`` on the Agg backend; `InputError` ``"<need> matplotlib: pip
    install ..."`` when matplotlib is not installed."""
    try:
        import matplotlib  # (optional: the plot extra)

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # (optional: the plot extra)
    except ImportError:
        raise InputError(f"{need} matplotlib: pip install 'radar-avoid[plot]'") from None
    return plt


def legend_below(ax, ncol: int = 1) -> None:
    """The axes' legend under them (below the x label), so that it never covers data; the
    figure's ``tight_layout`` then makes room for it."""
    ax.legend(
        loc="upper center",
        bbox_to_anchor=(0.5, -0.14),
        ncol=ncol,
        fontsize="small",
        frameon=False,
    )
