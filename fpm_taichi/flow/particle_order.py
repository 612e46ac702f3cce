"""The particles kept in the order of the neighbour grid's cells (``Numerics.sort_every``;
docs/method.md section 5.2).

Every stencil, matrix row and band pass gathers the values of a particle's neighbours.
Seeded on a lattice the particles are stored row by row, so a particle's neighbours lie
a few rows apart in memory.  As the flow carries particles past one another, and as
particle management appends the particles it inserts at the end, neighbours scatter
through memory and the gathers miss the cache: with the fluid particles of the static
drop shuffled at random a step took 1.4 to 2.0 times as long at 37,632 particles, 2.0 to
2.3 times at 148,992, and the same within the noise at 9,600 (docs/benchmarks.md,
"Particles in cell order").  Every ``sort_every`` steps the fluid particles are
therefore put in the order of the cell list (the cells row by row, each cell's
particles by index; the wall particles stay first, as they are), before the neighbour
list is built again
(:meth:`~fpm_taichi.flow.projection.Stepper._sort_particles`).  What a step carries
over follows the permutation: the particles' data, the pressure unknown (the next
solve's warm start), the volumes of the diagnostics and a multigrid hierarchy.

A permutation reorders the sums over neighbours and the blocked reductions, so a
sorted run agrees with an unsorted one to rounding, not to the bit (the permutation
itself is deterministic, and a run resumed from a frame sorts at the same steps).  The
default therefore sorts only where the validated runs do not go, from
:data:`SORT_FROM` particles (the validations run below it), on the CPU and on a GPU
alike (on a GPU, not measured: no device was lent to this work).
"""

import numpy as np

SORT_EVERY = 20  # steps between sorts where the default sorts
SORT_FROM = 80_000  # the default sorts from this many particles


def sort_interval(numerics, n: int) -> int:
    """Steps between sorts for ``n`` particles (0: never): ``numerics.sort_every``, or
    with None (the default) :data:`SORT_EVERY` from :data:`SORT_FROM` particles, else
    0 (module doc)."""
    if numerics.sort_every is not None:
        return numerics.sort_every
    return SORT_EVERY if n >= SORT_FROM else 0


def sort_due(numerics, n: int, step: int) -> bool:
    """Whether step number ``step`` (1 for the first) sorts the particles first."""
    every = sort_interval(numerics, n)
    return every > 0 and step % every == 0


def cell_order(members: np.ndarray, n_walls: int) -> np.ndarray:
    """``origin`` of the sorted particles: particle k of the new order is particle
    ``origin[k]`` of the old, the walls ``0 .. n_walls - 1`` first and unchanged, then
    the fluid particles in the order of ``members`` (the cell list's particles, cell by
    cell)."""
    members = np.asarray(members)
    return np.concatenate([np.arange(n_walls), members[members >= n_walls]])
