"""The pressure projection in flux form, for any density ratio (docs/method.md section 8.12)
(``Numerics.pressure_form = "flux"``, and what ``"auto"``, the default, picks from a
density ratio of 100 up; the FPM form is :mod:`fpm_taichi.engine.elliptic`).

With g_ij and l_ij the gradient and Laplacian stencils of the difference fit
(:class:`~fpm_taichi.engine.operators.DerivativeOperators` with ``fit="difference"``) and the
pair coefficient k_ij = 2 / (rho_i + rho_j) (the harmonic mean of 1/rho),

    G_k(f)_i = sum_j k_ij g_ij (f_j - f_i)   ~ (1/rho) grad f,
    L_k(f)_i = sum_j k_ij l_ij (f_j - f_i)   ~ div((1/rho) grad f).

Both are consistent because the stencils reproduce quadratics: with k_ij = (k_i + k_j)/2
+ O(d^2), sum_j l_ij k_ij (f_j - f_i) = k_i lap f + (1/2) sum_j l_ij (k_j - k_i)(f_j - f_i)
= k_i lap f + grad k . grad f + O(h).  The pressure q and the velocity then satisfy

    L_k(q)_i = (div v*)_i / dt + s_i L_k(c~)_i            at fluid particles,
    q_i - <q>_i = -rho_i (g_b . n_i) <n_i . (x - x_i)>_i   at wall particles,
    v^{n+1}_i = v*_i - dt G_k(q)_i + dt s_i G_k(c~)_i,

with div the difference-fit divergence, s the interface-force strength and g_b the
body-force gravity (:mod:`fpm_taichi.flow.projection`).  Where s is constant, q = q' + s c~
solves the system exactly and the interface force cancels in the correction (the
balanced force, as for the FPM form).

The source s_i L_k(c~)_i is the divergence of the interface acceleration s G_k(c~)
with s frozen at particle i, as in the FPM form.  (Adding the rest of that
divergence, sum_j (s_j - s_i) d_ij . G_k(c~)_j with d_ij the divergence stencil, took
the area change of the rising bubble of docs/validation.md at dx = 1/40 from 8.0 % to
8.7 %: it is left out; ``Numerics.strength_gradient`` adds grad s . G_k(c~) with the
least-squares grad s, an option measured in docs/validation.md, "Where the force
acts".)

<a>_i is the Shepard average over the fluid neighbours of wall particle i
(:func:`fpm_taichi.flow.interface.fluid_average`): the wall row is the Neumann condition
dq/dn = rho g_b . n for a q linear along the normal, exact where the fluid neighbours
sit symmetrically along the wall.  A row from the one-sided quadratic fit,
n . G_k(q) = g_b . n, has weights of both signs, and their sum (the diagonal) came out
negative at a free-slip wall during a rising-bubble run; this closure always has the
diagonal 1.

*Why.*  The FPM form solves lap p - (grad rho / rho) . grad p = (rho / dt) div v* and
corrects with (1/rho_i) times the least-squares gradient of p.  Across a density jump
of 1000 smoothed over a band about h wide, grad rho / rho is of order 1000 / h at the
light edge of the band, p has a kink there (grad p / rho is what is continuous), and the
smooth quadratic fit of p over a stencil that straddles the kink gives light particles
the heavy side's pressure gradient, divided by their own small density.  The discrete
projection then adds energy: applied six times to a random velocity field it grows
the kinetic energy 1.8-fold at density ratio 1000 and 122-fold at 1/1000, and reduces
it at ratios from 1/100 to 100 (``tests/test_flux_pressure.py``), so every flow with
such a ratio blows up within tens of steps.  In flux form each pair exchanges pressure through k_ij: a light
particle feels a heavy neighbour's pressure with weight 2 / (rho_l + rho_h) ~ 2 / rho_h,
as in finite volumes with harmonic face densities, and the interface force acts
through the same pairs, so it lands mostly on the heavy side.

The system is nonsymmetric with diagonal sum_j k_ij l_ij at fluid rows (from about
1 / (rho_h h^2) to 1 / (rho_l h^2)), so the Jacobi preconditioner matters here.  It is
pure Neumann: the constant null space is handled as in :mod:`fpm_taichi.engine.elliptic`
(a rank-one term d_mean/n 1 1^T, here scaled by the mean diagonal, then zero mean).
The rows are assembled once per step into a :class:`~fpm_taichi.engine.krylov.SlotMatrix`
(fluid rows: a_ij = -k_ij l_ij, d_i = sum_j k_ij l_ij; wall rows: d_i = 1,
a_ij = -w_ij / sum_j w_ij over the fluid neighbours).
"""

import taichi as ti

