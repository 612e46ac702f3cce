"""Particles laid along the interface (``Numerics.seeding = "fitted"``, an option).

The lattice of spacing dx meets a curved interface in steps.  On that staircase the
colour's normal is 4 degrees off (RMS) and the raw curvature -div n scatters by about
1/R at R/dx = 25, whatever the resolution, because the steps are dx high at every dx
(docs/validation.md, "Curvature that varies").  Here, for every phase region that has a
signed distance d (:func:`fpm_taichi.flow.shapes.signed_distance`), the lattice's fluid
particles with |d| < LAYERS dx are replaced by particles on the level sets

    d = +-(k + 1/2) dx,   k = 0 .. LAYERS - 1,

each level spaced by L / round(L / dx) along its length L: rows parallel to the
interface, dx apart across it as the lattice's rows are, with the interface half way
between two of them.  With LAYERS = 4 the stencils (radius h = 3 dx) of the particles
within dx / 2 of the interface hold layer particles only.

The levels are contours (contourpy, the contouring library of matplotlib) of d sampled
on a grid of spacing dx / GRID_REFINE over the band, and every resampled point is moved
onto its level by Newton steps p <- p - (d(p) - level) grad d / |grad d|^2.  A point
closer than dx / 2 to a wall, or than MIN_GAP dx to a particle kept before it, is left
out.  A band that reaches a periodic seam is refused (its levels would not join across
the seam).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .shapes import signed_distance

LAYERS = 4          # levels on either side of the interface
GRID_REFINE = 4     # the contour grid's spacing is dx / GRID_REFINE
MIN_GAP = 0.5       # in dx: a new point closer than this to a particle is left out
NEWTON_STEPS = 3


def fitted_particles(x: np.ndarray, fluid: np.ndarray, regions, box, dx: float):
    """(keep, added): which of the particles ``x`` (``fluid`` marks the lattice's fluid
    ones) stay, and the (m, 2) positions laid along the boundaries of ``regions`` (the
    phases' regions, None or shapes; those without a signed distance are left to the
    lattice)."""
    keep = np.ones(len(x), dtype=bool)
    added = []
    for region in regions:
        distance = None if region is None else signed_distance(region)
        if distance is None:
            continue
        d = _checked(distance, x[:, 0], x[:, 1])
        keep &= ~(fluid & (np.abs(d) < LAYERS * dx))
        grid = _band_grid(distance, box, dx)
        for k in range(LAYERS):
            for level in (-(k + 0.5) * dx, (k + 0.5) * dx):
                added += [_on_level(distance, p, level, dx)
                          for p in _level_points(grid, level, dx)]
    if not added:
        return keep, np.zeros((0, 2))
    points = np.concatenate(added)
    return keep, _spaced(points[_inside(points, box, dx)], x[keep], dx)


def _checked(distance, px, py) -> np.ndarray:
    """distance(px, py), checked: one finite value per point."""
    d = np.asarray(distance(px, py), dtype=float)
    if d.shape != np.shape(px) or not np.all(np.isfinite(d)):
        raise ValueError("a region's distance(x, y) must return one finite value per "
                         "point")
    return d


def _band_grid(distance, box, dx: float):
    """(gx, gy, values): d on a grid of spacing dx / GRID_REFINE over the box, taken
    where the nearest node of the dx grid has |d| < (LAYERS + 2) dx, and set to
    +-(LAYERS + 2) dx elsewhere (beyond every level, with the nearest node's sign)."""
    nx, ny = int(round(box.width / dx)), int(round(box.height / dx))
    reach = (LAYERS + 2) * dx
    coarse = _checked(distance, *np.meshgrid(box.x0 + dx * np.arange(nx + 1),
                                             box.y0 + dx * np.arange(ny + 1)))
    if box.periodic_x and (np.abs(coarse[:, [0, -1]]) < reach).any():
        raise ValueError("Numerics.seeding = 'fitted': an interface within "
                         f"{LAYERS + 2} dx of the periodic seam x = {box.x0:g} cannot "
                         "be fitted; move it away from the seam or use seeding = "
                         "'lattice'")
    r = GRID_REFINE
    gx = box.x0 + dx / r * np.arange(nx * r + 1)
    gy = box.y0 + dx / r * np.arange(ny * r + 1)
    nearest = coarse[np.rint(np.arange(ny * r + 1) / r).astype(int)][
        :, np.rint(np.arange(nx * r + 1) / r).astype(int)]
    values = np.where(nearest < 0, -reach, reach)
    near = np.abs(nearest) < reach
    fx, fy = np.meshgrid(gx, gy)
    values[near] = _checked(distance, fx[near], fy[near])
    return gx, gy, values


def _level_points(grid, level: float, dx: float):
    """Points spaced about dx along each contour d = level of ``grid``: a closed one
    gets round(L / dx) points (one at its centre if that is below 3), an open one
    round(L / dx) points at the middles of equal parts."""
    import contourpy

    gx, gy, values = grid
    lines = contourpy.contour_generator(gx, gy, values,
                                        line_type=contourpy.LineType.Separate).lines(level)
    for line in lines:
        length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0),
                                                                 axis=1))])
        n = int(round(length[-1] / dx))
        closed = np.allclose(line[0], line[-1])
        if closed and n < 3:
            yield line[:-1].mean(axis=0, keepdims=True)
            continue
        if n == 0:
            continue
        s = np.arange(n) * (length[-1] / n) + (0.0 if closed else 0.5 * length[-1] / n)
        yield np.column_stack([np.interp(s, length, line[:, 0]),
                               np.interp(s, length, line[:, 1])])


def _on_level(distance, points, level: float, dx: float) -> np.ndarray:
    """``points`` moved onto d = level by NEWTON_STEPS Newton steps along grad d
    (central differences of step dx / 1000)."""
    p = points.copy()
    e = 1e-3 * dx
    for _ in range(NEWTON_STEPS):
        px, py = p[:, 0], p[:, 1]
        gap = _checked(distance, px, py) - level
        gx = (_checked(distance, px + e, py) - _checked(distance, px - e, py)) / (2 * e)
        gy = (_checked(distance, px, py + e) - _checked(distance, px, py - e)) / (2 * e)
        g2 = gx * gx + gy * gy
        step = np.where(g2 > 0.25, gap / np.where(g2 > 0.25, g2, 1.0), 0.0)
        p -= np.column_stack([step * gx, step * gy])
    return p


def _inside(points, box, dx: float) -> np.ndarray:
    """Points at least dx / 2 from every wall (x free in a periodic domain)."""
    tol = 1e-9 * dx
    ok = (points[:, 1] >= box.y0 + dx / 2 - tol) & (points[:, 1] <= box.y1 - dx / 2 + tol)
    if not box.periodic_x:
        ok &= (points[:, 0] >= box.x0 + dx / 2 - tol) & (points[:, 0] <= box.x1 - dx / 2 + tol)
    return ok


def _spaced(points, kept, dx: float) -> np.ndarray:
    """``points`` without those closer than MIN_GAP dx to a particle of ``kept`` or to
    an earlier point of ``points``."""
    gap = MIN_GAP * dx
    if len(kept):
        clear = np.isinf(cKDTree(kept).query(points, distance_upper_bound=gap)[0])
        points = points[clear]
    dropped = np.zeros(len(points), dtype=bool)
    for i, j in sorted(cKDTree(points).query_pairs(gap)):
        if not dropped[i]:
            dropped[j] = True
    return points[~dropped]
