"""Weighted least-squares building blocks of FPM (method.md section 2).

Neighbour j of particle i, with d = x_j - x_i and (xi, eta) = d / h, contributes the
Taylor row

    m_j = [1, xi, eta, xi^2/2, xi eta, eta^2/2]

and the weight

    w_ij = exp(-alpha |d|^2 / h^2)   for |d| <= h.

The unknowns are scaled by h, a = (psi, h psi_x, h psi_y, h^2 psi_xx, h^2 psi_xy,
h^2 psi_yy), so the 6 x 6 normal matrix M = sum_j w_j m_j m_j^T has entries of order one
whatever h is.  M is symmetric positive definite for a non-degenerate cloud and is
factored per particle by Cholesky, M = L L^T.

Conditioning guard: the squared ratio of the smallest to the largest Cholesky pivot,
(min L_kk / max L_kk)^2, estimates 1 / cond(M).  A particle whose ratio falls below
``rcond_min`` (or whose M is not positive definite, or who has fewer than ``MIN_ROWS``
rows) is recorded in a :class:`StencilGuard`, and the build raises
:class:`IllConditionedStencil` naming the particle.
"""

import numpy as np
import taichi as ti

NUNK = 6  # unknowns of the quadratic fit
MIN_ROWS = 6  # a quadratic fit needs at least six independent rows
# No vector/matrix *types* are built at import time: ``float`` would be bound to the
# precision in force then (float32 before ``init``).  The helpers below are resolved
# when a kernel compiles, under the running precision.


@ti.func
def zeros6():
    """A zero vector of length six in the running precision."""
    return ti.Vector.zero(float, NUNK)


@ti.func
def zeros66():
    """A zero 6 x 6 matrix in the running precision."""
    return ti.Matrix.zero(float, NUNK, NUNK)


class IllConditionedStencil(RuntimeError):
    """A particle's least-squares system is singular or too badly conditioned."""


@ti.func
def weight(d, h, alpha):
    """Gaussian weight exp(-alpha |d|^2 / h^2) (the caller ensures |d| <= h)."""
    return ti.exp(-alpha * d.dot(d) / (h * h))


@ti.func
def taylor_row(d, h):
    """The scaled Taylor row m = [1, xi, eta, xi^2/2, xi eta, eta^2/2], (xi, eta) = d/h."""
    xi = d[0] / h
    eta = d[1] / h
    return ti.Vector([1.0, xi, eta, 0.5 * xi * xi, xi * eta, 0.5 * eta * eta], dt=float)


@ti.func
def cholesky(M):
    """Lower factor L of M = L L^T; a non-positive pivot leaves a zero on the diagonal."""
    L = zeros66()
    for k in range(NUNK):
        s = M[k, k]
        for m in range(k):
            s -= L[k, m] * L[k, m]
        if s > 0.0:
            L[k, k] = ti.sqrt(s)
            for r in range(k + 1, NUNK):
                t = M[r, k]
                for m in range(k):
                    t -= L[r, m] * L[k, m]
                L[r, k] = t / L[k, k]
    return L


@ti.func
def pivot_ratio(L):
    """(min_k L_kk / max_k L_kk)^2, an estimate of 1 / cond(M); 0 if M is singular."""
    lo = L[0, 0]
    hi = L[0, 0]
    for k in range(1, NUNK):
        lo = ti.min(lo, L[k, k])
        hi = ti.max(hi, L[k, k])
    ratio = 0.0
    if hi > 0.0:
        ratio = (lo / hi) * (lo / hi)
    return ratio


@ti.func
def cholesky_solve(L, b):
    """Solve L L^T s = b by forward and back substitution (L must be non-singular)."""
    y = zeros6()
    for k in range(NUNK):
        t = b[k]
        for m in range(k):
            t -= L[k, m] * y[m]
        y[k] = t / L[k, k]
    s = zeros6()
    for kk in range(NUNK):
        k = NUNK - 1 - kk
        t = y[k]
        for m in range(k + 1, NUNK):
            t -= L[m, k] * s[m]
        s[k] = t / L[k, k]
    return s


@ti.func
def unit(k):
    """The k-th unit vector of length six."""
    e = zeros6()
    e[k] = 1.0
    return e


class StencilGuard:
    """Per-particle 1/cond estimates of a stencil build, and its first failure."""

    _NONE = int(np.iinfo(np.int32).max)

    def __init__(self, capacity: int):
        self.rcond = ti.field(float, capacity)
        self.first_bad = ti.field(ti.i32, ())

    def reset(self):
        self.first_bad[None] = self._NONE

    def raise_if_bad(self, x, rows, what: str, rcond_min: float):
        """Raise :class:`IllConditionedStencil` naming the lowest failing particle.

        ``x`` is the position field and ``rows`` the field of row counts per particle.
        """
        i = self.first_bad[None]
        if i == self._NONE:
            return
        pos = x[i]
        nrows = rows[i]
        if nrows < MIN_ROWS:
            detail = (f"it has only {nrows} least-squares rows (a quadratic fit needs "
                      f"{MIN_ROWS}): increase h")
        else:
            detail = (f"1/cond estimate {self.rcond[i]:.3g} < rcond_min {rcond_min:.3g}: "
                      f"its neighbours are nearly degenerate (too few or collinear); "
                      f"increase h or add particles there")
        raise IllConditionedStencil(
            f"{what}: particle {i} at ({pos[0]:.6g}, {pos[1]:.6g}): {detail}")


@ti.func
def guard_check(first_bad: ti.template(), rcond: ti.template(), i, L, rows, rcond_min):
    """True if particle i's factor passes the guard; records its 1/cond estimate."""
    ratio = pivot_ratio(L)
    rcond[i] = ratio
    ok = rows >= MIN_ROWS and ratio >= rcond_min
    if not ok:
        ti.atomic_min(first_bad[None], i)
    return ok
