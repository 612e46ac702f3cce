"""The flux-form viscous operator with the transpose term in the operator
(``Numerics.viscous_transpose = "implicit"``, :mod:`fpm_taichi.flow.flux_viscous`)."""

import numpy as np
import pytest
import taichi as ti

import fpm_taichi as fpm
from fpm_taichi.flow.flux_viscous import FluxViscous
from fpm_taichi.flow.scene import Numerics
from fpm_taichi.engine.state import FLUID, WALL

SLOPE = 0.5  # mu = 1 + SLOPE x


def _coupled_operator_error(points):
    """Max error, away from the walls, of the coupled rows' viscous force against
    div(mu (grad v + grad v^T)) + grad(mu div v) for v = (x^2, x y), mu = 1 + a x:
    exactly (8 + 15 a x, a y) (the second term, a bulk viscosity, vanishes where
    div v = 0)."""
    box = fpm.Box(0.0, 0.0, 1.0, 1.0)
    cloud = fpm.jittered_box(box, points, seed=5)
    walls_first = np.argsort(cloud.kind != WALL, kind="stable")
    kind = cloud.kind[walls_first]
    n, n_walls = cloud.n, int((kind == WALL).sum())
    state = fpm.ParticleState(capacity=n)
    state.set_particles(cloud.x[walls_first], kind=kind, normal=cloud.normal[walls_first])
    nl = fpm.NeighborList(n, box, h=3.0 * cloud.dx)
    nl.build(state.x, n)
    x, y = cloud.x[walls_first].T
    fields = {}
    for name, value in (("mu", 1.0 + SLOPE * x), ("rho", np.ones(n))):
        fields[name] = ti.field(float, n)
        fields[name].from_numpy(value)
    fixed = ti.Vector.field(2, ti.i32, max(n_walls, 1))
    fixed.fill(1)
    viscous = FluxViscous(nl, alpha=6.25, n_walls=n_walls, fixed=fixed,
                          transpose="implicit")
    viscous.build(state.x)
    dt = 1e-3
    A, _ = viscous.coupled_matrix(dt, fields["rho"], fields["mu"], state.x,
                                  state.kind).to_scipy()
    z = np.concatenate([x ** 2, x * y])
    force = (z - A @ z) / dt  # (dt / rho) times the force, rho = 1
    exact = np.concatenate([8.0 + 15.0 * SLOPE * x, SLOPE * y])
    inner = (kind == FLUID) & (np.minimum.reduce([x, y, 1 - x, 1 - y]) > 3.5 / points)
    return float(np.abs(force - exact)[np.concatenate([inner, inner])].max())


def test_coupled_viscous_operator_is_the_full_stress_and_converges():
    """The pair stencils mu_ij (l_ij + 2 d_k d_l) reproduce the whole stress of a
    variable viscosity; dropping the transpose pairs would leave an O(1) error
    (the transpose and bulk pairs give (6 + 11 a x, 0) here)."""
    coarse, fine = _coupled_operator_error(24), _coupled_operator_error(48)
    assert fine < 0.03  # of a force 8 to 15.5 (measured 0.0145 at 24 and 0.0088 at 48)
    assert coarse / fine > 1.3  # converging (measured 1.66)


def test_transpose_and_pair_viscosity_need_the_flux_form():
    assert Numerics(viscous_form="flux", viscous_transpose="implicit",
                    pair_viscosity="phase").pair_viscosity == "phase"
    for name, value in (("viscous_transpose", "implicit"), ("pair_viscosity", "phase")):
        with pytest.raises(ValueError, match=f"{name}.*viscous_form"):
            Numerics(**{name: value})
        with pytest.raises(ValueError, match=name):
            Numerics(viscous_form="flux", **{name: "sometimes"})
