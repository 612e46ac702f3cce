"""Scenes as data: the domain, its walls, the phases, the physics and the numerics.

A :class:`Scene` is a frozen dataclass.  Every parameter is checked when it is built,
so a bad value fails at once with a message naming it, never as a NaN later:

>>> from fpm_taichi.flow.scene import Scene, Phase
>>> from fpm_taichi.flow.shapes import Circle
>>> drop = Scene(name="drop", domain=(0, 0, 1, 1), dx=0.02,
...              phases=(Phase("gas", density=1.0, viscosity=0.05),
...                      Phase("liquid", density=10.0, viscosity=0.05,
...                            region=Circle(0.5, 0.5, 0.25))),
...              sigma=1.0, t_end=0.5)

Phases: ``phases[0]`` fills everything not claimed by a later phase; each later phase
claims the points of its ``region`` (a shape, a list of shapes, or a function of
(x, y)), later phases over earlier ones.  A phase's index is its colour c (0 or 1 when
there are two phases), so the surface tension acts between phases 0 and 1.  In a
periodic domain a shape that reaches past the seam wraps round it.

Walls: each side is ``"no-slip"``, ``"free-slip"`` or ``"periodic"`` (left and right
together).  The initial particles are a lattice of spacing ``dx`` (optionally jittered)
with wall particles at spacing ``dx`` on every wall side; see :mod:`fpm_taichi.engine.clouds`.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field, fields

import numpy as np

from ..engine.clouds import BOTTOM, LEFT, RIGHT, TOP, jittered_box
from ..engine.domain import Box
from ..engine.state import FLUID, WALL
from .checks import checked_number
from .seeding import fitted_particles
from .shapes import as_shape, shape_from_table

SIDES = ("left", "right", "bottom", "top")
WALL_KINDS = ("no-slip", "free-slip", "periodic")
SIDE_BITS = {"left": LEFT, "right": RIGHT, "bottom": BOTTOM, "top": TOP}
H_FACTOR_RANGE = (2.0, 5.0)
PRESSURE_FORMS = ("auto", "fpm", "flux")
FLUX_DENSITY_RATIO = 100.0
VISCOUS_FORMS = ("fpm", "flux")
TRANSPOSE_FORMS = ("explicit", "implicit")  # Numerics.viscous_transpose
PAIR_VISCOSITIES = ("smoothed", "phase")  # Numerics.pair_viscosity
CURVATURE_FILTERS = ("gaussian", "flat")  # Numerics.curvature_filter
POTENTIAL_WEIGHTS = ("gradient", "inverse-variance")  # Numerics.potential_weight
FORCE_WEIGHTS = ("volume", "density")  # Numerics.force_weight
SEEDINGS = ("lattice", "fitted")  # Numerics.seeding
PRECONDITIONERS = ("auto", "jacobi", "multigrid")  # Numerics.pressure_preconditioner
MAX_PRESSURE_PASSES = 4  # Numerics.pressure_passes
# "auto" takes multigrid from this many particles (docs/benchmarks.md, "The multigrid
# cycle inside the serial iterations (v0.29)": with the cycle in the serial kernels the
# whole rising bubble takes the same time both ways at 20,594 particles, 1.12x less
# with multigrid at 29,664, 1.03x more at 13,318 and 1.3x more at 3,422, where the
# builds and the cycles cost more than Jacobi's cheap iterations save; a step of the
# static drop is 1.3x to 2x faster with multigrid from 9,600 particles, of
# Rayleigh-Taylor 1.5x to 1.75x from 4,416; 40,000 in v0.26 to v0.28, where the cycle
# ran parallel kernels)
MULTIGRID_ABOVE = 20_000
MAX_PARTICLES = 1e8  # more than one device holds: a dx beyond it is a typing error


@dataclass(frozen=True)
class Phase:
    """One fluid: its name, density (> 0), dynamic viscosity (>= 0) and region.

    ``region`` is None only for the first (background) phase.
    """

    name: str
    density: float
    viscosity: float = 0.0
    region: object = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Phase.name must be a non-empty string; got {self.name!r}")
        owner = f"Phase {self.name!r}"
        checked_number(owner, "density", self.density, low=0.0, low_open=True)
        checked_number(owner, "viscosity", self.viscosity, low=0.0)
        if self.region is not None:
            object.__setattr__(self, "region", as_shape(self.region))


@dataclass(frozen=True)
class Numerics:
    """Choices of the method (docs/method.md section 1.4 lists them), with measured defaults.

    alpha : exponent of the least-squares weight exp(-alpha r^2 / h^2).
    cfl : advection safety, dt <= cfl h / max|v|.
    capillary_safety : dt <= capillary_safety sqrt((rho_1 + rho_2) h^3 / (4 pi sigma)).
    gravity_safety : dt <= gravity_safety sqrt(h / |g|).
    dt_max : upper bound on dt (None: t_end / 20).
    normal_threshold : a normal exists where |grad c~| > normal_threshold / h.
    smooth_curvature : average kappa over the interface band, weighted by |grad c~|.
    colour_passes : Shepard passes that make c~ (more passes: a smoother interface).
    curvature_passes : passes n of the band average of kappa (with smooth_curvature);
        n passes smooth over about sqrt(n) h / sqrt(2 alpha) (30 passes: 1.55 h).
    curvature_filter : "flat" (kappa^ = [1 - (1 - B^n)^3] kappa
        = (3 B^n - 3 B^2n + B^3n) kappa, B one pass, 3 n passes: mode k along the
        interface kept by 1 - (1 - exp(-k^2 s^2 / 2))^3, s the smoothing length above,
        flat to third order, and as low as B^n at high k) or "gaussian"
        (kappa^ = B^n kappa: kept by exp(-k^2 s^2 / 2), a loss of k^2 s^2 / 2; the
        default until v0.14, with 20 passes).  The flat filter with 3 x 30 passes and
        the compensation below keeps modes 2 and 4 within 2 % at R/dx = 25 and the
        Rayleigh-Taylor rate with surface tension within 2.3 % where the Gaussian was
        13 % off (docs/validation.md, "The raw curvature's own smoothing").
    curvature_compensation : undo, to first order, the smoothing that the raw curvature
        itself carries.  kappa = -div n comes through s = colour_passes + 2 stages that
        each act along the interface as a Gaussian of variance h^2 / (2 alpha), the
        variance of one band pass B (the Shepard passes of c~, and the least-squares
        gradient and divergence: a second-order fit's derivative is the derivative of
        the Gaussian-weighted average), so mode k reaches the raw kappa multiplied by
        about exp(-s k^2 h^2 / (4 alpha)); with the compensation
        kappa^ = (1 + s (1 - B)) F kappa, F the ``curvature_filter``, which keeps mode k
        by exp(-s y) (1 + s (1 - exp(-y))) = 1 - O(y^2), y = k^2 h^2 / (4 alpha).  One
        more band pass; on by default since v0.15.
    potential_passes : passes of the band average, weighted towards the normal, of the
        gravity potential taken at the nearest interface point (buoyancy with two
        densities): fewer leave it varying across the band, more smooth it along.
    potential_weight : how that average weighs a neighbour's value: "gradient"
        (w_ij |grad c~_j| (n_i . e_ij)^4, the default) or "inverse-variance"
        (w_ij |grad c~_j|^2 (n_i . e_ij)^4: the inverse of the foot distance's error
        variance, which keeps the band's tails, where erfinv(2 c~ - 1) answers to the
        cloud's arrangement many times over, from moving the potential; stratified
        fluids at rest 64 times quieter, a Rayleigh-Taylor mode's potential at alpha 4
        0.98 of the exact instead of 1.11, the rising bubble a little worse: an option,
        not the default; docs/validation.md, "The potential's tails").
    force_weight : how the interface force F_s = s grad H(c~) is spread across the
        band: "volume" (H = c~: the same force per unit volume on both sides, so the
        light side of the band is accelerated rho_heavy / rho_light times more than
        the heavy side) or "density" (H' = rho(c~) / rho_bar, rho_bar the mean of
        the two densities, H(0) = 0, H(1) = 1: Brackbill et al.'s density scaling,
        the same acceleration s grad c~ / rho_bar on both sides).  The jump of the
        pressure across the band is s either way, and a constant s stays balanced
        exactly (p = q + s H); with one density the two are the same.
    strength_gradient : the pressure source holds grad s . grad H as well as
        s [(I - beta) H] (flux form: grad s . G_k(H) beside s L_k(H)), so that the
        source is the whole divergence of the interface acceleration s grad H / rho
        where s varies (across the band: the potential's and the curvature's tails;
        along it: the buoyancy of a tilted or curved interface); with the frozen s
        alone (false, the default) the corrected velocity keeps the divergence
        (dt / rho) grad s . grad H in the band.  A constant s is balanced exactly
        either way.
    rtol : relative residual of the pressure and viscous solves.
    viscous_pde_weight : weight of the PDE row in the viscous solve (docs/method.md section 4.2).
    pressure_form : "fpm" (the FPM elliptic rows with B = -grad rho / rho), "flux"
        (pair coefficients 2 / (rho_i + rho_j) on difference stencils;
        :mod:`fpm_taichi.flow.flux_pressure`) or "auto": flux where the largest density is
        at least ``FLUX_DENSITY_RATIO`` (100) times the smallest, fpm below.  Repeated
        projections of a random field gain energy with the FPM form at density
        ratio 1000 (x1.8 in six) and lose it at 100 and below; the flux form loses it
        at every ratio (docs/validation.md, "Large density ratios").
    pressure_preconditioner : the pressure solve's preconditioner: "jacobi" (the
        matrix-free default, any size and form), "multigrid" (one V-cycle of smoothed
        aggregation on a density-weighted graph Laplacian of the cloud's nearest
        neighbours, set up by PyAMG:
        :mod:`fpm_taichi.engine.multigrid`; FPM pressure form only), or "auto":
        multigrid for the FPM form from ``MULTIGRID_ABOVE`` particles when PyAMG is
        installed, Jacobi otherwise.
    pressure_passes : how many times steps 5 and 6 (pressure and correction) run per
        step: the first pass projects v* with the interface force, and each further
        one projects the corrected velocity again with no force and the first pass's
        constraint, adding its pressure to q.  The FPM form is an approximate
        projection (a second projection of the rising bubble's first step raises its
        rise velocity by 61 %, the flux form's by 0.6 %), so more passes bring its
        velocity closer to the constraint, at one pressure solve each; 1 (the default)
        is the plain projection (docs/validation.md, "More pressure passes").
    viscous_form : "fpm" (the FPM elliptic rows mu lap v + grad mu . grad v, with
        ``viscous_pde_weight``) or "flux" (pair viscosities 2 mu_i mu_j / (mu_i + mu_j)
        on difference stencils, a continuous shear stress across a viscosity jump;
        :mod:`fpm_taichi.flow.flux_viscous`).
    viscous_transpose : with ``viscous_form = "flux"``, the transpose part of the
        viscous stress, div(mu (grad v)^T), "explicit" (from v^n, on the right-hand
        side: two systems of n unknowns) or "implicit" (in the operator, the pairwise
        full-strain stencils mu_ij (l_ij I + 2 S_ij) of :mod:`fpm_taichi.flow.flux_viscous`:
        one system of 2 n unknowns that couples the two components; stable with a
        sharp pair viscosity where the explicit term is not).
    pair_viscosity : with ``viscous_form = "flux"``, the viscosities mu_ij is formed
        from: "smoothed" (the Shepard-averaged mu of the band) or "phase" (each
        particle's own phase viscosity: a sharp jump between the phases).
    mirror_walls : the interface fields (c~, rho, mu, curvature and its band average)
        see, within h of a wall, the mirror images of the fluid particles across it,
        as if the fluid continued symmetrically beyond the wall: an interface meets a
        wall at 90 degrees, as at a free-slip wall of a periodic flow (false: the
        one-sided sums; docs/validation.md, "Side walls").
    move_jacobian : the pressure source holds the second-order term of the next move's
        Jacobian, div v^{n+1} = -dt det(grad v*), so that x + dt v keeps areas to
        O(dt^3) per step; with div v^{n+1} = 0 (false) the move gains the area
        dt^2 det(grad v) per step wherever the flow turns (docs/validation.md,
        "Area drift of the move").
    area_correction : each phase's area held at its initial value: the pressure
        equation's constraint is div v^{n+1} = D_k in phase k, a uniform dilatation set
        every step from the phase's measured area by a proportional-integral control
        that leaves errors below 1e-3 of the area alone and moves an interface at most
        a tenth of the fastest particle's speed (:mod:`fpm_taichi.flow.area_control`;
        false: div v^{n+1} = 0, and the areas drift; docs/validation.md, "The area
        correction").
    manage_every : particle management (holes, merging) every this many steps; 0 = off.
    hole_radius : a hole is a disc of this radius (in units of h) with no particle.
        The default 0.33 h (0.99 dx, h = 3 dx) finds the holes of a lattice stretched
        twofold along one axis (its columns 2 dx apart: a candidate at r from a particle
        towards the next column is empty while r < dx); with 0.4 h (1.2 dx) the cloud
        could stretch until least squares degenerated (docs/validation.md, "The cloud
        stretches below the bubble").
    merge_radius : same-phase particles closer than this (in units of h) are merged.
    sort_every : the fluid particles are put in the neighbour grid's cell order every
        this many steps, so that neighbours lie near each other in memory (0: never;
        None, the default: every 20 steps from 80,000 particles, else never; :mod:`fpm_taichi.flow.particle_order`).  A sorted run
        agrees with an unsorted one to rounding, not to the bit.
    seeding : the initial particles: "lattice" (the lattice alone, whose rows meet a
        curved interface in steps) or "fitted" (the lattice, with rows laid along each
        phase region that has a signed distance, a circle, a union of circles or a
        function region given one: :mod:`fpm_taichi.flow.seeding`).  Fitted rows make
        the static curvature converge and static drops 7 to 46 times quieter, but
        the rising bubble's least circularity 2 % lower (docs/validation.md, "Rows
        along the interface"): an option, not the default.
    """

    alpha: float = 6.25
    cfl: float = 0.2
    capillary_safety: float = 0.5
    gravity_safety: float = 0.25
    dt_max: float | None = None
    normal_threshold: float = 0.01
    smooth_curvature: bool = True
    colour_passes: int = 1
    curvature_passes: int = 30
    curvature_filter: str = "flat"
    curvature_compensation: bool = True
    potential_passes: int = 12
    potential_weight: str = "gradient"
    force_weight: str = "volume"
    strength_gradient: bool = False
    rtol: float = 1e-8
    viscous_pde_weight: float = 1e6
    pressure_form: str = "auto"
    pressure_preconditioner: str = "auto"
    pressure_passes: int = 1
    viscous_form: str = "fpm"
    viscous_transpose: str = "explicit"
    pair_viscosity: str = "smoothed"
    mirror_walls: bool = True
    move_jacobian: bool = False
    area_correction: bool = True
    manage_every: int = 1
    hole_radius: float = 0.33
    merge_radius: float = 0.15
    sort_every: int | None = None
    seeding: str = "lattice"

    def __post_init__(self):
        o = "Numerics"
        checked_number(o, "alpha", self.alpha, low=0.0, low_open=True, high=20.0)
        for name in ("cfl", "capillary_safety", "gravity_safety"):
            checked_number(o, name, getattr(self, name), low=0.0, low_open=True, high=1.0)
        if self.dt_max is not None:
            checked_number(o, "dt_max", self.dt_max, low=0.0, low_open=True)
        checked_number(o, "normal_threshold", self.normal_threshold, low=0.0, low_open=True,
                high=1.0)
        for name in ("smooth_curvature", "curvature_compensation", "mirror_walls",
                     "move_jacobian", "area_correction", "strength_gradient"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"Numerics.{name} must be true or false; got "
                                 f"{getattr(self, name)!r}")
        for name, top in (("colour_passes", 50), ("curvature_passes", 50),
                          ("potential_passes", 50), ("pressure_passes", MAX_PRESSURE_PASSES)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= top:
                raise ValueError(f"Numerics.{name} must be an integer in [1, {top}]; got "
                                 f"{value!r}")
        checked_number(o, "rtol", self.rtol, low=1e-14, high=1e-2)
        checked_number(o, "viscous_pde_weight", self.viscous_pde_weight, low=1e-3, high=1e8)
        if self.pressure_form not in PRESSURE_FORMS:
            raise ValueError(f"Numerics.pressure_form must be one of "
                             f"{', '.join(PRESSURE_FORMS)}; got {self.pressure_form!r}")
        if self.viscous_form not in VISCOUS_FORMS:
            raise ValueError(f"Numerics.viscous_form must be one of "
                             f"{', '.join(VISCOUS_FORMS)}; got {self.viscous_form!r}")
        for name, allowed in (("curvature_filter", CURVATURE_FILTERS),
                              ("potential_weight", POTENTIAL_WEIGHTS),
                              ("force_weight", FORCE_WEIGHTS),
                              ("seeding", SEEDINGS),
                              ("pressure_preconditioner", PRECONDITIONERS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"Numerics.{name} must be one of {', '.join(allowed)}; "
                                 f"got {getattr(self, name)!r}")
        for name, allowed, default in (("viscous_transpose", TRANSPOSE_FORMS, "explicit"),
                                       ("pair_viscosity", PAIR_VISCOSITIES, "smoothed")):
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"Numerics.{name} must be one of {', '.join(allowed)}; "
                                 f"got {value!r}")
            if value != default and self.viscous_form != "flux":
                raise ValueError(f"Numerics.{name} = {value!r} needs viscous_form = "
                                 f"'flux'; got viscous_form = {self.viscous_form!r}")
        if isinstance(self.manage_every, bool) or not isinstance(self.manage_every, int) \
                or self.manage_every < 0:
            raise ValueError(f"Numerics.manage_every must be an integer >= 0; got "
                             f"{self.manage_every!r}")
        if self.sort_every is not None and (isinstance(self.sort_every, bool) or not
                                            isinstance(self.sort_every, int)
                                            or self.sort_every < 0):
            raise ValueError(f"Numerics.sort_every must be None (automatic) or an "
                             f"integer >= 0; got {self.sort_every!r}")
        checked_number(o, "hole_radius", self.hole_radius, low=0.2, high=0.5)
        checked_number(o, "merge_radius", self.merge_radius, low=0.02, high=0.3)


def pressure_form(scene) -> str:
    """The pressure form a scene runs with: ``Numerics.pressure_form``, with "auto"
    resolved by the scene's density ratio (see :class:`Numerics`)."""
    form = scene.numerics.pressure_form
    if form != "auto":
        return form
    rho = scene.densities
    return "flux" if rho.max() >= FLUX_DENSITY_RATIO * rho.min() else "fpm"


def pressure_preconditioner(scene, n: int) -> str:
    """The preconditioner of the pressure solve for ``n`` particles: "jacobi" or
    "multigrid" (``Numerics.pressure_preconditioner`` with "auto" resolved; an explicit
    "multigrid" that cannot run is an error that says why)."""
    choice, form = scene.numerics.pressure_preconditioner, pressure_form(scene)
    if choice == "jacobi":
        return choice
    available = importlib.util.find_spec("pyamg") is not None
    if choice == "multigrid":
        if form != "fpm":
            raise ValueError("Numerics.pressure_preconditioner = 'multigrid' needs the FPM "
                             f"pressure form; this scene runs the {form!r} form")
        if not available:
            raise ValueError("Numerics.pressure_preconditioner = 'multigrid' needs PyAMG "
                             "(pip install pyamg)")
        return choice
    return "multigrid" if form == "fpm" and available and n >= MULTIGRID_ABOVE \
        else "jacobi"


@dataclass
class InitialParticles:
    """The particles of a scene at t = 0 (NumPy arrays, wall particles first)."""

    x: np.ndarray
    v: np.ndarray
    kind: np.ndarray
    phase: np.ndarray
    normal: np.ndarray
    side: np.ndarray  # wall-side bit mask (clouds.LEFT, ...), 0 for fluid

    def reordered(self, order) -> "InitialParticles":
        """The same particles, particle k of the result being particle ``order[k]``."""
        return InitialParticles(**{name: getattr(self, name)[order] for name in
                                   ("x", "v", "kind", "phase", "normal", "side")})

    @property
    def n(self) -> int:
        return len(self.x)

    @property
    def n_walls(self) -> int:
        return int(np.count_nonzero(self.kind == WALL))


@dataclass(frozen=True)
class Scene:
    """A two-phase flow problem.  See the module docstring for the meaning of each part.

    domain : (x0, y0, x1, y1); width and height must be whole multiples of ``dx``.
    walls : {side: kind} for sides left/right/bottom/top (missing sides are no-slip).
    wall_velocity : {side: (u, v)}, the velocity of a moving no-slip wall along itself
        (its normal component must be zero); missing sides are at rest.
    phases : one or more :class:`Phase`; at most two when ``sigma > 0``.
    sigma : surface tension between phases 0 and 1 (>= 0).
    gravity : (g_x, g_y).
    velocity : initial velocity, a constant (u, v) or a function (x, y) -> (u, v).
    displacement : None, or a function (x, y) -> (d_x, d_y) that moves the fluid
        particles of the lattice after their phases are assigned (a divergence-free
        one keeps the spacing uniform: it perturbs an interface smoothly, by less
        than dx if need be).
    dx : initial particle spacing; h = h_factor dx is the smoothing length.
    jitter : random offset of the initial lattice, in spacings (0 = regular).
    t_end : end time of a run.
    """

    name: str
    domain: tuple
    phases: tuple
    dx: float
    t_end: float
    walls: dict = field(default_factory=dict)
    wall_velocity: dict = field(default_factory=dict)
    sigma: float = 0.0
    gravity: tuple = (0.0, 0.0)
    velocity: object = (0.0, 0.0)
    displacement: object = None
    h_factor: float = 3.0
    jitter: float = 0.0
    seed: int = 0
    numerics: Numerics = field(default_factory=Numerics)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Scene.name must be a non-empty string; got {self.name!r}")
        if not isinstance(self.domain, (tuple, list)) or len(self.domain) != 4:
            raise ValueError(f"Scene.domain must be (x0, y0, x1, y1); got {self.domain!r}")
        domain = tuple(checked_number("Scene", f"domain[{k}]", v) for k, v in
                       enumerate(self.domain))
        object.__setattr__(self, "domain", domain)
        walls = dict(self.walls)
        for side in walls:
            if side not in SIDES:
                raise ValueError(f"Scene.walls: unknown side {side!r}; sides are "
                                 f"{', '.join(SIDES)}")
            if walls[side] not in WALL_KINDS:
                raise ValueError(f"Scene.walls[{side!r}] must be one of "
                                 f"{', '.join(WALL_KINDS)}; got {walls[side]!r}")
        walls = {side: walls.get(side, "no-slip") for side in SIDES}
        if walls["bottom"] == "periodic" or walls["top"] == "periodic":
            raise ValueError("Scene.walls: only left/right can be periodic")
        if (walls["left"] == "periodic") != (walls["right"] == "periodic"):
            raise ValueError("Scene.walls: left and right must both be periodic or "
                             "neither")
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "wall_velocity", self._checked_wall_velocity(walls))
        try:
            box = Box(*domain, periodic_x=walls["left"] == "periodic")
        except ValueError as err:  # x1 <= x0 or y1 <= y0
            raise ValueError(f"Scene.domain = {domain}: {err}") from None

        dx = checked_number("Scene", "dx", self.dx, low=0.0, low_open=True)
        spacings = box.width / dx * (box.height / dx)
        if not spacings <= MAX_PARTICLES:
            raise ValueError(f"Scene.dx = {dx} makes about {spacings:.3g} particles in the "
                             f"domain; at most {MAX_PARTICLES:.0e} are allowed")
        for what, length in (("width", box.width), ("height", box.height)):
            m = length / dx
            if abs(m - round(m)) > 1e-6 * max(1.0, m) or round(m) < 4:
                raise ValueError(f"Scene.dx = {dx} must divide the domain {what} "
                                 f"{length} into a whole number (>= 4) of spacings; "
                                 f"got {m:.6g}")
        lo, hi = H_FACTOR_RANGE
        hf = checked_number("Scene", "h_factor", self.h_factor)
        if not lo <= hf <= hi:
            raise ValueError(
                f"Scene.h_factor = {hf} is outside [{lo}, {hi}]: below {lo} a particle "
                f"of the initial lattice has too few neighbours for the six-unknown "
                f"least-squares fit once the cloud moves (h = 2 dx gives 12); above {hi} "
                f"the stencils get costly and smear the interface (default 3)")
        h = self.h_factor * dx
        if box.periodic_x and box.width < 3 * h:
            raise ValueError(f"Scene: a periodic domain must be at least 3 h = "
                             f"{3 * h:.4g} wide; got {box.width}")
        checked_number("Scene", "jitter", self.jitter, low=0.0, high=0.45)
        checked_number("Scene", "t_end", self.t_end, low=0.0, low_open=True)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"Scene.seed must be an integer >= 0; got {self.seed!r}")

        if not isinstance(self.phases, (tuple, list)) or not self.phases:
            raise ValueError("Scene.phases must hold at least one Phase")
        phases = tuple(self.phases)
        for k, ph in enumerate(phases):
            if not isinstance(ph, Phase):
                raise ValueError(f"Scene.phases[{k}] must be a Phase; got {ph!r}")
            if k > 0 and ph.region is None:
                raise ValueError(f"Phase {ph.name!r} needs a region (only the first "
                                 f"phase fills the rest of the domain)")
            if ph.region is not None:
                bx0, by0, bx1, by1 = ph.region.bounds()
                if bx1 < box.x0 or bx0 > box.x1 or by1 < box.y0 or by0 > box.y1:
                    raise ValueError(f"Phase {ph.name!r}: its region "
                                     f"{ph.region} lies outside the domain {domain}")
        names = [ph.name for ph in phases]
        if len(set(names)) != len(names):
            raise ValueError(f"Scene.phases: names must be unique; got {names}")
        object.__setattr__(self, "phases", phases)

        sigma = checked_number("Scene", "sigma", self.sigma, low=0.0)
        if sigma > 0 and len(phases) != 2:
            raise ValueError(f"Scene.sigma > 0 needs exactly two phases; got "
                             f"{len(phases)}")
        if not isinstance(self.gravity, (tuple, list)) or len(self.gravity) != 2:
            raise ValueError(f"Scene.gravity must be (g_x, g_y); got {self.gravity!r}")
        object.__setattr__(self, "gravity", tuple(
            checked_number("Scene", f"gravity[{k}]", g) for k, g in enumerate(self.gravity)))
        v = self.velocity
        if not callable(v):
            if not isinstance(v, (tuple, list)) or len(v) != 2:
                raise ValueError(f"Scene.velocity must be (u, v) or a function (x, y) "
                                 f"-> (u, v); got {v!r}")
            object.__setattr__(self, "velocity", tuple(
                checked_number("Scene", f"velocity[{k}]", c) for k, c in enumerate(v)))
        if self.displacement is not None and not callable(self.displacement):
            raise ValueError(f"Scene.displacement must be None or a function (x, y) -> "
                             f"(d_x, d_y); got {self.displacement!r}")
        if not isinstance(self.numerics, Numerics):
            raise ValueError(f"Scene.numerics must be a Numerics; got {self.numerics!r}")

    # ---------------------------------------------------------------- derived values
    @property
    def box(self) -> Box:
        return Box(*self.domain, periodic_x=self.walls["left"] == "periodic")

    @property
    def h(self) -> float:
        return self.h_factor * self.dx

    @property
    def densities(self) -> np.ndarray:
        return np.array([ph.density for ph in self.phases])

    @property
    def viscosities(self) -> np.ndarray:
        return np.array([ph.viscosity for ph in self.phases])

    def _checked_wall_velocity(self, walls) -> dict:
        """Scene.wall_velocity as {side: (u, v)} of floats, checked (class doc)."""
        if not isinstance(self.wall_velocity, dict):
            raise ValueError(f"Scene.wall_velocity must be {{side: (u, v)}}; got "
                             f"{self.wall_velocity!r}")
        out = {}
        for side, velocity in self.wall_velocity.items():
            where = f"Scene.wall_velocity[{side!r}]"
            if side not in SIDES:
                raise ValueError(f"{where}: unknown side; sides are {', '.join(SIDES)}")
            if walls[side] != "no-slip":
                raise ValueError(f"{where}: only a no-slip wall can move; "
                                 f"Scene.walls[{side!r}] is {walls[side]!r}")
            if not isinstance(velocity, (list, tuple)) or len(velocity) != 2:
                raise ValueError(f"{where} must be (u, v); got {velocity!r}")
            u, v = (checked_number(where, axis, c) for axis, c in zip("uv", velocity))
            normal = u if side in ("left", "right") else v
            if normal != 0.0:
                raise ValueError(f"{where} = {velocity!r}: a wall moves along itself "
                                 f"only; its normal component must be 0")
            out[side] = (u, v)
        return out

    # ---------------------------------------------------------------- particles
    def _claimed(self, region, x) -> np.ndarray:
        """The points x inside ``region``.  In a periodic domain a bounded region that
        reaches past the seam wraps round it: its images one period either side claim
        their points too (a region without finite bounds, a half plane or a function,
        is taken as given)."""
        inside = region.contains(x[:, 0], x[:, 1])
        box = self.box
        bx0, _, bx1, _ = region.bounds()
        if box.periodic_x and np.isfinite([bx0, bx1]).all() and (bx0 < box.x0
                                                                 or bx1 > box.x1):
            for image in (-box.width, box.width):
                inside = inside | region.contains(x[:, 0] - image, x[:, 1])
        return inside

    def initial_particles(self) -> InitialParticles:
        """The lattice (with rows along the interfaces if ``Numerics.seeding`` is
        "fitted"), its wall particles, the phases and the initial velocity.  The jitter
        moves every fluid particle, the lattice's and the fitted rows'."""
        box = self.box
        m = int(round(box.width / self.dx))
        cloud = jittered_box(box, m, jitter=self.jitter, seed=self.seed)
        order = np.argsort(cloud.kind != WALL, kind="stable")  # wall particles first
        x, kind = cloud.x[order], cloud.kind[order]
        normal, side = cloud.normal[order], cloud.side[order]
        if self.numerics.seeding == "fitted":
            x, kind, normal, side = self._fitted(x, kind, normal, side)
        fluid = kind != WALL
        phase = np.where(fluid, 0, -1).astype(np.int32)
        for k, ph in enumerate(self.phases[1:], start=1):
            phase[self._claimed(ph.region, x) & fluid] = k
        for k, ph in enumerate(self.phases):
            if not np.any(phase == k):
                raise ValueError(f"Phase {ph.name!r} holds no particle: its region is "
                                 f"outside the domain or thinner than dx = {self.dx}")
        if self.displacement is not None:
            x = x.copy()
            x[fluid] += self._pairs("displacement", self.displacement, x[fluid])
            inside = (x[fluid, 1] > box.y0) & (x[fluid, 1] < box.y1)
            if not box.periodic_x:
                inside &= (x[fluid, 0] > box.x0) & (x[fluid, 0] < box.x1)
            if not inside.all():
                raise ValueError("Scene.displacement moves particles out of the domain")
            if box.periodic_x:
                x[fluid, 0] = box.x0 + (x[fluid, 0] - box.x0) % box.width
        v = np.zeros_like(x)
        if callable(self.velocity):
            v[fluid] = self._pairs("velocity", self.velocity, x[fluid])
        else:
            v[fluid] = self.velocity
        return InitialParticles(x=x, v=v, kind=kind, phase=phase, normal=normal, side=side)

    def _fitted(self, x, kind, normal, side):
        """The lattice with the rows of :func:`~fpm_taichi.flow.seeding.fitted_particles`
        in place of its particles near the interfaces, jittered like it."""
        keep, added = fitted_particles(x, kind != WALL, [ph.region for ph in self.phases],
                                       self.box, self.dx)
        if self.jitter > 0:
            rng = np.random.default_rng([self.seed, 1])
            added = added + rng.uniform(-self.jitter, self.jitter, added.shape) * self.dx
        m = len(added)
        return (np.concatenate([x[keep], added]),
                np.concatenate([kind[keep], np.full(m, FLUID, dtype=kind.dtype)]),
                np.concatenate([normal[keep], np.zeros((m, 2))]),
                np.concatenate([side[keep], np.zeros(m, dtype=side.dtype)]))

    @staticmethod
    def _pairs(name, fn, points):
        """fn(x, y) -> (a, b) evaluated at ``points``, checked: shape (n, 2), finite."""
        n = len(points)
        try:
            out = np.column_stack([np.broadcast_to(np.asarray(c, float), (n,))
                                   for c in fn(points[:, 0], points[:, 1])])
        except (TypeError, ValueError) as err:
            raise ValueError(f"Scene.{name}(x, y) must return two arrays, one value per "
                             f"point: {err}") from None
        if out.shape != (n, 2) or not np.all(np.isfinite(out)):
            raise ValueError(f"Scene.{name}(x, y) must return two finite arrays, one "
                             f"value per point")
        return out

    def describe(self) -> dict:
        """The scene's parameters as plain data (for frame metadata and summaries)."""
        out = {"name": self.name, "domain": list(self.domain), "walls": self.walls,
               "wall_velocity": {side: list(u) for side, u in self.wall_velocity.items()},
               "phases": [{"name": p.name, "density": p.density,
                           "viscosity": p.viscosity, "region": repr(p.region)}
                          for p in self.phases],
               "sigma": self.sigma, "gravity": list(self.gravity),
               "velocity": repr(self.velocity) if callable(self.velocity)
               else list(self.velocity),
               "displacement": None if self.displacement is None
               else repr(self.displacement),
               "dx": self.dx, "h_factor": self.h_factor, "jitter": self.jitter,
               "seed": self.seed, "t_end": self.t_end,
               "numerics": {f.name: getattr(self.numerics, f.name)
                            for f in fields(self.numerics)}}
        return out


# -------------------------------------------------------------------- TOML
def scene_from_toml(path) -> Scene:
    """Read a scene from a TOML file (see docs/scenes.md for the format)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    with open(path, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"{path}: not valid TOML: {err}") from None
    try:
        return scene_from_dict(data, source=str(path))
    except ValueError as err:  # the Scene's own checks do not know the file
        if str(path) in str(err):
            raise
        raise ValueError(f"{path}: {err}") from None


def scene_from_dict(data: dict, source: str = "scene") -> Scene:
    """Build a scene from nested plain data (the TOML layout)."""
    known = {"name", "domain", "walls", "wall_velocity", "phases", "physics", "particles",
             "numerics", "run"}
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"{source}: unknown table(s) {sorted(unknown)}; allowed: "
                         f"{sorted(known)}")

    def table(name):
        value = data.get(name, {})
        if not isinstance(value, dict):
            raise ValueError(f"{source}: [{name}] must be a table")
        return value

    def take(tab, name, keys):
        if not isinstance(tab, dict):
            raise ValueError(f"{source}: each [{name}] must be a table; got {tab!r}")
        extra = set(tab) - set(keys)
        if extra:
            raise ValueError(f"{source}: unknown key(s) {sorted(extra)} in [{name}]; "
                             f"allowed: {sorted(keys)}")
        return tab

    def pair(name, key, value):
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise ValueError(f"{source}: [{name}] {key} must be two numbers; got {value!r}")
        return tuple(value)

    domain = take(table("domain"), "domain", {"x", "y"})
    if "x" not in domain or "y" not in domain:
        raise ValueError(f"{source}: [domain] needs x = [x0, x1] and y = [y0, y1]")
    domain = {key: pair("domain", key, domain[key]) for key in ("x", "y")}
    particles = take(table("particles"), "particles", {"dx", "h_factor", "jitter", "seed"})
    if "dx" not in particles:
        raise ValueError(f"{source}: [particles] needs dx")
    physics = take(table("physics"), "physics", {"sigma", "gravity", "velocity"})
    run = take(table("run"), "run", {"t_end"})
    if "t_end" not in run:
        raise ValueError(f"{source}: [run] needs t_end")
    numerics = Numerics(**take(table("numerics"), "numerics",
                               {f.name for f in fields(Numerics)}))
    phase_list = data.get("phases")
    if not isinstance(phase_list, list) or not phase_list:
        raise ValueError(f"{source}: needs at least one [[phases]] entry")
    phases = []
    for entry in phase_list:
        entry = take(entry, "phases", {"name", "density", "viscosity", "region"})
        region = entry.get("region")
        if region is not None:
            try:
                region = shape_from_table(region)
            except ValueError as err:
                raise ValueError(f"{source}: [[phases]] {entry.get('name')!r}: region: "
                                 f"{err}") from None
        phases.append(Phase(name=entry.get("name", ""), density=entry.get("density"),
                            viscosity=entry.get("viscosity", 0.0), region=region))
    (x0, x1), (y0, y1) = domain["x"], domain["y"]
    return Scene(name=data.get("name", "scene"), domain=(x0, y0, x1, y1),
                 walls=table("walls"), phases=tuple(phases), dx=particles["dx"],
                 wall_velocity=take(table("wall_velocity"), "wall_velocity", set(SIDES)),
                 h_factor=particles.get("h_factor", 3.0),
                 jitter=particles.get("jitter", 0.0), seed=particles.get("seed", 0),
                 sigma=physics.get("sigma", 0.0),
                 gravity=pair("physics", "gravity", physics.get("gravity", (0.0, 0.0))),
                 velocity=pair("physics", "velocity", physics.get("velocity", (0.0, 0.0))),
                 t_end=run["t_end"], numerics=numerics)


def wall_components(side: np.ndarray, walls: dict) -> np.ndarray:
    """Boundary type of each velocity component at wall particles, shape (n, 2).

    Component k is Dirichlet (True) on a wall normal to axis k (v.n = 0) and, on a
    no-slip wall, for both components; it is Neumann (False: zero normal derivative,
    no tangential stress) for the tangential component on a free-slip wall.
    """
    side = np.asarray(side)
    normal_axis = np.column_stack([(side & (LEFT | RIGHT)) != 0,
                                   (side & (BOTTOM | TOP)) != 0])
    no_slip = np.zeros(len(side), dtype=bool)
    for name, bit in SIDE_BITS.items():
        if walls[name] == "no-slip":
            no_slip |= (side & bit) != 0
    return normal_axis | no_slip[:, None]
