"""Interfaces that meet a wall (``Numerics.mirror_walls``): the interface fields of a
free-slip box of width lambda/2 are those of the periodic box of width lambda, whose
fluid is the mirror image of the half box across its side walls."""

import numpy as np
import pytest

from fpm_taichi.flow.projection import Stepper
from fpm_taichi.flow.scene import Numerics
from fpm_taichi.studies.scenes.rayleigh_taylor import rayleigh_taylor_scene

DX = 0.2 / 32


def _interface_fields(sides, mirror, colour_passes=1):
    """Fluid positions and interface fields of a Rayleigh-Taylor cosine interface."""
    scene = rayleigh_taylor_scene(amplitude=0.02, sigma=0.02, sides=sides, dx=DX,
                                  numerics=Numerics(mirror_walls=mirror,
                                                    colour_passes=colour_passes))
    stepper = Stepper(scene)
    fields = stepper.interface_fields()
    n = stepper.n
    fluid = stepper.state.kind.to_numpy()[:n] == 0
    x = stepper.state.x.to_numpy()[:n][fluid]
    return x, {name: value[fluid] for name, value in fields.items()}


def _lattice_key(p):
    return tuple(np.round(p / DX * 1000).astype(int))


@pytest.fixture(scope="module")
def periodic():
    x, fields = _interface_fields("periodic", True)
    return {_lattice_key(p): i for i, p in enumerate(x)}, fields


def _differences(periodic, mirror):
    key, reference = periodic
    x, fields = _interface_fields("free-slip", mirror)
    same = np.array([key[_lattice_key(p)] for p in x])
    return {name: float(np.abs(fields[name] - reference[name][same]).max())
            for name in ("colour", "normal", "kappa_raw", "kappa")}, \
        float(np.abs(reference["kappa"]).max())


def test_mirror_walls_give_the_periodic_interface_fields(periodic):
    """c~, the normals and the raw curvature agree to rounding; the band-averaged
    curvature to 0.5 % (its weights |grad c~| come from the one-sided gradient that
    the balanced force needs; measured 0.05 %, 0.09 % with the seeding of v0.16)."""
    diff, scale = _differences(periodic, True)
    assert diff["colour"] < 1e-12
    assert diff["normal"] < 1e-12
    assert diff["kappa_raw"] < 1e-9 * scale
    assert diff["kappa"] < 5e-3 * scale


def test_one_sided_sums_at_walls_differ_from_the_periodic_fields(periodic):
    """The control: without the mirror the normals next to the walls tilt and the
    raw curvature there is off by more than the interface's own curvature (measured:
    0.10 rad, 2.1 times, and 3.5 % of it after the band average, against 0.05 % with
    the mirror; with the seeding of v0.16, which slid the fluids past each other,
    0.19 rad, 7.5 times and 15 %)."""
    diff, scale = _differences(periodic, False)
    assert diff["normal"] > 0.05
    assert diff["kappa_raw"] > scale
    assert diff["kappa"] > 0.02 * scale


@pytest.mark.slow  # an option's path with steppers of its own: kept out of the suite's time
def test_mirror_walls_hold_for_more_colour_passes():
    """A second Shepard pass of c~ sees the images too: c~ and the normals of the half
    box still agree with the periodic box to rounding."""
    x_p, periodic = _interface_fields("periodic", True, colour_passes=2)
    key = {_lattice_key(p): i for i, p in enumerate(x_p)}
    x, fields = _interface_fields("free-slip", True, colour_passes=2)
    same = np.array([key[_lattice_key(p)] for p in x])
    for name in ("colour", "normal"):
        assert np.abs(fields[name] - periodic[name][same]).max() < 1e-12, name


def test_mirror_walls_is_a_switch():
    with pytest.raises(ValueError, match="mirror_walls"):
        Numerics(mirror_walls=1)


@pytest.mark.slow
def test_free_slip_box_grows_at_the_periodic_rate_with_surface_tension():
    """Rayleigh-Taylor at 0.5 sigma_c, wavelength/32: the half box with free-slip
    sides grows at the rate of the periodic box (measured +13.4 % and +13.2 % against
    theory, so 0.2 % apart), and without the mirror it does not (+8.1 %, 4.5 % apart).
    About a minute: slow."""
    from fpm_taichi.studies.rt_study import run_growth_case

    def rate(sides, mirror=True):
        return run_growth_case(0.5, 32, "rate", 1.5, sides=sides, progress=False,
                               numerics=Numerics(mirror_walls=mirror))["rate"]

    periodic = rate("periodic")
    assert rate("free-slip") == pytest.approx(periodic, rel=0.01)
    assert abs(rate("free-slip", mirror=False) / periodic - 1) > 0.03
