"""The rectangular domain and the minimum-image displacement used by every kernel.

With ``periodic_x`` the domain is periodic in x with period ``L = x1 - x0``, and the
displacement from particle i to particle j is the minimum image

    d = x_j - x_i,   d_x <- d_x - L * round(d_x / L).

Kernels receive the period as a plain float argument (0 means not periodic), so one
compiled kernel serves periodic and bounded domains.
"""


import math
from dataclasses import dataclass

import taichi as ti


@dataclass(frozen=True)
class Box:
    """Axis-aligned rectangle [x0, x1] x [y0, y1], optionally periodic in x."""

    x0: float
    y0: float
    x1: float
    y1: float
    periodic_x: bool = False

    def __post_init__(self):
        for name in ("x0", "y0", "x1", "y1"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Box.{name} must be finite; got {getattr(self, name)!r}")
        if not self.x1 > self.x0:
            raise ValueError(f"Box needs x1 > x0; got x0={self.x0}, x1={self.x1}")
        if not self.y1 > self.y0:
            raise ValueError(f"Box needs y1 > y0; got y0={self.y0}, y1={self.y1}")

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def period(self) -> float:
        """Period in x for kernels: the width if periodic, else 0."""
        return self.width if self.periodic_x else 0.0


@ti.func
def displacement(xi, xj, period_x):
    """x_j - x_i, wrapped to the nearest periodic image in x when period_x > 0."""
    d = xj - xi
    if period_x > 0.0:
        d[0] -= period_x * ti.round(d[0] / period_x)
    return d