from ..engine.domain import NO_WALLS, displacement
from ..engine.field_pool import allocate
from ..engine.krylov import KrylovSolver, SlotMatrix, SolveInfo
from ..engine.lsq import IllConditionedStencil, shepard_weight
from ..engine.neighbors import SlotTable, slot
from ..engine.operators import DerivativeOperators
from ..engine.state import FLUID
from ..engine.vectors import Reducer, add_scalar_slot
from .interface import fluid_average_row


@ti.func
def pair_coefficient(rho: ti.template(), i, j):
    """k_ij = 2 / (rho_i + rho_j)."""
    return 2.0 / (rho[i] + rho[j])


@ti.kernel
def _gradient_k(f: ti.template(), n: ti.i32, table: ti.template(), coef: ti.template(),
                kind: ti.template(), rho: ti.template(), out: ti.template()):
    """out_i = G_k(f)_i at fluid particles, zero at walls."""
    for i in range(n):
        g = ti.Vector([0.0, 0.0])
        if kind[i] == FLUID:
            for k in range(table.count[i]):
                s = slot(table, i, k)
                j = table.index[s]
                g += pair_coefficient(rho, i, j) * (f[j] - f[i]) \
                    * ti.Vector([coef[s][0], coef[s][1]])
        out[i] = g


@ti.kernel
def _assemble_rows(n: ti.i32, n_walls: ti.i32, nb: ti.template(), coef: ti.template(),
                   rho: ti.template(), h: float, alpha: float, period_x: float,
                   diag: ti.template(), off: ti.template(), first_bad: ti.template()):
    """The rows of the module doc; the lowest fluid row whose diagonal is not positive
    goes to first_bad."""
    for i in range(n):
        d = 0.0
        if i < n_walls:
            d = 1.0
            fluid_average_row(nb, i, h, alpha, period_x, True, off, slot(nb, i, 0))
        else:
            for k in range(nb.count[i]):
                s = slot(nb, i, k)
                w = -pair_coefficient(rho, i, nb.index[s]) * coef[s][2]
                off[s] = w
                d -= w
            if not d > 0.0:
                ti.atomic_min(first_bad[None], i)
        diag[i] = d


@ti.kernel
def _wall_offset(n_walls: ti.i32, nb: ti.template(), normal: ti.template(), h: float,
                 alpha: float, period_x: float, out: ti.template()):
    """<n_i . (x - x_i)>_i at wall particles (negative: the fluid is inside), the
    Shepard average over the fluid neighbours."""
    for i in range(n_walls):
        sw = 0.0
        s = 0.0
        for k in range(nb.count[i]):
            j, w, ok = shepard_weight(nb, i, k, nb.x[i], 0, NO_WALLS, h, alpha, period_x,
                                      False)
            if ok:
                sw += w
                s += w * normal[i].dot(displacement(nb.x[i], nb.x[j], period_x))
        value = 0.0
        if sw > 0.0:
            value = s / sw
        out[i] = value


@ti.kernel
def _rhs(n: ti.i32, n_walls: ti.i32, dt: float, div_vstar: ti.template(),
         coef_s: ti.template(), lap_c: ti.template(), use_source: ti.i32, gx: float,
         gy: float, normal: ti.template(), rho: ti.template(), offset: ti.template(),
         rhs: ti.template()):
    """-(div v*_i / dt + s_i L_k(c~)_i) at fluid rows,
    -rho_i (g_b . n_i) <n_i . (x - x_i)> at wall rows."""
    for i in range(n):
        if i < n_walls:
            rhs[i] = -rho[i] * (gx * normal[i][0] + gy * normal[i][1]) * offset[i]
        else:
            value = div_vstar[i] / dt
            if use_source:
                value += coef_s[i] * lap_c[i]
            rhs[i] = -value


@ti.kernel
def _laplacian_k(f: ti.template(), n: ti.i32, table: ti.template(), coef: ti.template(),
                 rho: ti.template(), out: ti.template()):
    """out_i = L_k(f)_i."""
    for i in range(n):
        value = 0.0
        for k in range(table.count[i]):
            s = slot(table, i, k)
            j = table.index[s]
            value += pair_coefficient(rho, i, j) * coef[s][2] * (f[j] - f[i])
        out[i] = value


@ti.kernel
def _correct(n: ti.i32, n_walls: ti.i32, dt: float, vstar: ti.template(),
             grad_q: ti.template(), grad_c: ti.template(), coef_s: ti.template(),
             use_force: ti.i32, v: ti.template()):
    """v = v* - dt G_k(q) + dt s G_k(c~) at fluid particles."""
    for i in range(n_walls, n):
        u = vstar[i] - dt * grad_q[i]
        if use_force:
            u += dt * coef_s[i] * grad_c[i]
        v[i] = u


