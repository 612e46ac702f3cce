"""Exact and theoretical results the scenes are checked against (validation.md)."""


def laplace_jump(sigma: float, radius: float) -> float:
    """Pressure jump p_in - p_out = sigma / R across a circular interface in 2D."""
    if not radius > 0:
        raise ValueError(f"radius must be positive; got {radius!r}")
    return sigma / radius
