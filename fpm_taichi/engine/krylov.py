"""Jacobi-preconditioned Krylov solvers for A x = b on particle fields (docs/method.md
sections 4.6 and 4.7).

The matrix is a :class:`SlotMatrix`: one row per particle with its off-diagonal
entries on the particle's neighbour slots, laid out as the compact neighbour table
(:mod:`fpm_taichi.engine.neighbors`: slot k of row i at s = start_i + k),

    (A x)_i = d_i x_i + sum_{k < count_i} a_s x_{index_s} + gamma sum_j x_j,

where the rank-one term gamma 1 1^T (gamma = 0 unless set) removes the constant null
space of a pure Neumann problem (:mod:`fpm_taichi.engine.elliptic`).  Every solver of the
package fills one: the FPM elliptic rows, the flux-form pressure and viscous rows.

The solvers own their work fields (allocated once for a capacity), keep every Krylov
scalar in a small Taichi field so the iteration never waits for the host, and read the
residual back only every ``check_every`` iterations.  Two ways to run the same
iterations, with bitwise-identical results (every sum is blocked in the same fixed
order, :mod:`fpm_taichi.engine.vectors`):

* **parallel**: each dot product is fused with the scalar and vector updates that use
  it: a BiCGSTAB iteration is two matrix applications and three more kernel launches,
  a CG iteration one and one;
* **serial**: ``check_every`` whole iterations in one kernel launch whose loops run on
  one thread, and the steps around them (the Jacobi inverse with ||b||, the start of
  each cycle, the true residual) one launch each.  On the CPU a parallel loop costs a
  thread-pool dispatch (about 0.1 ms measured on the 2-core machine, whatever its
  length: docs/benchmarks.md), which dominates below tens of thousands of unknowns;
  :func:`serial_below` gives the size under which the serial way is used (never on a
  GPU).  A preconditioner other than Jacobi runs serially too if it has a serial form
  (:class:`SerialPreconditioner`: the multigrid cycle's, the same numbers as its
  parallel kernels).

A solve is a generator (:meth:`KrylovSolver.steps`) that yields each block of
iterations, serial or parallel, for its caller to run: :meth:`KrylovSolver.solve` runs
them as they come (:func:`run_alone`), and :func:`solve_together` runs independent
solves side by side, every solve doing what it does alone, bit for bit (the viscous
step's two components).  Two Jacobi-preconditioned BiCGSTAB blocks of at least
:data:`PAIR_FROM` unknowns run in one launch with a thread each where the CPU has two
threads or more: serial blocks as they are, and blocks of parallel iterations below
:data:`SERIAL_PAIR_BELOW` unknowns as serial blocks that run every iteration
(:data:`WHOLE_BLOCK`, the parallel kernels' numbers).  Elsewhere (a GPU, one CPU
thread, larger systems) two such parallel blocks on one neighbour table run in the same
launches, where the second matrix's rows that repeat the first's
(:class:`RepeatedRows`) are read once for both.

Stopping rule (one function, :func:`converged`): ||b - A x||_2 <= rtol ||b||_2.  The
recurrence residual decides when to stop iterating: the parallel iterations at the
first check after it met the tolerance, a serial block at the very iteration that met
it (the kernel tests it after each iteration and skips the rest of its block), so that
the serial iterations are the parallel ones checked after every iteration, bit for
bit.  The true residual is then computed and is what :class:`SolveInfo` reports.  If
it misses the tolerance (or BiCGSTAB breaks down), the method restarts from the
current iterate while iterations remain.

* ``KrylovSolver.solve(method="bicgstab")``: van der Vorst's BiCGSTAB,
  right-preconditioned.  For the nonsymmetric FPM operators.
* ``KrylovSolver.solve(method="cg")``: preconditioned conjugate gradients.  Correct only for
  symmetric positive definite operators; on the (nonsymmetric) FPM operator it
  typically fails, which it reports as ``diverged`` or ``max_iterations``.
"""

import functools
import math
import time
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import taichi as ti

from .field_pool import allocate
from .neighbors import slot_positions
from .runtime import current, on_cpu
from .vectors import BLOCK, Reducer, blocked_dot, blocked_sum, copy, fill

# slots of the scalar field
RHO, RHO_OLD, ALPHA, OMEGA, BETA, R0V, TS, TT, RR, BB, PQ, RZ, RZ_NEW, FLAG, STOP, USED = \
    range(16)
NSLOTS = 16
# iterations per CPU task of the loop that runs two serial blocks at once
# (_bicg_serial_pair): the CPU splits a range-for into tasks of block_dim iterations,
# and gives a loop of fewer than about a thousand to one thread
PAIR_TASK = 1024
# solve_together pairs the serial blocks of systems of this many unknowns and more: on
# the 2-core machine two viscous solves side by side took 0.84x to 0.99x the time of
# one after the other at 2,496 to 7,560 unknowns and 1.14x to 1.35x less at 9,600 to
# 37,632 (a probe timing both ways on the same systems; docs/benchmarks.md)
PAIR_FROM = 9_000
# ... and only where the CPU has two threads or more: on one the paired launch ran
# both blocks one after the other, 0.85x to 0.87x the time of two launches
# solve_together runs two blocks of parallel iterations below this many unknowns as
# serial blocks a thread each that run every iteration (the same bits): on the 2-core
# machine the viscous solves took 0.90x the time of the shared parallel launches at
# 37,632 unknowns, 0.70x at 148,992 and 0.81x at 298,112, and 1.11x at 592,896
# (benchmarks/viscous_pair.py, medians of 10; docs/benchmarks.md)
SERIAL_PAIR_BELOW = 400_000
WHOLE_BLOCK = -1.0  # a serial block's stop_at that runs all its iterations
METHODS = ("bicgstab", "cg")
# below this many unknowns the CPU runs the serial iterations (module doc): on the
# 2-core machine serial was faster at 37,632 unknowns and parallel at 148,992
# (``fpm-taichi bench step --serial-below``, docs/benchmarks.md)
SERIAL_BELOW_CPU = 40_000
_serial_below_cpu = SERIAL_BELOW_CPU


