"""Each phase's area held at its initial value (``Numerics.area_correction``;
docs/method.md section 8.11).

The projection makes div v^{n+1} = 0 only as the least-squares operators see it, and
the particles then move by x + dt v.  Between the two, a phase's region gains or
loses area step after step: the move's own term dt^2 det(grad v), the approximate
projection's residual, particle-scale patterns at the band that the fits smooth away
(docs/validation.md, "Area drift of the move").  The correction closes the loop on the
area itself, as the diagnostics measure it: A_k, the area of the union of the Voronoi
cells of the fluid particles of phase k, sampled
(:meth:`~.diagnostics.Diagnostics.phase_areas`), taken at the positions the
projection works on (after the move and particle management), every step.  The pressure
equation's constraint becomes

    div v^{n+1} = D_k = [s (A_k(0) - A_k) / T + J_k] / A_k,   T = RELAXATION_STEPS dt,
    J_k <- J_k + s (A_k(0) - A_k) / (INTEGRAL_STEPS dt)   (before D_k is formed),

at the fluid particles of phase k: a uniform dilatation of each phase, which the
next move turns into the area change dA_k/dt = D_k A_k.  It is a proportional-integral
control: the first term relaxes an error over T, and J_k learns the rate of a drift
that persists (the move's dt^2 det(grad v) is one), so that the area does not lag behind
it (with the first term alone it would, by T times the drift's rate: 0.8 % in the
vortex of tests/test_move_jacobian.py).  The areas partition the box, so
sum_k (A_k(0) - A_k) = 0, every J_k update adds up to zero over the phases, and
sum_k A_k D_k = 0: no net source, as the pure-Neumann pressure problem needs.

*The tolerance.*  The sampled area is not the exact area of the Voronoi cells: it
differs from it by a smooth function of where the Voronoi edges between the phases lie
among the samples, up to 7.7e-4 of the area for a drop of radius 0.25 at R/dx = 12
pushed outward by up to 0.25 dx (tests/test_area_correction.py; before the samples
near an interface were shared between the phases, the area flickered by a few 1e-4 and
jumped by up to 0.9 %, docs/validation.md).  A correction of that error would be a
flow of its own: for a static drop of radius R = 0.2 at R/dx = 25 (sigma 0.5, mu 0.1,
dt 1.05e-3) one sample (3.2e-5 of its area) corrected over four steps moves the
interface at (R / 2) D = 7.6e-4, a capillary number of 1.5e-4, above the 1e-4 allowed
for the spurious currents.  So errors below e_tol = TOLERANCE of the phase's
area are left alone: with e = max_k |A_k - A_k(0)| / A_k(0), the share s = 1 - e_tol / e
of every phase's error is corrected where e > e_tol, and s = 0 elsewhere (one share for
all phases, so that the dilatations still add up to no net source).  A run whose areas
stay within e_tol is the run without the correction, bit for bit.
The velocity the correction adds is the gradient of a potential with a
piecewise-constant source, continuous across the interface, about (R / 2) |D_k| for a
drop of radius R.

*The speed limit.*  A correction over four steps moves an interface at a speed that
scales with 1/dt, whatever the flow: in a static drop, where particle management's
merging changes the area by a few 1e-3 and the capillary dt is small, that speed was
twice the spurious currents (the ratio-1000 drop and the 1/1000 bubble at R/dx = 12: Ca
8.1e-5 and 6.4e-5 without the correction, 1.6e-4 and 1.3e-4 with it, unlimited).  The
errors it removes come from the motion (the move's dt^2 det(grad v), management
following the flow), so a speed tied to the motion suffices: every D_k is scaled by one
factor (so that they still add up to no net source) until the fastest interface speed
the dilatations can cause, max_k |D_k| sqrt(A_k / 4 pi) (that of a disc; any other shape
is slower), is at most SPEED_SHARE = 0.1 of the fastest particle's speed, and J_k learns
only the scaled share.

*Why T is four steps, and the integral eight times slower.*  The projection does not
remove all of a divergence that changes sign from step to step: asked for a dilatation
D one step and -D the next, the FPM form's velocities carry 1.4 to 1.6 times D (the
rising bubble of docs/validation.md, dx = 1/40), and an area estimate answered with up
to 3.3 times the change asked for.  With T = dt the loop overshoots and grows; with
T = 4 dt an error decays without changing sign for any response up to four times the
one asked for, and an integral time of 8 T keeps that margin (a model of the loop with
the measured noise, 0.15 % a step, and a drift of 0.2 % a step: mean error 0.01 %,
largest 0.25 % to 0.44 % for responses 1 to 3.3 times the one asked for).
"""

import numpy as np
import taichi as ti

from ..engine.state import numpy_dtype

RELAXATION_STEPS = 4  # T = RELAXATION_STEPS dt (module doc)
INTEGRAL_STEPS = 32  # J_k gains s (A_k(0) - A_k) / (INTEGRAL_STEPS dt) a step
TOLERANCE = 1e-3  # e below which the areas are left alone (module doc)
SPEED_SHARE = 0.1  # the correction moves an interface at most this share of max |u|


@ti.kernel
def subtract_dilatation(n: ti.i32, n_walls: ti.i32, phase: ti.template(),
                        rates: ti.template(), div: ti.template()):
    """div_i -= D_k, k the phase of fluid particle i (the constraint's right side moved
    into the pressure source's div v*)."""
    for i in range(n_walls, n):
        div[i] -= rates[phase[i]]


class AreaControl:
    """The dilatation rates D_k of the module doc, from the phases' areas A_k(0), into
    ``rates`` (a field of one value per phase, which the kernel reads)."""

    def __init__(self, initial_areas, rates):
        self.initial = np.asarray(initial_areas, dtype=float)
        self.drift = np.zeros_like(self.initial)  # J_k, the drift learnt so far
        self.rates = rates

    def resume(self, initial_areas, drift):
        """Continue a run: its A_k(0) and J_k, from a checkpoint.  (D_k is formed
        afresh before every projection.)"""
        self.initial = np.asarray(initial_areas, dtype=float)
        self.drift = np.asarray(drift, dtype=float)

    def update(self, areas, dt: float, speed: float) -> np.ndarray:
        """D_k from the areas A_k at the projection's positions, the step dt and the
        fastest particle's speed; also into ``rates``."""
        areas = np.asarray(areas, dtype=float)
        live = (self.initial > 0) & (areas > 0)
        safe = np.where(live, areas, 1.0)
        error = np.where(live, np.abs(areas - self.initial) / np.where(live, self.initial,
                                                                        1.0), 0.0)
        worst = float(error.max(initial=0.0))
        share = 1.0 - TOLERANCE / worst if worst > TOLERANCE else 0.0
        excess = np.where(live, share * (self.initial - areas), 0.0)
        # J_k as updated before the speed limit scales this step's gain
        rates = np.where(live, (excess / (RELAXATION_STEPS * dt)
                                + (self.drift + excess / (INTEGRAL_STEPS * dt))) / safe, 0.0)
        # the speed the dilatations move an interface at, at most (a disc's, D sqrt(A / 4 pi))
        moving = float((np.abs(rates) * np.sqrt(safe / (4.0 * np.pi))).max(initial=0.0))
        limit = SPEED_SHARE * speed
        scale = limit / moving if moving > limit else 1.0
        self.drift = self.drift + scale * excess / (INTEGRAL_STEPS * dt)
        rates = scale * rates
        self.rates.from_numpy(rates.astype(numpy_dtype(self.rates.dtype)))
        return rates
