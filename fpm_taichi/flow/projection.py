"""The time step (docs/method.md section 8): Chorin projection, implicit in velocity and
pressure, assembled at set-up from only the stages a scene needs.

From step n to n+1, with F_s the interface force (below) and F = dt g_b the body
force, g_b the part of gravity not absorbed into the pressure (see *Gravity*: zero,
or g_x e_x along a periodic x axis, or all of g with three or more phases):

1. **move**: x^{n+1} = x^n + dt v^n for fluid particles; put back those that left
   the domain; rebuild the neighbour lists; manage particles (:mod:`.management`).
2. **stencils**: least-squares gradient, divergence and Laplacian at the new positions.
3. **interface** (:mod:`.interface`): rho, mu, c~, normal, curvature, the strength s of
   F_s (F_s itself is formed where the correction uses it).
4. **viscous** (implicit, per velocity component k):

       v~_k - (dt/rho) (mu lap v~_k + grad mu . grad v~_k)
           = v^n_k + F_k + (dt/rho) ((grad v^n)^T grad mu)_k,

   an FPM elliptic problem with A = 1, B = -(dt/rho) grad mu, C = -(dt/rho) mu, whose
   PDE row carries the weight ``Numerics.viscous_pde_weight`` (1e6: a near-constraint,
   so that mu = 0 gives v~ = v^n to about 1e-6 instead of a least-squares filter of
   v^n).  v~ is the wall particle's velocity where a component is Dirichlet (no-slip
   walls, zero unless the wall moves; the normal component on every wall) and dv~/dn = 0 for the tangential component on a free-slip wall.
   Then v* = v~.  The body force F is on the right-hand side, so a flow that F drives
   against viscosity settles at the discrete steady solution; added after the solve
   (v* = v~ + F) it would leave the steady state off by dt F (11 % in the channel of
   docs/validation.md at dt = 0.01).  Without a viscous solve v* = v^n + F; at walls always.
   With ``Numerics.viscous_form = "flux"`` the operator is in flux form instead
   (:mod:`.flux_viscous`): v~_i - (dt/rho_i) sum_j mu_ij l_ij (v~_j - v~_i) = v^n_i + F_i
   + (dt/rho_i) div(mu d_k v^n)_i with the harmonic pair viscosity mu_ij on
   difference stencils, so the shear stress is continuous across a viscosity jump;
   with ``Numerics.viscous_transpose = "implicit"`` the transpose part is in the
   operator instead, v~_i - (dt/rho_i) sum_j mu_ij (l_ij I + 2 S_ij)(v~_j - v~_i)
   = v^n_i + F_i (S_ij the stencils of d_a d_b; one system for both components), and
   ``Numerics.pair_viscosity = "phase"`` takes mu_ij from the particles' own phases.
5. **pressure** (A = 0, B = -grad rho / rho, C = 1), *balanced force*:

       lap p - (grad rho / rho) . grad p = (rho / dt) div v*  +  [CSF source],

   with dp/dn = rho F . n / dt on every wall (consistent with v* . n = F . n there, so
   v^{n+1} . n = 0 after the correction).  The interface force F_s = s grad c~ is *not*
   put into v*; its pressure is built into the discrete system instead: the source at
   particle i is s_i [(I - beta) c~]_i, the assembled FPM operator applied to the field
   s_i c~ as particle i sees it.  Where s is constant, p = q + s c~ solves the discrete
   system exactly, so the least-squares gradient of p cancels F_s exactly (measured:
   1e-10 velocities; docs/validation.md).  The problem is pure Neumann: p is fixed to
   zero mean (:mod:`.elliptic`).
   With ``Numerics.move_jacobian`` the constraint is div v^{n+1} = -dt J instead of 0,
   J = det(grad v*) (least-squares gradients of the stencils of the form in use): the
   next move x -> x + dt v has the Jacobian det(I + dt grad v) = 1 + dt div v
   + dt^2 det(grad v) (exact in 2D), so with div v = 0 every step changes areas by
   dt^2 det(grad v) (> 0 where the flow turns: a bubble's inner circulation grows the
   bubble); with the constraint the change is O(dt^3), v* standing in for v^{n+1} in J.  The source's div v* becomes div v* + dt J (both forms).
   With ``Numerics.area_correction`` (the default) the constraint is div v^{n+1} = D_k
   at the fluid particles of phase k, the dilatation that holds each phase's area at
   its initial value (:mod:`.area_control`); the source's div v* becomes div v* - D_k
   (both forms).
   With ``Numerics.pressure_form = "flux"`` steps 5 and 6 use the flux form instead
   (:mod:`.flux_pressure`): L_k(q) = div v* / dt + s L_k(c~) with pair coefficients k_ij = 2 / (rho_i + rho_j), and v^{n+1} = v* - dt G_k(q)
   + dt s G_k(c~); it stays stable at density ratios where the form above gains
   energy (1000 and above).
6. **correct**: v^{n+1} = v* + (dt / rho) (F_s - grad q) at fluid particles, and the
   reported pressure p = q + rho g_r . (x - x_ref), g_r = g - g_b; wall particles get
   their boundary values (the wall's own velocity for Dirichlet components: zero,
   or ``Scene.wall_velocity`` along a moving no-slip wall, :func:`wall_speeds`; the
   Shepard average of the fluid neighbours for a free-slip tangential component).
   With ``Numerics.pressure_passes`` P > 1, steps 5 and 6 run P - 1 more times on
   the corrected velocity: with u = v^{n+1} of the pass before (and its wall values),
   (lap - (grad rho / rho) . grad) dq = (rho / dt) (div u - D_k) with
   dq/dn = 0 on the walls (flux form: L_k(dq) = (div u - D_k) / dt), then
   v^{n+1} = u - (dt / rho) grad dq and q += dq; no force acts in them.  The FPM form
   does not project exactly (its corrected velocity keeps a divergence of about 0.2
   max|v| / h in the band), so its velocity comes closer to the constraint with
   each pass (:meth:`Stepper._further_passes`).

*Interface force.*  s = sigma kappa^ - [rho] Phi^ ([rho] = rho_1 - rho_0).  *Gravity*
(one or two phases) is written in reduced form: with Phi = g . (x - x_ref) and
rho = rho_0 + [rho] c~,

    rho g = grad(rho Phi) - [rho] Phi grad c~,

and the gradient is absorbed into the pressure, p = q + rho Phi.  What remains is an
interface force, with the potential taken at the nearest interface point and
averaged across the band (Phi^, :func:`fpm_taichi.flow.interface.potential`), so a flat
interface at rest is balanced like a drop of constant curvature, and a single fluid at
rest stays at rest with the hydrostatic pressure.
Along a periodic x axis Phi = g_x (x - x_ref) is not periodic, so the component g_x
cannot be absorbed: it is a body force, g_b = g_x e_x (F = dt g_x e_x in v*: the
force per unit volume rho g_x drives a channel along its axis), and only g_r = g_y e_y
is reduced.  With three or more phases all of gravity is a body force in v*
(g_b = g, not balanced).  :func:`gravity_parts` makes the split.

*Where the force acts in the band* (``Numerics.force_weight``).  Everywhere above,
c~ in the interface force and its source can be replaced by a colour H(c~) with
H(0) = 0 and H(1) = 1: F_s = s grad H, source s_i [(I - beta) H]_i (flux form:
s L_k(H), s G_k(H)), and p = q + s H where s is constant, so the balance is as exact.
"volume" (the default) is H = c~: the same force per unit volume across the band, an
acceleration s grad c~ / rho that is rho_heavy / rho_light times larger on the band's
light side.  "density" is H' = rho(c~) / rho_bar, rho_bar = (rho_0 + rho_1) / 2
(Brackbill et al.'s density scaling; :func:`fpm_taichi.flow.interface.density_weighted_colour`):
the same acceleration s grad c~ / rho_bar on both sides.  With
``Numerics.strength_gradient`` div v* in the source gains (dt / rho) grad s . grad H
(flux form: dt grad s . G_k(H)): the rest of the divergence of the interface
acceleration, div(s grad H / rho) = (s L H + grad s . grad H) / rho, where s varies;
with the frozen s alone the corrected velocity keeps the divergence
(dt / rho) grad s . grad H (docs/method.md section 7.6).

Skipped when the scene does not need them (decided once, in :class:`Features`): the
whole interface stage when one phase has the same density and viscosity everywhere;
normal, curvature and CSF when sigma = 0; the grad rho term when the densities are
equal; the viscous solve when every viscosity is zero; the grad mu terms when the
viscosities are equal.  ``all_stages=True`` runs the general path with the
coefficients as they are (zero where a feature is off), for testing that skipping
changes nothing.
"""


