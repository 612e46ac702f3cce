"""Weighted least-squares building blocks of FPM (docs/method.md section 2).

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

This module is the one least-squares core of the package (docs/method.md section 2):
every fit builds M from :func:`moment` terms (:func:`moment_matrix` over a whole
neighbour list), factors it with :func:`factor` (or :func:`guarded_factor`, which records
the guard), and every Shepard average

    <a>_c = sum_j w(x_j - c) a_j / sum_j w(x_j - c)

over the fluid particles around a point c takes its terms from :func:`shepard_weight`.
Neighbour loops read a :class:`~fpm_taichi.engine.neighbors.Neighborhood` (positions,
kinds and the neighbour table as one kernel argument).
"""

from typing import NamedTuple

import numpy as np
import taichi as ti

from .domain import displacement, mirror_image
from .field_pool import allocate
from .neighbors import neighbour, slot
from .state import FLUID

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


class KeptFit(NamedTuple):
    """What a fit keeps for the fits at the same positions and weights to start from
    (one kernel argument): M = sum_j w_j m_j m_j^T per particle, and w_ij per
    neighbour slot."""

    moments: object
    weights: object


class IllConditionedStencil(RuntimeError):
    """A particle's least-squares system is singular or too badly conditioned."""


@ti.func
def weight(d, h, alpha):
    """Gaussian weight exp(-alpha |d|^2 / h^2).  The cut-off at |d| = h is the caller's:
    neighbour loops see only |d| <= h (the hole filling's Shepard averages about a
    point off the particles take the neighbours' weights a little beyond)."""
    return ti.exp(-alpha * d.dot(d) / (h * h))


@ti.func
def slot_weight(d, h, alpha, kept: ti.template(), weights: ti.template(), s):
    """The weight w(d) of the neighbour in slot s: with ``kept`` (compile-time) read
    from ``weights`` (a :class:`KeptFit`'s, for the same d), else evaluated."""
    w = 0.0
    if ti.static(kept):
        w = weights[s]
    else:
        w = weight(d, h, alpha)
    return w


@ti.func
def taylor_row(d, h):
    """The scaled Taylor row m = [1, xi, eta, xi^2/2, xi eta, eta^2/2], (xi, eta) = d/h."""
    xi = d[0] / h
    eta = d[1] / h
    return ti.Vector([1.0, xi, eta, 0.5 * xi * xi, xi * eta, 0.5 * eta * eta], dt=float)


@ti.func
def fit_row(d, h, differences):
    """The Taylor row of d, its constant term 0 in a difference fit (``differences``
    true: the unknowns are the derivatives only, the fit of f_j - f_i)."""
    m = taylor_row(d, h)
    if differences:
        m[0] = 0.0
    return m


@ti.func
def weighted_moment(w, d, h, differences):
    """w m m^T, m the fit row of displacement d."""
    m = fit_row(d, h, differences)
    return w * m.outer_product(m)


@ti.func
def moment(d, h, alpha, differences):
    """w(d) m m^T: the term of one neighbour at displacement d in M = sum_j w_j m_j m_j^T."""
    return weighted_moment(weight(d, h, alpha), d, h, differences)


@ti.func
def moment_matrix(nb: ti.template(), i, h, alpha, period_x, differences,
                  keep_weights: ti.template(), weights: ti.template()):
    """M of particle i over all its neighbours (``nb`` a Neighborhood); in a difference
    fit, whose unknown 0 is absent, M_00 = 1 keeps the factor regular.  With
    ``keep_weights`` (compile-time) each neighbour's w_ij is kept in ``weights`` (a
    field on the neighbour slots) for the stencils that the same fit gives."""
    M = zeros66()
    for k in range(nb.count[i]):
        d = displacement(nb.x[i], nb.x[neighbour(nb, i, k)], period_x)
        w = weight(d, h, alpha)
        if ti.static(keep_weights):
            weights[slot(nb, i, k)] = w
        M += weighted_moment(w, d, h, differences)
    if differences:
        M[0, 0] = 1.0
    return M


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
def factor(M, rows, rcond_min):
    """(L, ratio, ok): the Cholesky factor of M, its 1/cond estimate
    :func:`pivot_ratio`, and whether the fit passes the guard (at least ``MIN_ROWS``
    rows and ratio >= ``rcond_min``)."""
    L = cholesky(M)
    ratio = pivot_ratio(L)
    return L, ratio, rows >= MIN_ROWS and ratio >= rcond_min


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


