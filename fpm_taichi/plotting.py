"""Matplotlib for figures written to files: the offscreen Agg backend, chosen before
pyplot is first imported (no display is needed or used)."""


def pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
