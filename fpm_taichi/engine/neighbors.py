"""Fixed-radius neighbour search with a cell list built by counting sort
(docs/method.md section 5.2).

For particles ``0 .. n-1`` with positions ``x`` the list holds, for each particle i, every
j != i with |x_j - x_i| <= h (minimum image when the box is periodic in x), in a
deterministic order.

Construction, each step O(n):

1. bin: cell c(i) = floor((x_i - origin) / cell_size) (wrapped in periodic x, clamped to
   the grid otherwise, so particles slightly outside the box are still found), and an
   atomic count per cell;
2. exclusive prefix sum of the counts gives each cell's start (:func:`exclusive_scan`:
   blocks of 1024 summed in parallel, a serial scan of the block sums, then each
   block's running sum in parallel; Taichi's own scan does not run on the CPU);
3. scatter every particle into its cell's range, then sort each (short) range by particle
   index, which makes the order independent of thread scheduling;
4. for each particle scan the 3 x 3 surrounding cells (cell size >= h) and count the
   particles within h; an exclusive prefix sum of the counts gives each particle's start;
   scan again and write them from there.

The table is compact (compressed rows): neighbour k of particle i is at
``start[i] + k`` (:func:`slot`), and every per-neighbour field is laid out the same
(:class:`SlotTable`).  There is no cap per particle:
only the total is bounded, by the entries the table holds (``capacity`` times a room per
particle, set from the mean count with a quarter to spare), and when the total would
exceed it the table is reallocated (``grown`` counts how often).  So a particle that
gains neighbours neither overflows nor widens a table that every kernel is compiled
for, and loops over the neighbours read consecutive entries.  A non-finite position is
an error naming the particle.  A periodic box needs at least 3 cells across (width >= 3 h)
so that no neighbour is seen through two images.
"""


import math
import numbers
from typing import NamedTuple

import numpy as np
import taichi as ti

from .domain import Box, displacement
from .field_pool import allocate, current_owner
from .runtime import epsilon, on_cpu


class NonFinitePosition(RuntimeError):
    """A particle position is NaN or infinite."""


@ti.kernel
def _bin(x: ti.template(), n: ti.i32, cell_of: ti.template(), cell_count: ti.template(),
         x0: float, y0: float, inv_cx: float, inv_cy: float, ncx: ti.i32, ncy: ti.i32,
         periodic: ti.i32, first_bad: ti.template(), serial: ti.template()):
    ti.loop_config(serialize=serial)
    for c in cell_count:
        cell_count[c] = 0
    ti.loop_config(serialize=serial)
    for i in range(n):
        p = x[i]
        cell = 0
        if ti.math.isnan(p[0]) or ti.math.isnan(p[1]) or ti.math.isinf(p[0]) \
                or ti.math.isinf(p[1]):
            ti.atomic_min(first_bad[None], i)
        else:
            cx = ti.cast(ti.floor((p[0] - x0) * inv_cx), ti.i32)
            cy = ti.cast(ti.floor((p[1] - y0) * inv_cy), ti.i32)
            if periodic:
                cx = cx % ncx
                if cx < 0:
                    cx += ncx
            else:
                cx = ti.min(ti.max(cx, 0), ncx - 1)
            cy = ti.min(ti.max(cy, 0), ncy - 1)
            cell = cy * ncx + cx
        cell_of[i] = cell
        ti.atomic_add(cell_count[cell], 1)


SCAN_BLOCK = 1024  # entries per block of the prefix sum
# below this many particles the CPU bins them and sums the prefix on one thread
# (serial_cells).  On the 2-core VM one thread was faster at every size measured, ms
# per binning parallel / one thread: 2,496 particles 0.80 / 0.29, 37,632 1.25 / 0.56,
# 148,992 3.2-3.6 / 1.3-1.8, 592,896 6.5-10.4 / 4.2-4.9 (benchmarks/cell_binning.py;
# docs/benchmarks.md, "The band passes and the solves' starts on one thread"); from
# this size on the saving is below 0.2 % of a step, and the parallel loops are left to
# the machines with more cores
SERIAL_CELLS_BELOW_CPU = 40_000