class GuardFields(NamedTuple):
    """The fields a stencil build records its guard in (:func:`guarded_factor`)."""

    first_bad: object  # the lowest failing particle (int32 scalar)
    rcond: object      # each particle's 1/cond estimate


class StencilGuard:
    """Per-particle 1/cond estimates of a stencil build, and its first failure."""

    _NONE = int(np.iinfo(np.int32).max)

    def __init__(self, capacity: int):
        self.rcond = allocate(float, capacity)
        self.first_bad = allocate(ti.i32, ())
        self.fields = GuardFields(self.first_bad, self.rcond)  # the kernels' argument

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
def guarded_factor(guard: ti.template(), i, M, rows, rcond_min):
    """(L, ok) of :func:`factor`, with particle i's 1/cond estimate recorded in
    ``guard.rcond`` and a failure in ``guard.first_bad`` (``guard`` a GuardFields)."""
    L, ratio, ok = factor(M, rows, rcond_min)
    guard.rcond[i] = ratio
    if not ok:
        ti.atomic_min(guard.first_bad[None], i)
    return L, ok


@ti.func
def neighbour_or_self(nb: ti.template(), i, k):
    """Slot k of particle i's neighbours, or i itself for k = count[i]."""
    j = i
    if k < nb.count[i]:
        j = neighbour(nb, i, k)
    return j


@ti.func
def slot_shepard_weight(nb: ti.template(), i, k, centre, image, walls, h, alpha,
                        period_x, kept: ti.template(), weights: ti.template()):
    """:func:`shepard_weight` with ``cutoff`` for slot k around particle i; with
    ``kept`` (compile-time: the centre x_i, image 0, k < count[i]) its weight is read
    from ``weights`` (the fit's w_ij, :class:`KeptFit`) instead of evaluated, the same
    number."""
    if ti.static(kept):
        j = neighbour(nb, i, k)
        w = 0.0
        ok = nb.kind[j] == FLUID
        if ok:
            d = displacement(nb.x[i], nb.x[j], period_x)
            ok = d.dot(d) <= h * h
            if ok:
                w = slot_weight(d, h, alpha, True, weights, slot(nb, i, k))
        return j, w, ok
    else:
        return shepard_weight(nb, i, k, centre, image, walls, h, alpha, period_x, True)


@ti.func
def shepard_weight(nb: ti.template(), i, k, centre, image, walls, h, alpha, period_x,
                   cutoff: ti.template()):
    """(j, w, ok) for slot k around particle i (``nb`` a Neighborhood): j the particle
    there (i itself for k = count[i]), ok whether it counts in a Shepard average about
    ``centre`` (a fluid particle; with ``cutoff``, one within h of it), and its weight
    w = exp(-alpha |x_j' - c|^2 / h^2) (0 if it does not count), x_j' its mirror image
    ``image`` across ``walls`` (0: x_j itself; :func:`~fpm_taichi.engine.domain.mirror_image`)."""
    j = neighbour_or_self(nb, i, k)
    w = 0.0
    ok = nb.kind[j] == FLUID
    if ok:
        d = displacement(centre, mirror_image(nb.x[j], centre, image, walls), period_x)
        if ti.static(cutoff):
            ok = d.dot(d) <= h * h
        if ok:
            w = weight(d, h, alpha)
    return j, w, ok
