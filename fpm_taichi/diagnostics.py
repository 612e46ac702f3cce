"""Per-step measurements of a run: speed, kinetic energy, phase areas and centroids,
neighbour counts.

**Areas** are those of the Voronoi cells of the fluid particles: the domain is sampled
by a fixed lattice of points with spacing ``dx / SAMPLES_PER_DX`` and each sample is
given to its nearest fluid particle (a k-d tree, periodic in x when the domain is).
A particle's volume V_i is its number of samples times the sample area, so the
volumes always add up to the domain's area and A_k = sum of V_i over phase k measures
the region the phase occupies, whatever the particles' spacing or anisotropy.  The
sampling error is about (perimeter x sample spacing) / sqrt(samples on the perimeter),
a few 1e-4 of the area for the scenes here.  Centroids are sum V_i x_i / A_k (not
unwrapped across a periodic seam).  Kinetic energy is (1/2) sum rho_i V_i |v_i|^2.
"""

import math

import numpy as np
from scipy.spatial import cKDTree

from .state import FLUID

SAMPLES_PER_DX = 4


class Diagnostics:
    """Measure a :class:`~fpm_taichi.projection.Stepper`'s particles (see module doc)."""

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
        self.volumes = None

    def _volumes(self, x, fluid):
        box = self.box
        pts = x[fluid] - np.array([box.x0, box.y0])
        if box.periodic_x:
            pts[:, 0] %= box.width
            # periodic in x only: a y period far larger than the box never wraps
            tree = cKDTree(np.clip(pts, 0, None), boxsize=[box.width, 1e6 * box.height])
        else:
            tree = cKDTree(pts)
        _, owner = tree.query(self.samples)
        vol = np.zeros(len(x))
        vol[np.flatnonzero(fluid)] = np.bincount(owner, minlength=pts.shape[0]) \
            * self.sample_area
        return vol

    def measure(self) -> dict:
        """One row of diagnostics for the current state (flat dict of numbers)."""
        st = self.stepper
        n = st.state.n
        x = st.state.x.to_numpy()[:n]
        v = st.state.v.to_numpy()[:n]
        phase = st.state.phase.to_numpy()[:n]
        fluid = st.state.kind.to_numpy()[:n] == FLUID
        rho = st.fields.rho.to_numpy()[:n]
        counts = st.neighbors.count.to_numpy()[:n][fluid]
        if not (np.isfinite(x).all() and np.isfinite(v).all()):
            return {"max_speed": math.nan, "kinetic_energy": math.nan, "n_particles": n,
                    "min_neighbours": int(counts.min()), "max_neighbours": int(counts.max()),
                    **{f"{q}_{ph.name}": math.nan for ph in st.scene.phases
                       for q in ("area", "cx", "cy")}}
        vol = self._volumes(x, fluid)
        self.volumes = vol
        speed2 = (v[fluid] ** 2).sum(axis=1)
        row = {"max_speed": float(np.sqrt(speed2.max())) if speed2.size else 0.0,
               "kinetic_energy": float(0.5 * (rho[fluid] * vol[fluid] * speed2).sum()),
               "n_particles": int(n),
               "min_neighbours": int(counts.min()), "max_neighbours": int(counts.max())}
        for k, ph in enumerate(st.scene.phases):
            sel = fluid & (phase == k)
            area = float(vol[sel].sum())
            row[f"area_{ph.name}"] = area
            for axis, name in ((0, "cx"), (1, "cy")):
                row[f"{name}_{ph.name}"] = float((vol[sel] * x[sel, axis]).sum() / area) \
                    if area > 0 else math.nan
        return row