def serial_cells(n: int) -> bool:
    """Whether the binning and prefix sums of n particles run on one thread: on the
    CPU below :data:`SERIAL_CELLS_BELOW_CPU`, never on a GPU.  Integer counts and a
    sort by index in each cell, so the table is the same either way."""
    return on_cpu() and n < SERIAL_CELLS_BELOW_CPU


def scan_blocks(n: int) -> int:
    """The block sums an :func:`exclusive_scan` of n entries needs room for."""
    return (n + SCAN_BLOCK - 1) // SCAN_BLOCK + 1


@ti.kernel
def exclusive_scan(counts: ti.template(), starts: ti.template(), blocks: ti.template(),
                   n: ti.i32, serial: ti.template()):
    """:func:`prefix_sum` in a launch of its own."""
    prefix_sum(counts, starts, blocks, n, serial)


@ti.func
def prefix_sum(counts: ti.template(), starts: ti.template(), blocks: ti.template(), n,
               serial: ti.template()):
    """starts[c] = sum_{c' < c} counts[c'] for c = 0 .. n (starts[n] is the total), in
    blocks of SCAN_BLOCK entries: each block's sum (in parallel), an exclusive scan of the
    block sums (serial, n / SCAN_BLOCK entries), then each block's own running sum from
    its start (in parallel).  Integer sums, so the result does not depend on the
    order.  ``blocks`` holds at least :func:`scan_blocks` (n) entries.  Called at a
    kernel's top level (its loops are the kernel's)."""
    nblocks = (n + SCAN_BLOCK - 1) // SCAN_BLOCK
    ti.loop_config(serialize=serial)
    for b in range(nblocks):
        total = 0
        for c in range(b * SCAN_BLOCK, ti.min(n, (b + 1) * SCAN_BLOCK)):
            total += counts[c]
        blocks[b + 1] = total
    ti.loop_config(serialize=True)
    for b in range(nblocks + 1):
        if b == 0:
            blocks[0] = 0
        else:
            blocks[b] += blocks[b - 1]
    ti.loop_config(serialize=serial)
    for b in range(nblocks):
        run = blocks[b]
        for c in range(b * SCAN_BLOCK, ti.min(n, (b + 1) * SCAN_BLOCK)):
            starts[c] = run
            run += counts[c]
    starts[n] = blocks[nblocks]


@ti.kernel
def _scatter_and_sort(n: ti.i32, cell_of: ti.template(), cell_start: ti.template(),
                      cursor: ti.template(), members: ti.template(), ncell: ti.i32,
                      serial: ti.template()):
    ti.loop_config(serialize=serial)
    for c in range(ncell):
        cursor[c] = 0
    ti.loop_config(serialize=serial)
    for i in range(n):
        c = cell_of[i]
        members[cell_start[c] + ti.atomic_add(cursor[c], 1)] = i
    ti.loop_config(serialize=serial)
    for c in range(ncell):  # insertion sort of each short cell range by index
        lo = cell_start[c]
        hi = cell_start[c + 1]
        for a in range(lo + 1, hi):
            key = members[a]
            b = a - 1
            while b >= lo and members[b] > key:
                members[b + 1] = members[b]
                b -= 1
            members[b + 1] = key


@ti.func
def _visit(x: ti.template(), i, cell_of: ti.template(), cell_start: ti.template(),
           members: ti.template(), h2, ncx, ncy, periodic, period_x,
           index: ti.template(), base, write: ti.template()):
    """The number of particles j != i within sqrt(h2) of particle i, in the 3 x 3 cells
    around its own, in cell order; with ``write`` also index[base + k] = the k-th."""
    c = cell_of[i]
    cx = c % ncx
    cy = c // ncx
    found = 0
    for oy in range(-1, 2):
        ny = cy + oy
        if 0 <= ny < ncy:
            for ox in range(-1, 2):
                nx = cx + ox
                if periodic:
                    nx = (nx + ncx) % ncx
                if 0 <= nx < ncx:
                    cell = ny * ncx + nx
                    for s in range(cell_start[cell], cell_start[cell + 1]):
                        j = members[s]
                        if j != i:
                            d = displacement(x[i], x[j], period_x)
                            if d.dot(d) <= h2:
                                if ti.static(write):
                                    index[base + found] = j
                                found += 1
    return found


