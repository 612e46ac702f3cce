"""Gradient, divergence and Laplacian of particle fields from the least-squares fit
(docs/method.md section 3).

For particle i, the fit of docs/method.md section 2 over its neighbours j != i gives
a = M^{-1} sum_j w_j m_j psi_j (scaled unknowns, see :mod:`fpm_taichi.engine.lsq`).  Any
derivative is a linear functional e^T a, so it is a stencil over the neighbours:

    D psi(x_i) = sum_j c_ij psi_j,   c_ij = w_j m_j^T M^{-1} e / h^k

with e = e_1, e_2 for d/dx, d/dy (k = 1) and e = e_3 + e_5 for the Laplacian (k = 2);
with ``hessian=True`` also e = e_3, e_4, e_5 for d2/dx2, d2/dxdy, d2/dy2 (k = 2), the
stencils of the whole second-derivative matrix (the implicit transpose term of
:mod:`fpm_taichi.flow.flux_viscous` needs them).
The fit reproduces constants, so sum_j c_ij = 0 and the stencil is applied to the
differences psi_j - psi_i, which loses less to rounding.  The stencils reproduce every
quadratic polynomial exactly; on scattered points the gradient is second order and the
Laplacian first order in h.

``fit="difference"`` fits the differences instead (docs/method.md section 2.5, the cheaper
variant): the rows are m_j without their constant, for psi_j - psi_i, and the five
derivatives are the unknowns (the constant is pinned to psi_i: M gets the row and
column e_0 e_0^T).  Then sum_j c_ij != 0, and D psi(x_i) = sum_j c_ij (psi_j - psi_i)
depends on psi_i itself: the Laplacian stencil has the diagonal -sum_j c_ij, which is
what an operator assembled from it (:mod:`fpm_taichi.flow.flux_pressure`) needs.  These
stencils reproduce every quadratic too.
"""

import taichi as ti

from .domain import displacement
from .field_pool import allocate
from .lsq import (KeptFit, StencilGuard, cholesky_solve, fit_row, guarded_factor,
                  moment_matrix, slot_weight, unit)
from .neighbors import NeighborList, SlotTable, neighbour, slot
from .runtime import epsilon

DEFAULT_ALPHA = 6.25
FITS = ("full", "difference")


@ti.kernel
def _build(nb: ti.template(), n: ti.i32, coef: ti.template(), h: float, alpha: float,
           period_x: float, differences: ti.i32, rcond_min: float, guard: ti.template(),
           hessian: ti.template(), second: ti.template(), keep: ti.template(),
           fit: ti.template()):
    for i in range(n):
        c = nb.count[i]
        M = moment_matrix(nb, i, h, alpha, period_x, differences, keep, fit.weights)
        if ti.static(keep):
            fit.moments[i] = M
        L, ok = guarded_factor(guard, i, M, c, rcond_min)
        if ok:
            sx = cholesky_solve(L, unit(1))
            sy = cholesky_solve(L, unit(2))
            sl = cholesky_solve(L, unit(3) + unit(5))
            sxx, sxy, syy = sl, sl, sl
            if ti.static(hessian):
                sxx = cholesky_solve(L, unit(3))
                sxy = cholesky_solve(L, unit(4))
                syy = cholesky_solve(L, unit(5))
            for k in range(c):
                d = displacement(nb.x[i], nb.x[neighbour(nb, i, k)], period_x)
                m = fit_row(d, h, differences)
                s = slot(nb, i, k)
                w = slot_weight(d, h, alpha, keep, fit.weights, s)
                coef[s] = ti.Vector([w * m.dot(sx) / h, w * m.dot(sy) / h,
                                     w * m.dot(sl) / (h * h)])
                if ti.static(hessian):
                    second[s] = ti.Vector([w * m.dot(sxx), w * m.dot(sxy),
                                           w * m.dot(syy)]) / (h * h)


@ti.kernel
def _gradient(f: ti.template(), n: ti.i32, table: ti.template(), coef: ti.template(),
              out: ti.template()):
    for i in range(n):
        g = ti.Vector([0.0, 0.0])
        for k in range(table.count[i]):
            s = slot(table, i, k)
            df = f[table.index[s]] - f[i]
            g += df * ti.Vector([coef[s][0], coef[s][1]])
        out[i] = g


@ti.kernel
def _divergence(u: ti.template(), n: ti.i32, table: ti.template(), coef: ti.template(),
                out: ti.template()):
    for i in range(n):
        value = 0.0
        for k in range(table.count[i]):
            s = slot(table, i, k)
            du = u[table.index[s]] - u[i]
            value += coef[s][0] * du[0] + coef[s][1] * du[1]
        out[i] = value


