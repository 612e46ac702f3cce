"""Matplotlib for figures written to files: the offscreen Agg backend, chosen before
pyplot is first imported (no display is needed or used)."""


def pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path, dpi: int = 120):
    """Lay out ``fig``, write it to ``path`` (making its folder), close it; the path."""
    from pathlib import Path

    plt = pyplot()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
