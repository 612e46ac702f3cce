"""The implicit viscous step in flux form, for large viscosity ratios (docs/method.md
section 8.10)
(``Numerics.viscous_form = "flux"``; the default ``"fpm"`` is the FPM elliptic problem
of :mod:`fpm_taichi.flow.projection`, step 4).

With l_ij and d_ij the Laplacian and gradient stencils of the difference fit
(:class:`~fpm_taichi.engine.operators.DerivativeOperators` with ``fit="difference"``, as in
:mod:`fpm_taichi.flow.flux_pressure`) and the pair viscosity

    mu_ij = 2 mu_i mu_j / (mu_i + mu_j)      (the harmonic mean; 0 where both are 0)

of the smoothed viscosities mu_i (:func:`fpm_taichi.flow.interface.smooth_phase_fields`;
with ``Numerics.pair_viscosity = "phase"`` of each particle's own phase viscosity
instead, a sharp jump: a pair of unlike particles then carries the harmonic mean, as a
face between two layers in finite volumes),

each velocity component k solves, at fluid particles,

    v~_i - (dt/rho_i) L_mu(v~)_i = v^n_i + F_i + (dt/rho_i) T_i,
    L_mu(f)_i = sum_j mu_ij l_ij (f_j - f_i)            ~ div(mu grad f),
    T_i = D(mu G_k(v^n))_i = sum_j d_ij . (w_j - w_i),  w = mu (d_k v_x, d_k v_y)
                                                    ~ (div(mu (grad v)^T))_k,

with F the body force (:mod:`fpm_taichi.flow.projection`) and G, D the difference-fit
gradient and divergence, and at wall particles

    v~_i = v_i                  (Dirichlet: no-slip, and the normal component on every
                                 wall; v_i the wall particle's boundary value),
    v~_i - <v~>_i = 0           (the tangential component on a free-slip wall: the
                                 Neumann condition dv/dn = 0 for a v linear along the
                                 normal, as the pressure walls of flux_pressure),

<f>_i the Shepard average over the fluid neighbours of wall particle i
(:func:`fpm_taichi.flow.interface.fluid_average`).  L_mu is consistent because the stencils
reproduce quadratics: with mu_ij = (mu_i + mu_j)/2 + O(d^2) for a smooth mu (either
mean), sum_j l_ij mu_ij (f_j - f_i) = mu_i lap f + grad mu . grad f + O(h), the same
operator as the FPM form's mu lap f + grad mu . grad f.  T is the divergence of the
flux mu d_k v, the second half of div(mu (grad v + grad v^T)) (equal to
((grad v)^T grad mu)_k when div v = 0, the FPM form's explicit term): it is kept in
divergence form so that the whole viscous force is a difference of fluxes.  (It
vanishes in a channel; it matters where the interface is not aligned with the flow.)
*The transpose term implicit* (``Numerics.viscous_transpose = "implicit"``, where the
viscosity varies).  With s^{ab}_ij the difference-fit stencils of d_a d_b
(``DerivativeOperators(hessian=True)``), the whole stress goes into the operator, one
system of 2 n unknowns that couples the components:

    v~_i - (dt/rho_i) sum_j mu_ij [l_ij (v~_j - v~_i) + 2 S_ij (v~_j - v~_i)]
        = v^n_i + F_i,          S_ij = (s^{ab}_ij)_{a,b = x,y}.

For a smooth mu, sum_j mu_ij s^{ab}_ij (f_j - f_i) = mu d_a d_b f + (d_a mu d_b f +
d_b mu d_a f) / 2 + O(h), so the pair sum is div(mu (grad v + grad v^T)) +
grad(mu div v): the stress plus a bulk viscosity that vanishes where div v = 0 (the
pairwise full-strain form of particle methods).  Each pair's coefficient matrix
mu_ij (l_ij I + 2 S_ij) is close to positive semidefinite, like mu_ij w_ij
(I + 2 e e^T) / d^2 with e = d / |d| (over the interior pairs of a regular lattice,
h = 3 dx, its smallest eigenvalue is at least -0.3 % of its largest; with a 0.2 dx
jitter, -19 %): no pair anti-diffuses much.  The measured consequence: it is stable
with the sharp pair viscosity, where every explicit form of T tried drifted or blew
up (docs/validation.md, two-layer channel).  The form 2 (mu_ij - mu_i) S_ij,
which drops the bulk part and vanishes where mu is uniform, does not do: with a sharp
jump mu_ij - mu_i is large and negative on the high-viscosity side, an
anti-diffusion (measured: the channel at ratio 100, 16 across, blew up in 159 steps).  Wall rows
are as above, per component (row k n + i).  Where the viscosity is uniform the
transpose term is zero and the two component systems are solved.

The PDE row weight ``Numerics.viscous_pde_weight`` of the FPM form has no counterpart:
the rows here are the equation itself, and mu = 0 gives v~ = v^n + F exactly.

*Why.*  The FPM form discretises mu lap v + grad mu . grad v with the smoothed mu and
its least-squares gradient over a radius h of a field that jumps by the viscosity
ratio within about two particle rows.  Where mu has already reached the low value,
grad mu is still large, grad mu . grad v dominates mu lap v, and the discrete shear
stress mu dv/dn is not continuous across the band: in the two-layer channel of
docs/validation.md at viscosity ratio 100 the low-viscosity fluid's u dips just above
the band and the profile is 20 % off at 64 particles across, converging at order 0.5.
In flux form each pair exchanges momentum through mu_ij (l_ij (v_j - v_i) is a
pairwise flux, as in finite volumes with face viscosities), so the stress that leaves
the high-viscosity side arrives on the other: measured, the channel's lower layer is
then on the exact profile, the dip is gone, and the error at ratio 100, 64 across
falls from 23.6 % to 10.1 % (ratio 10: 0.59 % to 0.14 %).  The harmonic mean is the
face viscosity of layered media (the conductances of two half-gaps in series); with
the arithmetic mean a pair that straddles the jump carries the high viscosity, which
over-couples the low-viscosity side (measured 13.8 % at ratio 100, equal at ratio 10;
docs/validation.md).  What is left is the smoothing of mu itself (the Shepard average,
high well into the low-viscosity side), not the operator.  mu_ij from the particles'
own phase viscosities (a sharp jump) drifts with the explicit T (not steady at ratio
100); with the implicit T it is steady and converges at second order (0.46 % at
ratio 100, 64 across; docs/validation.md).

The system is nonsymmetric (l_ij != l_ji on scattered points), with the diagonal
1 + (dt/rho_i) sum_j mu_ij l_ij >= 1 at fluid rows and 1 at wall rows; it is solved by
the Jacobi-preconditioned BiCGSTAB of :mod:`fpm_taichi.engine.krylov` from v^n, as a
:class:`~fpm_taichi.engine.krylov.SlotMatrix` (fluid rows, once for both components:
a_ij = -(dt/rho_i) mu_ij l_ij; wall rows, per component: d_i = 1 and, on a free-slip
tangential component, a_ij = -w_ij / sum_j w_ij over the fluid neighbours).
"""

