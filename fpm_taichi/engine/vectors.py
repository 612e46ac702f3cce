"""Vector kernels on the first n entries of 1-D fields, with deterministic reductions.

A parallel sum by atomics adds the partial sums of the threads in whatever order they
finish, so its last bits change from run to run.  Here every sum is blocked in a fixed
way instead:

    partial_b = sum_{i in block b} a_i b_i     (blocks of BLOCK entries, one thread each)
    result    = sum_b partial_b                (serial, in block order)

so a result depends only on n and the data: not on the thread count, nor on scheduling.
Results land in a slot of a small scalar field, where later kernels read them without a
trip to the host; only convergence checks read a value back.  The ``blocked_*`` functions
are inlined into the Krylov kernels, so that a dot product, the scalar update that needs
it and the vector update that follows cost one kernel launch.
"""

import taichi as ti

from .field_pool import allocate

BLOCK = 512


@ti.func
def _sum_blocks(partial: ti.template(), n, out: ti.template(), slot):
    """out[slot] = sum of the block partials, serially in block order."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        total = 0.0
        for blk in range((n + BLOCK - 1) // BLOCK):
            total += partial[blk]
        out[slot] = total


@ti.func
def blocked_dot(a: ti.template(), b: ti.template(), n, partial: ti.template(),
                out: ti.template(), slot):
    """out[slot] = sum_{i<n} a_i b_i, blocked in a fixed order (call at kernel top level)."""
    for blk in range((n + BLOCK - 1) // BLOCK):
        s = 0.0
        for i in range(blk * BLOCK, ti.min(n, (blk + 1) * BLOCK)):
            s += a[i] * b[i]
        partial[blk] = s
    _sum_blocks(partial, n, out, slot)


@ti.func
def blocked_sum(a: ti.template(), n, partial: ti.template(), out: ti.template(), slot):
    """out[slot] = sum_{i<n} a_i, blocked in a fixed order (call at kernel top level)."""
    for blk in range((n + BLOCK - 1) // BLOCK):
        s = 0.0
        for i in range(blk * BLOCK, ti.min(n, (blk + 1) * BLOCK)):
            s += a[i]
        partial[blk] = s
    _sum_blocks(partial, n, out, slot)


@ti.kernel
def _dot(a: ti.template(), b: ti.template(), n: ti.i32, partial: ti.template(),
         out: ti.template(), slot: ti.i32):
    blocked_dot(a, b, n, partial, out, slot)


@ti.kernel
def _sum(a: ti.template(), n: ti.i32, partial: ti.template(), out: ti.template(),
         slot: ti.i32):
    blocked_sum(a, n, partial, out, slot)


@ti.kernel
def copy(src: ti.template(), dst: ti.template(), n: ti.i32):
    """dst = src."""
    for i in range(n):
        dst[i] = src[i]


@ti.kernel
def fill(dst: ti.template(), value: float, n: ti.i32):
    """dst = value."""
    for i in range(n):
        dst[i] = value


@ti.kernel
def scale_add(dst: ti.template(), a: float, src: ti.template(), b: float, n: ti.i32):
    """dst = a dst + b src; with a = 0, dst = b src whatever dst held (a NaN too)."""
    for i in range(n):
        dst[i] = ti.select(a == 0.0, 0.0, a * dst[i]) + b * src[i]


@ti.kernel
def add_scalar_slot(dst: ti.template(), scalars: ti.template(), slot: ti.i32,
                    factor: float, n: ti.i32):
    """dst += factor * scalars[slot]."""
    for i in range(n):
        dst[i] += factor * scalars[slot]


class Reducer:
    """Deterministic dot products and sums of fields with up to ``capacity`` entries."""

    def __init__(self, capacity: int):
        self.partial = allocate(float, max(1, (capacity + BLOCK - 1) // BLOCK))
        self.scratch = allocate(float, 1)  # a result that stays on the device

    def dot(self, a, b, n: int, out, slot: int):
        """out[slot] = sum_{i<n} a_i b_i."""
        _dot(a, b, n, self.partial, out, slot)

    def sum(self, a, n: int, out, slot: int):
        """out[slot] = sum_{i<n} a_i."""
        _sum(a, n, self.partial, out, slot)
