"""The buoyancy potential at the interface: erfinv, and Phi taken at the nearest
interface point (constant across the band of a flat interface)."""

import numpy as np
import taichi as ti

from fpm_taichi.flow.interface import erfinv
from fpm_taichi.flow.projection import Stepper
from fpm_taichi.flow.scene import Phase, Scene
from fpm_taichi.flow.shapes import Rectangle


def test_erfinv_matches_scipy():
    from scipy.special import erfinv as exact

    xs = np.array([-0.998, -0.9, -0.5, -0.01, 0.0, 0.2, 0.7, 0.95, 0.999])
    size = len(xs)
    out = ti.field(float, size)
    src = ti.field(float, size)
    src.from_numpy(xs)

    @ti.kernel
    def apply():
        for i in range(size):
            out[i] = erfinv(src[i])

    apply()
    assert np.allclose(out.to_numpy(), exact(xs), rtol=1e-6, atol=1e-9)


def test_potential_is_constant_across_a_flat_band():
    """Heavy below light: Phi at the particles varies by g times the band's width;
    taken at the nearest interface point it varies by a small fraction of that, and
    after the band average by less still."""
    scene = Scene(name="layers", domain=(0, 0, 1, 1), dx=1 / 24, t_end=1.0,
                  gravity=(0.0, -9.81),
                  walls={s: "free-slip" for s in ("left", "right", "bottom", "top")},
                  phases=(Phase("light", 1.0, 0.1),
                          Phase("heavy", 3.0, 0.1, region=Rectangle(0, 0, 1, 0.5))))
    st = Stepper(scene)
    st._neighbours()
    st._stencils()
    st._properties()
    st._interface_force()
    n, f = st.n, st.fields
    band = (f.has_normal.to_numpy()[:n] == 1) & (st.state.kind.to_numpy()[:n] == 0)
    w = np.linalg.norm(f.grad_c.to_numpy()[:n][band], axis=1)  # the force's weight

    def spread(values):  # |grad c~|-weighted rms about the weighted mean
        mean = np.average(values, weights=w)
        return np.sqrt(np.average((values - mean) ** 2, weights=w))

    at_particles = spread(-9.81 * (st.state.x.to_numpy()[:n, 1][band] - 0.5))
    raw, smoothed = (spread(g.to_numpy()[:n][band]) for g in (f.phi_raw, f.phi))
    assert at_particles > 9.81 * scene.dx
    assert raw < 0.1 * at_particles
    assert smoothed < 0.01 * raw
    # x_ref is the box centre, on the interface: Phi there is zero
    assert abs(np.average(f.phi.to_numpy()[:n][band], weights=w)) < 1e-3
