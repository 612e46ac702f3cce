"""The FPM elliptic solver (docs/method.md section 4).

Solves, on the particles,

    A psi + B . grad psi + C lap psi = f        at interior particles,
    psi = g                                     at Dirichlet particles,
    A psi + B . grad psi + C lap psi = f  and  d psi / dn = phi   at Neumann particles,

with per-particle coefficients A, B (a vector), C and data f, g, phi.

At a non-Dirichlet particle i the least-squares fit over its neighbours j != i
(:mod:`fpm_taichi.engine.lsq`) gains one row for the PDE,

    r = [A, B_x / h, B_y / h, C / h^2, 0, C / h^2] . a = f,

normalised to unit length and given the weight ``pde_weight``, and at a Neumann particle
one row for the boundary condition, [0, n_x, n_y, 0, 0, 0] . a = h phi, with weight
``neumann_weight``.  With M the resulting 6 x 6 normal matrix and s = M^{-1} e_0, the
first unknown of the fit is

    psi_i = sum_j beta_ij psi_j + c_i,
    beta_ij = w_ij m_j . s,   c_i = w_pde (r . s) f_i / |r| (+ w_n (q . s) h phi_i),

which for all particles together is the sparse, nonsymmetric system
(I - beta) psi = c, with unit rows psi_i = g_i at Dirichlet particles: a
:class:`~fpm_taichi.engine.krylov.SlotMatrix` with d_i = 1 and a_ik = -beta_ik (zero on
Dirichlet rows).  Its diagonal is exactly one (the fit leaves particle i out), so the
Jacobi preconditioner is the identity for this form; it is applied all the same,
through the generic Krylov interface.

**Pure Neumann problems.**  With A = 0 and no Dirichlet particle, constants solve the
homogeneous system: (I - beta) 1 = 0.  The discrete right-hand side is in general not
exactly compatible, so the singular system has no solution.  We solve instead

    (I - beta + 1 w^T) psi = c,    w = (1/n) 1,

which is nonsingular whenever 1 is not in the range of I - beta (the generic case).  Its
solution satisfies (I - beta) psi = c - mean(psi) 1: the incompatibility is spread as a
uniform shift of the right-hand side, the discrete analogue of adjusting f by a
constant.  psi is then shifted to zero mean, which leaves (I - beta) psi unchanged.
(The rank-one term is the matrix's ``shift`` = 1/n.)
``null_space="auto"`` detects this case (no Dirichlet particle and A = 0 everywhere).
"""

from typing import NamedTuple

import numpy as np
import taichi as ti

from .domain import displacement
from .field_pool import allocate
from .krylov import KrylovSolver, RepeatedRows, SlotMatrix, SolveInfo, matvec, run_alone
from .lsq import (KeptFit, StencilGuard, cholesky_solve, guarded_factor, moment_matrix,
                  slot_weight, taylor_row, unit, zeros66)
from .neighbors import NeighborList, SlotTable, neighbour, slot
from .operators import DEFAULT_ALPHA, DerivativeOperators
from .runtime import epsilon
from .vectors import Reducer, add_scalar_slot

INTERIOR = 0
DIRICHLET = 1
NEUMANN = 2
NULL_SPACE_CHOICES = ("auto", "constant", "none")


class Problem(NamedTuple):
    """The coefficients and boundary data of A psi + B . grad psi + C lap psi = f, one
    value per particle (the fields of :class:`EllipticSolver` a caller fills)."""

    A: object
    B: object     # vec2
    C: object
    f: object
    bc: object    # INTERIOR, DIRICHLET or NEUMANN
    bval: object  # g at Dirichlet particles, phi at Neumann ones


class Rows(NamedTuple):
    """The assembled system: the unit diagonal, the off-diagonal entries -beta_ik per
    neighbour slot, the right-hand side c, and per row the coefficients ``factors`` =
    (w_pde (r . s), |r|, w_n (q . s)) that give c from f and bval (:func:`_row_rhs`)."""

    diag: object
    off: object
    rhs: object
    factors: object