def serial_below() -> int:
    """Systems smaller than this run the serial iterations (0 on a GPU)."""
    return _serial_below_cpu if on_cpu() else 0


def set_serial_below(n: int | None):
    """Set the CPU size limit of the serial iterations that every solver made without
    its own ``serial_below`` uses (``None`` restores :data:`SERIAL_BELOW_CPU`)."""
    global _serial_below_cpu
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 0):
        raise ValueError(f"serial_below must be an integer >= 0; got {n!r}")
    _serial_below_cpu = SERIAL_BELOW_CPU if n is None else n


class MatrixFields(NamedTuple):
    """The fields of a :class:`SlotMatrix`, as one kernel argument."""

    diag: object
    off: object
    index: object
    count: object
    start: object


class BicgWork(NamedTuple):
    """BiCGSTAB's work vectors (r0 the shadow residual; ``inv`` = 1 / diag(A))."""

    r0: object
    r: object
    p: object
    v: object
    phat: object
    sv: object
    shat: object
    t: object
    inv: object


class SerialPreconditioner(NamedTuple):
    """A preconditioner as the serial BiCGSTAB iterations call it: ``apply``, a
    ti.func (src, dst, n, fields) that sets dst = M^-1 src on one thread (inside a
    serial loop), and the ``fields`` it reads (one kernel argument)."""

    apply: object
    fields: object


class CgWork(NamedTuple):
    """CG's work vectors (q = A p, z = inv r)."""

    p: object
    q: object
    r: object
    z: object
    inv: object


class RepeatedRows(NamedTuple):
    """Rows ``first_row`` to n - 1 of a matrix have the off-diagonals ``off`` of
    another on the same table (an assembly that copied them, bit for bit)."""

    off: object
    first_row: int


@dataclass
class SlotMatrix:
    """The matrix of the module doc: ``diag`` (d_i), ``off`` (a_s, one per slot), the
    compact table ``index``/``count``/``start`` it is laid on, the size ``n``, the
    rank-one coefficient ``shift`` (gamma), and ``repeats``, the rows it shares with
    another matrix (:class:`RepeatedRows`, or None)."""

    n: int
    diag: object
    off: object
    index: object
    count: object
    start: object
    shift: float = 0.0
    repeats: RepeatedRows | None = None

    def repeats_rows_of(self, other: "SlotMatrix") -> int:
        """The first row from which this matrix's off-diagonals are ``other``'s (n if
        it repeats none of them)."""
        if self.repeats is not None and self.repeats.off is other.off \
                and _on_one_table(self, other):
            return self.repeats.first_row
        return self.n

    @cached_property
    def fields(self) -> MatrixFields:
        """The fields as one kernel argument, built once per matrix (a matvec of every
        Krylov iteration passes it)."""
        return MatrixFields(self.diag, self.off, self.index, self.count, self.start)

    def to_scipy(self, dtype=None):
        """(CSR copy of the sparse part, without the rank-one term and with explicit
        zeros dropped; its number of stored entries)."""
        import numpy as np
        import scipy.sparse as sp

        n = self.n
        count = self.count.to_numpy()[:n].astype(np.int64)
        slots = slot_positions(self.start.to_numpy()[:n], count)
        rows = np.concatenate([np.arange(n), np.repeat(np.arange(n), count)])
        cols = np.concatenate([np.arange(n), self.index.to_numpy()[slots].astype(np.int64)])
        vals = np.concatenate([self.diag.to_numpy()[:n], self.off.to_numpy()[slots]])
        dtype = dtype or vals.dtype
        A = sp.csr_matrix((vals.astype(dtype), (rows, cols)), shape=(n, n), dtype=dtype)
        A.sum_duplicates()
        A.eliminate_zeros()
        return A, int(A.nnz)


@dataclass
class SolveInfo:
    """Outcome of one linear solve."""

    method: str
    converged: bool
    iterations: int
    residual: float  # true relative residual ||b - A x|| / ||b|| at exit
    reason: str  # "converged", "max_iterations", "breakdown", "diverged"
    restarts: int
    seconds: float


def default_maxiter(n: int) -> int:
    """Iteration cap when none is given: max(1000, 20 sqrt(n)).

    Jacobi-preconditioned BiCGSTAB on FPM Poisson problems needs about 3 sqrt(n)
    iterations (docs/verification.md), so the cap leaves a wide margin while stopping a
    stalled solve (float32 at fine resolution) in seconds, not hours.
    """
    return max(1000, int(20 * math.sqrt(n)))


def converged(residual_norm: float, b_norm: float, rtol: float) -> bool:
    """The stopping rule: ||r|| <= rtol ||b|| (with ||b|| = 0, only r = 0 passes)."""
    return residual_norm <= rtol * b_norm


# ------------------------------------------------------------------ the matrix
@ti.func
def _row(x: ti.template(), i, A: ti.template()):
    """d_i x_i + sum_k a_s x_{index_s}, s = start_i + k (``A`` the MatrixFields of a
    SlotMatrix)."""
    value = A.diag[i] * x[i]
    s = A.start[i]
    for k in range(A.count[i]):
        value += A.off[s + k] * x[A.index[s + k]]
    return value


@ti.kernel
def _matvec(x: ti.template(), y: ti.template(), n: ti.i32, A: ti.template()):
    for i in range(n):
        y[i] = _row(x, i, A)


@ti.kernel
def _matvec_shifted(x: ti.template(), y: ti.template(), n: ti.i32, A: ti.template(),
                    shift: float, partial: ti.template(), total: ti.template()):
    """y = A x with the rank-one term (sum_j x_j blocked into total[0] first)."""
    blocked_sum(x, n, partial, total, 0)
    for i in range(n):
        y[i] = _row(x, i, A) + shift * total[0]


def matvec(A: SlotMatrix, x, y, reducer: Reducer):
    """y = A x with parallel loops (the reducer sums x for the rank-one term)."""
    if A.shift != 0.0:
        _matvec_shifted(x, y, A.n, A.fields, A.shift, reducer.partial, reducer.scratch)
    else:
        _matvec(x, y, A.n, A.fields)