import time
from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..engine import runtime, vectors
from ..engine.clouds import BOTTOM, FIXED, FREE, LEFT, RIGHT, TOP
from ..engine.domain import wall_lines
from ..engine.elliptic import DIRICHLET, INTERIOR, NEUMANN, EllipticSolver
from ..engine.field_pool import allocate, owned_by
from ..engine.krylov import solve_together
from ..engine.multigrid import ProxyMultigrid
from ..engine.neighbors import NeighborList, SlotTable
from ..engine.operators import DerivativeOperators
from ..engine.renumbering import Renumbering, gather
from ..engine.runtime import epsilon
from ..engine.state import FLUID, ParticleState, numpy_dtype, rounded_capacity
from ..io.output import MEASURE_EVERY
from . import interface, particle_order
from .area_control import AreaControl, subtract_dilatation
from .diagnostics import Diagnostics
from .float32_limits import check_float32
from .flux_pressure import FluxPressure
from .flux_viscous import FluxViscous
from .management import ParticleManager, keep_inside, move_fluid
from .scene import (POTENTIAL_WEIGHTS, SIDE_BITS, InitialParticles, Scene,
                    pressure_form, pressure_preconditioner, wall_components)
from .timestep import TimeStepLimits


def gravity_parts(scene: Scene) -> tuple[tuple, tuple]:
    """(g_r, g_b): the scene's gravity split into the part absorbed into the pressure
    and the body force (module doc, *Gravity*); g_r + g_b = g."""
    gx, gy = (float(g) for g in scene.gravity)
    if len(scene.phases) > 2:
        return (0.0, 0.0), (gx, gy)
    if scene.box.periodic_x:
        return (0.0, gy), (gx, 0.0)
    return (gx, gy), (0.0, 0.0)


@dataclass(frozen=True)
class Features:
    """Which stages a scene needs (all True for the general path)."""

    interface: bool  # smoothed rho, mu, c~ (two phases that differ)
    surface_tension: bool  # normal, curvature, CSF
    variable_density: bool  # the grad rho term of the pressure equation
    viscous: bool  # the implicit viscous solve
    variable_viscosity: bool  # the grad mu terms
    reduced_gravity: bool  # gravity g_r absorbed into the pressure (one or two phases)
    buoyancy: bool  # ... and its remainder as an interface force (two densities)
    body_gravity: bool  # gravity g_b as a body force in v* (three or more phases, or
    # its x component along a periodic x axis; see gravity_parts)
    management: bool
    area_correction: bool  # Numerics.area_correction with two or more phases

    @classmethod
    def of(cls, scene: Scene, all_stages: bool = False) -> "Features":
        reduced, body = gravity_parts(scene)
        gravity = any(g != 0 for g in reduced)
        nph = len(scene.phases)
        manage = scene.numerics.manage_every > 0
        areas = scene.numerics.area_correction and nph >= 2
        if all_stages:
            return cls(True, True, True, True, True, nph <= 2, nph == 2, True, manage,
                       areas)
        rho, mu = scene.densities, scene.viscosities
        variable_density = bool(np.ptp(rho) > 0)
        variable_viscosity = bool(np.ptp(mu) > 0)
        tension = scene.sigma > 0
        return cls(interface=variable_density or variable_viscosity or tension,
                   surface_tension=tension, variable_density=variable_density,
                   viscous=bool(mu.max() > 0), variable_viscosity=variable_viscosity,
                   reduced_gravity=gravity,
                   buoyancy=gravity and nph == 2 and variable_density,
                   body_gravity=any(g != 0 for g in body), management=manage,
                   area_correction=areas)

    @property
    def interface_force(self) -> bool:
        return self.surface_tension or self.buoyancy

    def stage_names(self) -> list[str]:
        names = ["move", "neighbours"]
        names += ["management"] if self.management else []
        names += ["stencils"]
        names += ["interface"] if self.interface else ["properties"]
        names += ["interface_force"] if self.interface_force else []
        names += ["body_force"]
        names += ["viscous"] if self.viscous else []
        names += ["pressure", "correct"]
        return names


# ------------------------------------------------------------------------ kernels
@ti.kernel
def _uniform_properties(n: ti.i32, kind: ti.template(), phase: ti.template(),
                        density: ti.template(), viscosity: ti.template(),
                        rho: ti.template(), mu: ti.template()):
    for i in range(n):
        k = 0
        if kind[i] == FLUID:
            k = phase[i]
        rho[i] = density[k]
        mu[i] = viscosity[k]


