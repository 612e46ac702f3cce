"""Per-step measurements of a run: speed, kinetic energy, phase areas and centroids,
neighbour counts (docs/method.md section 11.1).

Two kinds of measurement, so that the one the next time step needs costs little:

* :meth:`Diagnostics.quick`, every step: max |u| over the fluid, kinetic energy,
  neighbour counts and a finiteness check of positions and velocities, as one device
  reduction (blocked in a fixed order, so deterministic) that returns five numbers;
* :meth:`Diagnostics.measure`, when asked (frames, every ``measure_every`` steps, after
  particle management, the last step): all of that plus the areas and centroids below,
  which need the particles on the host and a k-d tree.  The columns it alone fills are
  NaN in the rows of quick steps (:func:`full_only_columns`).

**Areas** are those of the Voronoi cells of the fluid particles: the domain is sampled
by a fixed lattice of points with spacing h_s = ``dx / SAMPLES_PER_DX`` and each sample
is given to its nearest fluid particle (a k-d tree, periodic in x when the domain is).
A particle's volume V_i is its share of samples times the sample area, so the volumes
always add up to the domain's area and A_k = sum of V_i over phase k measures the
region the phase occupies, whatever the particles' spacing or anisotropy.

*Between phases the samples are shared.*  With d_k the distance from a sample to the
nearest particle of phase k and m_k = (d_k^2 - min_(j != k) d_j^2) / (2 dx), the sample
goes to that particle in the share

    w_k = r_k / sum_j r_j,   r_k = clip(1/2 - m_k / h_s, 0, 1),

and within a phase whole to the nearest particle, as before.  With two phases r_a +
r_b = 1, so w_a = 1/2 + t |a - b| / (dx h_s) between the nearest a and the other b,
where t = (d_b^2 - d_a^2) / (2 |a - b|) is the sample's distance from the bisector of a
and b: the share is linear in that distance across the Voronoi edge between the phases,
over about one sample spacing, and an edge along the lattice gets its exact area
wherever it lies.  (With more phases r_k sum to more than 1 only near a point where
three meet.)  The shares are continuous in the positions, and so is A_k.  Given whole
(the nearest particle's), a lattice-aligned interface moves whole rows of samples at
once: a drop of radius 0.2 at R/dx 12 on its lattice measured A jumping by 64 samples
(0.9 % of its area) in one step where its particles had moved 0.01 dx, and the area
correction, which reads A_k every step, answered with a dilatation of the other sign
(docs/validation.md, "The sampled area's jumps").  Shared, A_k follows the area the
Voronoi edges sweep; what remains of the sampling error is smooth in the positions, up
to 8e-4 of the area of a drop at R/dx 12 whose particles are pushed outward
(tests/test_area_correction.py) and 6e-4 of a layer 8 spacings thick along which the
other phase's row slides (the samples see the zigzag of the edges between the rows).
Centroids are sum V_i x_i / A_k (not
unwrapped across a periodic seam).  Kinetic energy is (1/2) sum rho_i V_i |v_i|^2,
with the volumes of the last full measurement (the particles are the same between
two, since management forces one).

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
from scipy.spatial import cKDTree

from ..engine.field_pool import allocate
from ..engine.state import FLUID, load_padded
from ..engine.vectors import BLOCK

SAMPLES_PER_DX = 4
BLOCK_DX = 3  # the blocks of Diagnostics.phase_areas, in spacings
BLOCK_SAMPLES = BLOCK_DX * SAMPLES_PER_DX
PARALLEL_QUERIES = 50_000  # a k-d tree query of at least this many points uses all cores
_QUICK = 5  # max |v|^2, kinetic energy, non-finite count, min and max neighbour count


def _workers(queries: int) -> int:
    """Threads for a k-d tree query of this many points: all cores for a large one
    (the same owners either way), one for a small one, which starting the threads
    would cost more than it saves (2.7 ms against 0.05 ms for 64 points, measured)."""
    return -1 if queries >= PARALLEL_QUERIES else 1


def _phase_shares(dist, width: float) -> np.ndarray:
    """w_k of the module doc for samples at distances ``dist`` (samples x phases; inf for
    a phase with no particle) from each phase's nearest particle; ``width`` = dx h_s."""
    if dist.shape[1] == 1:
        return np.ones_like(dist)
    square = dist ** 2
    lowest = np.sort(square, axis=1)
    nearest_other = np.where(square == lowest[:, :1], lowest[:, 1:2], lowest[:, :1])
    closeness = np.clip(0.5 - (square - nearest_other) / (2.0 * width), 0.0, 1.0)
    return closeness / closeness.sum(axis=1, keepdims=True)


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
                  partial: ti.template(), out: ti.template()):
    """out = (max |v|^2, sum rho V |v|^2 / 2, non-finite particles, min count, max
    count) over the fluid particles (the finiteness check over all), blocked."""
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
        out[None] = total


