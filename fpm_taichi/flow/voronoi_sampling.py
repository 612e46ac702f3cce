"""The Voronoi cells of the fluid particles, sampled on the device: each phase's area
and each particle's volume (docs/method.md section 11.1).

The domain is sampled by a fixed lattice of points with spacing h_s = dx /
``SAMPLES_PER_DX`` (the box's width and height divided into whole numbers of samples).
Within a phase a sample goes whole to its nearest fluid particle; between phases it is
shared.  With d_k the distance from the sample to the nearest particle of phase k and

    m_k = (d_k^2 - min_(j != k) d_j^2) / (2 dx),

the nearest particle of phase k gets the share

    w_k = r_k / sum_j r_j,   r_k = clip(1/2 - m_k / h_s, 0, 1).

With two phases r_a + r_b = 1, so w_a = 1/2 + t |a - b| / (dx h_s) between the nearest
a and the other b, where t = (d_b^2 - d_a^2) / (2 |a - b|) is the sample's distance from
the bisector of a and b: the share is linear in that distance across the Voronoi edge
between the phases, over about one sample spacing, and an edge along the lattice gets its
exact area wherever it lies.  (With more phases the r_k sum to more than 1 only near a
point where three meet.)  The shares are continuous in the positions, and so are the
areas.  Given whole to the nearest particle, a lattice-aligned interface moved whole rows
of samples at once (docs/validation.md, "The sampled area's jumps").  A particle's
volume V_i is the sum of its shares times the sample area, so the volumes add up to the
domain's area, and A_k = sum of V_i over phase k.

*The search.*  The particles are binned into cells at least dx wide
(:class:`~fpm_taichi.engine.neighbors.CellGrid`), and each sample scans the rings of
cells around its own, r = 0, 1, 2, ...: after ring r every particle within r dx of the
sample has been seen.  A phase whose nearest particle is at d_k gets no share where
d_k^2 - d_0^2 >= dx h_s (d_0 the nearest of all), so the scan stops after the first r with
d_0^2 + dx h_s <= (r dx)^2 (or when it has seen every cell): every share is then exact.
On a cloud of spacing dx that is r = 1, nine cells.  Ties between particles at the same
distance go to the lower index.  The areas alone (:meth:`SampledVoronoi.areas`, which
the area correction reads every step) skip the search where it can only give the
sample whole to one phase: where the sample's cell holds a fluid particle (so d_0 is at
most a cell's diagonal, sqrt(2) cells) and the 5 x 5 cells around it hold fluid of that
phase only (so every other phase is at least two cells away, and d_k^2 - d_0^2 >= 2
cells^2 > dx h_s).

*Deterministic sums.*  Every share is counted in units of 2^-32 of a sample
(``FIXED_POINT``), as a 64-bit integer: the sums do not depend on the order in which
threads add them, so the areas and volumes are the same bits on any number of threads and
on a GPU.  The phase nearest to the sample gets what the others leave of the 2^32, so
the phases' areas add up to the box exactly; a share's rounding is at most 2^-33 of a
sample.
"""

import numpy as np
import taichi as ti

from ..engine.domain import displacement
from ..engine.field_pool import allocate
from ..engine.neighbors import CellGrid
from ..engine.state import FLUID

SAMPLES_PER_DX = 4
FIXED_POINT = 1 << 32  # a whole sample, in the integer units of the sums
FAR = 1e30  # the squared distance of a phase not seen (finite in float32 too)


@ti.func
def phase_shares(square, width):
    """w_k (module doc) from the squared distances ``square`` (a vector, one per phase,
    FAR for a phase not seen) of a sample to each phase's nearest particle; ``width`` =
    dx h_s."""
    lowest, second = FAR, FAR
    for k in ti.static(range(square.n)):
        if square[k] < lowest:
            second = lowest
            lowest = square[k]
        elif square[k] < second:
            second = square[k]
    closeness = ti.Vector([0.0] * square.n)
    for k in ti.static(range(square.n)):
        other = ti.select(square[k] == lowest, second, lowest)
        closeness[k] = ti.math.clamp(0.5 - (square[k] - other) / (2.0 * width), 0.0, 1.0)
    return closeness / closeness.sum()


@ti.func
def _cell_of(p, ncx, ncy, inv_cx, inv_cy, x0, y0):
    """(cx, cy) of the cell holding the point p (clamped to the grid)."""
    cx = ti.min(ti.max(ti.cast(ti.floor((p[0] - x0) * inv_cx), ti.i32), 0), ncx - 1)
    cy = ti.min(ti.max(ti.cast(ti.floor((p[1] - y0) * inv_cy), ti.i32), 0), ncy - 1)
    return cx, cy


