"""A renumbering of the particles, built and applied on the device.

Particle management (merging and filling holes) and the sort into cell order change
which particle has which index.  Both describe the change by two maps over the new
numbering,

    origin[k]   = the index before of new particle k   (-1: inserted),
    absorbed[k] = the index before of the particle merged into k   (-1: none),

which every holder of per-particle data (the state, the diagnostics' volumes, the
multigrid hierarchy, the pressure unknown) applies with a gather on the device,
``new[k] = old[origin[k]]``.  The maps are built by compaction: the particles that
stay are flagged (``kept``), an exclusive prefix sum of the flags gives each its new
index, ``position[k] = sum_{k' < k} kept[k']``, and the new particles come after them.
Integer sums, so the maps do not depend on the thread count; nothing but the count of
particles goes to the host (docs/method.md section 10.4).
"""

import taichi as ti

from .field_pool import allocate
from .neighbors import exclusive_scan, scan_blocks, serial_cells


@ti.kernel
def _survivors(kept: ti.template(), position: ti.template(), partner: ti.template(),
               n: ti.i32, n_kept: ti.i32, inserted: ti.i32, origin: ti.template(),
               absorbed: ti.template()):
    """origin and absorbed of the particles that stay (flagged in ``kept``, each
    ``partner`` the particle merged into it or -1), then ``inserted`` new ones."""
    for k in range(n):
        if kept[k]:
            origin[position[k]] = k
            absorbed[position[k]] = partner[k]
    for a in range(inserted):
        origin[n_kept + a] = -1
        absorbed[n_kept + a] = -1


@ti.kernel
def gather(values: ti.template(), spare: ti.template(), origin: ti.template(), n: ti.i32):
    """f[k] = f[origin[k]] for k < n with origin[k] >= 0, for every field f of the tuple
    ``values`` (through the fields of ``spare``, a tuple of fields of the same types),
    in one launch; the others are left as they were."""
    for k in range(n):
        if origin[k] >= 0:
            for f, s in ti.static(zip(values, spare)):
                s[k] = f[origin[k]]
    for k in range(n):
        if origin[k] >= 0:
            for f, s in ti.static(zip(values, spare)):
                f[k] = s[k]


class Renumbering:
    """The maps of the module doc for up to ``capacity`` particles (``origin``,
    ``absorbed``), the flags ``kept`` a caller sets before :meth:`compact`, and the
    size ``n`` of the last numbering built."""

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.origin = allocate(ti.i32, self.capacity)
        self.absorbed = allocate(ti.i32, self.capacity)
        self.kept = allocate(ti.i32, self.capacity)
        self.position = allocate(ti.i32, self.capacity + 1)
        self._blocks = allocate(ti.i32, scan_blocks(self.capacity))
        self.n = 0

    def compact(self, n: int) -> int:
        """position[k] = the number of flagged particles before k (k <= n); returns
        how many of the n are flagged."""
        exclusive_scan(self.kept, self.position, self._blocks, n, serial_cells(n))
        return int(self.position[n])

    def keep_flagged(self, n: int, partner, inserted: int = 0) -> int:
        """The maps for n particles of which those flagged in ``kept`` stay in their
        order, each with the particle ``partner[k]`` merged into it (-1: none), and
        ``inserted`` new particles after them; returns the new count."""
        n_kept = self.compact(n)
        if n_kept + inserted > self.capacity:
            raise RuntimeError(f"particle management needs {n_kept + inserted} "
                               f"particles, more than the capacity {self.capacity}: the "
                               f"cloud is opening up (raise capacity or check the flow)")
        _survivors(self.kept, self.position, partner, n, n_kept, inserted, self.origin,
                   self.absorbed)
        self.n = n_kept + inserted
        return self.n
