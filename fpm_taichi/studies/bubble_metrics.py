"""The rising-bubble benchmark's quantities (Hysing et al. 2009), over the bubble phase.

With V_i the Voronoi area of fluid particle i (:mod:`fpm_taichi.flow.diagnostics`) and the
sums over the particles of the bubble phase,

    area  A   = sum V_i,
    centroid  y_c = sum V_i y_i / sum V_i,
    rise velocity  V_c = sum V_i v_i / sum V_i      (v_i the vertical velocity),

so a particle inserted or merged by the particle management changes them only by what
it changes of the region the phase covers (the Voronoi cells always tile the domain).

    circularity  = P_a / P = 2 sqrt(pi A_c) / L_c,

the perimeter of the circle of the bubble's area over the bubble's perimeter, both taken
from the interface c~ = 1/2: the smoothed colour c~ of the particles (the solver's
``stepper.fields.colour``) is interpolated onto a grid of spacing dx / 4
(:func:`colour_on_grid`, a Gaussian Shepard average with the solver's weight and radius
h), and the 1/2 contour is traced by marching squares (``contourpy``, which ships with
matplotlib); L_c is its length and A_c the area it encloses (:func:`contour_measures`).
Taking A_c rather than the Voronoi area makes the ratio a pure shape measure (at most 1,
by the isoperimetric inequality): the smoothing moves the 1/2 contour inwards by about
3 dx^2 / R, which changes L_c and A_c together and cancels to second order.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import Voronoi, cKDTree

from ..engine.state import FLUID

GRID_PER_DX = 4      # contour grid: spacing dx / GRID_PER_DX
LEVEL = 0.5          # the interface is c~ = LEVEL
NEIGHBOURS = 64      # at most this many particles within h of a grid node


def volume_average(values: np.ndarray, volumes: np.ndarray, selected: np.ndarray) -> float:
    """sum V_i q_i / sum V_i over the selected particles (NaN when they have no area)."""
    weight = volumes[selected]
    total = weight.sum()
    return float((weight * values[selected]).sum() / total) if total > 0 else math.nan


def colour_on_grid(x: np.ndarray, colour: np.ndarray, h: float, alpha: float,
                   spacing: float, bounds):
    """c~ on the grid of nodes k * spacing inside ``bounds`` = (x0, y0, x1, y1):

        c(g) = sum_j w(g - x_j) c~_j / sum_j w(g - x_j),  w(d) = exp(-alpha |d|^2 / h^2),

    over the particles j within h of the node g, evaluated where the particle nearest
    to g is in the interface band (0 < c~ < 1); elsewhere c(g) is that particle's c~,
    0 or 1, on the same side of 1/2 as the average.  Returns (gx, gy, C) with C of
    shape (len(gy), len(gx)).
    """
    x0, y0, x1, y1 = bounds
    gx = spacing * np.arange(math.ceil(x0 / spacing), math.floor(x1 / spacing) + 1)
    gy = spacing * np.arange(math.ceil(y0 / spacing), math.floor(y1 / spacing) + 1)
    X, Y = np.meshgrid(gx, gy)
    nodes = np.column_stack([X.ravel(), Y.ravel()])
    tree = cKDTree(x)
    values = colour[tree.query(nodes)[1]]
    band = np.flatnonzero((values > 0) & (values < 1))
    k = min(NEIGHBOURS, len(x))
    dist, index = tree.query(nodes[band], k=k, distance_upper_bound=h)
    dist, index = dist.reshape(len(band), k), index.reshape(len(band), k)
    found = np.isfinite(dist)
    if k < len(x) and found[:, -1].any():
        raise ValueError(f"colour_on_grid: more than {k} particles within h of a node")
    w = np.where(found, np.exp(-alpha * np.where(found, dist, 0.0) ** 2 / h ** 2), 0.0)
    c = colour[np.where(found, index, 0)]
    values[band] = (w * c).sum(axis=1) / w.sum(axis=1)
    return gx, gy, values.reshape(X.shape)


def contour_lines(gx, gy, values, level: float = LEVEL) -> list[np.ndarray]:
    """The ``level`` contour of a grid field as a list of (m, 2) point arrays (closed
    loops repeat their first point at the end)."""
    import contourpy

    return contourpy.contour_generator(x=gx, y=gy, z=values).lines(level)


def contour_measures(lines) -> tuple[float, float]:
    """(L, A): the total length of the lines and the area they enclose,
    A = |sum over segments of (x_k y_{k+1} - x_{k+1} y_k) / 2| (the shoelace formula;
    every loop around a region above the level turns the same way)."""
    length, signed = 0.0, 0.0
    for pts in lines:
        if len(pts) < 2:
            continue
        a, b = pts[:-1], pts[1:]
        length += float(np.hypot(*(b - a).T).sum())
        signed += 0.5 * float((a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]).sum())
    return length, abs(signed)


def voronoi_area(x: np.ndarray, selected: np.ndarray) -> float:
    """The exact area of the Voronoi cells of the points x[selected] in the diagram of
    all of x (SciPy), each by the shoelace formula; the diagnostics' areas are sampled.
    Raises ValueError if a selected cell is unbounded (a point on the hull of x)."""
    diagram = Voronoi(x)
    area = 0.0
    for i in np.nonzero(selected)[0]:
        region = diagram.regions[diagram.point_region[i]]
        if not region or -1 in region:
            raise ValueError(f"the Voronoi cell of point {i} at {tuple(x[i])} is unbounded")
        p = diagram.vertices[region]
        area += 0.5 * abs(p[:, 0] @ np.roll(p[:, 1], 1) - p[:, 1] @ np.roll(p[:, 0], 1))
    return area


def circularity(length: float, area: float) -> float:
    """2 sqrt(pi A) / L: 1 for a circle, below 1 for any other closed curve."""
    return 2.0 * math.sqrt(math.pi * area) / length if length > 0 else math.nan


def interface_band(x, colour, phase, selected_phase, h):
    """Bounds (x0, y0, x1, y1) of the particles of ``selected_phase`` and those with
    0 < c~ < 1, widened by h: the 1/2 contour lies inside."""
    near = (phase == selected_phase) | ((colour > 0) & (colour < 1))
    lo, hi = x[near].min(axis=0) - h, x[near].max(axis=0) + h
    return lo[0], lo[1], hi[0], hi[1]


def bubble_state(stepper, bubble_phase: int = 1) -> dict:
    """The benchmark's quantities for the stepper's current state (after its
    diagnostics have measured it, which sets the Voronoi areas): t, y_c, V_c,
    circularity, area (Voronoi), contour_area, contour_length, and ``lines``, the
    c~ = 1/2 contour (list of point arrays)."""
    st = stepper
    n = st.state.n
    x = st.state.x.to_numpy()[:n]
    v = st.state.v.to_numpy()[:n]
    phase = st.state.phase.to_numpy()[:n]
    fluid = st.state.kind.to_numpy()[:n] == FLUID
    colour = st.fields.colour.to_numpy()[:n]
    volumes = st.diagnostics.volumes
    bubble = fluid & (phase == bubble_phase)
    xf, colour = x[fluid], colour[fluid]
    band = interface_band(xf, colour, phase[fluid], bubble_phase, st.h)
    gx, gy, grid = colour_on_grid(xf, colour, st.h, st.alpha,
                                  st.scene.dx / GRID_PER_DX, band)
    lines = contour_lines(gx, gy, grid)
    length, area = contour_measures(lines)
    return {"t": st.t, "y_c": volume_average(x[:, 1], volumes, bubble),
            "V_c": volume_average(v[:, 1], volumes, bubble),
            "circularity": circularity(length, area),
            "area": float(volumes[bubble].sum()), "contour_area": area,
            "contour_length": length, "lines": lines}