@ti.func
def _column(column, ncx, period):
    """A column index wrapped into the grid where x is periodic (else as it is)."""
    if period > 0.0:
        column = (column % ncx + ncx) % ncx
    return column


@ti.func
def _nearest_of_each_phase(p, cx, cy, cell_start: ti.template(), members: ti.template(),
                           sorted_x: ti.template(), sorted_phase: ti.template(), ncx, ncy,
                           nph: ti.template(), size, width, period):
    """(squared distance, index) of the nearest fluid particle of each phase to the
    point p, as far as the shares need them: the rings of the ``ncx`` x ``ncy`` cells
    around p's cell (cx, cy) (module doc); ``sorted_x`` and ``sorted_phase`` are the
    particles' positions and phases (-1 for a wall) in the order of ``members``."""
    square = ti.Vector([FAR] * nph)
    slot = ti.Vector([-1] * nph, dt=ti.i32)
    r = 0
    searching = True
    while searching:
        for oy in range(-r, r + 1):
            row = cy + oy
            if 0 <= row < ncy:
                for ox in range(-r, r + 1):
                    column = _column(cx + ox, ncx, period)
                    if (ti.abs(ox) == r or ti.abs(oy) == r) and 0 <= column < ncx:
                        cell = row * ncx + column
                        for m in range(cell_start[cell], cell_start[cell + 1]):
                            ph = sorted_phase[m]
                            d = displacement(p, sorted_x[m], period)
                            d2 = d.dot(d)
                            for k in ti.static(range(nph)):
                                if ph == k:
                                    closer = d2 < square[k]
                                    if d2 == square[k]:  # a tie: the lower index
                                        closer = members[m] < members[slot[k]]
                                    if closer:
                                        square[k] = d2
                                        slot[k] = m
        reach = r * size
        searching = square.min() + width > reach * reach and r < ti.max(ncx, ncy)
        r += 1
    owner = ti.Vector([-1] * nph, dt=ti.i32)
    for k in ti.static(range(nph)):
        if slot[k] >= 0:
            owner[k] = members[slot[k]]
    return square, owner


@ti.kernel
def _sort_by_cell(n: ti.i32, members: ti.template(), x: ti.template(),
                  kind: ti.template(), phase: ti.template(), sorted_x: ti.template(),
                  sorted_phase: ti.template()):
    """The positions and phases (-1 for a wall) in the cells' order."""
    for m in range(n):
        j = members[m]
        sorted_x[m] = x[j]
        sorted_phase[m] = phase[j] if kind[j] == FLUID else -1


@ti.kernel
def _pure_cells(ncx: ti.i32, ncy: ti.i32, period: float, cell_start: ti.template(),
                sorted_phase: ti.template(), nph: ti.template(), cell_phase: ti.template()):
    """cell_phase[c] = k where cell c holds a fluid particle and every fluid particle in
    the 5 x 5 cells around it is of phase k, else -1 (module doc)."""
    for c in range(ncx * ncy):
        cx, cy = c % ncx, c // ncx
        own = 0
        for m in range(cell_start[c], cell_start[c + 1]):
            if sorted_phase[m] >= 0:
                own = 1
        seen = 0  # a bit per phase
        for oy in range(-2, 3):
            row = cy + oy
            if 0 <= row < ncy:
                for ox in range(-2, 3):
                    column = _column(cx + ox, ncx, period)
                    if 0 <= column < ncx:
                        cell = row * ncx + column
                        for m in range(cell_start[cell], cell_start[cell + 1]):
                            if sorted_phase[m] >= 0:
                                seen |= 1 << sorted_phase[m]
        pure = -1
        for k in ti.static(range(nph)):
            if own and seen == 1 << k:
                pure = k
        cell_phase[c] = pure