class Diagnostics:
    """Measure a :class:`~fpm_taichi.flow.projection.Stepper`'s particles (see module doc)."""

    def __init__(self, stepper):
        self.stepper = stepper
        scene = stepper.scene
        box = scene.box
        self.box = box
        step = scene.dx / SAMPLES_PER_DX
        nx = int(round(box.width / step))
        ny = int(round(box.height / step))
        gx = box.x0 + (np.arange(nx) + 0.5) * box.width / nx
        gy = box.y0 + (np.arange(ny) + 0.5) * box.height / ny
        X, Y = np.meshgrid(gx, gy)
        self.samples = np.column_stack([X.ravel() - box.x0, Y.ravel() - box.y0])
        self.sample_area = box.width * box.height / (nx * ny)
        self._sample_step = step  # h_s
        self._share_width = scene.dx * step  # dx h_s: the shares' d_k^2 - d_0^2 scale
        # the blocks of phase_areas: each sample's block, and each block's centre,
        # half-diagonal and number of samples
        ix, iy = np.meshgrid(np.arange(nx) // BLOCK_SAMPLES, np.arange(ny) // BLOCK_SAMPLES)
        nbx = (nx + BLOCK_SAMPLES - 1) // BLOCK_SAMPLES
        self._block_of = (iy * nbx + ix).ravel()
        # a block's first and last sample along each axis (rows of blocks in y, as above)
        def corner(g, origin, first):
            start = np.arange(0, len(g), BLOCK_SAMPLES)
            return g[start if first else np.minimum(start + BLOCK_SAMPLES, len(g)) - 1] - origin

        low, high = (np.stack(np.meshgrid(corner(gx, box.x0, first), corner(gy, box.y0, first)),
                              axis=-1).reshape(-1, 2) for first in (True, False))
        self._block_centre = 0.5 * (low + high)
        self._block_radius = 0.5 * np.hypot(*(high - low).T)
        self._block_size = np.bincount(self._block_of).astype(float)
        self._nph = len(scene.phases)
        # host copies of the last full measurement: volumes, positions, phases and
        # the fluid mask (the energy budget of the stability stop reads them)
        self.volumes = self.positions = self.phases = self.fluid = None
        cap = stepper.capacity
        self.volume = allocate(float, cap)  # V_i of the last full measurement
        self._partial = allocate(ti.types.vector(_QUICK, float),
                                 max(1, (cap + BLOCK - 1) // BLOCK))
        self._out = allocate(ti.types.vector(_QUICK, float), ())
        self._unmeasured = {key: math.nan
                            for key in full_only_columns(stepper.scene.phases)}

    def _volumes(self, x, phase, fluid):
        """V_i of every particle (0 for walls) at positions x (module doc)."""
        _, shares = self._sample_shares(self._sample_frame(x[fluid]), phase[fluid],
                                        per_particle=True)
        vol = np.zeros(len(x))
        vol[np.flatnonzero(fluid)] = shares
        return vol

    def phase_areas(self) -> np.ndarray | None:
        """A_k, each phase's area at the current positions, or None where a fluid
        position is not finite: the sums of :meth:`measure`'s volumes over the phases,
        found with less work (no share per particle)."""
        copies = self._host_copies()
        if copies is None:
            return None
        x, phase, fluid = copies
        areas, _ = self._sample_shares(self._sample_frame(x[fluid]), phase[fluid],
                                       per_particle=False)
        return areas

    def _sample_shares(self, pts, phase, per_particle: bool):
        """(A_k, V_i or None) of the fluid particles at ``pts`` (the samples' frame) of
        phases ``phase``: every sample shared as the module doc says.

        The samples are taken in blocks of BLOCK_DX x BLOCK_DX spacings.  With d the
        distance from a block's centre to its nearest fluid particle and rho the
        block's half-diagonal, every sample of the block has its nearest particle
        within d_0 <= d + rho of itself.  A phase whose nearest particle is at d_k from
        a sample gets no share where d_k^2 - d_0^2 >= dx h_s.  Where the nearest
        particle of every other phase is farther from the centre than d + 2 rho + h_s,
        d_k - d_0 >= h_s and d_k + d_0 >= rho >= dx at every sample of the block, so
        the whole block belongs to the phase of the nearest one.  Only the samples of
        the other blocks (those near an interface) are measured one by one: the
        nearest particle, at d_0, and the nearest of each other phase within
        sqrt(d_0^2 + dx h_s) (a bounded query; one farther gets no share)."""
        members = [np.flatnonzero(phase == k) for k in range(self._nph)]
        trees = [self._tree(pts[m]) if len(m) else None for m in members]
        nearest = np.full((len(self._block_centre), self._nph), np.inf)
        for k, tree in enumerate(trees):
            if tree is not None:
                nearest[:, k], _ = tree.query(self._block_centre,
                                              workers=_workers(len(self._block_centre)))
        first = nearest.argmin(axis=1)
        reach = nearest.min(axis=1) + 2.0 * self._block_radius + self._sample_step
        others = np.where(np.arange(self._nph)[None, :] == first[:, None], np.inf, nearest)
        pure = others.min(axis=1) > reach
        counts = np.bincount(first[pure], weights=self._block_size[pure],
                             minlength=self._nph).astype(float)  # (int when none is)
        in_pure = pure[self._block_of]
        everyone = self._tree(pts)
        mixed = self.samples[~in_pure]
        if per_particle:  # every sample's nearest; a pure block's samples go whole to it
            d_all, owner_all = everyone.query(self.samples,
                                              workers=_workers(len(self.samples)))
            volumes = np.bincount(owner_all[in_pure], minlength=len(pts)).astype(float)
            d_0, owner = d_all[~in_pure], owner_all[~in_pure]
        else:
            d_0, owner = everyone.query(mixed, workers=_workers(len(mixed)))
        own = phase[owner]
        rows = np.arange(len(mixed))
        dist = np.full((len(mixed), self._nph), np.inf)
        dist[rows, own] = d_0
        owners = np.zeros((len(mixed), self._nph), dtype=int)
        owners[rows, own] = owner
        for k, tree in enumerate(trees):
            other = np.flatnonzero(own != k)
            if tree is None or not len(other):
                continue
            bound = math.sqrt(float(d_0[other].max()) ** 2 + self._share_width)
            d_k, i_k = tree.query(mixed[other], workers=_workers(len(other)),
                                  distance_upper_bound=bound)
            found = np.isfinite(d_k)
            dist[other, k] = d_k
            owners[other[found], k] = members[k][i_k[found]]
        share = _phase_shares(dist, self._share_width)
        counts += share.sum(axis=0)
        if not per_particle:
            return counts * self.sample_area, None
        for k in range(self._nph):
            volumes += np.bincount(owners[:, k], weights=share[:, k], minlength=len(pts))
        volumes *= self.sample_area
        return counts * self.sample_area, volumes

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

    def _sample_frame(self, points):
        """Points in the samples' frame (box origin at 0; wrapped in a periodic x)."""
        box = self.box
        pts = points - np.array([box.x0, box.y0])
        if box.periodic_x:
            pts[:, 0] %= box.width
        return pts

    def _tree(self, pts):
        box = self.box
        if box.periodic_x:
            # periodic in x only: a y period far larger than the box never wraps
            return cKDTree(np.clip(pts, 0, None), boxsize=[box.width, 1e6 * box.height])
        return cKDTree(pts)

    def quick(self) -> dict:
        """The per-step row without areas and centroids (NaN there); see module doc."""
        st = self.stepper
        n = st.state.n
        _quick_reduce(n, st.state.x, st.state.v, st.state.kind, st.fields.rho, self.volume,
                      st.neighbors.count, self._partial, self._out)
        speed2, energy, bad, low, high = (float(a) for a in self._out.to_numpy())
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
        vol = self._volumes(x, phase, fluid)
        self.volumes, self.positions, self.phases, self.fluid = vol, x, phase, fluid
        load_padded(self.volume, vol)
        row = self.quick()
        for k, ph in enumerate(st.scene.phases):
            sel = fluid & (phase == k)
            area = float(vol[sel].sum())
            row[f"area_{ph.name}"] = area
            for axis, name in ((0, "cx"), (1, "cy")):
                row[f"{name}_{ph.name}"] = float((vol[sel] * x[sel, axis]).sum() / area) \
                    if area > 0 else math.nan
        return row
