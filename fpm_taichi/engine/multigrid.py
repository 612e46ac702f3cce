"""Algebraic multigrid preconditioner for the pressure solve (docs/method.md section 4.8).

The FPM pressure matrix A (nonsymmetric, rows that sum to zero) is preconditioned with
one V-cycle of smoothed-aggregation multigrid built not on A itself, on which it does not
converge (docs/benchmarks.md), but on a symmetric stand-in with the same smooth modes:
a graph Laplacian of the variable-density operator div(grad q / rho) that A discretises
(row i scaled by rho_i),

    L = D - W,   w_ij = exp(-alpha r_ij^2 / h^2) / max(r_ij, dx)^2 * 2 / (rho_i + rho_j),
    D = (1 + 1e-6) diag(sum_j w_ij)                         (definite: walls are Neumann),

on a sparse graph of near pairs (:func:`proxy_pairs`), with W symmetrised, so that
A ~ diag(A) D^-1 L and

    M^-1 r = V(L) (D diag(A)^-1 r),

V(L) one V-cycle for L^-1.  The 1 / r^2 is the finite-difference weight of a second
difference, floored at the particle spacing dx (v0.29): particle management and the
flow bring pairs as close as 0.25 dx, whose 1 / r^2 made them couple 16 times as
strongly as two lattice neighbours, where the FPM rows, a Gaussian-weighted fit, treat
them like any near neighbour; the aggregates then followed those pairs, and the
iterations on a managed cloud were up to 1.6 times those with the floor
(docs/benchmarks.md, "A floor on the proxy's 1 / r^2 (v0.29)").  2 / (rho_i + rho_j)
is the harmonic mean of 1 / rho, the flux form's pair coefficient
(fpm_taichi.flow.flux_pressure.pair_coefficient).  The graph:

* a fluid particle is joined to its nearest neighbour in each of 8 sectors of 45
  degrees, centred on the axes and the diagonals: on the lattice that is the ring
  r <= sqrt(2) dx (8 neighbours, where a row of A has about 26);
* a wall particle (the walls come first) is joined to the particles closer than its
  ring, 1.5 dx (Stepper's MULTIGRID_WALL_RING).

Why not fewer, more or other pairs (docs/benchmarks.md, "Multigrid for the pressure
solve"): the whole stencil coarsens the cloud 30-fold per level and took more
iterations; the ring r < 1.5 dx for every particle (v0.14 to v0.25) falls apart where
the flow stretches the cloud: beside the rising bubble's side walls at dx = 1/80 the
particles stand 1.58 dx apart across and 0.63 dx apart along the wall at t = 1, the
ring holds only the particles along it, and the graph there is a chain per column that
knows nothing of the pressure's coupling across (132 iterations at t = 1 against 34 at
the start; with the sectors 58, with the density weights too 52).  The sectors for
the walls' pairs as well cost the static drop iterations (24 against 18 at R/dx = 48,
host GMRES); the density weights take 10 to 21 % off the bubble's iterations and 23 to
31 % off the drop's.

The hierarchy (aggregates, smoothed prolongators P_l, coarse operators L_{l+1} =
P_l^T L_l P_l) is built on the host by PyAMG when a solve needed more than
:data:`REBUILD_GROWTH` times the iterations of the first solve after the last build
(the cloud moved on), and when asked (:meth:`ProxyMultigrid.invalidate`).  In between
the particles move and the same hierarchy preconditions the new matrices.  Particle
management does not rebuild it either (:meth:`ProxyMultigrid.follow`): the cycle runs
on the particles it was built on, a particle merged away since taking no part, and one
inserted since gets Jacobi's r_i / A_ii,

    (M^-1 r)_k = V(L) (D diag(A)^-1 r|_built)_{i(k)},   or  r_k / A_kk if k is new,

which is still a fixed linear map, what BiCGSTAB needs of a preconditioner; the few
extra iterations it costs are what the growth rule watches.  It is copied to flat
Taichi fields and the cycle runs on the device, every row a gather (R_l = P_l^T is
stored as its own CSR matrix, so restriction needs no atomics): parallel and
deterministic, or, where the Krylov iterations run on one thread (the CPU below
krylov.SERIAL_BELOW_CPU unknowns), inside their serial kernel (:func:`cycle_serial`,
the same rows in the same order: the same numbers, without four launches a level);
on the CPU the parallel cycle runs its coarse levels, from the first below the finest
with fewer than :data:`SERIAL_LEVEL_BELOW` rows, in one serial launch the same way
(:func:`_coarse_levels`),

    l < c, down:  b_{l+1} = R_l (b_l - L_l x0_l),   x0_l = w_l D_l^-1 b_l  (one Jacobi sweep)
    l = c:        y_c = L_c^-1 b_c                  (a dense inverse, n_c <= MAX_COARSE)
    l < c, up:    x_l = x0_l + P_l y_{l+1}
                  y_l = x_l + w_l D_l^-1 (b_l - L_l x_l)     (one more sweep),

M^-1 r = y_0 with b_0 = D diag(A)^-1 r, and w_l = 4 / (3 rho(D_l^-1 L_l)).  Jacobi
weights from Gershgorin's bound instead of that estimate (and in PyAMG's prolongation
smoothing) took 48 iterations instead of 34 (drop at R/dx = 48).  The estimates start
from random vectors: PyAMG's set-up runs with NumPy's global generator seeded, and
restored afterwards, so that a build is repeatable bit for bit.
"""