@ti.kernel
def _wall_velocity(nb: ti.template(), v: ti.template(), n_walls: ti.i32,
                   fixed: ti.template(), wall_speed: ti.template(), h: float,
                   alpha: float, period_x: float):
    """Boundary values of the wall particles' velocity (see module doc, step 6): the
    wall's own velocity (``wall_speed``, zero at rest) on the fixed components."""
    for i in range(n_walls):
        avg = interface.fluid_average(nb, i, v, h, alpha, period_x)
        out = wall_speed[i]
        for c in ti.static(range(2)):
            if fixed[i][c] == FREE:
                out[c] = avg[c]
        v[i] = out


@ti.kernel
def _body_force(n: ti.i32, n_walls: ti.i32, dt: float, gx: float, gy: float,
                fixed: ti.template(), wall_normal_axis: ti.template(),
                force: ti.template()):
    """F = dt g at fluid particles; at walls dt g on the wall-normal and free
    components, zero on no-slip tangential ones."""
    for i in range(n):
        g = ti.Vector([gx, gy])
        f = dt * g
        if i < n_walls:
            for c in ti.static(range(2)):
                if fixed[i][c] == FIXED and wall_normal_axis[i][c] == 0:
                    f[c] = 0.0
        force[i] = f


@ti.kernel
def _split(v: ti.template(), n: ti.i32, vx: ti.template(), vy: ti.template()):
    for i in range(n):
        vx[i] = v[i][0]
        vy[i] = v[i][1]


@ti.kernel
def _viscous_problem(n: ti.i32, n_walls: ti.i32, dt: float, rho: ti.template(),
                     mu: ti.template(), grad_mu: ti.template(), v_comp: ti.template(),
                     force: ti.template(),
                     grad_vx: ti.template(), grad_vy: ti.template(),
                     component: ti.template(), fixed: ti.template(), pb: ti.template(),
                     guess: ti.template()):
    """Coefficients and data of the implicit viscous equation for one component, into
    the elliptic Problem ``pb``."""
    for i in range(n):
        s = dt / rho[i]
        pb.A[i] = 1.0
        pb.B[i] = -s * grad_mu[i]
        pb.C[i] = -s * mu[i]
        transpose = grad_mu[i][0] * grad_vx[i][component] \
            + grad_mu[i][1] * grad_vy[i][component]
        pb.f[i] = v_comp[i] + force[i][component] + s * transpose
        guess[i] = v_comp[i]
        pb.bval[i] = 0.0
        pb.bc[i] = INTERIOR
        if i < n_walls:
            pb.bc[i] = DIRICHLET
            pb.bval[i] = v_comp[i]
            if fixed[i][component] == FREE:
                pb.bc[i] = NEUMANN
                pb.bval[i] = 0.0


@ti.kernel
def _add_move_jacobian(n: ti.i32, n_walls: ti.i32, dt: float, grad_ux: ti.template(),
                       grad_uy: ti.template(), div: ti.template()):
    """div_i += dt J_i, J = det(grad v*) = d_x u d_y v - d_y u d_x v, at fluid particles
    (step 5: the constraint that keeps the next move's areas)."""
    for i in range(n_walls, n):
        div[i] += dt * (grad_ux[i][0] * grad_uy[i][1] - grad_ux[i][1] * grad_uy[i][0])


@ti.kernel
def _vstar(n: ti.i32, n_walls: ti.i32, v: ti.template(), force: ti.template(),
           vx: ti.template(), vy: ti.template(), use_viscous: ti.i32,
           vstar: ti.template()):
    """v* = the viscous solution (which holds F) at fluid particles, or v^n + F
    without one; v^n + F at walls."""
    for i in range(n):
        u = v[i] + force[i]
        if use_viscous and i >= n_walls:
            u = ti.Vector([vx[i], vy[i]])
        vstar[i] = u


@ti.kernel
def _pressure_problem(n: ti.i32, n_walls: ti.i32, dt: float, gx: float, gy: float,
                      rho: ti.template(), grad_rho: ti.template(), use_grad_rho: ti.i32,
                      div_vstar: ti.template(), wall_normal: ti.template(),
                      pb: ti.template()):
    """Coefficients and data of the pressure equation, into the elliptic Problem ``pb``."""
    for i in range(n):
        pb.A[i] = 0.0
        b = ti.Vector([0.0, 0.0])
        if use_grad_rho:
            b = -grad_rho[i] / rho[i]
        pb.B[i] = b
        pb.C[i] = 1.0
        pb.f[i] = rho[i] / dt * div_vstar[i]
        pb.bc[i] = INTERIOR
        pb.bval[i] = 0.0
        if i < n_walls:
            pb.bc[i] = NEUMANN
            pb.bval[i] = rho[i] * (gx * wall_normal[i][0] + gy * wall_normal[i][1])


@ti.kernel
def _correct(n: ti.i32, n_walls: ti.i32, dt: float, vstar: ti.template(),
             rho: ti.template(), grad_p: ti.template(), fs: ti.template(),
             use_fs: ti.i32, v: ti.template()):
    """v^{n+1} = v* + (dt/rho)(F - grad q) at fluid particles."""
    for i in range(n_walls, n):
        u = vstar[i] - dt / rho[i] * grad_p[i]
        if use_fs:
            u += dt / rho[i] * fs[i]
        v[i] = u


@ti.kernel
def _hydrostatic_shift(x: ti.template(), n: ti.i32, rho: ti.template(),
                       src: ti.template(), sign: float, gx: float, gy: float,
                       x_ref: float, y_ref: float, dst: ti.template()):
    """dst = src + sign rho g_r . (x - x_ref): with sign 1 the reported pressure
    p = q + rho g_r . (x - x_ref) from the unknown q, with sign -1 q from p."""
    for i in range(n):
        dst[i] = src[i] + sign * (rho[i] * (gx * (x[i][0] - x_ref)
                                            + gy * (x[i][1] - y_ref)))


def wall_speeds(side: np.ndarray, normal_axis: np.ndarray, wall_velocity: dict):
    """(n_walls, 2) velocities of the wall particles: the sum of their sides'
    ``Scene.wall_velocity``, with every component normal to one of their sides zero (a
    corner of a moving lid and a wall at rest does not move)."""
    speed = np.zeros((len(side), 2))
    for name, velocity in wall_velocity.items():
        speed[(side & SIDE_BITS[name]) != 0] += velocity
    speed[normal_axis.astype(bool)] = 0.0
    return speed


# ------------------------------------------------------------------------ stepper
@dataclass
class StepReport:
    """What one step did (the solver part of the diagnostics)."""

    step: int
    t: float
    dt: float
    limit: str  # which time-step limit was active
    solves: dict  # name -> SolveInfo
    inserted: int
    merged: int
    put_back: int
    measured: dict  # Diagnostics.measure() after the step