@ti.kernel
def _count(x: ti.template(), n: ti.i32, cell_of: ti.template(), cell_start: ti.template(),
           members: ti.template(), count: ti.template(), h: float, ncx: ti.i32,
           ncy: ti.i32, periodic: ti.i32, period_x: float):
    for i in range(n):
        count[i] = _visit(x, i, cell_of, cell_start, members, h * h, ncx, ncy, periodic,
                          period_x, count, 0, False)


@ti.kernel
def _fill(x: ti.template(), n: ti.i32, cell_of: ti.template(), cell_start: ti.template(),
          members: ti.template(), index: ti.template(), start: ti.template(), h: float,
          ncx: ti.i32, ncy: ti.i32, periodic: ti.i32, period_x: float):
    for i in range(n):
        _visit(x, i, cell_of, cell_start, members, h * h, ncx, ncy, periodic, period_x,
               index, start[i], True)


@ti.func
def slot(table: ti.template(), i, k):
    """Where neighbour k of particle i sits in a compact table (``table`` anything with
    its ``start``: a Neighborhood, a Table, a MatrixFields) and in every slot field laid
    on it."""
    return table.start[i] + k


@ti.func
def neighbour(table: ti.template(), i, k):
    """Neighbour k of particle i."""
    return table.index[slot(table, i, k)]


def slot_positions(start: np.ndarray, count: np.ndarray) -> np.ndarray:
    """The slots of rows 0 .. len(count) - 1 of a compact table, row after row, as
    positions in it (NumPy): start[i] + k for k < count[i]."""
    count = np.asarray(count, np.int64)
    first = np.cumsum(count) - count
    return np.repeat(np.asarray(start, np.int64) - first, count) + np.arange(count.sum())


class Table(NamedTuple):
    """A compact neighbour table as one kernel argument (:meth:`NeighborList.table`)."""

    index: object  # index[start[i] + k]: neighbour k of particle i
    count: object  # count[i]: how many
    start: object  # start[i]: where particle i's neighbours begin


class Neighborhood(NamedTuple):
    """What a neighbour loop reads, as one kernel argument: positions, particle kinds
    (None where a kernel needs none) and the neighbour table of a :class:`NeighborList`
    (:meth:`NeighborList.neighborhood`).  A kernel compiles once per set of fields:
    take a new one after every build, whose table may have been reallocated."""

    x: object      # vec2 positions
    kind: object   # FLUID / WALL per particle, or None
    index: object  # index[start[i] + k]: neighbour k of particle i (see slot)
    count: object  # count[i]: how many
    start: object  # start[i]: where particle i's neighbours begin