@ti.kernel
def _share_samples(nx: ti.i32, ny: ti.i32, sx: float, sy: float,
                   cell_start: ti.template(), members: ti.template(),
                   sorted_x: ti.template(), sorted_phase: ti.template(),
                   cell_phase: ti.template(), ncx: ti.i32, ncy: ti.i32, inv_cx: float,
                   inv_cy: float, x0: float, y0: float, nph: ti.template(), size: float,
                   width: float, period: float, whole: ti.i64, per_particle: ti.template(),
                   n: ti.i32, totals: ti.template(), volume: ti.template()):
    """totals[k] = phase k's shares of every sample, volume[i] (with ``per_particle``)
    particle i's, in units of 1 / ``whole`` of a sample (module doc); without
    ``per_particle`` the samples of the cells in ``cell_phase`` go whole to their
    phase."""
    for k in range(nph):
        totals[k] = 0
    if ti.static(per_particle):
        for i in range(n):
            volume[i] = 0
    for row in range(ny):  # a row's shares summed in a local, then added once
        sums = ti.Vector([0] * nph, dt=ti.i64)
        for column in range(nx):
            p = ti.Vector([x0 + (column + 0.5) * sx, y0 + (row + 0.5) * sy])
            cx, cy = _cell_of(p, ncx, ncy, inv_cx, inv_cy, x0, y0)
            pure = -1
            if ti.static(not per_particle):
                pure = cell_phase[cy * ncx + cx]
            if pure >= 0:  # the whole sample, as the search would find
                for k in ti.static(range(nph)):
                    if k == pure:
                        sums[k] += whole
                continue
            square, owner = _nearest_of_each_phase(p, cx, cy, cell_start, members,
                                                   sorted_x, sorted_phase, ncx, ncy, nph,
                                                   size, width, period)
            if square.min() < FAR:  # else no fluid particle at all
                w = phase_shares(square, width)
                first = 0
                for k in ti.static(range(1, nph)):
                    if square[k] < square[first]:
                        first = k
                rest = whole
                for k in ti.static(range(nph)):
                    if k != first:
                        q = ti.cast(w[k] * ti.cast(whole, float) + 0.5, ti.i64)
                        rest -= q
                        sums[k] += q
                        if ti.static(per_particle) and q > 0:
                            ti.atomic_add(volume[owner[k]], q)
                for k in ti.static(range(nph)):
                    if k == first:
                        sums[k] += rest
                        if ti.static(per_particle):
                            ti.atomic_add(volume[owner[k]], rest)
        for k in ti.static(range(nph)):
            ti.atomic_add(totals[k], sums[k])


@ti.kernel
def _to_volumes(n: ti.i32, count: ti.template(), unit: float, out: ti.template()):
    for i in range(n):
        out[i] = ti.cast(count[i], float) * unit


class SampledVoronoi:
    """The sampled Voronoi areas of the phases and volumes of the particles (module doc)
    for up to ``capacity`` particles of ``phases`` phases in ``box``, at spacing ``dx``."""

    def __init__(self, box, dx: float, capacity: int, phases: int):
        self.box = box
        step = dx / SAMPLES_PER_DX
        self.nx = max(1, int(round(box.width / step)))
        self.ny = max(1, int(round(box.height / step)))
        if self.nx * self.ny >= 1 << 30:  # the integer sums hold 2^(62 - 32) samples
            raise ValueError(f"the area sampling would need {self.nx * self.ny} samples "
                             f"(dx = {dx} in a {box.width} x {box.height} box); at most "
                             f"{1 << 30} are counted exactly")
        self.sample_area = box.width * box.height / (self.nx * self.ny)
        self.phases = int(phases)
        self._size = float(dx)
        self._width = float(dx) * step  # dx h_s
        self._grid = CellGrid(capacity, box, dx)
        self._totals = allocate(ti.i64, self.phases)
        self._count = allocate(ti.i64, capacity)
        self._sorted_x = allocate(ti.types.vector(2, float), capacity)
        self._sorted_phase = allocate(ti.i32, capacity)
        self._cell_phase = allocate(ti.i32, self._grid.ncell)

    def _share(self, x, kind, phase, n: int, per_particle: bool) -> np.ndarray:
        grid, box = self._grid, self.box
        grid.bin(x, n)
        _sort_by_cell(n, grid.members, x, kind, phase, self._sorted_x, self._sorted_phase)
        if not per_particle:
            _pure_cells(grid.ncx, grid.ncy, box.period, grid.cell_start, self._sorted_phase,
                        self.phases, self._cell_phase)
        _share_samples(self.nx, self.ny, box.width / self.nx, box.height / self.ny,
                       grid.cell_start, grid.members, self._sorted_x, self._sorted_phase,
                       self._cell_phase, grid.ncx, grid.ncy, grid.inv_cx, grid.inv_cy, box.x0, box.y0,
                       self.phases, self._size, self._width, box.period, FIXED_POINT,
                       per_particle, n, self._totals, self._count)
        return self._totals.to_numpy().astype(float) * (self.sample_area / FIXED_POINT)

    def areas(self, x, kind, phase, n: int) -> np.ndarray:
        """A_k of every phase for the particles ``0 .. n-1`` (positions ``x``, kinds and
        phases as fields); a non-finite position raises
        :class:`~fpm_taichi.engine.neighbors.NonFinitePosition`."""
        return self._share(x, kind, phase, n, False)

    def volumes(self, x, kind, phase, n: int, out) -> np.ndarray:
        """As :meth:`areas`, and V_i of every particle into the field ``out`` (0 for
        walls)."""
        areas = self._share(x, kind, phase, n, True)
        _to_volumes(n, self._count, self.sample_area / FIXED_POINT, out)
        return areas