import taichi as ti

from ..engine.clouds import FREE
from ..engine.field_pool import allocate
from ..engine.krylov import KrylovSolver, SlotMatrix, SolveInfo
from ..engine.neighbors import SlotTable, neighbour, slot
from ..engine.operators import DerivativeOperators
from .interface import fluid_average_row
from .scene import PAIR_VISCOSITIES, TRANSPOSE_FORMS

HARMONIC, ARITHMETIC = 0, 1
MEANS = {"harmonic": HARMONIC, "arithmetic": ARITHMETIC}



@ti.func
def pair_viscosity(mu: ti.template(), i, j, mean: ti.template()):
    """mu_ij: the harmonic mean 2 mu_i mu_j / (mu_i + mu_j) (0 where both are 0), or
    the arithmetic mean (mu_i + mu_j) / 2."""
    value = 0.5 * (mu[i] + mu[j])
    if ti.static(mean == HARMONIC):
        total = mu[i] + mu[j]
        value = 0.0
        if total > 0.0:
            value = 2.0 * mu[i] * mu[j] / total
    return value


@ti.kernel
def _fluid_rows(n: ti.i32, n_walls: ti.i32, table: ti.template(), coef: ti.template(),
                mu: ti.template(), rho: ti.template(), dt: float, mean: ti.template(),
                diag: ti.template(), off: ti.template()):
    """The fluid rows (module doc), the same for both components."""
    for i in range(n_walls, n):
        d = 1.0
        scale = dt / rho[i]
        for k in range(table.count[i]):
            s = slot(table, i, k)
            w = scale * pair_viscosity(mu, i, table.index[s], mean) * coef[s][2]
            off[s] = -w
            d += w
        diag[i] = d


