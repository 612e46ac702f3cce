"""Matrix-free, Jacobi-preconditioned Krylov solvers for A x = b on particle fields.

An operator is any object with

* ``n``: the number of unknowns (the first n entries of the fields),
* ``matvec(x, y)``: y = A x, launching kernels only,
* ``diagonal(d)``: d_i = A_ii.

No global matrix is assembled.  The solvers own their work fields (allocated once for a
capacity), keep every Krylov scalar in a small Taichi field so the iteration never
waits for the host, and read the residual back only every ``check_every`` iterations.
All reductions are deterministic (:mod:`fpm_taichi.vectors`).

Stopping rule (one function, :func:`converged`): ||b - A x||_2 <= rtol ||b||_2.  The
recurrence residual decides when to stop iterating; the true residual is then computed
and is what :class:`SolveInfo` reports.  If it misses the tolerance (or BiCGSTAB breaks
down), the method restarts from the current iterate while iterations remain.

* :meth:`KrylovSolver.bicgstab`: van der Vorst's BiCGSTAB, right-preconditioned.  For
  the nonsymmetric FPM operators.
* :meth:`KrylovSolver.cg`: preconditioned conjugate gradients.  Correct only for
  symmetric positive definite operators; on the (nonsymmetric) FPM operator it
  typically fails, which it reports as ``diverged`` or ``max_iterations``.
"""

import math
import time
from dataclasses import dataclass

import taichi as ti

from .vectors import Reducer, copy, fill

# slots of the scalar field
RHO, RHO_OLD, ALPHA, OMEGA, BETA, R0V, TS, TT, RR, BB, PQ, RZ, RZ_NEW, FLAG = range(14)
NSLOTS = 16
METHODS = ("bicgstab", "cg")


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


def converged(residual_norm: float, b_norm: float, rtol: float) -> bool:
    """The stopping rule: ||r|| <= rtol ||b|| (with ||b|| = 0, only r = 0 passes)."""
    return residual_norm <= rtol * b_norm


@ti.kernel
def _residual(b: ti.template(), ax: ti.template(), r: ti.template(), n: ti.i32):
    for i in range(n):
        r[i] = b[i] - ax[i]


@ti.kernel
def _scale(src: ti.template(), w: ti.template(), dst: ti.template(), n: ti.i32):
    for i in range(n):
        dst[i] = w[i] * src[i]


@ti.kernel
def _invert(d: ti.template(), inv: ti.template(), n: ti.i32, first_zero: ti.template()):
    for i in range(n):
        if d[i] != 0.0:
            inv[i] = 1.0 / d[i]
        else:
            inv[i] = 1.0
            ti.atomic_min(first_zero[None], i)


@ti.kernel
def _bicg_reset(s: ti.template()):
    s[RHO_OLD] = 1.0
    s[ALPHA] = 1.0
    s[OMEGA] = 1.0
    s[FLAG] = 0.0


@ti.kernel
def _bicg_beta(s: ti.template()):
    if s[RHO_OLD] == 0.0 or s[OMEGA] == 0.0:
        s[BETA] = 0.0
        s[FLAG] = 1.0
    else:
        s[BETA] = (s[RHO] / s[RHO_OLD]) * (s[ALPHA] / s[OMEGA])


@ti.kernel
def _bicg_p(p: ti.template(), r: ti.template(), v: ti.template(), s: ti.template(),
            n: ti.i32):
    for i in range(n):
        p[i] = r[i] + s[BETA] * (p[i] - s[OMEGA] * v[i])


@ti.kernel
def _bicg_alpha(s: ti.template()):
    if s[R0V] == 0.0:
        s[ALPHA] = 0.0
        s[FLAG] = 1.0
    else:
        s[ALPHA] = s[RHO] / s[R0V]


@ti.kernel
def _axpy_slot(y: ti.template(), x: ti.template(), out: ti.template(), s: ti.template(),
               slot: ti.i32, sign: float, n: ti.i32):
    """out = y + sign * s[slot] * x."""
    for i in range(n):
        out[i] = y[i] + sign * s[slot] * x[i]


@ti.kernel
def _bicg_omega(s: ti.template()):
    if s[TT] == 0.0:
        s[OMEGA] = 0.0
    else:
        s[OMEGA] = s[TS] / s[TT]
    s[RHO_OLD] = s[RHO]


@ti.kernel
def _bicg_xr(x: ti.template(), r: ti.template(), phat: ti.template(),
             shat: ti.template(), sv: ti.template(), t: ti.template(), s: ti.template(),
             n: ti.i32):
    for i in range(n):
        x[i] += s[ALPHA] * phat[i] + s[OMEGA] * shat[i]
        r[i] = sv[i] - s[OMEGA] * t[i]


@ti.kernel
def _cg_alpha(s: ti.template()):
    if s[PQ] <= 0.0:
        s[ALPHA] = 0.0
        s[FLAG] = 1.0
    else:
        s[ALPHA] = s[RZ] / s[PQ]


@ti.kernel
def _cg_beta(s: ti.template()):
    if s[RZ] == 0.0:
        s[BETA] = 0.0
    else:
        s[BETA] = s[RZ_NEW] / s[RZ]
    s[RZ] = s[RZ_NEW]


