"""How the interface force enters the step: spread across the band
(``Numerics.force_weight``: F_s = s grad H(c~), with H = c~, "volume", or
H' = rho(c~) / rho_bar, "density"), and with the pressure source's grad s . grad H
(``Numerics.strength_gradient``)."""

import numpy as np
import pytest
import taichi as ti

from fpm_taichi.engine.field_pool import allocate
from fpm_taichi.flow import interface
from fpm_taichi.flow.projection import Stepper
from fpm_taichi.flow.scene import Numerics, Phase, Scene
from fpm_taichi.flow.shapes import Circle


def test_density_weighted_colour_runs_from_zero_to_one_with_the_density_as_slope():
    rho_0, rho_1 = 1000.0, 100.0  # the rising bubble's: the light phase is phase 1
    c = np.linspace(0.0, 1.0, 101)
    colour, out = allocate(float, c.size), allocate(float, c.size)
    colour.from_numpy(c)
    interface.density_weighted_colour(c.size, colour, rho_0, rho_1 - rho_0, out)
    H = out.to_numpy()
    assert H[0] == 0.0 and H[-1] == pytest.approx(1.0, abs=1e-15)
    slope = np.gradient(H, c, edge_order=2)
    rho = rho_0 + (rho_1 - rho_0) * c
    assert np.allclose(slope, rho / (0.5 * (rho_0 + rho_1)), rtol=1e-12)


def _drop(pressure_form, **numerics):
    return Scene(name="drop", domain=(0, 0, 1, 1), dx=1 / 24, t_end=1.0, sigma=1.0,
                 phases=(Phase("out", 1.0, 0.1),
                         Phase("drop", 10.0, 0.1, region=Circle(0.5, 0.5, 0.25))),
                 numerics=Numerics(pressure_form=pressure_form, **numerics))


CHOICES = ({"force_weight": "volume"}, {"force_weight": "density"},
           {"strength_gradient": True})


@pytest.mark.slow  # in CI's smoke run: 48 s, with the compilation of each choice's kernels
@pytest.mark.smoke
@pytest.mark.parametrize("pressure_form", ["fpm", "flux"])
def test_a_constant_strength_is_balanced_exactly_by_every_choice(monkeypatch,
                                                                 pressure_form):
    """With s the same at every particle, p = q + s H solves the pressure system, so
    the force and the pressure gradient cancel to rounding: the pressure's source and
    the force must be built from the same H, and grad s . grad H must vanish.  The
    drop of density 10 in a fluid of density 1, at rest, one step; the curvature's
    variation along the band (what moves a real drop) is taken out by setting s = 4
    everywhere."""

    @ti.kernel
    def constant_strength(n: ti.i32, sigma: float, kappa: ti.template(), drho: float,
                          phi: ti.template(), out: ti.template()):
        for i in range(n):
            out[i] = 4.0

    monkeypatch.setattr(interface, "interface_coefficient", constant_strength)
    speeds = []
    for choice in CHOICES:
        st = Stepper(_drop(pressure_form, **choice))
        st.step()
        speeds.append(np.abs(st.state.to_numpy()["v"]).max())
        assert speeds[-1] < 1e-8, (choice, speeds)
    # the control: the real strength sigma kappa^ moves the drop by far more
    monkeypatch.undo()
    st = Stepper(_drop(pressure_form, force_weight="density", strength_gradient=True))
    st.step()
    assert np.abs(st.state.to_numpy()["v"]).max() > 1e3 * max(speeds)
