"""Per-step measurements of a run: speed, kinetic energy, phase areas and centroids,
neighbour counts (docs/method.md section 11.1).

Two kinds of measurement, so that the one the next time step needs costs little:

* :meth:`Diagnostics.quick`, every step: max |u| over the fluid, kinetic energy,
  neighbour counts and a finiteness check of positions and velocities, as one device
  reduction (blocked in a fixed order, so deterministic) that returns five numbers;
* :meth:`Diagnostics.measure`, when asked (frames, every ``measure_every`` steps, the
  last step): all of that plus the areas and centroids below
  (the volumes on the device, the centroids from their host copy).  The columns it
  alone fills are NaN in the rows of quick steps (:func:`full_only_columns`).

**Areas** are those of the Voronoi cells of the fluid particles, sampled on the device
(:mod:`.voronoi_sampling`): a fixed lattice of samples with spacing h_s = dx / 4, each
given to its nearest fluid particle, and shared between the nearest particles of two
phases across the Voronoi edge between them, so that the areas are continuous in the
positions (docs/validation.md, "The sampled area's jumps").  A particle's volume V_i is
its share of samples times the sample area, so the volumes always add up to the domain's
area and A_k = sum of V_i over phase k measures the region the phase occupies, whatever
the particles' spacing or anisotropy.  What remains of the sampling error is smooth in
the positions, up to 8e-4 of the area of a drop at R/dx 12 whose particles are pushed
outward (tests/test_area_correction.py) and 6e-4 of a layer 8 spacings thick along
which the other phase's row slides (the samples see the zigzag of the edges between the
rows).  The areas alone (:meth:`Diagnostics.phase_areas`, which the area correction reads
every step) skip the search where a sample's cell and the cells around it hold one phase
only.  Centroids are sum V_i x_i / A_k (not unwrapped across a periodic seam).  Kinetic energy is (1/2) sum rho_i V_i |v_i|^2,
with the volumes of the last full measurement, followed through particle management
(:meth:`Diagnostics.follow`): a particle that stays keeps its volume, one that absorbed
a merged partner gets the pair's sum, and an inserted one the mean volume of those that
stayed (the hole it fills belonged to its neighbours' cells, so until the next full
measurement the volumes add up to a little more than the domain's area).

**Energy budget** (:func:`energy_budget`): in a closed box (no moving wall, no body
force along a periodic axis) the forces can supply at most

    E_k(0) + sigma L_0 + sum_i m_i max_c g . (c - x_i),

the initial kinetic energy, the whole initial interface's energy and every particle
falling to the lowest corner c of the box.  The bound is loose on purpose: kinetic
energy above it is energy made from nothing.  L_0 comes from the smoothed colour
(:func:`interface_length`): across a flat interface c~ is the Gaussian profile
Phi(n / s), s = h / sqrt(2 alpha) (the 1D marginal of the weight exp(-alpha r^2/h^2)),
and the integral of Phi (1 - Phi) over n is s / sqrt(pi), so

    L_0 ~ (sqrt(pi) / s) sum_i V_i c~_i (1 - c~_i).
"""

import math

import numpy as np
import taichi as ti

from ..engine.field_pool import allocate
from ..engine.neighbors import NonFinitePosition
from ..engine.state import FLUID
from ..engine.vectors import BLOCK
from .voronoi_sampling import SampledVoronoi

_QUICK = 5  # max |v|^2, kinetic energy, non-finite count, min and max neighbour count


def interface_length(colour, volume, h: float, alpha: float) -> float:
    """The interface length from the smoothed colour of the fluid particles and their
    volumes (module doc)."""
    s = h / math.sqrt(2.0 * alpha)
    return float(math.sqrt(math.pi) / s * (volume * colour * (1.0 - colour)).sum())