# SNode trees a Stepper allocates by the end of its second step (12 measured for the
# Laplace drop and the rising bubble, 13 for the bubble in flux form), with a margin for
# the tables that grow later: runtime.check_room
FIELD_TREES = 24
# the multigrid preconditioner's graph joins a wall particle to the particles closer
# than this many dx (its nearest ring; a fluid particle to its nearest in each sector:
# fpm_taichi.engine.multigrid), and its solves check the residual after every
# iteration (each costs two V-cycles)
MULTIGRID_WALL_RING = 1.5
MULTIGRID_CHECK_EVERY = 1
FLAT_FILTER = (3.0, -3.0, 1.0)  # kappa^ = 3 B^n kappa - 3 B^2n kappa + B^3n kappa


class Stepper:
    """Advance a scene's particles in time.

    ``stepper.step()`` advances one adaptive step and returns a :class:`StepReport`;
    ``stepper.state`` holds the particles (wall particles first, then fluid),
    ``stepper.fields`` the derived per-particle fields (rho, mu, colour, kappa, ...).
    ``stage_seconds`` accumulates the wall-clock time of each stage, and
    ``diagnostics_seconds`` that of the step's diagnostics (after the stages).
    ``measure_every`` (default :data:`~fpm_taichi.io.output.MEASURE_EVERY`) sets how
    often a step's diagnostics are a full measurement with areas and centroids (0: only
    when :meth:`step` is asked to or must), and ``measure_after_management`` (default
    False) adds the steps that inserted or merged particles; the others are the quick
    reduction that the time step needs.
    """

    def __init__(self, scene: Scene, particles: InitialParticles | None = None,
                 capacity: int | None = None, all_stages: bool = False):
        # the fields of a Stepper that is gone, where one of the same shapes was built:
        # its kernels are compiled already (fpm_taichi.engine.field_pool)
        with owned_by(self):
            self._build(scene, particles, capacity, all_stages)

    def _build(self, scene, particles, capacity, all_stages):
        runtime.ensure_initialized()
        runtime.check_room(FIELD_TREES, "Stepper")
        self.scene = scene
        num = scene.numerics
        particles = scene.initial_particles() if particles is None else particles
        self.features = Features.of(scene, all_stages)
        self.n_walls = particles.n_walls
        cap = int(capacity or rounded_capacity(max(2 * particles.n, particles.n + 1000)))
        self.capacity = cap
        self.state = ParticleState(cap)
        self.state.set_particles(particles.x, kind=particles.kind,
                                 normal=particles.normal, v=particles.v,
                                 phase=particles.phase)
        box = scene.box
        self.h = scene.h
        self.alpha = num.alpha
        self.period = box.period
        self.neighbors = NeighborList(cap, box, self.h)
        self.pressure_form = pressure_form(scene)
        flux_viscous = self.features.viscous and num.viscous_form == "flux"
        fpm_viscous = self.features.viscous and not flux_viscous
        # the FPM rows (either solve) start from the stencils' moment matrices
        self.ops = DerivativeOperators(self.neighbors, num.alpha,
                                       moments=self.pressure_form == "fpm" or fpm_viscous)
        self.rcond_min = 100.0 * epsilon()

        comp = wall_components(particles.side[: self.n_walls], scene.walls)
        side = particles.side[: self.n_walls]
        self.wall_side = np.array(side)  # the wall-side bits of the wall particles
        normal_axis = np.column_stack([(side & (LEFT | RIGHT)) != 0,
                                       (side & (BOTTOM | TOP)) != 0])
        # one entry per wall particle (they come first), in fields as long as the
        # particles' so that scenes with other numbers of walls share their shapes
        # (and so the kernels that take them: fpm_taichi.engine.field_pool)
        self.fixed = allocate(ti.types.vector(2, ti.i32), cap)
        self.wall_normal_axis = allocate(ti.types.vector(2, ti.i32), cap)
        self.wall_speed = allocate(ti.types.vector(2, float), cap)
        speed = wall_speeds(side, normal_axis, scene.wall_velocity)
        self._wall_speed_max = float(np.linalg.norm(speed, axis=1).max(initial=0.0))
        if self.n_walls:
            for field, rows in ((self.fixed, np.where(comp, FIXED, FREE)),
                                (self.wall_normal_axis, normal_axis),
                                (self.wall_speed, speed)):
                padded = np.zeros(field.shape + (2,), dtype=numpy_dtype(field.dtype))
                padded[: self.n_walls] = rows
                field.from_numpy(padded)
        nph = len(scene.phases)
        self.density = allocate(float, nph)
        self.viscosity = allocate(float, nph)
        self.area_rates = allocate(float, nph)  # D_k of the area correction
        self.density.from_numpy(scene.densities.astype(numpy_dtype(self.density.dtype)))
        self.viscosity.from_numpy(scene.viscosities.astype(numpy_dtype(self.density.dtype)))

        self.fields = f = _Fields(cap)
        self._band = interface.Band(f.has_normal, f.near_band, f.grad_c, f.normal,
                                    f.band_members, f.band_size)
        # interface.BandWeights: the band neighbours' weights and indices
        self._band_slots = SlotTable(self.neighbors, float)
        self._band_index = SlotTable(self.neighbors, ti.i32)
        implicit_transpose = flux_viscous and num.viscous_transpose == "implicit"
        self.flux = FluxPressure(self.neighbors, num.alpha, self.n_walls,
                                 hessian=implicit_transpose) \
            if self.pressure_form == "flux" else None
        self.pressure = None if self.flux else EllipticSolver(self.neighbors, num.alpha)
        self.pressure_preconditioner = pressure_preconditioner(scene, self.n)
        self.pressure_multigrid = self.new_pressure_multigrid() \
            if self.pressure_preconditioner == "multigrid" else None
        if runtime.current().precision == "f32":
            check_float32(num, fpm_viscous)
        self.viscous = [EllipticSolver(self.neighbors, num.alpha,
                                       pde_weight=num.viscous_pde_weight)
                        for _ in range(2)] if fpm_viscous else []
        # one set of difference-fit stencils when both steps are in flux form
        self.flux_viscous = FluxViscous(self.neighbors, num.alpha, self.n_walls,
                                        self.fixed,
                                        ops=self.flux.ops if self.flux else None,
                                        transpose=num.viscous_transpose,
                                        pair_viscosity=num.pair_viscosity) \
            if flux_viscous else None
        # the viscous solution v~ (None without a viscous solve)
        self.viscous_velocity = tuple(self.flux_viscous.psi) if flux_viscous else \
            (self.viscous[0].psi, self.viscous[1].psi) if self.viscous else None
        # the renumberings of particle management and of the sort into cell order,
        # and the field the pressure unknown follows them through
        self.renumbering = Renumbering(cap)
        self._unknown_spare = allocate(float, cap)
        self.manager = ParticleManager(cap, self.neighbors, num, self.h, scene.dx,
                                       len(scene.phases), self.renumbering) \
            if self.features.management else None
        self.limits = TimeStepLimits(scene)
        x0, y0, x1, y1 = scene.domain
        self._x_ref = (0.5 * (x0 + x1), 0.5 * (y0 + y1))
        self._g_reduced, self._g_body = gravity_parts(scene)
        self._drho = float(scene.densities[1] - scene.densities[0]) \
            if len(scene.phases) == 2 else 0.0
        self._rho_0 = float(scene.densities[0])
        # the colour H that carries the interface force, and its gradient: c~ itself,
        # or H(c~) with Numerics.force_weight = "density" (module doc, "Where the
        # force acts in the band")
        self._density_weighted = self.features.interface_force and \
            num.force_weight == "density" and self._drho != 0.0
        self._force_colour = (allocate(float, cap),
                              allocate(ti.types.vector(2, float), cap)) \
            if self._density_weighted else (self.fields.colour, self.fields.grad_c)
        # Numerics.strength_gradient: grad s . grad H in the pressure's source
        self._strength_gradient = self.features.interface_force and \
            num.strength_gradient
        # the wall lines across which the interface fields see the fluid's mirror
        # image (Numerics.mirror_walls); _mirror is set per step by _properties: on
        # only while some particle within 3 h of a wall sees both phases (the mirror
        # kernels are compiled only for scenes where that happens)
        self._walls = ti.math.vec4(*wall_lines(box))
        self._contact = allocate(ti.i32, ())
        self._mirror = (self._walls, 0)
        self._counter = allocate(ti.i32, ())
        self._unknown_from_p = False  # set by particle management (_manage)
        self.t = 0.0
        self.step_index = 0
        self.max_speed = max(float(np.abs(particles.v).max(initial=0.0)),
                             self._wall_speed_max)
        self.stage_seconds = {name: 0.0 for name in self.features.stage_names()}
        self.diagnostics_seconds = 0.0
        self.measure_every = MEASURE_EVERY
        self.measure_after_management = False
        self._stages = self._compose()
        # boundary values and derived fields at t = 0 (for the first frame)
        self.neighbors.build(self.state.x, self.state.n)
        self._wall_velocity()
        self._properties()
        self.diagnostics = Diagnostics(self)
        self.last = self.diagnostics.measure()
        self.initial = dict(self.last)
        self.area_control = AreaControl(self.diagnostics.phase_areas(), self.area_rates) \
            if self.features.area_correction else None

    # ---------------------------------------------------------------- composition
    def _compose(self):
        table = {"move": self._move, "neighbours": self._neighbours,
                 "management": self._manage, "stencils": self._stencils,
                 "interface": self._properties, "properties": self._properties,
                 "interface_force": self._interface_force,
                 "body_force": self._body_force,
                 "viscous": self._viscous_flux if self.flux_viscous else self._viscous,
                 "pressure": self._pressure,
                 "correct": self._correct_flux if self.flux else self._correct}
        return [(name, table[name]) for name in self.features.stage_names()]

    @property
    def n(self) -> int:
        return self.state.n

    def step(self, remaining: float = float("inf"), measure: bool = False) -> StepReport:
        """Advance one step with the adaptive dt (at most ``remaining``).

        The step's diagnostics are a full measurement (areas and centroids) when
        ``measure`` is true, every ``measure_every`` steps, after particle management
        changed the particles where ``measure_after_management``, and on the step that
        ends at ``remaining``; otherwise the quick device reduction
        (:mod:`.diagnostics`), with the volumes followed through particle management."""
        dt, limit = self.limits.dt(self.max_speed, remaining)
        self._dt = dt
        self._solves = {}
        self._inserted = self._merged = self._put_back = 0
        for name, stage in self._stages:
            start = time.perf_counter()
            stage()
            ti.sync()
            self.stage_seconds[name] += time.perf_counter() - start
        self.t += dt
        self.step_index += 1
        managed = self._inserted or self._merged
        full = measure or limit == "end" or (self.measure_after_management and managed) \
            or (self.measure_every and self.step_index % self.measure_every == 0)
        start = time.perf_counter()  # the diagnostics read back to the host: synced
        self.last = self.diagnostics.measure() if full else self.diagnostics.quick()
        self.diagnostics_seconds += time.perf_counter() - start
        self.max_speed = self.last["max_speed"]  # NaN stays NaN: the run stops
        if self._wall_speed_max > self.max_speed:  # a moving wall limits the step too
            self.max_speed = self._wall_speed_max
        return StepReport(self.step_index, self.t, dt, limit, self._solves,
                          self._inserted, self._merged, self._put_back, self.last)

    def interface_fields(self) -> dict:
        """The interface quantities at the current positions, without a step: the
        properties, stencils and interface stages as a step runs them.  NumPy copies,
        for the active particles, of colour (c~), grad_c, normal, has_normal, kappa_raw
        (-div n) and kappa (after the band average), and with buoyancy phi_raw (the
        potential at the nearest interface point) and phi (after its band average);
        needs sigma > 0."""
        if not self.features.surface_tension:
            raise ValueError("interface_fields needs a scene with sigma > 0 (no "
                             "curvature is computed without surface tension)")
        self._properties()
        self._stencils()
        self._interface_force()
        names = ("colour", "grad_c", "normal", "has_normal", "kappa_raw", "kappa")
        names += ("phi_raw", "phi") if self.features.buoyancy else ()
        return {name: getattr(self.fields, name).to_numpy()[:self.n] for name in names}

    def project(self, dt: float):
        """Apply the pressure projection alone to the current velocities, v <- P v,
        with dt, the stencils and the smoothed properties at the current positions:
        no move, force, interface force or viscous step (a test of the projection:
        tests/test_flux_pressure.py).  Returns the pressure solve's SolveInfo."""
        if self.features.interface_force:
            raise ValueError("project() takes a scene without surface tension or "
                             "buoyancy (sigma = 0, no gravity)")
        self._dt = float(dt)
        self._solves = {}
        self._stencils()
        self._properties()
        self.fields.vstar.copy_from(self.state.v)
        if self.flux:
            self._solve_pressure_flux(move_jacobian=False)
            self._correct_flux()
        else:
            self._solve_pressure_fpm(move_jacobian=False)
            self._correct()
        return self._solves["pressure"]

    # ---------------------------------------------------------------- stages
    def _move(self):
        s = self.state
        move_fluid(s.x, s.v, self.n_walls, s.n, self._dt)
        self._put_back = keep_inside(s.x, s.v, self.n_walls, s.n, self.scene.box,
                                     self.scene.dx, self._counter)

    def _neighbours(self):
        self.neighbors.build(self.state.x, self.state.n)
        if particle_order.sort_due(self.scene.numerics, self.n, self.step_index + 1):
            self._sort_particles()
            self.neighbors.build(self.state.x, self.state.n)

    def _sort_particles(self):
        """The fluid particles in the order of the cell list just built, and what the
        next stages carry over with them (:mod:`.particle_order`)."""
        n, order = self.n, self.renumbering
        particle_order.cell_order(self.neighbors.members, n, self.n_walls, order)
        self.state.renumber(order.origin, n)
        gather((self.pressure_unknown,), (self._unknown_spare,), order.origin, n)
        self.diagnostics.follow(order)
        if self.pressure_multigrid:
            self.pressure_multigrid.follow(order)

    def _manage(self):
        if self.step_index % self.scene.numerics.manage_every:
            return
        inserted, merged = self.manager.manage(self.state)
        self._inserted, self._merged = inserted, merged
        if inserted or merged:
            self.neighbors.build(self.state.x, self.state.n)
            if self.pressure_multigrid:
                self.pressure_multigrid.follow(self.renumbering)
            self.diagnostics.follow(self.renumbering)
            # the particles are new: the pressure solve starts from their p, less the
            # hydrostatic part, once rho is known (_pressure); the viscous solves start
            # from v^n anyway
            self._unknown_from_p = True

    @property
    def pressure_unknown(self):
        """The field of q (psi of the pressure solve, either form)."""
        return (self.flux or self.pressure).psi

    def _stencils(self):
        self.ops.build(self.state.x)
        if self.flux:
            self.flux.build(self.state.x)

    def _properties(self):
        """rho, mu (and c~) at the current positions."""
        s, f, nl = self.state, self.fields, self.neighbors
        if self.features.interface:
            args = (nl.neighborhood(s.x, s.kind), s.n,
                    interface.Phases(s.phase, self.density, self.viscosity),
                    interface.Properties(f.colour, f.rho, f.mu), self.h, self.alpha,
                    self.period, self._walls)
            # the weights about each particle are the stencils' fit's where it keeps
            # them for these positions (not at set-up, nor before the stencils)
            kept = self.ops.keeps_current_fit()
            weights = self.ops.kept_fit().weights if kept else f.colour
            self._contact[None] = 0
            interface.smooth_phase_fields(*args, 0, self._contact, kept, weights)
            mirror = int(self.scene.numerics.mirror_walls and self._contact[None] > 0)
            if mirror:
                interface.smooth_phase_fields(*args, 1, self._contact, kept, weights)
            self._mirror = (self._walls, mirror)
        else:
            _uniform_properties(s.n, s.kind, s.phase, self.density, self.viscosity,
                                f.rho, f.mu)

    def _interface_force(self):
        s, f, feat = self.state, self.fields, self.features
        nb = self.neighbors.neighborhood(s.x, s.kind)
        num = self.scene.numerics
        for _ in range(num.colour_passes - 1):
            interface.resmooth_colour(nb, s.n, f.colour, f.scratch, self.h, self.alpha,
                                      self.period, *self._mirror)
            f.colour.copy_from(f.scratch)
        self.ops.gradient(f.colour, f.grad_c)
        interface.normals(nb, s.n, f.colour, f.grad_c, num.normal_threshold / self.h,
                          self.h, self.alpha, self.period, self.rcond_min, *self._mirror,
                          f.normal, f.has_normal)
        interface.mark_band(nb, s.n, self._band)
        if feat.surface_tension:
            interface.curvature(nb, s.n, f.normal, f.has_normal, f.kappa_raw, self.h,
                                self.alpha, self.period, self.rcond_min, *self._mirror)
            self._band_average(f.kappa_raw, f.kappa, num.curvature_passes,
                               num.smooth_curvature, False,
                               num.curvature_filter == "flat" and num.smooth_curvature,
                               (num.colour_passes + 2) * int(num.curvature_compensation
                                                             and num.smooth_curvature))
        if feat.buoyancy:
            gx, gy = self._g_reduced
            interface.potential(s.x, s.n, f.has_normal, f.colour, f.normal, gx, gy,
                                *self._x_ref, self.h, self.alpha, f.phi_raw)
            self._band_average(f.phi_raw, f.phi, num.potential_passes, True,
                               1 + POTENTIAL_WEIGHTS.index(num.potential_weight))
        interface.interface_coefficient(s.n, self.scene.sigma, f.kappa, self._drho,
                                        f.phi, f.coef)
        if self._density_weighted:  # Numerics.force_weight: F_s = s grad H(c~)
            interface.density_weighted_colour(s.n, f.colour, self._rho_0, self._drho,
                                              self._force_colour[0])
            self.ops.gradient(*self._force_colour)

    def _band_average(self, raw, out, passes, smooth, along_normal, flat=False,
                      stages=0):
        """``passes`` band averages B of ``raw`` into ``out`` (F raw = B^n raw), or with
        ``flat`` F raw = (3 B^n - 3 B^2n + B^3n) raw, 3 n passes (see
        ``Numerics.curvature_filter``); with ``stages`` s > 0, then
        out = (1 + s (1 - B)) F raw, one pass more (``Numerics.curvature_compensation``).
        The weights are set once (``interface.band_weights``); the n passes of a block
        run a few to a launch (``interface.band_average``), alternating between two
        work fields, the same for every band field, so that the kernel is compiled for
        those two (src, dst) pairs and two counts of passes per launch only.
        ``along_normal`` is 0 (the plain weight) or the weight towards the normal of
        ``interface.band_weights`` (1: |grad c~|, 2: its square;
        ``Numerics.potential_weight``)."""
        s, f = self.state, self.fields
        nb = self.neighbors.neighborhood(s.x, s.kind)
        band = self._band
        weights = self._band_weight_fields()
        interface.band_weights(nb, s.n, band, weights, int(along_normal), self.h,
                               self.alpha, self.period, *self._mirror)
        passes = passes if smooth else 1
        serial = interface.serial_band(band)  # the band's size read once
        interface.start_band_average(s.n, band, raw, f.band_work, f.scratch)
        src, dst = f.band_work, f.scratch
        for block, factor in enumerate(FLAT_FILTER if flat else (1.0,)):
            self._band_passes(nb, band, weights, src, dst, smooth, along_normal, passes,
                              serial)
            if passes % 2:
                src, dst = dst, src
            vectors.scale_add(out, float(block > 0), src, factor, s.n)  # out (+)= f B^k
        if stages:
            vectors.copy(out, f.band_work, s.n)
            self._band_passes(nb, band, weights, f.band_work, f.scratch, smooth,
                              along_normal, 1, serial)
            vectors.scale_add(out, 1.0 + stages, f.scratch, -float(stages), s.n)

    def _band_weight_fields(self) -> interface.BandWeights:
        """The fields of the band averages' weights (the slot tables' current fields:
        they are reallocated when the neighbour table grows)."""
        f = self.fields
        return interface.BandWeights(self._band_slots.field(), self._band_index.field(),
                                     f.band_count, f.band_own, f.band_total)

    def _band_passes(self, nb, band, weights, src, dst, smooth, along_normal, passes,
                     serial):
        interface.band_average(nb, band, src, dst, weights, int(smooth),
                               int(along_normal), self.h, self.alpha, self.period,
                               *self._mirror, passes, serial)

    def _body_force(self):
        s, f = self.state, self.fields
        _split(s.v, s.n, f.vx, f.vy)
        gx, gy = self._g_body
        _body_force(s.n, self.n_walls, self._dt, gx, gy, self.fixed,
                    self.wall_normal_axis, f.force)

    def _viscous(self):
        s, f, ops = self.state, self.fields, self.ops
        if self.features.variable_viscosity:
            ops.gradient(f.mu, f.grad_mu)
            ops.gradient(f.vx, f.grad_vx)
            ops.gradient(f.vy, f.grad_vy)
        else:
            f.grad_mu.fill(0.0)
        for k, (solver, comp) in enumerate(zip(self.viscous, (f.vx, f.vy))):
            _viscous_problem(s.n, self.n_walls, self._dt, f.rho, f.mu, f.grad_mu, comp,
                             f.force, f.grad_vx, f.grad_vy, k, self.fixed, solver.problem,
                             solver.psi)
            # the second component's rows are the first's except at some walls; every
            # row's fit starts from the stencils' moment matrices
            solver.assemble(s.x, s.normal, like=self.viscous[0] if k else None,
                            moments=ops)
        # the two components' solves side by side (serial, a thread each on the CPU)
        infos = solve_together(solver.steps(rtol=self.scene.numerics.rtol)
                               for solver in self.viscous)
        self._solves["viscous_x"], self._solves["viscous_y"] = infos

    def _viscous_flux(self):
        """Step 4 in flux form (``Numerics.viscous_form = "flux"``, :mod:`.flux_viscous`)."""
        s, f, fv = self.state, self.fields, self.flux_viscous
        fv.build(s.x)
        self._solves.update(fv.solve(self._dt, f.rho, f.mu, s.x, s.kind, f.vx, f.vy,
                                     f.force, self.features.variable_viscosity,
                                     self.scene.numerics.rtol, s.phase, self.viscosity))

    def _pressure(self):
        s, f = self.state, self.fields
        if self._unknown_from_p:
            gx, gy = self._g_reduced
            _hydrostatic_shift(s.x, s.n, f.rho, s.p, -1.0, gx, gy, *self._x_ref,
                               self.pressure_unknown)
            self._unknown_from_p = False
        vx, vy = self.viscous_velocity or (f.vx, f.vy)
        _vstar(s.n, self.n_walls, s.v, f.force, vx, vy,
               int(self.viscous_velocity is not None), f.vstar)
        move_jacobian = self.scene.numerics.move_jacobian
        if self.flux:
            self._solve_pressure_flux(move_jacobian)
        else:
            self._solve_pressure_fpm(move_jacobian)

    def _solve_pressure_fpm(self, move_jacobian: bool):
        s, f, ops, solver = self.state, self.fields, self.ops, self.pressure
        ops.divergence(f.vstar, f.scratch)
        self._constraint(ops, move_jacobian)
        if self._strength_gradient:
            ops.gradient(f.coef, f.fs)  # grad s (f.fs is free until _correct)
            interface.add_strength_gradient(s.n, self.n_walls, self._dt, f.rho, 1, f.fs,
                                            self._force_colour[1], f.scratch)
        if self.features.variable_density:
            ops.gradient(f.rho, f.grad_rho)
        gx, gy = self._g_body
        _pressure_problem(s.n, self.n_walls, self._dt, gx, gy, f.rho, f.grad_rho,
                          int(self.features.variable_density), f.scratch, s.normal,
                          solver.problem)
        solver.assemble(s.x, s.normal, moments=ops)
        if self.features.interface_force:
            solver.apply_stencil(self._force_colour[0], f.scratch)
            interface.add_interface_source(s.n, f.coef, f.scratch, solver.rhs)
        self._solves["pressure"] = self._solve_fpm_rows(first_pass=True)

    def new_pressure_multigrid(self, walls_first: int | None = None) -> ProxyMultigrid:
        """A multigrid preconditioner for this stepper's pressure systems, made as the
        stepper makes its own: its capacity, h, alpha and period, the first
        ``walls_first`` particles (default: the walls) joined to the particles closer
        than MULTIGRID_WALL_RING dx, the others to their nearest in each sector
        (``walls_first`` = the capacity: every particle within its ring, the graph up
        to v0.25), the pairs' distances floored at dx in their weights."""
        return ProxyMultigrid(self.capacity, MULTIGRID_WALL_RING * self.scene.dx, self.h,
                              self.scene.numerics.alpha, self.period,
                              self.n_walls if walls_first is None else walls_first,
                              spacing=self.scene.dx)

    def _solve_fpm_rows(self, first_pass: bool):
        """Solve the assembled FPM pressure system, with the multigrid preconditioner
        where the stepper has one (its rebuild rule counts the first pass's solves)."""
        solver, multigrid = self.pressure, self.pressure_multigrid
        if multigrid is None:
            return solver.solve(rtol=self.scene.numerics.rtol)
        multigrid.prepare(solver.matrix(), self.state.x, self.fields.rho)
        info = solver.solve(rtol=self.scene.numerics.rtol, preconditioner=multigrid,
                            check_every=MULTIGRID_CHECK_EVERY)
        if first_pass:
            multigrid.record(info.iterations)
        return info

    def _constraint(self, ops, move_jacobian: bool, update: bool = True):
        """scratch (div v*) -= the constraint's div v^{n+1}: -dt det(grad v*) with
        ``move_jacobian`` (the gradient of ``ops``), and D_k with the area correction
        (its rates set from the measured areas when ``update``, else those of the
        step's first pass)."""
        if move_jacobian:
            self._add_move_jacobian(ops)
        if self.area_control:
            s = self.state
            areas = self.diagnostics.phase_areas() if update else None
            if areas is not None:  # else the step's finiteness check stops the run
                self.area_control.update(areas, self._dt, self.max_speed)
            subtract_dilatation(s.n, self.n_walls, s.phase, self.area_control.rates,
                                self.fields.scratch)

    def _add_move_jacobian(self, ops):
        """scratch (div v*) += dt det(grad v*), with the gradient of ``ops``."""
        s, f = self.state, self.fields
        _split(f.vstar, s.n, f.vx, f.vy)
        ops.gradient(f.vx, f.grad_vx)
        ops.gradient(f.vy, f.grad_vy)
        _add_move_jacobian(s.n, self.n_walls, self._dt, f.grad_vx, f.grad_vy, f.scratch)

    def _solve_pressure_flux(self, move_jacobian: bool):
        s, f, flux = self.state, self.fields, self.flux
        flux.divergence(f.vstar, f.scratch)
        self._constraint(flux.ops, move_jacobian)
        flux.assemble(f.rho, s.x, s.kind, s.normal)
        if self._strength_gradient:
            flux.ops.gradient(f.coef, f.fs)  # grad s (f.fs is free until _correct)
            flux.gradient_k(self._force_colour[0], s.kind, f.grad_p)  # G_k(H)
            interface.add_strength_gradient(s.n, self.n_walls, self._dt, f.rho, 0, f.fs,
                                            f.grad_p, f.scratch)
        self._solves["pressure"] = flux.solve(
            f.scratch, self._dt, f.coef, self._force_colour[0],
            self.features.interface_force,
            self._g_body, self.scene.numerics.rtol)

    def _correct(self):
        s, f = self.state, self.fields
        self.ops.gradient(self.pressure.psi, f.grad_p)
        if self.features.interface_force:  # F_s = s grad H (the flux form has its own)
            interface.interface_force(s.n, s.kind, f.coef, self._force_colour[1], f.fs)
        _correct(s.n, self.n_walls, self._dt, f.vstar, f.rho, f.grad_p, f.fs,
                 int(self.features.interface_force), s.v)
        self._further_passes()
        self._finish_correction()

    def _correct_flux(self):
        s, f = self.state, self.fields
        self.flux.correct(self._dt, f.vstar, f.coef, self.features.interface_force,
                          s.kind, s.v)
        self._further_passes()
        self._finish_correction()

    def _further_passes(self):
        """Passes 2 to ``Numerics.pressure_passes`` of steps 5 and 6 (module doc):
        each projects the corrected velocity v again (the wall particles' values set
        for it first), with no force (no interface source, dp/dn = 0 on the walls,
        where v . n = 0 already) and the first pass's constraint (the same area rates;
        the move's Jacobian from v), solving for the increment of q from zero; the
        increments add up to q.  Their solves are reported as ``pressure_pass2`` and
        on."""
        passes = self.scene.numerics.pressure_passes
        if passes == 1:
            return
        s, f, q = self.state, self.fields, self.pressure_unknown
        move_jacobian = self.scene.numerics.move_jacobian
        vectors.copy(q, s.p, s.n)  # s.p sums the passes' q until _finish_correction
        for k in range(2, passes + 1):
            self._wall_velocity()  # the walls' values for the pass before's velocity
            f.vstar.copy_from(s.v)
            q.fill(0.0)
            if self.flux:
                self.flux.divergence(f.vstar, f.scratch)
                self._constraint(self.flux.ops, move_jacobian, update=False)
                info = self.flux.solve(f.scratch, self._dt, f.coef, f.colour, False,
                                       (0.0, 0.0), self.scene.numerics.rtol)
                self.flux.correct(self._dt, f.vstar, f.coef, False, s.kind, s.v)
            else:
                solver = self.pressure
                self.ops.divergence(f.vstar, f.scratch)
                self._constraint(self.ops, move_jacobian, update=False)
                _pressure_problem(s.n, self.n_walls, self._dt, 0.0, 0.0, f.rho,
                                  f.grad_rho, int(self.features.variable_density),
                                  f.scratch, s.normal, solver.problem)
                # the first pass's rows, a new right-hand side
                solver.assemble(s.x, s.normal, like=solver, moments=self.ops)
                info = self._solve_fpm_rows(first_pass=False)
                self.ops.gradient(q, f.grad_p)
                _correct(s.n, self.n_walls, self._dt, f.vstar, f.rho, f.grad_p, f.fs, 0,
                         s.v)
            self._solves[f"pressure_pass{k}"] = info
            vectors.scale_add(s.p, 1.0, q, 1.0, s.n)
        vectors.copy(s.p, q, s.n)

    def _finish_correction(self):
        """The reported pressure and the wall particles' velocities."""
        s, f = self.state, self.fields
        gx, gy = self._g_reduced
        _hydrostatic_shift(s.x, s.n, f.rho, self.pressure_unknown, 1.0, gx, gy,
                           *self._x_ref, s.p)
        self._wall_velocity()

    def _wall_velocity(self):
        s, nl = self.state, self.neighbors
        if self.n_walls:
            _wall_velocity(nl.neighborhood(s.x, s.kind), s.v, self.n_walls, self.fixed,
                           self.wall_speed, self.h, self.alpha, self.period)


class _Fields:
    """Per-particle work and derived fields of the stepper."""

    def __init__(self, cap: int):
        scalar = lambda: allocate(float, cap)  # noqa: E731
        vector = lambda: allocate(ti.types.vector(2, float), cap)  # noqa: E731
        self.rho, self.mu, self.colour = scalar(), scalar(), scalar()
        self.kappa_raw, self.kappa = scalar(), scalar()
        self.phi_raw, self.phi, self.coef = scalar(), scalar(), scalar()
        self.vx, self.vy, self.scratch = scalar(), scalar(), scalar()
        self.band_work = scalar()  # the band averages' second work field
        self.band_own, self.band_total = scalar(), scalar()  # interface.BandWeights
        self.band_count = allocate(ti.i32, cap)
        self.grad_c, self.normal, self.fs, self.force = vector(), vector(), vector(), \
            vector()
        self.grad_mu, self.grad_rho, self.grad_p = vector(), vector(), vector()
        self.grad_vx, self.grad_vy, self.vstar = vector(), vector(), vector()
        self.has_normal = allocate(ti.i32, cap)
        self.near_band = allocate(ti.i32, cap)  # interface.mark_band
        self.band_members = allocate(ti.i32, cap)
        self.band_size = allocate(ti.i32, ())
