"""Regions of the plane that say where a phase starts: circle, rectangle, half-plane,
union, or any function of (x, y).

Every shape is a frozen dataclass with

* ``contains(x, y)``: a boolean NumPy array, True inside (points on the boundary count
  as inside),
* ``bounds()``: (x0, y0, x1, y1) of a box holding the shape (infinite for a half-plane),

so a scene can check that a shape meets its domain before any particle is made.
:func:`signed_distance` gives, where a shape has one, its signed distance (negative
inside), along whose level sets :mod:`fpm_taichi.flow.seeding` lays the particles of
the interface: a circle's is exact, a union's is the smallest of its members', and a
function region takes one as ``distance``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .checks import checked_number


def _finite(owner: str, **values):
    for name, value in values.items():
        checked_number(owner, name, value)


@dataclass(frozen=True)
class Circle:
    """The disc |(x, y) - (cx, cy)| <= radius."""

    cx: float
    cy: float
    radius: float

    def __post_init__(self):
        _finite("Circle", cx=self.cx, cy=self.cy, radius=self.radius)
        if not self.radius > 0:
            raise ValueError(f"Circle.radius must be positive; got {self.radius!r}")

    def contains(self, x, y):
        return (x - self.cx) ** 2 + (y - self.cy) ** 2 <= self.radius ** 2

    def distance(self, x, y):
        """|(x, y) - (cx, cy)| - radius."""
        return np.hypot(x - self.cx, y - self.cy) - self.radius

    def bounds(self):
        r = self.radius
        return (self.cx - r, self.cy - r, self.cx + r, self.cy + r)


@dataclass(frozen=True)
class Rectangle:
    """The box [x0, x1] x [y0, y1]."""

    x0: float
    y0: float
    x1: float
    y1: float

    def __post_init__(self):
        _finite("Rectangle", x0=self.x0, y0=self.y0, x1=self.x1, y1=self.y1)
        if not (self.x1 > self.x0 and self.y1 > self.y0):
            raise ValueError(f"Rectangle needs x1 > x0 and y1 > y0; got {self}")

    def contains(self, x, y):
        return (x >= self.x0) & (x <= self.x1) & (y >= self.y0) & (y <= self.y1)

    def bounds(self):
        return (self.x0, self.y0, self.x1, self.y1)


@dataclass(frozen=True)
class HalfPlane:
    """The points with nx x + ny y <= offset (the normal (nx, ny) points out of it).

    ``HalfPlane(0, 1, 0.5)`` is everything below y = 0.5.
    """

    nx: float
    ny: float
    offset: float

    def __post_init__(self):
        _finite("HalfPlane", nx=self.nx, ny=self.ny, offset=self.offset)
        if self.nx == 0 and self.ny == 0:
            raise ValueError("HalfPlane needs a non-zero normal (nx, ny)")

    def contains(self, x, y):
        return self.nx * x + self.ny * y <= self.offset

    def bounds(self):
        inf = math.inf
        return (-inf, -inf, inf, inf)


@dataclass(frozen=True)
class Union:
    """Points inside any of ``shapes``."""

    shapes: tuple

    def __init__(self, *shapes):
        if len(shapes) == 1 and isinstance(shapes[0], (list, tuple)):
            shapes = tuple(shapes[0])
        if not shapes:
            raise ValueError("Union needs at least one shape")
        object.__setattr__(self, "shapes", tuple(as_shape(s) for s in shapes))

    def contains(self, x, y):
        inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
        for s in self.shapes:
            inside |= s.contains(x, y)
        return inside

    def bounds(self):
        boxes = np.array([s.bounds() for s in self.shapes], dtype=float)
        return (boxes[:, 0].min(), boxes[:, 1].min(), boxes[:, 2].max(), boxes[:, 3].max())


@dataclass(frozen=True)
class Function:
    """Points where ``fn(x, y)`` is true; ``fn`` takes and returns NumPy arrays.

    ``distance``, if given, is the signed distance to the region's boundary (negative
    inside, |grad| = 1 near the boundary), a function of NumPy arrays (x, y)."""

    fn: Callable
    distance: Callable | None = None

    def __post_init__(self):
        if not callable(self.fn):
            raise ValueError(f"Function needs a callable fn(x, y); got {self.fn!r}")
        if self.distance is not None and not callable(self.distance):
            raise ValueError(f"Function.distance must be None or a callable "
                             f"distance(x, y); got {self.distance!r}")

    def contains(self, x, y):
        inside = np.asarray(self.fn(x, y))
        if inside.shape != np.broadcast(x, y).shape:
            raise ValueError(f"a region function must return one value per point; got "
                             f"shape {inside.shape} for {np.shape(x)} points")
        return inside.astype(bool)

    def bounds(self):
        inf = math.inf
        return (-inf, -inf, inf, inf)


SHAPES = (Circle, Rectangle, HalfPlane, Union, Function)


def signed_distance(shape) -> Callable | None:
    """The signed distance d(x, y) of ``shape`` (negative inside), or None where it has
    none (rectangles and half planes, whose straight sides the lattice already follows;
    a union holding one of them; a function region given no ``distance``).  A union's
    is min_k d_k: exact outside it and on its level sets that stay clear of where its
    members meet."""
    if isinstance(shape, Circle):
        return shape.distance
    if isinstance(shape, Function):
        return shape.distance
    if isinstance(shape, Union):
        members = [signed_distance(s) for s in shape.shapes]
        if any(d is None for d in members):
            return None
        return lambda x, y: np.min([d(x, y) for d in members], axis=0)
    return None


def as_shape(region):
    """A shape from a shape, a plain callable, or a list of shapes (their union)."""
    if isinstance(region, SHAPES):
        return region
    if isinstance(region, (list, tuple)):
        return Union(*region)
    if callable(region):
        return Function(region)
    raise ValueError(f"a region must be a shape (Circle, Rectangle, HalfPlane, Union), "
                     f"a function of (x, y) or a list of shapes; got {region!r}")


def shape_from_table(table) -> object:
    """A shape from its TOML form: ``{circle = [cx, cy, r]}``,
    ``{rectangle = [x0, y0, x1, y1]}``, ``{half_plane = [nx, ny, offset]}``, or a list
    of these (their union)."""
    if isinstance(table, list):
        return Union(*[shape_from_table(t) for t in table])
    kinds = {"circle": (Circle, 3), "rectangle": (Rectangle, 4), "half_plane": (HalfPlane, 3)}
    if not isinstance(table, dict) or len(table) != 1 or next(iter(table)) not in kinds:
        raise ValueError(f"a region must be one of {{circle = [cx, cy, r]}}, "
                         f"{{rectangle = [x0, y0, x1, y1]}}, {{half_plane = [nx, ny, "
                         f"offset]}} or a list of them; got {table!r}")
    key, values = next(iter(table.items()))
    cls, count = kinds[key]
    if not isinstance(values, list) or len(values) != count:
        raise ValueError(f"{key} takes {count} numbers; got {values!r}")
    return cls(*[checked_number("region", f"{key}[{k}]", v) for k, v in enumerate(values)])