@ti.func
def _assemble_row(i, nb: ti.template(), normal: ti.template(), pb: ti.template(),
                  rows: ti.template(), h, alpha, period_x, w_pde, w_neu, rcond_min,
                  guard: ti.template(), stats: ti.template(), stored: ti.template(),
                  fit: ti.template()):
    """Row i of the system (module doc) into ``rows``, for the problem ``pb`` on the
    Neighborhood ``nb``; with ``stored`` (compile-time) the fit's sum_j w_j m_j m_j^T
    and its weights w_ij are read from ``fit`` (a KeptFit) instead of formed again."""
    rows.diag[i] = 1.0
    if pb.bc[i] == DIRICHLET:
        rows.rhs[i] = pb.bval[i]
        guard.rcond[i] = 1.0
        for k in range(nb.count[i]):
            rows.off[slot(nb, i, k)] = 0.0
        ti.atomic_add(stats[0], 1)
    else:
        if pb.A[i] != 0.0:
            ti.atomic_add(stats[1], 1)
        c = nb.count[i]
        M = zeros66()
        if ti.static(stored):
            M = fit.moments[i]
        else:
            M = moment_matrix(nb, i, h, alpha, period_x, 0, False, fit.weights)
        r = ti.Vector([pb.A[i], pb.B[i][0] / h, pb.B[i][1] / h, pb.C[i] / (h * h), 0.0,
                       pb.C[i] / (h * h)], dt=float)
        r_norm = r.norm()
        n_rows = c
        if r_norm > 0.0:
            r /= r_norm
            M += w_pde * r.outer_product(r)
            n_rows += 1
        q = ti.Vector([0.0, normal[i][0], normal[i][1], 0.0, 0.0, 0.0], dt=float)
        if pb.bc[i] == NEUMANN:
            M += w_neu * q.outer_product(q)
            n_rows += 1
        L, ok = guarded_factor(guard, i, M, n_rows, rcond_min)
        if ok and r_norm > 0.0:
            sol = cholesky_solve(L, unit(0))
            for k in range(c):
                d = displacement(nb.x[i], nb.x[neighbour(nb, i, k)], period_x)
                s = slot(nb, i, k)
                rows.off[s] = -slot_weight(d, h, alpha, stored, fit.weights, s) \
                    * taylor_row(d, h).dot(sol)
            rows.factors[i] = ti.Vector([w_pde * r.dot(sol), r_norm, w_neu * q.dot(sol)])
            rows.rhs[i] = _row_rhs(i, rows.factors, pb, h)
        elif r_norm == 0.0:
            ti.atomic_min(guard.first_bad[None], i)


@ti.func
def _row_rhs(i, factors: ti.template(), pb: ti.template(), h):
    """c_i = w_pde (r . s) f_i / |r| (+ w_n (q . s) h phi_i at a Neumann row)."""
    value = factors[i][0] * pb.f[i] / factors[i][1]
    if pb.bc[i] == NEUMANN:
        value += factors[i][2] * h * pb.bval[i]
    return value


@ti.kernel
def _assemble(nb: ti.template(), normal: ti.template(), n: ti.i32, pb: ti.template(),
              rows: ti.template(), h: float, alpha: float, period_x: float, w_pde: float,
              w_neu: float, rcond_min: float, guard: ti.template(), stats: ti.template(),
              stored: ti.template(), fit: ti.template()):
    for i in range(n):
        _assemble_row(i, nb, normal, pb, rows, h, alpha, period_x, w_pde, w_neu,
                      rcond_min, guard, stats, stored, fit)


@ti.kernel
def _assemble_like(nb: ti.template(), normal: ti.template(), n: ti.i32, pb: ti.template(),
                   rows: ti.template(), h: float, alpha: float, period_x: float,
                   w_pde: float, w_neu: float, rcond_min: float, guard: ti.template(),
                   stats: ti.template(), stored: ti.template(), fit: ti.template(),
                   ref_pb: ti.template(), ref_rows: ti.template(),
                   ref_guard: ti.template()):
    """As :func:`_assemble`, copying from a solver assembled at the same positions each
    non-Dirichlet row whose A, B, C and boundary type are the same there; only the
    right-hand side is recomputed for it (the same arithmetic as a fresh row).
    stats[2] ends as 1 + the last row assembled afresh (0 if every row was copied)."""
    for i in range(n):
        if pb.bc[i] != DIRICHLET and pb.bc[i] == ref_pb.bc[i] and pb.A[i] == ref_pb.A[i] \
                and (pb.B[i] == ref_pb.B[i]).all() and pb.C[i] == ref_pb.C[i]:
            rows.diag[i] = 1.0
            if pb.A[i] != 0.0:
                ti.atomic_add(stats[1], 1)
            for k in range(nb.count[i]):
                rows.off[slot(nb, i, k)] = ref_rows.off[slot(nb, i, k)]
            rows.factors[i] = ref_rows.factors[i]
            guard.rcond[i] = ref_guard.rcond[i]
            rows.rhs[i] = _row_rhs(i, rows.factors, pb, h)
        else:
            ti.atomic_max(stats[2], i + 1)
            _assemble_row(i, nb, normal, pb, rows, h, alpha, period_x, w_pde, w_neu,
                          rcond_min, guard, stats, stored, fit)


