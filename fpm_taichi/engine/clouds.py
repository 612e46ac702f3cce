"""Point clouds built in NumPy: jittered lattices with wall particles (docs/method.md
section 5.3).

``jittered_box(box, m)`` fills ``box`` with spacing dx = box.width / m: interior points
at cell centres
((i + 1/2) dx, (j + 1/2) dx) moved by independent uniform offsets in
[-jitter dx, jitter dx] per coordinate, and wall particles at spacing dx on every
non-periodic side (corners included), each with its outward unit normal (the diagonal
at a corner).  ``side`` tells which walls a wall particle lies on, as a bit mask.
"""

from dataclasses import dataclass

import numpy as np

from .domain import Box
from .state import FLUID, WALL

LEFT, RIGHT, BOTTOM, TOP = 1, 2, 4, 8
FREE, FIXED = 0, 1  # a wall particle's velocity component: free-slip tangential
# (Neumann) or Dirichlet


@dataclass
class Cloud:
    """Particles of a box: positions, kinds, outward normals, wall-side bit masks."""

    x: np.ndarray
    kind: np.ndarray
    normal: np.ndarray
    side: np.ndarray
    dx: float

    @property
    def n(self) -> int:
        return len(self.x)


def jittered_box(box: Box, m: int, jitter: float = 0.3, seed: int = 0) -> Cloud:
    """Interior jittered lattice with ``m`` points across x, plus wall particles."""
    if not isinstance(m, (int, np.integer)) or m < 2:
        raise ValueError(f"m (points across) must be an integer >= 2; got {m!r}")
    if not 0 <= jitter < 0.5:
        raise ValueError(f"jitter must be in [0, 0.5) lattice spacings; got {jitter!r}")
    dx = box.width / m
    my = int(round(box.height / dx))
    if my < 2 or abs(my * dx - box.height) > 1e-9 * box.height:
        raise ValueError(f"box height {box.height} must be a whole number (>= 2) of "
                         f"spacings dx = width / m = {dx}")
    rng = np.random.default_rng(seed)
    gx = box.x0 + (np.arange(m) + 0.5) * dx
    gy = box.y0 + (np.arange(my) + 0.5) * dx
    X, Y = np.meshgrid(gx, gy)
    interior = np.column_stack([X.ravel(), Y.ravel()])
    half = abs(jitter)  # -0.0 passes the check, and uniform(0.0, -0.0) is an error
    interior += rng.uniform(-half, half, interior.shape) * dx

    sx = box.x0 + np.arange(m + 1) * dx
    sy = box.y0 + np.arange(my + 1) * dx
    if box.periodic_x:
        sx = sx[:-1]  # x1 is the periodic image of x0: no side walls
    walls = [np.column_stack([sx, np.full_like(sx, y)]) for y in (box.y0, box.y1)]
    if not box.periodic_x:
        inner = sy[1:-1]
        walls += [np.column_stack([np.full_like(inner, xw), inner])
                  for xw in (box.x0, box.x1)]
    wall_x = np.concatenate(walls)
    tol = 1e-9 * dx
    on = {bit: np.abs(wall_x[:, axis] - edge) < tol
          for bit, axis, edge in ((LEFT, 0, box.x0), (RIGHT, 0, box.x1),
                                  (BOTTOM, 1, box.y0), (TOP, 1, box.y1))}
    if box.periodic_x:
        on[LEFT][:] = on[RIGHT][:] = False
    wall_side = sum(bit * on[bit] for bit in on).astype(np.int64)
    wall_n = np.column_stack([on[RIGHT] * 1.0 - on[LEFT], on[TOP] * 1.0 - on[BOTTOM]])
    wall_n /= np.linalg.norm(wall_n, axis=1, keepdims=True)
    x = np.concatenate([interior, wall_x])
    kind = np.concatenate([np.full(len(interior), FLUID), np.full(len(wall_x), WALL)])
    normal = np.concatenate([np.zeros_like(interior), wall_n])
    side = np.concatenate([np.zeros(len(interior), np.int64), wall_side])
    return Cloud(x=x, kind=kind.astype(np.int32), normal=normal, side=side, dx=dx)
