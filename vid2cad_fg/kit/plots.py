"""Plots (matplotlib, the optional ``plot`` extra: ``pip install vid2cad-fg[plot]``)."""

from __future__ import annotations

from pathlib import Path

from ..core.errors import Vid2CadError

DEFAULT_THRESHOLDS = {"translation": 0.20, "rotation": 20.0, "scale": 0.20}
UNITS = {"translation": "m", "rotation": "deg", "scale": "fraction"}


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise Vid2CadError("plots need matplotlib: pip install 'vid2cad-fg[plot]'") from None
    return plt


def plot_accuracy_curves(curves: dict[str, dict], path: Path, title: str = "") -> Path:
    """Write a PNG of accuracy-vs-threshold curves, one panel per error type.

    Args:
        curves: ``{method: accuracy_curves(...)}`` (see :mod:`vid2cad_fg.kit.curves`).
        path: PNG to write.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), sharey=True)
    for col, kind in enumerate(DEFAULT_THRESHOLDS):
        for row, avg in enumerate(("class_average", "global_average")):
            ax = axes[row, col]
            for method, c in curves.items():
                ax.plot(c[kind]["thresholds"], [100 * v for v in c[kind][avg]], label=method)
            ax.axvline(DEFAULT_THRESHOLDS[kind], linestyle=":", color="gray")
            ax.set_xlabel(f"{kind} threshold ({UNITS[kind]})")
            ax.set_ylabel(f"{avg.replace('_', ' ')} accuracy (%)")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path
