"""Particle state: structure-of-arrays Taichi fields allocated once for a capacity.

The state knows nothing about the equations.  It holds, for particles ``0 .. n-1``:

=========  ===========  ====================================================
field      type         meaning
=========  ===========  ====================================================
``x``      vec2 float   position
``v``      vec2 float   velocity
``p``      float        pressure
``phase``  i32          colour flag of a fluid particle (0, 1, ...); -1 on walls
``kind``   i32          :data:`FLUID` or :data:`WALL`
``normal`` vec2 float   outward unit normal of a wall particle (0 for fluid)
=========  ===========  ====================================================

Slots ``n .. capacity-1`` are free; particle management fills them.  Data goes in and
out through NumPy (one bulk transfer per field), never element-wise; a renumbering of
the particles (:meth:`ParticleState.renumber`, :mod:`.renumbering`) stays on the device.
"""

from typing import NamedTuple

import numpy as np
import taichi as ti

from .field_pool import allocate
from .renumbering import gather
from .runtime import ensure_initialized

FLUID = 0
WALL = 1


POWER_OF_TWO_BELOW = 1 << 16  # capacities up to this are powers of two


def rounded_capacity(needed: int) -> int:
    """The capacity for ``needed`` particles: the smallest power of two (at least 256)
    up to POWER_OF_TWO_BELOW, the smallest multiple of a quarter octave (of 2^k,
    1.25 2^k, 1.5 2^k, 1.75 2^k) above it, at most a quarter spare there.

    Objects sized by it share their fields' shapes with those of nearby sizes.  Taichi
    keys a compiled kernel by its fields, and the offline cache by their shapes: a run
    whose shapes an earlier one had takes that run's fields in the same process
    (:mod:`.field_pool`), or loads its kernels from the cache in another, instead of
    compiling them again.  Small clouds, such as the test suite's and a sweep's coarse
    runs, share the most; their spare room costs little memory.
    """
    needed = int(needed)
    if needed < 1:
        raise ValueError(f"needed must be a positive number of particles; got {needed}")
    if needed <= POWER_OF_TWO_BELOW:
        return max(256, 1 << (needed - 1).bit_length())
    quarter = 1 << ((needed - 1).bit_length() - 3)
    return -(-needed // quarter) * quarter


class ParticleFields(NamedTuple):
    """The six fields of a :class:`ParticleState`, as one kernel argument (a tuple of
    fields, as :func:`~fpm_taichi.engine.renumbering.gather` takes)."""

    x: object
    v: object
    p: object
    phase: object
    kind: object
    normal: object


def _allocate_fields(capacity: int) -> ParticleFields:
    vec2 = ti.types.vector(2, float)
    return ParticleFields(allocate(vec2, capacity), allocate(vec2, capacity),
                          allocate(float, capacity), allocate(ti.i32, capacity),
                          allocate(ti.i32, capacity), allocate(vec2, capacity))


class ParticleState:
    """Fields for up to ``capacity`` particles in 2D."""

    def __init__(self, capacity: int):
        if not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"capacity must be a positive integer; got {capacity!r}")
        ensure_initialized()
        self.capacity = int(capacity)
        self.n = 0
        self.fields = _allocate_fields(self.capacity)
        self.x, self.v, self.p, self.phase, self.kind, self.normal = self.fields
        self._spare = _allocate_fields(self.capacity)  # what a renumbering goes through

    def set_particles(self, x, *, kind=None, normal=None, v=None, p=None, phase=None):
        """Replace the particles by ``len(x)`` new ones given as NumPy arrays.

        ``x`` and optional ``v``, ``normal`` have shape (n, 2); ``kind``, ``phase``,
        ``p`` shape (n,).  Omitted arrays default to fluid, zero, phase 0 (-1 on walls).
        Wall normals must be unit vectors.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 2:
            raise ValueError(f"x must have shape (n, 2); got {x.shape}")
        n = x.shape[0]
        if n > self.capacity:
            raise ValueError(f"{n} particles exceed the capacity {self.capacity}")
        if not np.all(np.isfinite(x)):
            raise ValueError("x holds non-finite positions")
        kind = np.full(n, FLUID, np.int32) if kind is None else np.asarray(kind, np.int32)
        self._check_shape("kind", kind, (n,))
        if not np.all((kind == FLUID) | (kind == WALL)):
            raise ValueError("kind must hold only FLUID (0) or WALL (1)")
        walls = kind == WALL
        normal = np.zeros((n, 2)) if normal is None else np.asarray(normal, np.float64)
        self._check_shape("normal", normal, (n, 2))
        if walls.any():
            lengths = np.linalg.norm(normal[walls], axis=1)
            if not np.allclose(lengths, 1.0, atol=1e-9):
                raise ValueError("every wall particle needs a unit outward normal")
        if phase is None:
            phase = np.where(walls, -1, 0).astype(np.int32)
        arrays = {
            "x": x,
            "v": np.zeros((n, 2)) if v is None else np.asarray(v, np.float64),
            "p": np.zeros(n) if p is None else np.asarray(p, np.float64),
            "phase": np.asarray(phase, np.int32),
            "kind": kind,
            "normal": normal,
        }
        for name, shape in (("v", (n, 2)), ("p", (n,)), ("phase", (n,))):
            self._check_shape(name, arrays[name], shape)
        for name, value in arrays.items():
            field = getattr(self, name)
            padded = np.zeros((self.capacity,) + value.shape[1:], dtype=value.dtype)
            padded[:n] = value
            field.from_numpy(padded.astype(numpy_dtype(field.dtype), copy=False))
        self.n = n

    @staticmethod
    def _check_shape(name, array, shape):
        if array.shape != shape:
            raise ValueError(f"{name} must have shape {shape}; got {array.shape}")

    def to_numpy(self) -> dict[str, np.ndarray]:
        """The active particles' data as NumPy arrays (copies)."""
        n = self.n
        return {name: getattr(self, name).to_numpy()[:n]
                for name in ("x", "v", "p", "phase", "kind", "normal")}

    def renumber(self, origin, n: int):
        """Renumber the particles on the device: there are ``n`` after, and particle k
        takes the data of particle ``origin[k]`` (an i32 field) where that is >= 0;
        the caller writes the others (inserted particles)."""
        if not 0 <= n <= self.capacity:
            raise ValueError(f"n must be in [0, capacity {self.capacity}]; got {n!r}")
        gather(self.fields, self._spare, origin, n)
        self.n = n


def numpy_dtype(taichi_dtype):
    """NumPy dtype of a Taichi primitive type."""
    return {ti.f32: np.float32, ti.f64: np.float64, ti.i32: np.int32}[taichi_dtype]


def load_padded(field, values):
    """field[:len(values)] = values and zeros after, in the field's dtype (a 1-D field
    of a primitive type; from_numpy needs the whole length)."""
    padded = np.zeros(field.shape[0], dtype=numpy_dtype(field.dtype))
    padded[:len(values)] = values
    field.from_numpy(padded)
