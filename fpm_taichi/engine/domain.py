"""The rectangular domain and the minimum-image displacement used by every kernel
(docs/method.md sections 5.1 and 5.5).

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


def wall_lines(box: Box) -> tuple:
    """(x0, x1, y0, y1): the lines across which :func:`mirror_image` reflects (the
    side lines are not used when the box is periodic in x)."""
    return (box.x0, box.x1, box.y0, box.y1)


NO_WALLS = (0.0, 0.0, 0.0, 0.0)  # the ``walls`` of a caller that takes only image 0


@ti.func
def mirror_image(p, centre, m, walls):
    """The image of point p across the walls nearest to ``centre``: m = 0 is p itself,
    m = 1 its image across the nearer side line (x = x0 or x1), m = 2 across the nearer
    of y = y0 and y = y1, m = 3 across both (a corner).  ``walls`` = (x0, x1, y0, y1)."""
    q = p
    if m & 1:
        xw = walls[0]
        if walls[1] - centre[0] < centre[0] - walls[0]:
            xw = walls[1]
        q[0] = 2.0 * xw - p[0]
    if m & 2:
        yw = walls[2]
        if walls[3] - centre[1] < centre[1] - walls[2]:
            yw = walls[3]
        q[1] = 2.0 * yw - p[1]
    return q


@ti.func
def reflect(v, m):
    """A vector as its image m under :func:`mirror_image` carries it (the x component
    flipped for m = 1, y for m = 2, both for m = 3)."""
    r = v
    if m & 1:
        r[0] = -v[0]
    if m & 2:
        r[1] = -v[1]
    return r


@ti.func
def images_near(p, walls, period_x, h):
    """How many of the images m = 0, 1, 2, 3 to visit around p: 4 when p is within h of
    a wall line, else 1 (the particles themselves).  A side image (m odd) must still be
    skipped where the box is periodic in x (:func:`image_allowed`)."""
    count = 1
    if wall_distance(p, walls, period_x) < h:
        count = 4
    return count


@ti.func
def image_allowed(m, period_x):
    """Images across a side line exist only where the box is not periodic in x."""
    return (m & 1) == 0 or period_x <= 0.0


@ti.func
def wall_distance(p, walls, period_x):
    """Distance from p to the nearest wall line (side lines only without period)."""
    dist = ti.min(ti.abs(p[1] - walls[2]), ti.abs(walls[3] - p[1]))
    if period_x <= 0.0:
        dist = ti.min(dist, ti.min(ti.abs(p[0] - walls[0]), ti.abs(walls[1] - p[0])))
    return dist


@ti.func
def mirror_point(p, walls, period_x):
    """A point outside the box (a wall particle) reflected into it across the lines it
    lies beyond; a point inside is returned as it is."""
    q = p
    if period_x <= 0.0:
        if p[0] < walls[0]:
            q[0] = 2.0 * walls[0] - p[0]
        elif p[0] > walls[1]:
            q[0] = 2.0 * walls[1] - p[0]
    if p[1] < walls[2]:
        q[1] = 2.0 * walls[2] - p[1]
    elif p[1] > walls[3]:
        q[1] = 2.0 * walls[3] - p[1]
    return q

