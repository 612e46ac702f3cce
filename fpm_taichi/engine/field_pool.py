"""Fields handed on from objects that are gone to new objects of the same shapes, so
that a process compiles each kernel once per shape instead of once per object.

Why: Taichi compiles a kernel for every new set of field arguments (a field argument
is keyed by the field itself) and frees no field until the runtime restarts.  A
second :class:`~fpm_taichi.flow.projection.Stepper` like the first therefore compiled
every kernel again (about 10 s on the 2-core VM) and took new groups of fields, and a
sweep of runs (a validation, the stress matrix, the test suite) spent most of its time
compiling.  With the pool, a new Stepper gets the very fields of one that is gone,
and every kernel launched on them was compiled already.

How:

* An *owner* (a Stepper) is built inside ``with owned_by(owner):``.  Every
  :func:`allocate` in that block, and every later one that names the owner (tables
  that grow during a run), takes a free field of the same type and shape from the pool
  or creates one, and records it as the owner's.
* When the owner is garbage-collected its fields go back to the pool.  ``owned_by``
  collects garbage first, so that owners that died in reference cycles have returned
  theirs.
* A field handed on was zeroed when it came back: the new owner sees what a new field
  holds, so its results are bitwise those of a run in a fresh process.  The fields of
  an owner that died are zeroed together, ZERO_CHUNK to a kernel, at the next
  :func:`owned_by` or :func:`allocate` (never inside the garbage collector, which may
  run while Taichi compiles another kernel): a kernel for each owner's set of fields,
  compiled once, where a ``fill`` per field compiled one kernel for every field (3.2 s
  against 10.5 s for 150 fields on the 2-core VM).
* Free fields of one type and shape are handed out oldest first: a second owner built
  the same way as the first gets each field in the same role (the same field for its
  positions, for its pressure, ...), which is what makes the compiled kernels match.
* Outside an owner :func:`allocate` creates a plain field that is never handed on.
* A field taken from an owner is valid while the owner lives: keep the owner, not the
  field, when the field is needed later.
* Restarting the runtime (:func:`fpm_taichi.engine.runtime.init`) empties the pool:
  the fields of a runtime that ended are invalid.
"""

import bisect
import gc
import itertools
import weakref
from contextlib import contextmanager

import taichi as ti

CURRENT = object()  # allocate's default owner: the innermost owned_by block's
ZERO_CHUNK = 32  # fields zeroed by one kernel (Taichi warns when it unrolls more)

_free: dict[tuple, list[tuple[int, object]]] = {}  # key -> [(serial, field)], oldest first
_owners: list[object] = []  # the owned_by blocks being run, innermost last
_held: dict[int, list] = {}  # id(owner) -> [(key, serial, field)] while the owner lives
_dead: list[list] = []  # the held lists of owners that died, not yet zeroed
_serial = itertools.count()
_generation = 0  # runtimes started: a release from an earlier one is dropped


@ti.kernel
def _zero(fields: ti.template()):
    """fields[k][I] = 0 for every element of every field of the tuple."""
    for k in ti.static(range(len(fields))):
        for I in ti.grouped(fields[k]):
            fields[k][I] = ti.zero(fields[k][I])


def _key(dtype, shape) -> tuple:
    shape = (int(shape),) if isinstance(shape, int) else tuple(int(s) for s in shape)
    if isinstance(dtype, ti.lang.matrix.VectorType):
        return ("vector", dtype.n, dtype.dtype, shape)
    return ("scalar", dtype, shape)


def _create(dtype, shape):
    if isinstance(dtype, ti.lang.matrix.VectorType):
        return dtype.field(shape=shape)
    return ti.field(dtype, shape)


@contextmanager
def owned_by(owner):
    """Fields allocated in this block belong to ``owner`` (module doc)."""
    gc.collect()  # owners that died in reference cycles give their fields back
    _reclaim()
    _owners.append(owner)
    try:
        yield owner
    finally:
        _owners.pop()


def current_owner():
    """The owner of the innermost :func:`owned_by` block, or None outside one."""
    return _owners[-1] if _owners else None


def allocate(dtype, shape, owner=CURRENT):
    """A zeroed field of ``dtype`` (a scalar type or ``ti.types.vector(n, t)``) and
    ``shape``: from the pool when ``owner`` (default: the current one) is not None and a
    free one fits, else new (module doc)."""
    if owner is CURRENT:
        owner = current_owner()
    if owner is None:
        return _create(dtype, shape)
    _reclaim()
    key = _key(dtype, shape)
    free = _free.get(key)
    serial, field = free.pop(0) if free else (next(_serial), _create(dtype, shape))
    held = _held.get(id(owner))
    if held is None:
        held = _held[id(owner)] = []
        weakref.finalize(owner, _release, id(owner), _generation).atexit = False
    held.append((key, serial, field))
    return field


def _release(owner_id: int, generation: int):
    """The owner died (run by the garbage collector: no kernel here)."""
    held = _held.pop(owner_id, None)
    if held and generation == _generation:
        _dead.append(held)


def _reclaim():
    """Zero the fields of the owners that died and make them free."""
    while _dead:
        held = _dead.pop(0)
        fields = tuple(field for _, _, field in held)
        for start in range(0, len(fields), ZERO_CHUNK):
            _zero(fields[start:start + ZERO_CHUNK])
        for key, serial, field in held:
            bisect.insort(_free.setdefault(key, []), (serial, field), key=lambda e: e[0])


def free_fields() -> int:
    """How many fields the pool holds for new owners (those of owners that died)."""
    return sum(len(v) for v in _free.values()) + sum(len(h) for h in _dead)


def clear():
    """Forget every field (the runtime restarted: they are invalid)."""
    global _generation
    _generation += 1
    _free.clear()
    _held.clear()
    _dead.clear()