def energy_budget(scene, x, v, mass, interface_length: float) -> float:
    """E_k(0) + sigma L_0 + sum_i m_i max_c g.(c - x_i) over the fluid particles given
    (positions, velocities and masses as arrays; module doc)."""
    x0, y0, x1, y1 = scene.domain
    corners = np.array([(x0, y0), (x1, y0), (x0, y1), (x1, y1)])
    g = np.asarray(scene.gravity, dtype=float)
    fall = (corners @ g)[None, :] - (x @ g)[:, None]
    kinetic = 0.5 * float((mass * (v ** 2).sum(axis=1)).sum())
    return kinetic + scene.sigma * interface_length + float((mass * fall.max(axis=1)).sum())


def full_only_columns(phases) -> list[str]:
    """The row keys that only a full measurement fills (NaN after a quick one)."""
    return [f"{q}_{ph.name}" for ph in phases for q in ("area", "cx", "cy")]


@ti.func
def _finite(a):
    """True unless a component is NaN or infinite (a - a is NaN for both)."""
    return (a - a).norm_sqr() == 0.0


@ti.kernel
def _quick_reduce(n: ti.i32, x: ti.template(), v: ti.template(), kind: ti.template(),
                  rho: ti.template(), volume: ti.template(), count: ti.template(),
                  partial: ti.template(), out: ti.types.ndarray()):
    """out = (max |v|^2, sum rho V |v|^2 / 2, non-finite particles, min count, max
    count) over the fluid particles (the finiteness check over all), blocked; ``out``
    a host array, written by the kernel itself (no launch to read a field back)."""
    for blk in range((n + BLOCK - 1) // BLOCK):
        speed2, energy, bad = 0.0, 0.0, 0.0
        low, high = 1e30, 0.0
        for i in range(blk * BLOCK, ti.min(n, (blk + 1) * BLOCK)):
            if not (_finite(x[i]) and _finite(v[i])):
                bad += 1.0
            elif kind[i] == FLUID:
                s2 = v[i].norm_sqr()
                speed2 = ti.max(speed2, s2)
                energy += 0.5 * rho[i] * volume[i] * s2
                low = ti.min(low, ti.cast(count[i], float))
                high = ti.max(high, ti.cast(count[i], float))
        partial[blk] = ti.Vector([speed2, energy, bad, low, high])
    ti.loop_config(serialize=True)
    for _ in range(1):
        total = ti.Vector([0.0, 0.0, 0.0, 1e30, 0.0])
        for blk in range((n + BLOCK - 1) // BLOCK):
            p = partial[blk]
            total = ti.Vector([ti.max(total[0], p[0]), total[1] + p[1], total[2] + p[2],
                               ti.min(total[3], p[3]), ti.max(total[4], p[4])])
        for c in ti.static(range(_QUICK)):
            out[c] = total[c]


@ti.kernel
def _follow_volumes(origin: ti.template(), absorbed: ti.template(), n: ti.i32,
                    n_walls: ti.i32, volume: ti.template(), spare: ti.template(),
                    partial: ti.template(), out: ti.template()):
    """volume[k] = volume[origin[k]] + volume[absorbed[k]] (each where >= 0) for k < n,
    and the inserted particles (origin -1) the mean of those that stayed fluid
    (origin >= n_walls), summed in blocks in a fixed order."""
    for k in range(n):
        value = 0.0
        if origin[k] >= 0:
            value = volume[origin[k]]
        if absorbed[k] >= 0:
            value += volume[absorbed[k]]
        spare[k] = value
    for blk in range((n + BLOCK - 1) // BLOCK):
        total, count = 0.0, 0.0
        for k in range(blk * BLOCK, ti.min(n, (blk + 1) * BLOCK)):
            if origin[k] >= n_walls:
                total += spare[k]
                count += 1.0
        partial[blk] = ti.Vector([total, count, 0.0, 0.0, 0.0])
    ti.loop_config(serialize=True)
    for _ in range(1):
        sums = ti.Vector([0.0, 0.0, 0.0, 0.0, 0.0])
        for blk in range((n + BLOCK - 1) // BLOCK):
            sums += partial[blk]
        out[None] = sums
    for k in range(n):
        value = spare[k]
        if origin[k] < 0 and out[None][1] > 0.0:
            value = out[None][0] / out[None][1]
        volume[k] = value


class Diagnostics:
    """Measure a :class:`~fpm_taichi.flow.projection.Stepper`'s particles (see module doc)."""

    def __init__(self, stepper):
        self.stepper = stepper
        scene = stepper.scene
        self.sampler = SampledVoronoi(scene.box, scene.dx, stepper.capacity,
                                      len(scene.phases))
        # host copies of the last full measurement: volumes, positions, phases and
        # the fluid mask (the energy budget of the stability stop reads them)
        self.volumes = self.positions = self.phases = self.fluid = None
        cap = stepper.capacity
        self.volume = allocate(float, cap)  # V_i of the last full measurement
        self._spare = allocate(float, cap)  # the volumes as a renumbering follows them
        self._partial = allocate(ti.types.vector(_QUICK, float),
                                 max(1, (cap + BLOCK - 1) // BLOCK))
        self._out = allocate(ti.types.vector(_QUICK, float), ())
        self._quick = np.zeros(_QUICK)  # quick()'s sums, written by its kernel
        self._unmeasured = {key: math.nan
                            for key in full_only_columns(stepper.scene.phases)}

    def phase_areas(self) -> np.ndarray | None:
        """A_k, each phase's area at the current positions, or None where a position is
        not finite: the sums of :meth:`measure`'s volumes over the phases, found with
        less work (no share per particle)."""
        state = self.stepper.state
        try:
            return self.sampler.areas(state.x, state.kind, state.phase, state.n)
        except NonFinitePosition:
            return None

    def _host_copies(self):
        """(x, phase, fluid mask) of the active particles on the host, or None where a
        fluid position is not finite."""
        st = self.stepper
        n = st.state.n
        x = st.state.x.to_numpy()[:n]
        fluid = st.state.kind.to_numpy()[:n] == FLUID
        if not np.isfinite(x[fluid]).all():
            return None
        return x, st.state.phase.to_numpy()[:n], fluid

    def follow(self, renumbering):
        """The particles were renumbered (particle management, the sort into cell
        order; a :class:`~fpm_taichi.engine.renumbering.Renumbering`): particle k was
        particle ``origin[k]`` before (-1: inserted) and absorbed particle
        ``absorbed[k]`` (-1: none).  Their volumes follow on the device (module doc):

            V_k <- V_origin[k] + V_absorbed[k],

        and an inserted particle gets the mean V of the fluid particles that stayed."""
        _follow_volumes(renumbering.origin, renumbering.absorbed, renumbering.n,
                        self.stepper.n_walls, self.volume, self._spare, self._partial,
                        self._out)

    def quick(self) -> dict:
        """The per-step row without areas and centroids (NaN there); see module doc."""
        st = self.stepper
        n = st.state.n
        _quick_reduce(n, st.state.x, st.state.v, st.state.kind, st.fields.rho, self.volume,
                      st.neighbors.count, self._partial, self._quick)
        speed2, energy, bad, low, high = (float(a) for a in self._quick)
        if bad:
            speed2 = energy = math.nan
        return {"max_speed": math.sqrt(speed2), "kinetic_energy": energy,
                "n_particles": int(n), "min_neighbours": int(low) if high else 0,
                "max_neighbours": int(high), **self._unmeasured}

    def measure(self) -> dict:
        """The full row: :meth:`quick` with fresh volumes, areas and centroids."""
        st = self.stepper
        copies = self._host_copies()
        if copies is None:
            return self.quick()
        x, phase, fluid = copies
        state = st.state
        self.sampler.volumes(state.x, state.kind, state.phase, state.n, self.volume)
        vol = self.volume.to_numpy()[:state.n]
        self.volumes, self.positions, self.phases, self.fluid = vol, x, phase, fluid
        row = self.quick()
        for k, ph in enumerate(st.scene.phases):
            sel = fluid & (phase == k)
            area = float(vol[sel].sum())
            row[f"area_{ph.name}"] = area
            for axis, name in ((0, "cx"), (1, "cy")):
                row[f"{name}_{ph.name}"] = float((vol[sel] * x[sel, axis]).sum() / area) \
                    if area > 0 else math.nan
        return row