@ti.kernel
def _wall_rows(n_walls: ti.i32, nb: ti.template(), fixed: ti.template(),
               component: ti.template(), h: float, alpha: float, period_x: float,
               diag: ti.template(), off: ti.template()):
    """The wall rows of one component (module doc)."""
    for i in range(n_walls):
        fluid_average_row(nb, i, h, alpha, period_x, fixed[i][component] == FREE, off,
                          slot(nb, i, 0))
        diag[i] = 1.0


@ti.kernel
def _flux_of_transpose(n: ti.i32, mu: ti.template(), grad_vx: ti.template(),
                       grad_vy: ti.template(), component: ti.template(),
                       w: ti.template()):
    """w = mu (d_k v_x, d_k v_y), k = component."""
    for i in range(n):
        w[i] = mu[i] * ti.Vector([grad_vx[i][component], grad_vy[i][component]])


@ti.kernel
def _rhs(n: ti.i32, n_walls: ti.i32, dt: float, v_comp: ti.template(),
         force: ti.template(), rho: ti.template(), transpose: ti.template(),
         use_transpose: ti.i32, fixed: ti.template(), component: ti.template(),
         offset: ti.i32, rhs: ti.template(), guess: ti.template()):
    """The right-hand side of one component, at rows offset + i (offset 0, or n for the
    second component of the coupled system), and the initial guess v^n."""
    for i in range(n):
        guess[offset + i] = v_comp[i]
        if i < n_walls:
            value = v_comp[i]
            if fixed[i][component] == FREE:
                value = 0.0
            rhs[offset + i] = value
        else:
            value = v_comp[i] + force[i][component]
            if use_transpose:
                value += dt / rho[i] * transpose[i]
            rhs[offset + i] = value


@ti.kernel
def _phase_viscosity(n: ti.i32, phase: ti.template(), viscosity: ti.template(),
                     mu: ti.template(), out: ti.template()):
    """out_i = the viscosity of particle i's own phase (the smoothed mu_i on walls)."""
    for i in range(n):
        value = mu[i]
        if phase[i] >= 0:
            value = viscosity[phase[i]]
        out[i] = value


@ti.kernel
def _coupled_rows(n: ti.i32, n_walls: ti.i32, nb: ti.template(), coef: ti.template(),
                  second: ti.template(), mu: ti.template(), rho: ti.template(), dt: float,
                  mean: ti.template(), fixed: ti.template(), h: float, alpha: float,
                  period_x: float, block: ti.i32, rows: ti.template()):
    """The rows of the coupled system (module doc) into the MatrixFields ``rows``: row
    r = k n + i holds component k of particle i; slots m < c_i: v_k at neighbour m,
    c_i + m: the other component there, 2 c_i: the other component of i itself.  Row r
    starts at k block + 2 start_i + i (the layout of a two-component SlotTable)."""
    for r in range(2 * n):
        i = r % n
        k = r // n
        other = (1 - k) * n
        c = nb.count[i]
        first = k * block + 2 * nb.start[i] + i
        rows.count[r] = 2 * c + 1
        rows.start[r] = first
        for m in range(c):
            j = neighbour(nb, i, m)
            rows.index[first + m] = j + k * n
            rows.index[first + c + m] = j + other
            rows.off[first + c + m] = 0.0
        rows.index[first + 2 * c] = i + other
        rows.off[first + 2 * c] = 0.0
        if i < n_walls:
            fluid_average_row(nb, i, h, alpha, period_x, fixed[i][k] == FREE, rows.off,
                              first)
            rows.diag[r] = 1.0
        else:
            scale = dt / rho[i]
            d = 1.0
            own_other = 0.0
            for m in range(c):
                s = slot(nb, i, m)
                mu_ij = pair_viscosity(mu, i, nb.index[s], mean)
                s2 = second[s]
                same = scale * (mu_ij * coef[s][2]
                                + (2.0 * mu_ij) * (s2[0] * (1 - k) + s2[2] * k))
                cross = scale * (2.0 * mu_ij) * s2[1]
                rows.off[first + m] = -same
                rows.off[first + c + m] = -cross
                d += same
                own_other += cross
            rows.diag[r] = d
            rows.off[first + 2 * c] = own_other


