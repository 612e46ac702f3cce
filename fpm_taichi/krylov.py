"""Matrix-free, Jacobi-preconditioned Krylov solvers for A x = b on particle fields.

An operator is any object with

* ``n``: the number of unknowns (the first n entries of the fields),
* ``matvec(x, y)``: y = A x, launching kernels only,
* ``diagonal(d)``: d_i = A_ii.

No global matrix is assembled.  The solvers own their work fields (allocated once for a
capacity), keep every Krylov scalar in a small Taichi field so the iteration never
waits for the host, and read the residual back only every ``check_every`` iterations.  Each dot product is
fused with the scalar and vector updates that use it: a BiCGSTAB iteration is two
operator applications and three more kernel launches, a CG iteration one and one.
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

from .vectors import Reducer, blocked_dot, copy, fill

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


@ti.kernel
def _residual(b: ti.template(), ax: ti.template(), r: ti.template(), n: ti.i32):
    for i in range(n):
        r[i] = b[i] - ax[i]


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
def _bicg_direction(r0: ti.template(), r: ti.template(), p: ti.template(),
                    v: ti.template(), phat: ti.template(), inv: ti.template(),
                    n: ti.i32, partial: ti.template(), s: ti.template()):
    """rho = (r0, r); beta = (rho / rho_old)(alpha / omega); p = r + beta (p - omega v);
    phat = M^-1 p."""
    blocked_dot(r0, r, n, partial, s, RHO)
    if s[RHO_OLD] == 0.0 or s[OMEGA] == 0.0:
        s[BETA] = 0.0
        s[FLAG] = 1.0
    else:
        s[BETA] = (s[RHO] / s[RHO_OLD]) * (s[ALPHA] / s[OMEGA])
    for i in range(n):
        p[i] = r[i] + s[BETA] * (p[i] - s[OMEGA] * v[i])
        phat[i] = inv[i] * p[i]


@ti.kernel
def _bicg_half(r0: ti.template(), v: ti.template(), r: ti.template(), sv: ti.template(),
               shat: ti.template(), inv: ti.template(), n: ti.i32, partial: ti.template(),
               s: ti.template()):
    """alpha = rho / (r0, v); s = r - alpha v; shat = M^-1 s."""
    blocked_dot(r0, v, n, partial, s, R0V)
    if s[R0V] == 0.0:
        s[ALPHA] = 0.0
        s[FLAG] = 1.0
    else:
        s[ALPHA] = s[RHO] / s[R0V]
    for i in range(n):
        sv[i] = r[i] - s[ALPHA] * v[i]
        shat[i] = inv[i] * sv[i]


@ti.kernel
def _bicg_update(t: ti.template(), sv: ti.template(), x: ti.template(), r: ti.template(),
                 phat: ti.template(), shat: ti.template(), n: ti.i32,
                 partial: ti.template(), s: ti.template()):
    """omega = (t, s) / (t, t); x += alpha phat + omega shat; r = s - omega t; ||r||^2."""
    blocked_dot(t, sv, n, partial, s, TS)
    blocked_dot(t, t, n, partial, s, TT)
    if s[TT] == 0.0:
        s[OMEGA] = 0.0
    else:
        s[OMEGA] = s[TS] / s[TT]
    s[RHO_OLD] = s[RHO]
    for i in range(n):
        x[i] += s[ALPHA] * phat[i] + s[OMEGA] * shat[i]
        r[i] = sv[i] - s[OMEGA] * t[i]
    blocked_dot(r, r, n, partial, s, RR)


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
    """alpha = rz / (p, q); x += alpha p; r -= alpha q; z = M^-1 r;
    beta = (r, z)_new / rz; p = z + beta p; ||r||^2."""
    blocked_dot(p, q, n, partial, s, PQ)
    if s[PQ] <= 0.0:  # not positive definite along p
        s[ALPHA] = 0.0
        s[FLAG] = 1.0
    else:
        s[ALPHA] = s[RZ] / s[PQ]
    for i in range(n):
        x[i] += s[ALPHA] * p[i]
        r[i] -= s[ALPHA] * q[i]
        z[i] = inv[i] * r[i]
    blocked_dot(r, z, n, partial, s, RZ_NEW)
    if s[RZ] == 0.0:
        s[BETA] = 0.0
    else:
        s[BETA] = s[RZ_NEW] / s[RZ]
    s[RZ] = s[RZ_NEW]
    for i in range(n):
        p[i] = z[i] + s[BETA] * p[i]
    blocked_dot(r, r, n, partial, s, RR)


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
        maxiter = default_maxiter(op.n) if maxiter is None else int(maxiter)
        if maxiter < 1:
            raise ValueError(f"maxiter must be >= 1; got {maxiter!r}")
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

    def _check(self, it, budget, check_every, b_norm, rtol, initial):
        """Every ``check_every`` iterations: read ||r|| back and decide whether to stop."""
        if it % check_every and it != budget:
            return None
        norm = math.sqrt(max(self.s[RR], 0.0))
        if converged(norm, b_norm, rtol):
            return "converged"
        if not math.isfinite(norm) or norm > 1e8 * initial:
            return "diverged"
        if self.s[FLAG] != 0.0:
            return "breakdown"
        return None

    # -- BiCGSTAB --------------------------------------------------------------------
    def _bicgstab_cycle(self, op, b, x, b_norm, rtol, budget, check_every):
        n, s, part = op.n, self.s, self.reducer.partial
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
            _bicg_direction(self.r0, self.r, self.p, self.v, self.phat, self.inv_diag, n,
                            part, s)
            op.matvec(self.phat, self.v)
            _bicg_half(self.r0, self.v, self.r, self.sv, self.shat, self.inv_diag, n,
                       part, s)
            op.matvec(self.shat, self.t)
            _bicg_update(self.t, self.sv, x, self.r, self.phat, self.shat, n, part, s)
            reason = self._check(it, budget, check_every, b_norm, rtol, initial)
            if reason:
                return it, reason
        return budget, "max_iterations"

    # -- CG --------------------------------------------------------------------------
    def _cg_cycle(self, op, b, x, b_norm, rtol, budget, check_every):
        n, s, part = op.n, self.s, self.reducer.partial
        op.matvec(x, self.tmp)
        _residual(b, self.tmp, self.r, n)
        initial = self._norm(self.r, n)
        if converged(initial, b_norm, rtol):
            return 0, "converged"
        _cg_start(self.r, self.shat, self.p, self.inv_diag, n, part, s)
        for it in range(1, budget + 1):
            op.matvec(self.p, self.v)
            _cg_update(self.p, self.v, x, self.r, self.shat, self.inv_diag, n, part, s)
            reason = self._check(it, budget, check_every, b_norm, rtol, initial)
            if reason:
                return it, reason
        return budget, "max_iterations"