import contextlib
from typing import NamedTuple

import numpy as np
import taichi as ti

from .field_pool import allocate, current_owner
from .krylov import SerialPreconditioner, SlotMatrix
from .neighbors import slot_positions
from .runtime import on_cpu
from .state import load_padded, rounded_capacity
from .vectors import copy

MAX_COARSE = 300  # unknowns of the coarsest level (solved with a dense inverse)
DIAGONAL_SHIFT = 1e-6  # D's factor 1 + 1e-6: L definite on a cloud with only walls
SECTORS = 8  # a fluid particle's graph: its nearest neighbour in each 45-degree sector
REBUILD_GROWTH = 1.5  # rebuild when a solve takes this many times the first's iterations
# on the CPU the parallel cycle runs its levels (below the finest) from the first of
# fewer rows than this down and back up in one launch on one thread (the same rows in
# the same order), where four launches a level cost more than their work
SERIAL_LEVEL_BELOW = 20_000
SEED = 20261220  # NumPy's global generator during PyAMG's set-up (module doc)


class Level(NamedTuple):
    """One level's matrices on the host (CSR): L_l, P_l, R_l = P_l^T, D_l^-1 and w_l."""

    L: object
    P: object
    R: object
    dinv: np.ndarray
    omega: float


@contextlib.contextmanager
def _seeded_global_rng(seed: int):
    """NumPy's global generator seeded inside the block, its state restored after."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def proxy_pairs(index, count, start, x, n, period, ring, sector_from):
    """(i, j, r^2) of the proxy's graph (module doc) among the neighbour slots of a
    compact table (index, count, start) (NumPy arrays; ``period`` 0 or the period in x
    of the minimum-image distance):

    * between two particles from ``sector_from`` on (the fluid's): each one's nearest
      neighbour in each of :data:`SECTORS` sectors of direction, centred on the axes
      and the diagonals (ties: the first slot);
    * with a particle below ``sector_from`` (a wall's): every pair closer than
      ``ring``; a wall particle with no pair that close (and a particle with no pair at
      all) is joined to every neighbour of its slots instead.

    Each pair appears once per particle that chose it (i, j); the Laplacian
    symmetrises."""
    i = np.repeat(np.arange(n), count[:n])
    j = index[slot_positions(start[:n], count[:n])].astype(np.int64)
    d = x[j] - x[i]
    if period > 0:
        d[:, 0] -= period * np.round(d[:, 0] / period)
    r2 = (d ** 2).sum(axis=1)
    other = j != i
    fluid = (i >= sector_from) & (j >= sector_from) & other
    keep = ~fluid & other & (r2 < ring ** 2)
    sector = np.floor(np.arctan2(d[:, 1], d[:, 0]) * (SECTORS / (2 * np.pi)) + 0.5)
    key = np.where(fluid, i * SECTORS + sector.astype(np.int64) % SECTORS, -1)
    order = np.lexsort((r2, key))  # stable: equal distances keep their slot order
    nearest = np.ones(len(order), dtype=bool)
    nearest[1:] = key[order][1:] != key[order][:-1]
    keep[order[nearest & (key[order] >= 0)]] = True
    isolated = np.bincount(i[keep], minlength=n) == 0
    keep |= other & isolated[i]
    return i[keep], j[keep], r2[keep]


def proxy_laplacian(index, count, start, x, n, h, alpha, period, ring, sector_from=0,
                    rho=None, spacing=0.0):
    """(L, D diag): the graph Laplacian of the module doc on the pairs of
    :func:`proxy_pairs`, with the density weight 2 / (rho_i + rho_j) where ``rho`` (the
    particles' densities) is given, and 1 / r^2 floored at ``spacing`` (dx; 0: no
    floor, the graph up to v0.28)."""
    import scipy.sparse as sp

    i, j, r2 = proxy_pairs(index, count, start, x, n, period, ring, sector_from)
    w = np.exp(-alpha * r2 / h ** 2) / np.maximum(r2, spacing ** 2)
    if rho is not None:
        w *= 2.0 / (rho[i] + rho[j])
    W = sp.csr_matrix((w, (i, j)), shape=(n, n))
    W = 0.5 * (W + W.T)
    degree = (1.0 + DIAGONAL_SHIFT) * np.asarray(W.sum(axis=1)).ravel()
    if np.any(degree <= 0):
        first = int(np.flatnonzero(degree <= 0)[0])
        raise ValueError(f"multigrid: particle {first} has no neighbour in its slots")
    return (sp.diags(degree) - W).tocsr(), degree


def hierarchy(L):
    """(levels, dense inverse of the coarsest operator, sizes) of smoothed aggregation
    on L (module doc)."""
    import pyamg
    from pyamg.util.linalg import approximate_spectral_radius

    with _seeded_global_rng(SEED):
        solver = pyamg.smoothed_aggregation_solver(
            L, symmetry="symmetric", max_coarse=MAX_COARSE, presmoother=None,
            postsmoother=None)
        levels = []
        for level in solver.levels[:-1]:
            A = level.A.tocsr()
            dinv = 1.0 / A.diagonal()
            rho = approximate_spectral_radius(A.multiply(dinv[:, None]).tocsr())
            levels.append(Level(A, level.P.tocsr(), level.P.T.tocsr(), dinv,
                                4.0 / (3.0 * rho)))
    coarse = np.linalg.inv(solver.levels[-1].A.toarray())
    return levels, coarse, [level.A.shape[0] for level in solver.levels]


# ------------------------------------------------------------------ the cycle's rows
# One smoothing sweep each way, fused: the start x = w D^-1 b is never stored, but
# folded into the residual going down and into the prolongation coming up, so that a
# level costs four loops.  Each loop's row is a ti.func that the parallel kernels (one
# launch per loop) and the serial cycle (the whole cycle inside a serial loop) share, so
# that both do the same arithmetic in the same order.
@ti.func
def _scaled_row(i, src: ti.template(), scale: ti.template(), dst: ti.template()):
    """b_0 at particle i, D diag(A)^-1 r."""
    dst[i] = scale[i] * src[i]


@ti.func
def _scaled_mapped_row(i, src: ti.template(), scale: ti.template(),
                       current_of: ti.template(), dst: ti.template()):
    """b_0 at particle i of the hierarchy when the particles changed since the build:
    one merged away since gets 0."""
    k = current_of[i]
    dst[i] = 0.0
    if k >= 0:
        dst[i] = scale[i] * src[k]


@ti.func
def _unmapped_row(k, y: ti.template(), built_of: ti.template(), src: ti.template(),
                  diag: ti.template(), dst: ti.template()):
    """dst_k = y_0 at particle k's place in the hierarchy, Jacobi's src_k / diag(A)_k
    if k was inserted since."""
    i = built_of[k]
    if i >= 0:
        dst[k] = y[i]
    else:
        dst[k] = src[k] / diag[k]


@ti.func
def _residual_of_start_row(i, L: ti.template(), row0, b: ti.template(),
                           dinv: ti.template(), omega, r: ti.template(), off):
    """r = b - L (w D^-1 b) at row i of a level's segment (``row0``: its first entry of
    ptr)."""
    s = b[off + i]
    for k in range(L.ptr[row0 + i], L.ptr[row0 + i + 1]):
        j = L.col[k]
        s -= L.val[k] * omega * dinv[j] * b[j]
    r[off + i] = s


@ti.func
def _restrict_row(i, R: ti.template(), row0, r: ti.template(), b: ti.template(), off):
    """b_{l+1} = R_l r_l at row i of the coarse segment (from ``off``)."""
    s = 0.0
    for k in range(R.ptr[row0 + i], R.ptr[row0 + i + 1]):
        s += R.val[k] * r[R.col[k]]
    b[off + i] = s


@ti.func
def _prolong_start_row(i, P: ti.template(), row0, y: ti.template(), b: ti.template(),
                       dinv: ti.template(), omega, x: ti.template(), off):
    """x = w D^-1 b + P_l y_{l+1} at row i of a level's segment."""
    s = omega * dinv[off + i] * b[off + i]
    for k in range(P.ptr[row0 + i], P.ptr[row0 + i + 1]):
        s += P.val[k] * y[P.col[k]]
    x[off + i] = s


@ti.func
def _smooth_row(i, L: ti.template(), row0, x: ti.template(), b: ti.template(),
                dinv: ti.template(), omega, y: ti.template(), off, y_off):
    """y = x + w D^-1 (b - L x) at row i of a level's segment (into ``y`` from
    ``y_off``)."""
    s = b[off + i]
    for k in range(L.ptr[row0 + i], L.ptr[row0 + i + 1]):
        s -= L.val[k] * x[L.col[k]]
    y[y_off + i] = x[off + i] + omega * dinv[off + i] * s


@ti.func
def _dense_row(i, inv: ti.template(), b: ti.template(), y: ti.template(), off, n):
    """y = L_c^-1 b at row i of the coarsest segment."""
    s = 0.0
    for j in range(n):
        s += inv[i * n + j] * b[off + j]
    y[off + i] = s


# ------------------------------------------------------------------ the parallel cycle
@ti.kernel
def _scaled(src: ti.template(), scale: ti.template(), dst: ti.template(), n: ti.i32):
    for i in range(n):
        _scaled_row(i, src, scale, dst)


@ti.kernel
def _scaled_mapped(src: ti.template(), scale: ti.template(), current_of: ti.template(),
                   dst: ti.template(), n: ti.i32):
    for i in range(n):
        _scaled_mapped_row(i, src, scale, current_of, dst)


@ti.kernel
def _unmapped(y: ti.template(), built_of: ti.template(), src: ti.template(),
              diag: ti.template(), dst: ti.template(), n: ti.i32):
    for k in range(n):
        _unmapped_row(k, y, built_of, src, diag, dst)


@ti.kernel
def _residual_of_start(L: ti.template(), row0: ti.i32, b: ti.template(),
                       dinv: ti.template(), omega: float, r: ti.template(), off: ti.i32,
                       n: ti.i32):
    for i in range(n):
        _residual_of_start_row(i, L, row0, b, dinv, omega, r, off)


@ti.kernel
def _restrict(R: ti.template(), row0: ti.i32, r: ti.template(), b: ti.template(),
              off: ti.i32, n: ti.i32):
    for i in range(n):
        _restrict_row(i, R, row0, r, b, off)


@ti.kernel
def _prolong_start(P: ti.template(), row0: ti.i32, y: ti.template(), b: ti.template(),
                   dinv: ti.template(), omega: float, x: ti.template(), off: ti.i32,
                   n: ti.i32):
    for i in range(n):
        _prolong_start_row(i, P, row0, y, b, dinv, omega, x, off)


@ti.kernel
def _smooth(L: ti.template(), row0: ti.i32, x: ti.template(), b: ti.template(),
            dinv: ti.template(), omega: float, y: ti.template(), off: ti.i32,
            y_off: ti.i32, n: ti.i32):
    for i in range(n):
        _smooth_row(i, L, row0, x, b, dinv, omega, y, off, y_off)


@ti.kernel
def _dense_solve(inv: ti.template(), b: ti.template(), y: ti.template(), off: ti.i32,
                 n: ti.i32):
    for i in range(n):
        _dense_row(i, inv, b, y, off, n)


# ------------------------------------------------------------------ the serial cycle
# CycleFields.plan: per level l, PLAN_WIDTH integers from l * PLAN_WIDTH, and after
# MAX_LEVELS levels, from META, the cycle's own
OFF, SIZE, ROW0, CROW0, NEXT_OFF, NEXT_SIZE = range(6)
PLAN_WIDTH = 6
MAX_LEVELS = 32  # levels a serial plan holds (PyAMG coarsens about 9-fold per level)
META = MAX_LEVELS * PLAN_WIDTH
LEVELS, COARSE_OFF, COARSE_SIZE, MAPPED, BUILT = range(META, META + 5)
PLAN_LENGTH = META + 5


class CycleFields(NamedTuple):
    """Everything the serial cycle reads, as one kernel argument: the flat vectors,
    the level CSR stores and the plan: per level its offset, size, first ptr entries
    of L_l and R_l, the next level's offset and size (w_l in ``omega``), then the
    number of levels, the coarsest segment, whether the particles changed since the
    build (follow) and the hierarchy's size."""

    x: object
    b: object
    y: object
    dinv: object
    coarse: object
    L: object
    P: object
    R: object
    scale: object
    current_of: object
    built_of: object
    diag: object
    plan: object
    omega: object


@ti.func
def _levels_serial(c: ti.template(), first):
    """The cycle from level ``first`` down and back up to it, on one thread: b_first in,
    y_first out, the rows of the parallel kernels in their order (``c`` the
    CycleFields)."""
    levels = c.plan[LEVELS]
    for l in range(first, levels):
        q = l * PLAN_WIDTH
        off, size, row0 = c.plan[q + OFF], c.plan[q + SIZE], c.plan[q + ROW0]
        for i in range(size):
            _residual_of_start_row(i, c.L, row0, c.b, c.dinv, c.omega[l], c.y, off)
        for i in range(c.plan[q + NEXT_SIZE]):
            _restrict_row(i, c.R, c.plan[q + CROW0], c.y, c.b, c.plan[q + NEXT_OFF])
    for i in range(c.plan[COARSE_SIZE]):
        _dense_row(i, c.coarse, c.b, c.y, c.plan[COARSE_OFF], c.plan[COARSE_SIZE])
    for up in range(levels - first):
        l = levels - 1 - up
        q = l * PLAN_WIDTH
        off, size, row0 = c.plan[q + OFF], c.plan[q + SIZE], c.plan[q + ROW0]
        for i in range(size):
            _prolong_start_row(i, c.P, row0, c.y, c.b, c.dinv, c.omega[l], c.x, off)
        for i in range(size):
            _smooth_row(i, c.L, row0, c.x, c.b, c.dinv, c.omega[l], c.y, off, off)


@ti.kernel
def _coarse_levels(c: ti.template(), first: ti.i32):
    """:func:`_levels_serial` from level ``first`` in one launch on one thread."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        _levels_serial(c, first)


@ti.func
def cycle_serial(src: ti.template(), dst: ti.template(), n, c: ti.template()):
    """dst = M^-1 src on the first n entries as :meth:`ProxyMultigrid.apply` computes
    it, level by level on one thread (inside a serial loop; ``c`` the CycleFields)."""
    mapped = c.plan[MAPPED]
    if mapped:
        for i in range(c.plan[BUILT]):
            _scaled_mapped_row(i, src, c.scale, c.current_of, c.b)
    else:
        for i in range(n):
            _scaled_row(i, src, c.scale, c.b)
    _levels_serial(c, 0)
    if mapped:
        for k in range(n):
            _unmapped_row(k, c.y, c.built_of, src, c.diag, dst)
    else:
        for i in range(n):
            dst[i] = c.y[i]


class _Csr(NamedTuple):
    """One flat CSR store: ``ptr`` (level blocks of n_l + 1 entries), ``col`` (indices
    into the flat vectors) and ``val``."""

    ptr: object
    col: object
    val: object


@ti.kernel
def _follow(origin: ti.template(), n: ti.i32, mapped: ti.i32, built_of: ti.template(),
            spare: ti.template(), current_of: ti.template(), n_built: ti.i32):
    """built_of[k] = the hierarchy's index of what particle k was, origin[k] (through
    the map before where ``mapped``), or -1 (inserted); current_of its inverse over
    the n_built particles of the hierarchy (-1: merged away)."""
    for k in range(n):
        o = origin[k]
        b = -1
        if o >= 0:
            b = o
            if mapped:
                b = built_of[o]
        spare[k] = b
    for i in range(n_built):
        current_of[i] = -1
    for k in range(n):
        built_of[k] = spare[k]
        if spare[k] >= 0:
            current_of[spare[k]] = k


class ProxyMultigrid:
    """The preconditioner of the module doc for systems of up to ``capacity`` unknowns,
    on clouds whose first ``n_walls`` particles are walls (joined to the particles
    closer than ``ring``; the others to their nearest in each sector: proxy_pairs),
    ``h``, ``alpha`` and ``period`` those of the neighbour list, ``spacing`` the floor
    of the pairs' distances in the weights (dx; 0: none).

    Call :meth:`prepare` before each solve (it rebuilds the hierarchy when due),
    :meth:`apply` inside the Krylov iterations (or hand the serial iterations
    :meth:`serial_form`), :meth:`record` with each solve's iterations, :meth:`follow`
    when particle management changed the particles.
    """

    def __init__(self, capacity: int, ring: float, h: float, alpha: float,
                 period: float = 0.0, n_walls: int = 0, spacing: float = 0.0):
        if not (ring > 0 and h > 0 and alpha > 0):
            raise ValueError(f"multigrid: ring, h and alpha must be positive; got "
                             f"{ring!r}, {h!r}, {alpha!r}")
        if not spacing >= 0:
            raise ValueError(f"multigrid: spacing must be >= 0; got {spacing!r}")
        if not (isinstance(n_walls, (int, np.integer)) and 0 <= n_walls <= capacity):
            raise ValueError(f"multigrid: n_walls must be an integer in [0, capacity "
                             f"{capacity}]; got {n_walls!r}")
        self.capacity = int(capacity)
        self.ring, self.h, self.alpha, self.period = ring, h, alpha, period
        self.spacing = float(spacing)
        self.n_walls = int(n_walls)  # the wall particles come first (proxy_pairs)
        self._owner = current_owner()  # of the fields allocated at a later build
        self.scale = allocate(float, self.capacity)
        self._sizes = {}  # flat field name -> allocated length
        self._fields = {}
        self.n = 0  # unknowns of the current hierarchy (0: none)
        self.builds = 0
        self._first_iterations = None
        self._stale = True
        self.level_sizes = []
        self._plan = []
        self._serial_from = 0  # the first level the parallel cycle runs serially
        # after follow(): each of the _size particles' index in the hierarchy, or -1
        # (inserted since), and for each of the hierarchy's its particle, or -1 (merged)
        self.mapped, self._size = False, 0
        self._built_of = allocate(ti.i32, self.capacity)
        self._spare = allocate(ti.i32, self.capacity)
        self._current_of = allocate(ti.i32, self.capacity)  # the inverse (-1: merged)
        self._diag = None  # the matrix's diagonal field (for particles inserted since)
        self._plan_fields = (allocate(ti.i32, PLAN_LENGTH), allocate(float, MAX_LEVELS))

    # -- set-up ----------------------------------------------------------------------
    def invalidate(self):
        """Rebuild before the next solve."""
        self._stale = True

    def follow(self, renumbering):
        """The particles changed (a :class:`~fpm_taichi.engine.renumbering.Renumbering`):
        particle k was particle ``origin[k]`` before (-1: inserted).  The hierarchy
        stays, on the particles it was built on (module doc); the maps follow on the
        device."""
        if self.n == 0 or self._stale:
            return
        n = renumbering.n
        if n > self.capacity:
            raise ValueError(f"multigrid: {n} particles exceed the capacity "
                             f"{self.capacity}")
        _follow(renumbering.origin, n, int(self.mapped), self._built_of, self._spare,
                self._current_of, self.n)
        self.mapped, self._size = True, n
        self._plan_fields[0][MAPPED] = 1

    @property
    def built_of(self):
        """After :meth:`follow`: each particle's index in the hierarchy (-1: inserted
        since), a NumPy copy; None while the particles are those it was built on."""
        return self._built_of.to_numpy()[:self._size] if self.mapped else None

    def record(self, iterations: int):
        """A solve with this preconditioner took ``iterations``: mark the hierarchy
        stale once that exceeds REBUILD_GROWTH times the first solve's."""
        if self._first_iterations is None:
            self._first_iterations = max(int(iterations), 1)
        elif iterations > REBUILD_GROWTH * self._first_iterations:
            self._stale = True

    def prepare(self, A: SlotMatrix, x, rho=None):
        """Rebuild the hierarchy for the matrix ``A`` (its neighbour slots and
        diagonal), positions ``x`` and densities ``rho`` (a field, or None: no density
        weight) if it is stale (or A's size is not the particles')."""
        self._diag = A.diag
        if not self._stale and A.n == self.size:
            return
        n = A.n
        if n > self.capacity:
            raise ValueError(f"multigrid: {n} unknowns exceed the capacity {self.capacity}")
        L, degree = proxy_laplacian(A.index.to_numpy(), A.count.to_numpy(),
                                    A.start.to_numpy(), x.to_numpy()[:n], n, self.h,
                                    self.alpha, self.period, self.ring,
                                    min(self.n_walls, n),
                                    None if rho is None else rho.to_numpy()[:n],
                                    self.spacing)
        diag = A.diag.to_numpy()[:n]
        if np.any(diag == 0):
            raise ZeroDivisionError(f"multigrid: row {int(np.flatnonzero(diag == 0)[0])} "
                                    "of the matrix has a zero diagonal")
        levels, coarse, sizes = hierarchy(L)
        self.n, self.level_sizes = n, sizes
        self._upload(levels, coarse, sizes, degree / diag)
        self.mapped = False
        self.builds += 1
        self._first_iterations = None
        self._stale = False

    @property
    def size(self) -> int:
        """The number of particles the preconditioner is for now (after follow())."""
        return self._size if self.mapped else self.n

    def _upload(self, levels, coarse, sizes, scale):
        """Copy the hierarchy into the flat fields, allocating first every field that
        must grow (all in one group of fields: no kernel runs between the
        allocations) and filling them after."""
        c = len(levels)
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        arrays = {"dinv": np.concatenate([lv.dinv for lv in levels] + [np.zeros(sizes[-1])]),
                  "coarse": coarse.ravel()}
        for name, matrices, sources in (("L", [lv.L for lv in levels], offsets[:c]),
                                        ("P", [lv.P for lv in levels], offsets[1:c + 1]),
                                        ("R", [lv.R for lv in levels], offsets[:c])):
            ptr, col, val = _flat_csr(matrices, sources)
            arrays.update({name + "_ptr": ptr, name + "_col": col, name + "_val": val})
        total = int(offsets[-1])
        lengths = {name: len(a) for name, a in arrays.items()}
        lengths.update(x=total, b=total, y=total)
        for name, length in lengths.items():
            if self._sizes.get(name, 0) < length:
                self._sizes[name] = rounded_capacity(length)
                dtype = ti.i32 if name.endswith(("_ptr", "_col")) else float
                self._fields[name] = allocate(dtype, self._sizes[name], owner=self._owner)
        f = self._fields
        for name, a in arrays.items():
            load_padded(f[name], a)
        load_padded(self.scale, scale)
        self.x_all, self.b_all, self.y_all, self.dinv, self.coarse = \
            f["x"], f["b"], f["y"], f["dinv"], f["coarse"]
        self.L, self.P, self.R = (_Csr(f[m + "_ptr"], f[m + "_col"], f[m + "_val"])
                                  for m in "LPR")
        # the first ptr entry of each level's block: L_l and P_l have n_l + 1 entries,
        # R_l has n_{l+1} + 1
        fine_rows = np.concatenate([[0], np.cumsum(np.add(sizes[:-1], 1))]).astype(int)
        coarse_rows = np.concatenate([[0], np.cumsum(np.add(sizes[1:], 1))]).astype(int)
        # per level: (offset, size, first ptr entry of L_l and P_l, first of R_l, w_l,
        # the next level's offset and size)
        self._plan = [(int(offsets[l]), sizes[l], int(fine_rows[l]), int(coarse_rows[l]),
                       levels[l].omega, int(offsets[l + 1]), sizes[l + 1])
                      for l in range(c)]
        self._coarse_segment = (int(offsets[c]), sizes[c])
        # the parallel cycle runs the levels from this one down in one serial launch
        self._serial_from = next((l for l in range(1, c) if sizes[l] < SERIAL_LEVEL_BELOW),
                                 c) if on_cpu() else c
        self._load_serial_plan()

    def _load_serial_plan(self):
        """The plan and the coarsest segment into the fields the serial cycle reads."""
        if len(self._plan) > MAX_LEVELS:
            raise ValueError(f"multigrid: {len(self._plan)} levels exceed the serial "
                             f"cycle's {MAX_LEVELS}")
        plan = np.zeros(PLAN_LENGTH, np.int32)
        weights = np.zeros(MAX_LEVELS)
        slots = np.array([OFF, SIZE, ROW0, CROW0, NEXT_OFF, NEXT_SIZE])
        for l, (off, size, row0, crow0, w, next_off, next_size) in enumerate(self._plan):
            plan[l * PLAN_WIDTH + slots] = off, size, row0, crow0, next_off, next_size
            weights[l] = w
        plan[[LEVELS, COARSE_OFF, COARSE_SIZE, MAPPED, BUILT]] = \
            len(self._plan), *self._coarse_segment, 0, self.n
        self._plan_fields[0].from_numpy(plan)
        self._plan_fields[1].from_numpy(weights)

    # -- the cycle -------------------------------------------------------------------
    def _check_size(self, n: int):
        if n != self.size:
            raise ValueError(f"multigrid: the preconditioner is for {self.size} unknowns, "
                             f"the system has {n} (prepare() first)")

    def serial_form(self, n: int) -> SerialPreconditioner:
        """The cycle for systems of n unknowns as the serial Krylov iterations call it
        (:func:`cycle_serial` and its fields; the same numbers as :meth:`apply`)."""
        self._check_size(n)
        return SerialPreconditioner(cycle_serial, self._cycle_fields())

    def _cycle_fields(self) -> CycleFields:
        return CycleFields(self.x_all, self.b_all, self.y_all, self.dinv, self.coarse,
                           self.L, self.P, self.R, self.scale, self._current_of,
                           self._built_of, self._diag, *self._plan_fields)

    def apply(self, src, dst, n: int):
        """dst = M^-1 src (module doc) on the first n entries: b holds each level's
        right-hand side, y its residual going down and its result coming up, x the
        prolongated iterate before the last sweep."""
        self._check_size(n)
        x, b, y, dinv = self.x_all, self.b_all, self.y_all, self.dinv
        mapped = self.mapped
        if mapped:
            _scaled_mapped(src, self.scale, self._current_of, b, self.n)
        else:
            _scaled(src, self.scale, b, n)
        parallel = self._plan[:self._serial_from]
        for off, size, row0, crow0, omega, next_off, next_size in parallel:
            _residual_of_start(self.L, row0, b, dinv, omega, y, off, size)
            _restrict(self.R, crow0, y, b, next_off, next_size)
        if self._serial_from < len(self._plan):
            _coarse_levels(self._cycle_fields(), self._serial_from)
        else:
            _dense_solve(self.coarse, b, y, *self._coarse_segment)
        for off, size, row0, _crow0, omega, _next_off, _next_size in reversed(parallel):
            _prolong_start(self.P, row0, y, b, dinv, omega, x, off, size)
            out, out_off = (dst, 0) if off == 0 and not mapped else (y, off)
            _smooth(self.L, row0, x, b, dinv, omega, out, off, out_off, size)
        if mapped:
            _unmapped(y, self._built_of, src, self._diag, dst, n)
        elif not self._plan:
            copy(y, dst, n)


def _flat_csr(matrices, col_offsets):
    """(ptr, col, val): CSR ``matrices`` one after the other, each ptr block of n_l + 1
    entries pointing into the common col and val, and each column index shifted by its
    matrix's entry of ``col_offsets`` (the segment of the flat vector it reads)."""
    if not matrices:  # a system small enough for the dense inverse alone
        return np.zeros(1, np.int32), np.zeros(1, np.int32), np.zeros(1)
    ptrs, cols, base = [], [], 0
    for M, shift in zip(matrices, col_offsets):
        ptrs.append(M.indptr.astype(np.int64) + base)
        cols.append(M.indices.astype(np.int64) + shift)
        base += M.nnz
    return (np.concatenate(ptrs).astype(np.int32), np.concatenate(cols).astype(np.int32),
            np.concatenate([M.data for M in matrices]))