class EllipticSolver:
    """Assemble and solve A psi + B . grad psi + C lap psi = f with FPM.

    Usage: fill the coefficient fields ``A``, ``B``, ``C``, ``f``, the boundary type
    ``bc`` (:data:`INTERIOR`, :data:`DIRICHLET`, :data:`NEUMANN`) and ``bval`` (g at
    Dirichlet particles, phi at Neumann ones), call :meth:`assemble` with the positions
    and outward normals, then :meth:`solve` (warm-started from ``psi``'s current values).

    Parameters
    ----------
    neighbors : NeighborList, built for the current positions.
    alpha : weight exponent of the least-squares fit.
    pde_weight, neumann_weight : weights of the PDE and Neumann rows (see module doc);
        the defaults were chosen by the convergence study in ``docs/verification.md``.
    rcond_min : conditioning guard (default ``100 * eps``).
    null_space : "auto" | "constant" | "none" (see module doc).
    """

    def __init__(self, neighbors: NeighborList, alpha: float = DEFAULT_ALPHA,
                 pde_weight: float = 1.0, neumann_weight: float = 1.0,
                 rcond_min: float | None = None, null_space: str = "auto"):
        for name, value in (("alpha", alpha), ("pde_weight", pde_weight),
                            ("neumann_weight", neumann_weight)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number; got {value!r}")
        if null_space not in NULL_SPACE_CHOICES:
            raise ValueError(f"null_space must be one of {', '.join(NULL_SPACE_CHOICES)}; "
                             f"got {null_space!r}")
        cap = neighbors.capacity
        self.neighbors = neighbors
        self.alpha = float(alpha)
        self.pde_weight = float(pde_weight)
        self.neumann_weight = float(neumann_weight)
        self.rcond_min = 100.0 * epsilon() if rcond_min is None else float(rcond_min)
        self.null_space = null_space
        self.A = allocate(float, cap)
        self.B = allocate(ti.types.vector(2, float), cap)
        self.C = allocate(float, cap)
        self.f = allocate(float, cap)
        self.bc = allocate(ti.i32, cap)
        self.bval = allocate(float, cap)
        self.rhs = allocate(float, cap)
        self.psi = allocate(float, cap)
        self.diag = allocate(float, cap)
        self.off = SlotTable(neighbors, float)  # -beta
        self.factors = allocate(ti.types.vector(3, float), cap)  # of c: see Rows
        self.problem = Problem(self.A, self.B, self.C, self.f, self.bc, self.bval)
        self.guard = StencilGuard(cap)
        self.krylov = KrylovSolver(cap)
        self.reducer = Reducer(cap)
        self.scalars = allocate(float, 1)
        # Dirichlet rows, rows with A != 0, 1 + the last row not copied from ``like``
        self._stats = allocate(ti.i32, 3)
        self.assemblies = 0  # how often assembled (a copy's record is of one of them)
        self._copied_from = None  # (like, its assemblies, the row from which all are copies)
        self.constant_null_space = False
        self.n = 0

    def assemble(self, x, normal, like: "EllipticSolver | None" = None,
                 moments: DerivativeOperators | None = None):
        """Build the stencils beta and right-hand side c for positions ``x``.

        ``like``: a solver on the same neighbour list and weights, assembled at the
        same positions; its rows are copied wherever A, B, C and the boundary type
        agree (the two velocity components of the viscous step), bit for bit what a
        fresh assembly gives, and only the right-hand side is recomputed there.  The
        solver itself may be ``like``: its rows stay, and only f and g are new (the
        further pressure passes).

        ``moments``: :class:`DerivativeOperators` that keep their moment matrices
        (``moments=True``), with the same weight, built on this neighbour list's latest
        build; M = sum_j w_j m_j m_j^T is where each row's fit starts, and the rows take
        their weights w_ij from there too (bit for bit what a row would form)."""
        nl = self.neighbors
        stored = moments is not None
        if stored and (moments.neighbors is not nl or moments.alpha != self.alpha
                       or not moments.keeps_current_fit()):
            raise ValueError("assemble(moments=...) needs DerivativeOperators that keep "
                             "their moments, with the same alpha, built on this neighbour "
                             "list's latest build")
        self.n = nl.n
        self.guard.reset()
        self._stats.fill(0)
        args = (nl.neighborhood(x), normal, nl.n, self.problem, self._rows(), nl.h,
                self.alpha, nl.box.period, self.pde_weight, self.neumann_weight,
                self.rcond_min, self.guard.fields, self._stats, stored,
                moments.kept_fit() if stored else KeptFit(self.diag, self.diag))
        if like is None:
            _assemble(*args)
        else:
            same = (like.neighbors is nl, like.n == nl.n, like.alpha == self.alpha,
                    like.pde_weight == self.pde_weight,
                    like.neumann_weight == self.neumann_weight)
            if not all(same):
                raise ValueError("assemble(like=...) needs a solver on the same "
                                 "neighbour list, weights and size, assembled first")
            _assemble_like(*args, like.problem, like._rows(), like.guard.fields)
        self.guard.raise_if_bad(x, nl.count, "elliptic stencil (or a row with "
                                "A = B = C = 0)", self.rcond_min)
        self.assemblies += 1
        dirichlet, with_a, copied_from_row = self._stats.to_numpy().tolist()
        self._copied_from = (like, like.assemblies, copied_from_row) \
            if like is not None and like is not self else None
        if self.null_space == "auto":
            self.constant_null_space = dirichlet == 0 and with_a == 0
        else:
            self.constant_null_space = self.null_space == "constant"

    def _rows(self) -> Rows:
        """The assembled system's fields (the slot table follows the neighbour list's
        reallocations)."""
        return Rows(self.diag, self.off.field(), self.rhs, self.factors)

    def matrix(self, null_space_term: bool = True) -> SlotMatrix:
        """The assembled I - beta (with the rank-one term of a pure Neumann problem
        unless ``null_space_term`` is false); with the rows it copied from the solver
        it was last assembled like (:class:`~fpm_taichi.engine.krylov.RepeatedRows`),
        while that one is not assembled again."""
        nl = self.neighbors
        shift = 1.0 / self.n if self.constant_null_space and null_space_term else 0.0
        repeats = None
        if self._copied_from is not None:
            like, assemblies, copied_from_row = self._copied_from
            if like.assemblies == assemblies:
                repeats = RepeatedRows(like.off.field(), copied_from_row)
        return SlotMatrix(self.n, self.diag, self.off.field(), *nl.table(), shift, repeats)

    def apply_stencil(self, psi, out):
        """out = (I - beta) psi with the assembled stencils (no null-space term): the
        discrete operator applied to any field, e.g. to build a source term."""
        matvec(self.matrix(null_space_term=False), psi, out, self.reducer)

    def solve(self, method: str = "bicgstab", rtol: float = 1e-10,
              maxiter: int | None = None, check_every: int = 10,
              preconditioner=None) -> SolveInfo:
        """Solve the assembled system into ``psi`` (its current values are the guess);
        ``preconditioner`` as for :meth:`KrylovSolver.solve` (None: Jacobi)."""
        if self.n == 0:
            raise RuntimeError("assemble() must be called before solve()")
        return run_alone(self.steps(method, rtol, maxiter, check_every, preconditioner))

    def steps(self, method: str = "bicgstab", rtol: float = 1e-10,
              maxiter: int | None = None, check_every: int = 10, preconditioner=None):
        """:meth:`solve` as a generator of serial blocks (:meth:`KrylovSolver.steps`),
        for :func:`~fpm_taichi.engine.krylov.solve_together`."""
        if self.n == 0:
            raise RuntimeError("assemble() must be called before solve()")
        info = yield from self.krylov.steps(self.matrix(), self.rhs, self.psi,
                                            method=method, rtol=rtol, maxiter=maxiter,
                                            check_every=check_every,
                                            preconditioner=preconditioner)
        if self.constant_null_space:
            self.reducer.sum(self.psi, self.n, self.scalars, 0)
            add_scalar_slot(self.psi, self.scalars, 0, -1.0 / self.n, self.n)
        return info