class KrylovSolver:
    """Work fields and the CG / BiCGSTAB iterations for up to ``capacity`` unknowns."""

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        names = ("r", "r0", "p", "v", "sv", "t", "phat", "shat", "tmp", "inv_diag")
        for name in names:
            setattr(self, name, ti.field(float, self.capacity))
        self.s = ti.field(float, NSLOTS)
        self._first_zero = ti.field(ti.i32, ())
        self.reducer = Reducer(self.capacity)

    # -- helpers ---------------------------------------------------------------------
    def _norm(self, a, n, slot=RR) -> float:
        self.reducer.dot(a, a, n, self.s, slot)
        return math.sqrt(max(self.s[slot], 0.0))

    def _jacobi(self, op):
        """inv_diag = 1 / diag(A); a zero diagonal is an error."""
        op.diagonal(self.tmp)
        big = 2**31 - 1
        self._first_zero[None] = big
        _invert(self.tmp, self.inv_diag, op.n, self._first_zero)
        if self._first_zero[None] != big:
            raise ZeroDivisionError(
                f"Jacobi preconditioner: row {self._first_zero[None]} has a zero diagonal")

    def _true_residual(self, op, b, x, b_norm):
        op.matvec(x, self.tmp)
        _residual(b, self.tmp, self.r, op.n)
        return self._norm(self.r, op.n) / b_norm if b_norm > 0 else self._norm(self.r, op.n)

    def solve(self, op, b, x, method="bicgstab", rtol=1e-10, maxiter=None,
              check_every=10):
        """Solve A x = b, starting from the values in ``x`` (warm start)."""
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
        if not 0 < rtol < 1:
            raise ValueError(f"rtol must be in (0, 1); got {rtol!r}")
        if op.n > self.capacity:
            raise ValueError(f"operator size {op.n} exceeds solver capacity {self.capacity}")
        if check_every < 1:
            raise ValueError(f"check_every must be >= 1; got {check_every!r}")
        maxiter = 10 * op.n + 100 if maxiter is None else int(maxiter)
        start = time.perf_counter()
        self._jacobi(op)
        b_norm = self._norm(b, op.n, BB)
        if b_norm == 0.0:
            fill(x, 0.0, op.n)
            return SolveInfo(method, True, 0, 0.0, "converged", 0, time.perf_counter() - start)
        iterate = self._bicgstab_cycle if method == "bicgstab" else self._cg_cycle
        iterations, restarts = 0, 0
        while True:
            used, reason = iterate(op, b, x, b_norm, rtol, maxiter - iterations, check_every)
            iterations += used
            residual = self._true_residual(op, b, x, b_norm)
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

    # -- BiCGSTAB --------------------------------------------------------------------
    def _bicgstab_cycle(self, op, b, x, b_norm, rtol, budget, check_every):
        n, s, red = op.n, self.s, self.reducer
        op.matvec(x, self.tmp)
        _residual(b, self.tmp, self.r, n)
        copy(self.r, self.r0, n)
        fill(self.p, 0.0, n)
        fill(self.v, 0.0, n)
        _bicg_reset(s)
        initial = self._norm(self.r, n)
        if converged(initial, b_norm, rtol):
            return 0, "converged"
        for it in range(1, budget + 1):
            red.dot(self.r0, self.r, n, s, RHO)
            _bicg_beta(s)
            _bicg_p(self.p, self.r, self.v, s, n)
            _scale(self.p, self.inv_diag, self.phat, n)
            op.matvec(self.phat, self.v)
            red.dot(self.r0, self.v, n, s, R0V)
            _bicg_alpha(s)
            _axpy_slot(self.r, self.v, self.sv, s, ALPHA, -1.0, n)
            _scale(self.sv, self.inv_diag, self.shat, n)
            op.matvec(self.shat, self.t)
            red.dot(self.t, self.sv, n, s, TS)
            red.dot(self.t, self.t, n, s, TT)
            _bicg_omega(s)
            _bicg_xr(x, self.r, self.phat, self.shat, self.sv, self.t, s, n)
            if it % check_every == 0 or it == budget:
                norm = self._norm(self.r, n)
                if converged(norm, b_norm, rtol):
                    return it, "converged"
                if not math.isfinite(norm) or norm > 1e8 * initial:
                    return it, "diverged"
                if s[FLAG] != 0.0:
                    return it, "breakdown"
        return budget, "max_iterations"

    # -- CG --------------------------------------------------------------------------
    def _cg_cycle(self, op, b, x, b_norm, rtol, budget, check_every):
        n, s, red = op.n, self.s, self.reducer
        op.matvec(x, self.tmp)
        _residual(b, self.tmp, self.r, n)
        initial = self._norm(self.r, n)
        if converged(initial, b_norm, rtol):
            return 0, "converged"
        s[FLAG] = 0.0
        _scale(self.r, self.inv_diag, self.shat, n)  # z
        copy(self.shat, self.p, n)
        red.dot(self.r, self.shat, n, s, RZ)
        for it in range(1, budget + 1):
            op.matvec(self.p, self.v)  # q = A p
            red.dot(self.p, self.v, n, s, PQ)
            _cg_alpha(s)
            _axpy_slot(x, self.p, x, s, ALPHA, 1.0, n)
            _axpy_slot(self.r, self.v, self.r, s, ALPHA, -1.0, n)
            _scale(self.r, self.inv_diag, self.shat, n)
            red.dot(self.r, self.shat, n, s, RZ_NEW)
            _cg_beta(s)
            _axpy_slot(self.shat, self.p, self.p, s, BETA, 1.0, n)
            if it % check_every == 0 or it == budget:
                norm = self._norm(self.r, n)
                if converged(norm, b_norm, rtol):
                    return it, "converged"
                if not math.isfinite(norm) or norm > 1e8 * initial:
                    return it, "diverged"
                if s[FLAG] != 0.0:
                    return it, "breakdown"
        return budget, "max_iterations"