class CellGrid:
    """Particles ``0 .. n-1`` binned into a grid of cells at least ``size`` wide over
    ``box`` (steps 1 to 3 of the module doc): after :meth:`bin`, the particles of cell c
    are ``members[cell_start[c]:cell_start[c + 1]]`` in increasing index, and
    ``cell_of[i]`` is particle i's cell (c = cy ncx + cx).  Every particle within
    ``r size`` of a point lies in the (2 r + 1) x (2 r + 1) cells around the point's
    cell (wrapped in a periodic x).  A periodic box has at least 3 columns, so that the
    3 x 3 cells around one are distinct."""

    def __init__(self, capacity: int, box: Box, size: float):
        self.capacity = int(capacity)
        self.box = box
        self._owner = current_owner()  # of the tables that grow later (field_pool)
        self.cell_of = allocate(ti.i32, self.capacity)
        self.members = allocate(ti.i32, self.capacity)
        self._first_bad = allocate(ti.i32, ())
        self._retired = []  # see SlotTable: never free a field in use
        self._cell_capacity = 0
        self.set_cell_size(size)

    def set_cell_size(self, size: float):
        """Cells at least ``size`` wide (call :meth:`bin` next)."""
        box = self.box
        # Cells must be wider than size by more than the rounding of the binning
        # floor((x - x0) * inv_cx), or a pair at distance <= size can land two cells apart.
        safety = 1.0 + 16.0 * epsilon() * (2.0 + (box.width + box.height) / size)
        self.ncx = max(1, int(box.width / (size * safety)))
        self.ncy = max(1, int(box.height / (size * safety)))
        if box.periodic_x:
            # 2 columns would be scanned twice (offsets -1 and +1 wrap to the same one);
            # with 3, every column is adjacent to every other whatever the cell width
            self.ncx = max(self.ncx, 3)
        self.ncell = self.ncx * self.ncy
        self.inv_cx = self.ncx / box.width
        self.inv_cy = self.ncy / box.height
        if self.ncell > self._cell_capacity:
            if self._cell_capacity:
                self._retired += [self.cell_count, self.cell_start, self._cursor,
                                  self._cell_blocks]
            # a power of two of cells, so that boxes of other sizes share the tables'
            # shapes (and so the kernels that take them: field_pool)
            self._cell_capacity = 1 << (self.ncell - 1).bit_length()
            self.cell_count = allocate(ti.i32, self._cell_capacity, self._owner)
            self.cell_start = allocate(ti.i32, self._cell_capacity + 1, self._owner)
            self._cursor = allocate(ti.i32, self._cell_capacity, self._owner)
            self._cell_blocks = allocate(ti.i32, scan_blocks(self._cell_capacity),
                                         self._owner)

    def bin(self, x, n: int, serial: bool | None = None):
        """Bin positions ``x[0:n]`` (a vec2 field); a non-finite one raises
        :class:`NonFinitePosition` naming the particle.  ``serial`` (default
        :func:`serial_cells`) runs the loops on one thread, the same table."""
        if not 0 <= n <= self.capacity:
            raise ValueError(f"n must be in [0, {self.capacity}]; got {n}")
        serial = serial_cells(n) if serial is None else bool(serial)
        big = np.iinfo(np.int32).max
        self._first_bad[None] = big
        b = self.box
        _bin(x, n, self.cell_of, self.cell_count, b.x0, b.y0, self.inv_cx, self.inv_cy,
             self.ncx, self.ncy, int(b.periodic_x), self._first_bad, serial)
        bad = self._first_bad[None]
        if bad != big:
            raise NonFinitePosition(f"particle {bad} has a non-finite position {x[bad]}")
        exclusive_scan(self.cell_count, self.cell_start, self._cell_blocks, self.ncell,
                       serial)
        _scatter_and_sort(n, self.cell_of, self.cell_start, self._cursor, self.members,
                          self.ncell, serial)