class FluxPressure:
    """Flux-form pressure solve and correction (module doc) on a neighbour list.

    Per step: :meth:`build` (after the neighbour rebuild), :meth:`assemble` with the
    densities and wall normals, then :meth:`solve` for q into ``psi`` (warm start from
    its values) and :meth:`correct`.
    """

    def __init__(self, neighbors, alpha: float, n_walls: int, hessian: bool = False):
        cap = neighbors.capacity
        self.wall_offset = allocate(float, cap)  # of the walls, as long as the particles'
        # hessian: also the second-derivative stencils, for a flux viscous solve that
        # shares these stencils (:mod:`.flux_viscous`, implicit transpose term)
        self.ops = DerivativeOperators(neighbors, alpha, fit="difference", hessian=hessian)
        self.n_walls = int(n_walls)
        self.psi = allocate(float, cap)
        self.rhs = allocate(float, cap)
        self.diag = allocate(float, cap)
        self.off = SlotTable(neighbors, float)
        self.lap_c = allocate(float, cap)
        self.grad_q = allocate(ti.types.vector(2, float), cap)
        self.grad_c = allocate(ti.types.vector(2, float), cap)
        self.krylov = KrylovSolver(cap)
        self.reducer = Reducer(cap)
        self.scalars = allocate(float, 2)
        self._first_bad = allocate(ti.i32, ())
        self.mean_diagonal = 0.0
        self.rho = self.normal = self.x = self.kind = None

    def build(self, x):
        """Difference-fit stencils at the current positions."""
        self.ops.build(x)

    def assemble(self, rho, x, kind, normal):
        """The rows for densities ``rho``, positions ``x``, kinds and wall normals."""
        self.rho, self.x, self.kind, self.normal = rho, x, kind, normal
        n, _, coef = self.ops.stencil_args()
        nl = self.ops.neighbors
        nb = nl.neighborhood(x, kind)
        none = 2**31 - 1
        self._first_bad[None] = none
        _assemble_rows(n, self.n_walls, nb, coef, rho, nl.h, self.ops.alpha, nl.box.period,
                       self.diag, self.off.field(), self._first_bad)
        _wall_offset(self.n_walls, nb, normal, nl.h, self.ops.alpha, nl.box.period,
                     self.wall_offset)
        bad = self._first_bad[None]
        if bad != none:
            pos = x[bad]
            raise IllConditionedStencil(
                f"flux pressure: row {bad} at ({pos[0]:.6g}, {pos[1]:.6g}) has a "
                f"diagonal {self.diag[bad]:.3g} <= 0: its stencil does not see its own "
                f"value; increase h")
        self.reducer.sum(self.diag, n, self.scalars, 0)
        self.mean_diagonal = self.scalars[0] / n

    def solve(self, div_vstar, dt: float, coef_s, colour, use_source: bool, g_body,
              rtol: float) -> SolveInfo:
        """Solve for q (module doc); ``coef_s`` and ``colour`` give the balanced
        interface source when ``use_source``."""
        n = self.ops.n
        if use_source:
            self.laplacian_k(colour, self.lap_c)
            self.gradient_k(colour, self.kind, self.grad_c)
        _rhs(n, self.n_walls, dt, div_vstar, coef_s, self.lap_c, int(use_source),
             g_body[0], g_body[1], self.normal, self.rho, self.wall_offset, self.rhs)
        _, table, _ = self.ops.stencil_args()
        matrix = SlotMatrix(n, self.diag, self.off.field(), *table, self.mean_diagonal / n)
        info = self.krylov.solve(matrix, self.rhs, self.psi, rtol=rtol)
        self.reducer.sum(self.psi, n, self.scalars, 1)
        add_scalar_slot(self.psi, self.scalars, 1, -1.0 / n, n)
        return info

    def divergence(self, u, out):
        """Difference-fit divergence of a vec2 field."""
        self.ops.divergence(u, out)

    def gradient_k(self, f, kind, out):
        """out = G_k(f) at fluid particles (zero at walls), with the assembled rho."""
        _gradient_k(f, *self.ops.stencil_args(), kind, self.rho, out)

    def laplacian_k(self, f, out):
        """out = L_k(f), with the assembled rho."""
        _laplacian_k(f, *self.ops.stencil_args(), self.rho, out)

    def correct(self, dt: float, vstar, coef_s, use_force: bool, kind, v):
        """v = v* - dt G_k(q) + dt s G_k(c~) at fluid particles (G_k(c~) from
        :meth:`solve`)."""
        self.gradient_k(self.psi, kind, self.grad_q)
        _correct(self.ops.n, self.n_walls, dt, vstar, self.grad_q, self.grad_c, coef_s,
                 int(use_force), v)