@ti.kernel
def _laplacian(f: ti.template(), n: ti.i32, table: ti.template(), coef: ti.template(),
               out: ti.template()):
    for i in range(n):
        value = 0.0
        for k in range(table.count[i]):
            s = slot(table, i, k)
            value += coef[s][2] * (f[table.index[s]] - f[i])
        out[i] = value


class DerivativeOperators:
    """Least-squares gradient, divergence and Laplacian on a neighbour list.

    Call :meth:`build` after every neighbour rebuild (the stencils depend on the
    positions), then apply the operators to any fields of the same particles.
    ``rcond_min`` defaults to ``100 * eps`` of the running precision; ``fit`` is
    ``"full"`` or ``"difference"`` (module doc); ``hessian`` adds the stencils of
    the second derivatives (:meth:`hessian_table`); ``moments`` (full fit only) keeps
    each particle's M = sum_j w_j m_j m_j^T in ``moments`` for the FPM elliptic rows.
    """

    def __init__(self, neighbors: NeighborList, alpha: float = DEFAULT_ALPHA,
                 rcond_min: float | None = None, fit: str = "full", hessian: bool = False,
                 moments: bool = False):
        if not alpha > 0:
            raise ValueError(f"alpha must be positive; got {alpha!r}")
        if fit not in FITS:
            raise ValueError(f"fit must be one of {', '.join(FITS)}; got {fit!r}")
        if moments and fit != "full":
            raise ValueError("moments=True needs fit='full' (the FPM rows' matrix)")
        self.fit = fit
        self.neighbors = neighbors
        self.alpha = float(alpha)
        self.rcond_min = 100.0 * epsilon() if rcond_min is None else float(rcond_min)
        self._coef = SlotTable(neighbors, ti.types.vector(3, float))
        self.hessian = bool(hessian)
        self._second = SlotTable(neighbors, ti.types.vector(3, float)) if hessian else None
        # with ``moments``, the full fit's M = sum_j w_j m_j m_j^T per particle and
        # its weights w_ij per slot, kept: the FPM elliptic rows start from the same
        # matrix and weights (EllipticSolver.assemble(moments=...))
        self.moments = (allocate(ti.types.matrix(6, 6, float), neighbors.capacity)
                        if moments else None)
        self._weights = SlotTable(neighbors, float) if moments else None
        self.built_on = None  # the neighbour build the stencils and moments are for
        self.guard = StencilGuard(neighbors.capacity)
        self.n = 0

    def build(self, x):
        """Compute the stencils for positions ``x`` (the field the list was built on)."""
        nl = self.neighbors
        self.n = nl.n
        self.guard.reset()
        coef = self._coef.field()
        second = self._second.field() if self.hessian else coef
        keep = self.moments is not None
        _build(nl.neighborhood(x), nl.n, coef, nl.h, self.alpha, nl.box.period,
               int(self.fit == "difference"), self.rcond_min, self.guard.fields,
               self.hessian, second, keep, self.kept_fit() if keep else KeptFit(coef, coef))
        self.built_on = nl.builds
        self.guard.raise_if_bad(x, nl.count, "derivative stencil", self.rcond_min)

    def kept_fit(self) -> KeptFit:
        """The moment matrices and slot weights kept (only with ``moments``)."""
        return KeptFit(self.moments, self._weights.field())

    def keeps_current_fit(self) -> bool:
        """Whether these operators keep their fit (``moments``) and built it on their
        neighbour list's latest build: what a fit at the same positions may start
        from."""
        return self.moments is not None and self.built_on == self.neighbors.builds

    def stencil_args(self):
        """(n, neighbour Table, stencils): what a kernel needs to apply the stencils;
        the stencils hold (c^x_ij, c^y_ij, c^lap_ij) per slot."""
        return self.n, self.neighbors.table(), self._coef.field()

    def hessian_table(self):
        """The table of (c^xx_ij, c^xy_ij, c^yy_ij) per slot (only with ``hessian``)."""
        if not self.hessian:
            raise RuntimeError("these operators were built without hessian=True")
        return self._second.field()

    def gradient(self, f, out):
        """out_i = (grad f)(x_i) for a scalar field f; out is a vec2 field."""
        _gradient(f, *self.stencil_args(), out)

    def divergence(self, u, out):
        """out_i = (div u)(x_i) for a vec2 field u."""
        _divergence(u, *self.stencil_args(), out)

    def laplacian(self, f, out):
        """out_i = (lap f)(x_i) for a scalar field f."""
        _laplacian(f, *self.stencil_args(), out)
