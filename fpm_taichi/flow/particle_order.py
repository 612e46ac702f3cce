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
solve's warm start), the volumes of the diagnostics and a multigrid hierarchy.  The
permutation is built and applied on the device (since v0.30; through the host before):
the cell list's fluid entries, compacted in its order
(:mod:`fpm_taichi.engine.renumbering`).

A permutation reorders the sums over neighbours and the blocked reductions, so a
sorted run agrees with an unsorted one to rounding, not to the bit (the permutation
itself is deterministic, and a run resumed from a frame sorts at the same steps).  The
default therefore sorts only where the validated runs do not go, from
:data:`SORT_FROM` particles (the validations run below it), on the CPU and on a GPU
alike (on a GPU, not measured: no device was lent to this work).
"""

import taichi as ti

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


@ti.kernel
def _flag_fluid(members: ti.template(), n: ti.i32, n_walls: ti.i32, kept: ti.template()):
    """kept[k] = 1 where the cell list's entry k is a fluid particle."""
    for k in range(n):
        kept[k] = ti.cast(members[k] >= n_walls, ti.i32)


@ti.kernel
def _cell_origin(members: ti.template(), n: ti.i32, n_walls: ti.i32, kept: ti.template(),
                 position: ti.template(), origin: ti.template(), absorbed: ti.template()):
    """origin: the walls, then the fluid entries of the cell list at their compacted
    positions (after the walls); nothing absorbed."""
    for k in range(n_walls):
        origin[k] = k
    for k in range(n):
        absorbed[k] = -1
        if kept[k]:
            origin[n_walls + position[k]] = members[k]


def cell_order(members, n: int, n_walls: int, renumbering):
    """The sort's renumbering of n particles into ``renumbering`` (a
    :class:`~fpm_taichi.engine.renumbering.Renumbering`), on the device: particle k of
    the new order is particle ``origin[k]`` of the old, the walls ``0 .. n_walls - 1``
    first and unchanged, then the fluid particles in the order of ``members`` (the cell
    list's particles, cell by cell); nothing is absorbed."""
    _flag_fluid(members, n, n_walls, renumbering.kept)
    fluid = renumbering.compact(n)
    if fluid != n - n_walls:
        raise ValueError(f"members must hold each of the {n} particles once; it holds "
                         f"{fluid} fluid particles for {n - n_walls}")
    _cell_origin(members, n, n_walls, renumbering.kept, renumbering.position,
                 renumbering.origin, renumbering.absorbed)
    renumbering.n = n