@ti.func
def _sum_serial(a: ti.template(), n):
    """sum_{i<n} a_i in the block order of blocked_sum (inside a serial loop)."""
    total = 0.0
    for blk in range((n + BLOCK - 1) // BLOCK):
        part = 0.0
        for i in range(blk * BLOCK, ti.min(n, (blk + 1) * BLOCK)):
            part += a[i]
        total += part
    return total


@ti.func
def _dot_serial(a: ti.template(), b: ti.template(), n):
    """sum_{i<n} a_i b_i in the block order of blocked_dot (inside a serial loop)."""
    total = 0.0
    for blk in range((n + BLOCK - 1) // BLOCK):
        part = 0.0
        for i in range(blk * BLOCK, ti.min(n, (blk + 1) * BLOCK)):
            part += a[i] * b[i]
        total += part
    return total


@ti.func
def _matvec_serial(x: ti.template(), y: ti.template(), n, A: ti.template(), shift):
    """y = A x as :func:`matvec` computes it, on one thread."""
    total = 0.0
    if shift != 0.0:
        total = _sum_serial(x, n)
    for i in range(n):
        value = _row(x, i, A)
        if shift != 0.0:
            value += shift * total
        y[i] = value


# ------------------------------------------------------------------ small kernels
@ti.kernel
def _residual(b: ti.template(), ax: ti.template(), r: ti.template(), n: ti.i32):
    for i in range(n):
        r[i] = b[i] - ax[i]


@ti.func
def _invert_entry(d: ti.template(), inv: ti.template(), i, first_zero: ti.template()):
    """inv_i = 1 / d_i; a zero d_i gives 1 and lowers first_zero to i."""
    if d[i] != 0.0:
        inv[i] = 1.0 / d[i]
    else:
        inv[i] = 1.0
        ti.atomic_min(first_zero[None], i)


@ti.kernel
def _invert(d: ti.template(), inv: ti.template(), n: ti.i32, first_zero: ti.template()):
    for i in range(n):
        _invert_entry(d, inv, i, first_zero)


@ti.func
def _invert_serial(d: ti.template(), inv: ti.template(), n, first_zero: ti.template()):
    for i in range(n):
        _invert_entry(d, inv, i, first_zero)


@ti.func
def _bicg_reset_scalars(s: ti.template()):
    s[RHO_OLD] = 1.0
    s[ALPHA] = 1.0
    s[OMEGA] = 1.0
    s[FLAG] = 0.0


@ti.kernel
def _bicg_reset(s: ti.template()):
    _bicg_reset_scalars(s)


# ------------------------------------------------------------------ serial starts
# below serial_below the steps around the iterations (the Jacobi inverse, ||b||, the
# first and the true residual) run on one thread too: one launch each instead of up to
# ten, with the parallel kernels' sums in their block order
@ti.kernel
def _prepare_serial(A: ti.template(), b: ti.template(), inv: ti.template(), n: ti.i32,
                    first_zero: ti.template(), s: ti.template()):
    """On one thread what :func:`_invert` and ||b||^2 into s[BB] compute in parallel."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        _invert_serial(A.diag, inv, n, first_zero)
        s[BB] = _dot_serial(b, b, n)


@ti.func
def _residual_serial(b: ti.template(), x: ti.template(), ax: ti.template(),
                     r: ti.template(), n, A: ti.template(), shift, s: ti.template()):
    """r = b - A x (A x into ``ax``) and s[RR] = ||r||^2, as the parallel kernels
    compute them (inside a serial loop)."""
    _matvec_serial(x, ax, n, A, shift)
    for i in range(n):
        r[i] = b[i] - ax[i]
    s[RR] = _dot_serial(r, r, n)


@ti.kernel
def _true_residual_serial(b: ti.template(), x: ti.template(), ax: ti.template(),
                          r: ti.template(), n: ti.i32, A: ti.template(), shift: float,
                          s: ti.template()):
    """r = b - A x and s[RR] = ||r||^2 in one launch on one thread."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        _residual_serial(b, x, ax, r, n, A, shift, s)


@ti.kernel
def _bicg_start_serial(b: ti.template(), x: ti.template(), ax: ti.template(),
                       w: ti.template(), n: ti.i32, A: ti.template(), shift: float,
                       s: ti.template()):
    """BiCGSTAB's start on one thread: r = b - A x, r0 = r, p = v = 0, the scalars
    reset, s[RR] = ||r||^2 (``w`` the BicgWork)."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        _residual_serial(b, x, ax, w.r, n, A, shift, s)
        for i in range(n):
            w.r0[i] = w.r[i]
            w.p[i] = 0.0
            w.v[i] = 0.0
        _bicg_reset_scalars(s)


@ti.kernel
def _cg_start_serial(b: ti.template(), x: ti.template(), ax: ti.template(),
                     w: ti.template(), n: ti.i32, A: ti.template(), shift: float,
                     s: ti.template()):
    """CG's start on one thread: r = b - A x, s[RR] = ||r||^2, then
    :func:`_cg_start`'s z = M^-1 r, p = z, rz = (r, z) (``w`` the CgWork)."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        _residual_serial(b, x, ax, w.r, n, A, shift, s)
        s[FLAG] = 0.0
        for i in range(n):
            w.z[i] = w.inv[i] * w.r[i]
            w.p[i] = w.z[i]
        s[RZ] = _dot_serial(w.r, w.z, n)


# ------------------------------------------------------------------ BiCGSTAB steps
# The scalar updates are ti.funcs shared by the parallel kernels and the serial one,
# so that both do the same arithmetic in the same order.
@ti.func
def _bicg_beta(s: ti.template()):
    """beta = (rho / rho_old)(alpha / omega), or a breakdown flag."""
    if s[RHO_OLD] == 0.0 or s[OMEGA] == 0.0:
        s[BETA] = 0.0
        s[FLAG] = 1.0
    else:
        s[BETA] = (s[RHO] / s[RHO_OLD]) * (s[ALPHA] / s[OMEGA])


@ti.func
def _bicg_alpha(s: ti.template()):
    """alpha = rho / (r0, v), or a breakdown flag."""
    if s[R0V] == 0.0:
        s[ALPHA] = 0.0
        s[FLAG] = 1.0
    else:
        s[ALPHA] = s[RHO] / s[R0V]


@ti.func
def _bicg_omega(s: ti.template()):
    """omega = (t, s) / (t, t); rho_old = rho."""
    if s[TT] == 0.0:
        s[OMEGA] = 0.0
    else:
        s[OMEGA] = s[TS] / s[TT]
    s[RHO_OLD] = s[RHO]


@ti.func
def _direction_row(i, w: ti.template(), s: ti.template(), jacobi: ti.template()):
    """p_i = r_i + beta (p_i - omega v_i), and with ``jacobi`` phat_i = inv_i p_i."""
    w.p[i] = w.r[i] + s[BETA] * (w.p[i] - s[OMEGA] * w.v[i])
    if ti.static(jacobi):
        w.phat[i] = w.inv[i] * w.p[i]


@ti.func
def _half_row(i, w: ti.template(), s: ti.template(), jacobi: ti.template()):
    """s_i = r_i - alpha v_i, and with ``jacobi`` shat_i = inv_i s_i."""
    w.sv[i] = w.r[i] - s[ALPHA] * w.v[i]
    if ti.static(jacobi):
        w.shat[i] = w.inv[i] * w.sv[i]


@ti.func
def _update_row(i, w: ti.template(), x: ti.template(), s: ti.template()):
    """x_i += alpha phat_i + omega shat_i; r_i = s_i - omega t_i."""
    x[i] += s[ALPHA] * w.phat[i] + s[OMEGA] * w.shat[i]
    w.r[i] = w.sv[i] - s[OMEGA] * w.t[i]


@ti.func
def _direction_step(w: ti.template(), n, partial: ti.template(), s: ti.template(),
                    jacobi: ti.template()):
    """rho = (r0, r); beta; p = r + beta (p - omega v); with ``jacobi`` phat = M^-1 p
    (else another preconditioner sets phat).  At kernel top level."""
    blocked_dot(w.r0, w.r, n, partial, s, RHO)
    _bicg_beta(s)
    for i in range(n):
        _direction_row(i, w, s, jacobi)


@ti.func
def _half_step(w: ti.template(), n, partial: ti.template(), s: ti.template(),
               jacobi: ti.template()):
    """alpha = rho / (r0, v); s = r - alpha v; with ``jacobi`` shat = M^-1 s.  At
    kernel top level."""
    blocked_dot(w.r0, w.v, n, partial, s, R0V)
    _bicg_alpha(s)
    for i in range(n):
        _half_row(i, w, s, jacobi)


@ti.func
def _update_step(w: ti.template(), x: ti.template(), n, partial: ti.template(),
                 s: ti.template()):
    """omega = (t, s) / (t, t); x += alpha phat + omega shat; r = s - omega t; ||r||^2.
    At kernel top level."""
    blocked_dot(w.t, w.sv, n, partial, s, TS)
    blocked_dot(w.t, w.t, n, partial, s, TT)
    _bicg_omega(s)
    for i in range(n):
        _update_row(i, w, x, s)
    blocked_dot(w.r, w.r, n, partial, s, RR)


@ti.kernel
def _bicg_direction(w: ti.template(), n: ti.i32, partial: ti.template(),
                    s: ti.template(), jacobi: ti.template()):
    _direction_step(w, n, partial, s, jacobi)


@ti.kernel
def _bicg_half(w: ti.template(), n: ti.i32, partial: ti.template(), s: ti.template(),
               jacobi: ti.template()):
    _half_step(w, n, partial, s, jacobi)


@ti.kernel
def _bicg_update(w: ti.template(), x: ti.template(), n: ti.i32, partial: ti.template(),
                 s: ti.template()):
    _update_step(w, x, n, partial, s)


@ti.func
def _serial_stop(s: ti.template(), stop_at):
    """After an iteration of a serial block: count it, and stop the block once
    ||r|| <= stop_at or at a breakdown; with stop_at < 0 (:data:`WHOLE_BLOCK`) never,
    as a block of parallel iterations runs."""
    s[USED] += 1.0
    if stop_at >= 0.0 and (ti.sqrt(ti.max(s[RR], 0.0)) <= stop_at or s[FLAG] != 0.0):
        s[STOP] = 1.0


@ti.func
def _serial_start(k, s: ti.template()):
    """At iteration k = 0 of a serial block: no stop yet, no iteration counted."""
    if k == 0:
        s[STOP] = 0.0
        s[USED] = 0.0


@ti.func
def _bicg_block(iterations, w: ti.template(), x: ti.template(), n, A: ti.template(),
                shift, s: ti.template(), pre: ti.template(), stop_at):
    """Up to ``iterations`` BiCGSTAB iterations on the calling thread: the parallel
    kernels' steps (direction, A phat, half, A shat, update) in the same order, stopping
    after the first whose recurrence residual is at most ``stop_at`` (or that breaks
    down); s[USED] counts them (``w`` the solver's BicgWork, ``A`` the MatrixFields,
    ``pre`` 0 for Jacobi or a SerialPreconditioner)."""
    for k in range(iterations):
        _serial_start(k, s)
        if s[STOP] != 0.0:
            continue
        s[RHO] = _dot_serial(w.r0, w.r, n)
        _bicg_beta(s)
        for i in range(n):
            _direction_row(i, w, s, ti.static(pre == 0))
        if ti.static(pre != 0):
            pre.apply(w.p, w.phat, n, pre.fields)
        _matvec_serial(w.phat, w.v, n, A, shift)
        s[R0V] = _dot_serial(w.r0, w.v, n)
        _bicg_alpha(s)
        for i in range(n):
            _half_row(i, w, s, ti.static(pre == 0))
        if ti.static(pre != 0):
            pre.apply(w.sv, w.shat, n, pre.fields)
        _matvec_serial(w.shat, w.t, n, A, shift)
        s[TS] = _dot_serial(w.t, w.sv, n)
        s[TT] = _dot_serial(w.t, w.t, n)
        _bicg_omega(s)
        for i in range(n):
            _update_row(i, w, x, s)
        s[RR] = _dot_serial(w.r, w.r, n)
        _serial_stop(s, stop_at)


@ti.kernel
def _bicg_serial(iterations: ti.i32, w: ti.template(), x: ti.template(), n: ti.i32,
                 A: ti.template(), shift: float, s: ti.template(), pre: ti.template(),
                 stop_at: float):
    """One serial block (:func:`_bicg_block`) on one thread."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        _bicg_block(iterations, w, x, n, A, shift, s, pre, stop_at)


@ti.kernel
def _bicg_serial_pair(iterations: ti.i32, w: ti.template(), x: ti.template(), n: ti.i32,
                      A: ti.template(), shift: float, s: ti.template(), stop_at: float,
                      iterations_2: ti.i32, w_2: ti.template(), x_2: ti.template(),
                      n_2: ti.i32, A_2: ti.template(), shift_2: float,
                      s_2: ti.template(), stop_at_2: float):
    """Two Jacobi-preconditioned serial blocks of two independent solves at once, each
    on a thread of its own: a loop of 2 PAIR_TASK iterations in tasks of PAIR_TASK
    (the CPU gives a loop shorter than that to one thread), whose first iteration of
    each task runs one block."""
    ti.loop_config(block_dim=PAIR_TASK)
    for task in range(2 * PAIR_TASK):
        if task == 0:
            _bicg_block(iterations, w, x, n, A, shift, s, 0, stop_at)
        if task == PAIR_TASK:
            _bicg_block(iterations_2, w_2, x_2, n_2, A_2, shift_2, s_2, 0, stop_at_2)


# ------------------------------------------------------------------ CG steps
@ti.func
def _cg_alpha(s: ti.template()):
    """alpha = rz / (p, q), or a flag where A is not positive definite along p."""
    if s[PQ] <= 0.0:
        s[ALPHA] = 0.0
        s[FLAG] = 1.0
    else:
        s[ALPHA] = s[RZ] / s[PQ]


@ti.func
def _cg_beta(s: ti.template()):
    """beta = (r, z)_new / rz; rz = (r, z)_new."""
    if s[RZ] == 0.0:
        s[BETA] = 0.0
    else:
        s[BETA] = s[RZ_NEW] / s[RZ]
    s[RZ] = s[RZ_NEW]


@ti.kernel
def _cg_start(r: ti.template(), z: ti.template(), p: ti.template(), inv: ti.template(),
              n: ti.i32, partial: ti.template(), s: ti.template()):
    """z = M^-1 r; p = z; rz = (r, z)."""
    s[FLAG] = 0.0
    for i in range(n):
        z[i] = inv[i] * r[i]
        p[i] = z[i]
    blocked_dot(r, z, n, partial, s, RZ)


@ti.kernel
def _cg_update(p: ti.template(), q: ti.template(), x: ti.template(), r: ti.template(),
               z: ti.template(), inv: ti.template(), n: ti.i32, partial: ti.template(),
               s: ti.template()):
    """alpha; x += alpha p; r -= alpha q; z = M^-1 r; beta; p = z + beta p; ||r||^2."""
    blocked_dot(p, q, n, partial, s, PQ)
    _cg_alpha(s)
    for i in range(n):
        x[i] += s[ALPHA] * p[i]
        r[i] -= s[ALPHA] * q[i]
        z[i] = inv[i] * r[i]
    blocked_dot(r, z, n, partial, s, RZ_NEW)
    _cg_beta(s)
    for i in range(n):
        p[i] = z[i] + s[BETA] * p[i]
    blocked_dot(r, r, n, partial, s, RR)


@ti.kernel
def _cg_serial(iterations: ti.i32, w: ti.template(), x: ti.template(), n: ti.i32,
               A: ti.template(), shift: float, s: ti.template(), stop_at: float):
    """Up to ``iterations`` CG iterations on one thread (q = A p, then
    :func:`_cg_update`'s steps in the same order), stopping as :func:`_bicg_serial`
    does (``w`` the solver's CgWork, ``A`` the MatrixFields)."""
    p, q, r, z, inv = ti.static(w.p, w.q, w.r, w.z, w.inv)
    ti.loop_config(serialize=True)
    for k in range(iterations):
        _serial_start(k, s)
        if s[STOP] != 0.0:
            continue
        _matvec_serial(p, q, n, A, shift)
        s[PQ] = _dot_serial(p, q, n)
        _cg_alpha(s)
        for i in range(n):
            x[i] += s[ALPHA] * p[i]
            r[i] -= s[ALPHA] * q[i]
            z[i] = inv[i] * r[i]
        s[RZ_NEW] = _dot_serial(r, z, n)
        _cg_beta(s)
        for i in range(n):
            p[i] = z[i] + s[BETA] * p[i]
        s[RR] = _dot_serial(r, r, n)
        _serial_stop(s, stop_at)


class KrylovSolver:
    """Work fields and the CG / BiCGSTAB iterations for up to ``capacity`` unknowns.

    ``serial_below`` (default :func:`serial_below`) is the size under which the
    serial iterations run (module doc); 0 always runs the parallel ones.
    """

    def __init__(self, capacity: int, serial_below: int | None = None):
        self.capacity = int(capacity)
        names = ("r", "r0", "p", "v", "sv", "t", "phat", "shat", "tmp", "inv_diag")
        for name in names:
            setattr(self, name, allocate(float, self.capacity))
        self.s = allocate(float, NSLOTS)
        # the serial iterations' work fields, one kernel argument each (the parallel
        # steps use the same fields: CG's q is v, its z is shat)
        self.bicg_work = BicgWork(self.r0, self.r, self.p, self.v, self.phat, self.sv,
                                  self.shat, self.t, self.inv_diag)
        self.cg_work = CgWork(self.p, self.v, self.r, self.shat, self.inv_diag)
        self._first_zero = allocate(ti.i32, ())
        self.reducer = Reducer(self.capacity)
        self.serial_below = serial_below

    # -- helpers ---------------------------------------------------------------------
    def _norm(self, a, n, slot=RR) -> float:
        self.reducer.dot(a, a, n, self.s, slot)
        return self._read_norm(slot)

    def _read_norm(self, slot=RR) -> float:
        """sqrt(s[slot]), the square norm a kernel left there."""
        return math.sqrt(max(self.s[slot], 0.0))

    def _prepare(self, A: SlotMatrix, b, serial: bool) -> float:
        """inv_diag = 1 / diag(A) (a zero diagonal is an error), and ||b||; with
        ``serial`` in one launch on one thread."""
        big = 2**31 - 1
        self._first_zero[None] = big
        if serial:
            _prepare_serial(A.fields, b, self.inv_diag, A.n, self._first_zero, self.s)
        else:
            _invert(A.diag, self.inv_diag, A.n, self._first_zero)
            self.reducer.dot(b, b, A.n, self.s, BB)
        if self._first_zero[None] != big:
            raise ZeroDivisionError(
                f"Jacobi preconditioner: row {self._first_zero[None]} has a zero diagonal")
        return self._read_norm(BB)

    def _apply(self, A, x, y):
        matvec(A, x, y, self.reducer)

    def _true_residual(self, A, b, x, b_norm, serial):
        """||b - A x|| / ||b|| (||b - A x|| if b = 0), leaving r = b - A x."""
        if serial:
            _true_residual_serial(b, x, self.tmp, self.r, A.n, A.fields, A.shift, self.s)
        else:
            self._apply(A, x, self.tmp)
            _residual(b, self.tmp, self.r, A.n)
            self.reducer.dot(self.r, self.r, A.n, self.s, RR)
        norm = self._read_norm()
        return norm / b_norm if b_norm > 0 else norm

    def is_serial(self, n: int, preconditioner=None) -> bool:
        """Whether a system of n unknowns runs the serial iterations (with a
        preconditioner other than Jacobi only if it has a ``serial_form``)."""
        if preconditioner is not None and not hasattr(preconditioner, "serial_form"):
            return False
        limit = serial_below() if self.serial_below is None else self.serial_below
        return n < limit

    def solve(self, A: SlotMatrix, b, x, method="bicgstab", rtol=1e-10, maxiter=None,
              check_every=10, preconditioner=None) -> SolveInfo:
        """Solve A x = b, starting from the values in ``x`` (warm start).

        ``preconditioner``: None (Jacobi) or an object whose ``apply(src, dst, n)``
        sets dst = M^-1 src with parallel kernels (BiCGSTAB only), and whose
        ``serial_form(n)``, if it has one, gives the :class:`SerialPreconditioner` that
        the serial iterations call; e.g. a prepared
        :class:`~fpm_taichi.engine.multigrid.ProxyMultigrid`."""
        return run_alone(self.steps(A, b, x, method, rtol, maxiter, check_every,
                                    preconditioner))

    def steps(self, A: SlotMatrix, b, x, method="bicgstab", rtol=1e-10, maxiter=None,
              check_every=10, preconditioner=None):
        """:meth:`solve` as a generator that yields each serial block (a
        :class:`SerialBlock`) for its caller to run and returns the
        :class:`SolveInfo` (:func:`run_alone`, :func:`solve_together`)."""
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
        if preconditioner is not None and method != "bicgstab":
            raise ValueError(f"a preconditioner other than Jacobi needs method "
                             f"'bicgstab'; got {method!r}")
        if not 0 < rtol < 1:
            raise ValueError(f"rtol must be in (0, 1); got {rtol!r}")
        if A.n > self.capacity:
            raise ValueError(f"operator size {A.n} exceeds solver capacity {self.capacity}")
        if check_every < 1:
            raise ValueError(f"check_every must be >= 1; got {check_every!r}")
        maxiter = default_maxiter(A.n) if maxiter is None else int(maxiter)
        if maxiter < 1:
            raise ValueError(f"maxiter must be >= 1; got {maxiter!r}")
        start = time.perf_counter()
        serial = self.is_serial(A.n, preconditioner)
        b_norm = self._prepare(A, b, serial)
        if b_norm == 0.0:
            fill(x, 0.0, A.n)
            return SolveInfo(method, True, 0, 0.0, "converged", 0,
                             time.perf_counter() - start)
        iterate = functools.partial(self._bicgstab_cycle, preconditioner=preconditioner) \
            if method == "bicgstab" else self._cg_cycle
        iterations, restarts = 0, 0
        while True:
            used, reason = yield from iterate(A, b, x, b_norm, rtol, maxiter - iterations,
                                              check_every, serial)
            iterations += used
            residual = self._true_residual(A, b, x, b_norm, serial)
            if converged(residual * b_norm, b_norm, rtol):
                reason = "converged"
                break
            if iterations >= maxiter or reason == "diverged" or not math.isfinite(residual):
                reason = "max_iterations" if reason == "converged" else reason
                break
            restarts += 1
        ti.sync()
        return SolveInfo(method, reason == "converged", iterations, residual, reason,
                         restarts, time.perf_counter() - start)

    def _check(self, b_norm, rtol, initial):
        """At a check point: read ||r|| back and decide whether to stop."""
        norm = math.sqrt(max(self.s[RR], 0.0))
        if converged(norm, b_norm, rtol):
            return "converged"
        if not math.isfinite(norm) or norm > 1e8 * initial:
            return "diverged"
        if self.s[FLAG] != 0.0:
            return "breakdown"
        return None

    def _iterate(self, budget, check_every, b_norm, rtol, initial, parallel_step,
                 serial_block, serial, parallel_half=None):
        """Run up to ``budget`` iterations, checking every ``check_every`` (and at the
        last): blocks of parallel iterations (the :class:`ParallelBlock` this
        generator yields, ``parallel_half`` its :class:`ParallelHalf` or None), or
        with ``serial`` serial blocks of up to ``check_every``, each of which stops at
        the first iteration that meets the tolerance (``serial_block(iterations,
        stop_at)``: the :class:`SerialBlock` this generator yields)."""
        it = 0
        while it < budget:
            block = min(check_every - it % check_every, budget - it)
            if serial:
                yield serial_block(block, rtol * b_norm)
                it += int(self.s[USED])
            else:
                yield ParallelBlock(block, parallel_step, parallel_half)
                it += block
            reason = self._check(b_norm, rtol, initial)
            if reason:
                return it, reason
        return budget, "max_iterations"

    # -- BiCGSTAB --------------------------------------------------------------------
    def _bicgstab_cycle(self, A, b, x, b_norm, rtol, budget, check_every, serial,
                        preconditioner=None):
        n, s, part = A.n, self.s, self.reducer.partial
        if serial:
            _bicg_start_serial(b, x, self.tmp, self.bicg_work, n, A.fields, A.shift, s)
        else:
            self._apply(A, x, self.tmp)
            _residual(b, self.tmp, self.r, n)
            copy(self.r, self.r0, n)
            fill(self.p, 0.0, n)
            fill(self.v, 0.0, n)
            _bicg_reset(s)
            self.reducer.dot(self.r, self.r, n, s, RR)
        initial = self._read_norm()
        if converged(initial, b_norm, rtol):
            return 0, "converged"

        w, jacobi = self.bicg_work, preconditioner is None

        def parallel_step():
            _bicg_direction(w, n, part, s, jacobi)
            if not jacobi:  # phat = M^-1 p
                preconditioner.apply(w.p, w.phat, n)
            self._apply(A, w.phat, w.v)
            _bicg_half(w, n, part, s, jacobi)
            if not jacobi:
                preconditioner.apply(w.sv, w.shat, n)
            self._apply(A, w.shat, w.t)
            _bicg_update(w, x, n, part, s)

        pre = 0 if preconditioner is None or not serial else preconditioner.serial_form(n)

        def serial_block(iterations, stop_at):
            half = (iterations, self.bicg_work, x, n, A.fields, A.shift, s)
            return SerialBlock(_bicg_serial, half + (pre, stop_at),
                               half + (stop_at,) if pre == 0 and n >= PAIR_FROM else None)

        half = ParallelHalf(A, w, x, part, s) \
            if preconditioner is None and A.shift == 0.0 else None
        return (yield from self._iterate(budget, check_every, b_norm, rtol, initial,
                                         parallel_step, serial_block, serial, half))

    # -- CG --------------------------------------------------------------------------
    def _cg_cycle(self, A, b, x, b_norm, rtol, budget, check_every, serial):
        n, s, part = A.n, self.s, self.reducer.partial
        # r = b - A x, ||r||^2, and the start z = M^-1 r, p = z, rz (which a converged
        # start does not read)
        if serial:
            _cg_start_serial(b, x, self.tmp, self.cg_work, n, A.fields, A.shift, s)
        else:
            self._apply(A, x, self.tmp)
            _residual(b, self.tmp, self.r, n)
            self.reducer.dot(self.r, self.r, n, s, RR)
            _cg_start(self.r, self.shat, self.p, self.inv_diag, n, part, s)
        initial = self._read_norm()
        if converged(initial, b_norm, rtol):
            return 0, "converged"

        def parallel_step():
            self._apply(A, self.p, self.v)
            _cg_update(self.p, self.v, x, self.r, self.shat, self.inv_diag, n, part, s)

        def serial_block(iterations, stop_at):
            return SerialBlock(_cg_serial, (iterations, self.cg_work, x, n, A.fields,
                                            A.shift, s, stop_at), None)

        return (yield from self._iterate(budget, check_every, b_norm, rtol, initial,
                                         parallel_step, serial_block, serial))


class SerialBlock(NamedTuple):
    """A serial block that a solve's generator (:meth:`KrylovSolver.steps`) asks to
    run: its kernel and arguments, and for a Jacobi-preconditioned BiCGSTAB block of
    at least PAIR_FROM unknowns its half of :func:`_bicg_serial_pair`'s arguments
    (else None)."""

    kernel: object
    args: tuple
    pair_args: tuple | None

    def run(self):
        self.kernel(*self.args)


class ParallelHalf(NamedTuple):
    """What a Jacobi-preconditioned BiCGSTAB solve without a rank-one term brings to
    iterations run two solves to a launch (:func:`_run_parallel_pair`)."""

    A: SlotMatrix
    w: BicgWork
    x: object
    partial: object
    s: object


class ParallelBlock(NamedTuple):
    """``iterations`` parallel iterations (``step`` runs one) that a solve's generator
    asks to run, and its :class:`ParallelHalf` where it can share launches (else
    None)."""

    iterations: int
    step: object
    half: ParallelHalf | None

    def run(self):
        for _ in range(self.iterations):
            self.step()

    def whole_block_args(self) -> tuple:
        """This block as its half of :func:`_bicg_serial_pair`'s arguments: a serial
        block that runs every iteration (:data:`WHOLE_BLOCK`), the parallel kernels'
        numbers on one thread."""
        h = self.half
        return (self.iterations, h.w, h.x, h.A.n, h.A.fields, h.A.shift, h.s, WHOLE_BLOCK)


def run_alone(steps) -> SolveInfo:
    """Run a solve's generator (:meth:`KrylovSolver.steps`) to its end, each block as
    it comes; returns its SolveInfo."""
    while True:
        try:
            block = next(steps)
        except StopIteration as done:
            return done.value
        block.run()


# ------------------------------------------------------------------ solves side by side
@ti.func
def _row_pair(x: ti.template(), y: ti.template(), x2: ti.template(), y2: ti.template(),
              i, A: ti.template(), A2: ti.template(), shared_from):
    """y_i = (A x)_i and y2_i = (A2 x2)_i as :func:`_row` sums them; from row
    ``shared_from`` on A2's off-diagonals are A's, read once for both."""
    if i < shared_from:
        y[i] = _row(x, i, A)
        y2[i] = _row(x2, i, A2)
    else:
        value = A.diag[i] * x[i]
        value2 = A2.diag[i] * x2[i]
        s = A.start[i]
        for k in range(A.count[i]):
            a = A.off[s + k]
            j = A.index[s + k]
            value += a * x[j]
            value2 += a * x2[j]
        y[i] = value
        y2[i] = value2


@ti.kernel
def _matvec_pair(x: ti.template(), y: ti.template(), x2: ti.template(), y2: ti.template(),
                 n: ti.i32, A: ti.template(), A2: ti.template(), shared_from: ti.i32):
    for i in range(n):
        _row_pair(x, y, x2, y2, i, A, A2, shared_from)


@ti.kernel
def _bicg_direction_pair(w: ti.template(), partial: ti.template(), s: ti.template(),
                         w2: ti.template(), partial2: ti.template(), s2: ti.template(),
                         n: ti.i32):
    """:func:`_bicg_direction` of two solves in one launch."""
    _direction_step(w, n, partial, s, True)
    _direction_step(w2, n, partial2, s2, True)


@ti.kernel
def _bicg_half_pair(w: ti.template(), partial: ti.template(), s: ti.template(),
                    w2: ti.template(), partial2: ti.template(), s2: ti.template(),
                    n: ti.i32):
    """:func:`_bicg_half` of two solves in one launch."""
    _half_step(w, n, partial, s, True)
    _half_step(w2, n, partial2, s2, True)


@ti.kernel
def _bicg_update_pair(w: ti.template(), x: ti.template(), partial: ti.template(),
                      s: ti.template(), w2: ti.template(), x2: ti.template(),
                      partial2: ti.template(), s2: ti.template(), n: ti.i32):
    """:func:`_bicg_update` of two solves in one launch."""
    _update_step(w, x, n, partial, s)
    _update_step(w2, x2, n, partial2, s2)


def _on_one_table(A: SlotMatrix, B: SlotMatrix) -> bool:
    """Whether A and B are laid on the same neighbour table, with the same size."""
    return A.n == B.n and A.index is B.index and A.count is B.count \
        and A.start is B.start


def _run_parallel_pair(first: ParallelBlock, second: ParallelBlock):
    """Both blocks' iterations, two solves to a launch: each solve's kernels do what
    its own do, in the same order, so each result is the solve's alone, bit for bit.
    Where one matrix repeats the other's rows (:attr:`SlotMatrix.repeats`), those rows
    are read once for both."""
    a, b = first.half, second.half
    if a.A.repeats_rows_of(b.A) < a.A.n:
        a, b = b, a
    n, shared_from = a.A.n, b.A.repeats_rows_of(a.A)
    for _ in range(first.iterations):
        _bicg_direction_pair(a.w, a.partial, a.s, b.w, b.partial, b.s, n)
        _matvec_pair(a.w.phat, a.w.v, b.w.phat, b.w.v, n, a.A.fields, b.A.fields,
                     shared_from)
        _bicg_half_pair(a.w, a.partial, a.s, b.w, b.partial, b.s, n)
        _matvec_pair(a.w.shat, a.w.t, b.w.shat, b.w.t, n, a.A.fields, b.A.fields,
                     shared_from)
        _bicg_update_pair(a.w, a.x, a.partial, a.s, b.w, b.x, b.partial, b.s, n)


def _shares_launches(first, second) -> bool:
    """Whether two parallel blocks can run as one (:func:`_run_parallel_pair`)."""
    return first.iterations == second.iterations \
        and _on_one_table(first.half.A, second.half.A)


def solve_together(solves) -> list:
    """Run several solves' generators (:meth:`KrylovSolver.steps`, on solvers and
    systems that share no field) side by side, each solve doing what it does alone,
    in the same order, so that its result is the same bit for bit; returns the
    SolveInfos in the order given.  Blocks of Jacobi-preconditioned BiCGSTAB due at
    the same time share launches where they can:

    * on a CPU of two threads or more, two serial blocks of PAIR_FROM unknowns or more
      run in one launch, a thread each (:func:`_bicg_serial_pair`), and so do two
      blocks of parallel iterations of PAIR_FROM to SERIAL_PAIR_BELOW unknowns, as
      serial blocks that run every iteration (:meth:`ParallelBlock.whole_block_args`);
    * otherwise two blocks of parallel iterations of the same length on the same
      neighbour table run two to each launch (:func:`_run_parallel_pair`): half the
      launches, and where one matrix repeats the other's rows (the viscous step's two
      components) those rows are read once.

    The others run one by one."""
    solves = list(solves)
    threads = current().threads if current() is not None else None
    pair = threads is None or threads >= 2
    results = [None] * len(solves)
    due = {}

    def advance(k):
        try:
            due[k] = next(solves[k])
        except StopIteration as done:
            results[k] = done.value
            due.pop(k, None)

    for k in range(len(solves)):
        advance(k)
    while due:
        serial = [k for k, block in due.items() if pair and isinstance(block, SerialBlock)
                  and block.pair_args is not None]
        for first, second in zip(serial[::2], serial[1::2]):
            _bicg_serial_pair(*due[first].pair_args, *due[second].pair_args)
        paired = set(serial[:len(serial) // 2 * 2])
        parallel = [k for k, block in due.items()
                    if isinstance(block, ParallelBlock) and block.half is not None]
        for first, second in zip(parallel[::2], parallel[1::2]):
            a, b = due[first], due[second]
            if pair and on_cpu() and all(PAIR_FROM <= block.half.A.n < SERIAL_PAIR_BELOW
                                         for block in (a, b)):
                _bicg_serial_pair(*a.whole_block_args(), *b.whole_block_args())
            elif _shares_launches(a, b):
                _run_parallel_pair(a, b)
            else:
                continue
            paired |= {first, second}
        for k, block in due.items():
            if k not in paired:
                block.run()
        for k in list(due):
            advance(k)
    return results