@ti.kernel
def _unstack(n: ti.i32, z: ti.template(), a: ti.template(), b: ti.template()):
    for i in range(n):
        a[i] = z[i]
        b[i] = z[n + i]


class FluxViscous:
    """The flux-form viscous solve (module doc) on a neighbour list.

    Per step: :meth:`build` after the neighbour rebuild (a no-op when ``ops``, a
    difference-fit :class:`DerivativeOperators` built by its owner, is shared), then
    :meth:`solve` with the velocity components; the solution is in ``psi[0]``,
    ``psi[1]``.  ``fixed`` holds, per wall particle, which components are Dirichlet
    (1) and which free-slip tangential (0).  ``mean`` is "harmonic" (the default) or
    "arithmetic" (for comparison; module doc); ``transpose`` is "explicit" or
    "implicit" and ``pair_viscosity`` "smoothed" or "phase" (module doc).
    """

    def __init__(self, neighbors, alpha: float, n_walls: int, fixed,
                 ops: DerivativeOperators | None = None, mean: str = "harmonic",
                 transpose: str = "explicit", pair_viscosity: str = "smoothed"):
        for name, value, allowed in (("mean", mean, MEANS), ("transpose", transpose,
                                     TRANSPOSE_FORMS),
                                     ("pair_viscosity", pair_viscosity, PAIR_VISCOSITIES)):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}; "
                                 f"got {value!r}")
        self.implicit = transpose == "implicit"
        if ops is not None and (ops.fit != "difference" or self.implicit and not ops.hessian):
            raise ValueError("FluxViscous needs difference-fit stencils (with hessian=True "
                             "for the implicit transpose term)")
        cap = neighbors.capacity
        self.mean = MEANS[mean]
        self._owns_ops = ops is None
        self.ops = ops or DerivativeOperators(neighbors, alpha, fit="difference",
                                              hessian=self.implicit)
        self.n_walls = int(n_walls)
        self.fixed = fixed
        self.psi = [allocate(float, cap) for _ in range(2)]
        self.phase_mu = allocate(float, cap) if pair_viscosity == "phase" else None
        self.rhs = allocate(float, cap)
        self.transpose = allocate(float, cap)
        self.flux = allocate(ti.types.vector(2, float), cap)
        self.grad = [allocate(ti.types.vector(2, float), cap) for _ in range(2)]
        self.krylov = KrylovSolver(cap)
        self.diag = allocate(float, cap)
        self.off = SlotTable(neighbors, float)
        if self.implicit:
            self.coupled = allocate(float, 2 * cap)
            self.coupled_rhs = allocate(float, 2 * cap)
            self.coupled_diag = allocate(float, 2 * cap)
            self.coupled_count = allocate(ti.i32, 2 * cap)
            self.coupled_start = allocate(ti.i32, 2 * cap)
            self.coupled_index = SlotTable(neighbors, ti.i32, components=2)
            self.coupled_off = SlotTable(neighbors, float, components=2)
            self.coupled_krylov = KrylovSolver(2 * cap)

    def build(self, x):
        """Difference-fit stencils at the current positions (unless shared)."""
        if self._owns_ops:
            self.ops.build(x)

    def solve(self, dt: float, rho, mu, x, kind, vx, vy, force, use_transpose: bool,
              rtol: float, phase=None, viscosity=None) -> dict:
        """Solve both components from v^n = (vx, vy) with the body force ``force``
        (vec2 field, dt g_b) and the smoothed rho, mu (with ``pair_viscosity="phase"``
        also the particles' ``phase`` and the phases' ``viscosity``); returns
        {"viscous_x": SolveInfo, "viscous_y": SolveInfo}, or {"viscous": SolveInfo}
        for the coupled system of the implicit transpose term."""
        n = self.ops.stencil_args()[0]
        if self.phase_mu is not None:
            _phase_viscosity(n, phase, viscosity, mu, self.phase_mu)
            mu = self.phase_mu
        if self.implicit and use_transpose:
            return self._solve_coupled(float(dt), rho, mu, x, kind, vx, vy, force, rtol)
        return self._solve_components(float(dt), rho, mu, x, kind, vx, vy, force,
                                      use_transpose, rtol)

    def _solve_components(self, dt, rho, mu, x, kind, vx, vy, force, use_transpose, rtol):
        """Two systems of n unknowns, with the explicit transpose term T."""
        n, table, coef = self.ops.stencil_args()
        nl = self.ops.neighbors
        if use_transpose:
            for comp, grad in zip((vx, vy), self.grad):
                self.ops.gradient(comp, grad)
        _fluid_rows(n, self.n_walls, table, coef, mu, rho, dt, self.mean, self.diag,
                    self.off.field())
        infos = {}
        for k, (comp, psi) in enumerate(zip((vx, vy), self.psi)):
            if use_transpose:
                _flux_of_transpose(n, mu, self.grad[0], self.grad[1], k, self.flux)
                self.ops.divergence(self.flux, self.transpose)
            _rhs(n, self.n_walls, dt, comp, force, rho, self.transpose,
                 int(use_transpose), self.fixed, k, 0, self.rhs, psi)
            _wall_rows(self.n_walls, nl.neighborhood(x, kind), self.fixed, k, nl.h,
                       self.ops.alpha, nl.box.period, self.diag, self.off.field())
            matrix = SlotMatrix(n, self.diag, self.off.field(), *table)
            info: SolveInfo = self.krylov.solve(matrix, self.rhs, psi, rtol=rtol)
            infos["viscous_" + "xy"[k]] = info
        return infos

    def coupled_matrix(self, dt: float, rho, mu, x, kind) -> SlotMatrix:
        """The matrix of the coupled system (module doc) for the current stencils, with
        the pair viscosities from ``mu`` as given."""
        n, _, coef = self.ops.stencil_args()
        nl = self.ops.neighbors
        matrix = SlotMatrix(2 * n, self.coupled_diag, self.coupled_off.field(),
                            self.coupled_index.field(), self.coupled_count,
                            self.coupled_start)
        _coupled_rows(n, self.n_walls, nl.neighborhood(x, kind), coef,
                      self.ops.hessian_table(), mu, rho, float(dt), self.mean, self.fixed,
                      nl.h, self.ops.alpha, nl.box.period, self.coupled_off.block,
                      matrix.fields)
        return matrix

    def _solve_coupled(self, dt, rho, mu, x, kind, vx, vy, force, rtol):
        """One system of 2 n unknowns, the transpose term implicit (module doc)."""
        n = self.ops.stencil_args()[0]
        matrix = self.coupled_matrix(dt, rho, mu, x, kind)
        for k, comp in enumerate((vx, vy)):
            _rhs(n, self.n_walls, dt, comp, force, rho, self.transpose, 0, self.fixed, k,
                 k * n, self.coupled_rhs, self.coupled)
        info: SolveInfo = self.coupled_krylov.solve(matrix, self.coupled_rhs, self.coupled,
                                                    rtol=rtol)
        _unstack(n, self.coupled, self.psi[0], self.psi[1])
        return {"viscous": info}