class NeighborList(CellGrid):
    """Neighbours within radius ``h`` of up to ``capacity`` particles in ``box``.

    After :meth:`build`, ``count[i]`` is the number of neighbours of particle i and
    ``index[start[i] + k]`` for ``k < count[i]`` are their indices (module doc).  The
    table holds ``entries`` in all, ``room`` per particle before the first build; it is
    reallocated when a build needs more, and ``generation`` increases each time, so that
    the per-neighbour tables elsewhere (:class:`SlotTable`) know when to follow.  The
    cell tables are sized for the smallest radius seen: build with the finest ``h``
    first when a study changes it.
    """

    def __init__(self, capacity: int, box: Box, h: float, room: int = 32):
        if isinstance(room, bool) or not isinstance(room, int) or room < 1:
            raise ValueError(f"room must be a positive integer; got {room!r}")
        self._check_radius(box, h)
        super().__init__(capacity, box, h)
        self.h = float(h)
        self.count = allocate(ti.i32, self.capacity)
        self.start = allocate(ti.i32, self.capacity + 1)
        self._blocks = allocate(ti.i32, scan_blocks(self.capacity))
        self.entries = 0
        self.generation = 0
        self.grown = 0
        self.builds = 0  # how many builds: what a table computed from it was built on
        self.index = None
        self._allocate(self.capacity * room)
        self.n = 0

    @staticmethod
    def _check_radius(box: Box, h):
        if isinstance(h, bool) or not (isinstance(h, numbers.Real) and math.isfinite(h)
                                       and h > 0):
            raise ValueError(f"h must be a positive finite number; got {h!r}")
        if box.periodic_x and box.width < 3 * h:
            raise ValueError(
                f"a periodic box must be at least 3 h wide (width {box.width} < 3 h = "
                f"{3 * h}): a neighbour would be seen through two periodic images")

    def set_radius(self, h: float):
        """Change the search radius (the cell grid follows; call :meth:`build` next)."""
        self._check_radius(self.box, h)
        self.h = float(h)
        self.set_cell_size(self.h)

    def _allocate(self, entries: int):
        if self.index is not None:
            self._retired.append(self.index)
        self.index = allocate(ti.i32, max(1, entries), self._owner)
        self.entries = max(1, entries)
        self.generation += 1

    def build(self, x, n: int):
        """Rebuild the list for positions ``x[0:n]`` (a vec2 field)."""
        if not 0 <= n <= self.capacity:
            raise ValueError(f"n must be in [0, {self.capacity}]; got {n}")
        self.n = n
        self.builds += 1
        if n == 0:
            return
        self.bin(x, n)
        b = self.box
        args = (self.h, self.ncx, self.ncy, int(b.periodic_x), b.period)
        _count(x, n, self.cell_of, self.cell_start, self.members, self.count, *args)
        exclusive_scan(self.count, self.start, self._blocks, n, serial_cells(n))
        total = int(self.start[n])
        if total > self.entries:
            # a quarter more than the mean count, for every particle there may be
            self._allocate(self.capacity * -(-5 * total // (4 * n)))
            self.grown += 1
        _fill(x, n, self.cell_of, self.cell_start, self.members, self.index, self.start,
              *args)

    def table(self) -> Table:
        """The current table (index, count, start) as one kernel argument."""
        return Table(self.index, self.count, self.start)

    def neighborhood(self, x, kind=None) -> Neighborhood:
        """Positions ``x``, kinds ``kind`` and this list's current table, bundled."""
        return Neighborhood(x, kind, self.index, self.count, self.start)

    def counts(self) -> np.ndarray:
        """Neighbour counts of the active particles (NumPy copy)."""
        return self.count.to_numpy()[: self.n]

    def to_lists(self) -> list[np.ndarray]:
        """Neighbour indices per particle as NumPy arrays, in the stored order."""
        index = self.index.to_numpy()
        start = self.start.to_numpy()
        return [index[s:s + c].copy() for s, c in zip(start, self.counts())]


class SlotTable:
    """A field with one value per entry of a :class:`NeighborList`'s compact table:
    the value of neighbour k of particle i is at ``slot(nb, i, k)``.

    With ``components`` = m > 1 it is laid out for a system that couples m unknowns
    per particle (row r = c n + i for component c of particle i), with m values per
    neighbour and m - 1 for the particle's other components: row (c, i) holds
    m count_i + m - 1 values from ``c block + m start[i] + (m - 1) i``, ``block`` =
    m entries + (m - 1) capacity (:attr:`block`).

    It follows its :class:`NeighborList`: when the list's table is reallocated, the next
    call to :meth:`field` reallocates (contents are then undefined until rewritten).

    Replaced fields are kept alive, not destroyed: Taichi keys a compiled kernel by the
    address of each field argument, and a new field allocated where a freed one lived
    would run the stale kernel compiled for the old shape.  Growth is rare, so the
    memory kept is small.
    """

    def __init__(self, neighbors: NeighborList, dtype, components: int = 1):
        self.neighbors = neighbors
        self.dtype = dtype
        self.components = int(components)
        self._generation = -1
        self._owner = current_owner()  # field_pool
        self._field = None
        self._retired = []

    @property
    def block(self) -> int:
        """The values per component (the row starts' stride between components)."""
        nl, m = self.neighbors, self.components
        return m * nl.entries + (m - 1) * nl.capacity

    def field(self):
        nl = self.neighbors
        if self._generation != nl.generation:
            if self._field is not None:
                self._retired.append(self._field)
            self._field = allocate(self.dtype, self.components * self.block, self._owner)
            self._generation = nl.generation
        return self._field
