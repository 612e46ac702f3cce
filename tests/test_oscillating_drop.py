"""The oscillating drop (:mod:`fpm_taichi.studies.oscillation_study`): its theory, its
measure of the shape, the fit of the frequency, the scene's checks, and a short run."""

import math

import numpy as np
import pytest

from fpm_taichi.engine.state import FLUID
from fpm_taichi.studies.oscillation_study import (EPS, fit_oscillation, oscillating_drop_scene,
                                                  run_case, shape_moment)
from fpm_taichi.studies.theory import drop_oscillation_mode, drop_oscillation_omega


def test_the_frequency_is_rayleighs():
    # omega^2 = m (m^2 - 1) sigma / ((rho_in + rho_out) R^3)
    assert drop_oscillation_omega(2, 1.0, 1.0, 1.0, 0.25) == pytest.approx(math.sqrt(192.0))
    assert drop_oscillation_omega(3, 2.0, 3.0, 1.0, 0.5) == pytest.approx(math.sqrt(24.0 * 2 / 4 / 0.125))
    # heavier drops and larger ones oscillate more slowly, R^(-3/2)
    assert drop_oscillation_omega(2, 1.0, 10.0, 1.0, 0.25) < drop_oscillation_omega(2, 1.0, 1.0, 1.0, 0.25)
    assert drop_oscillation_omega(2, 1.0, 1.0, 1.0, 1.0) == pytest.approx(
        drop_oscillation_omega(2, 1.0, 1.0, 1.0, 0.25) / 8.0)
    with pytest.raises(ValueError, match="mode"):
        drop_oscillation_omega(1, 1.0, 1.0, 1.0, 0.25)
    with pytest.raises(ValueError, match="radius"):
        drop_oscillation_omega(2, 1.0, 1.0, 1.0, 0.0)


def test_the_viscous_mode_has_its_limits():
    inviscid = drop_oscillation_omega(2, 1.0, 1.0, 1.0, 0.25)
    # nearly inviscid: Rayleigh's frequency
    assert drop_oscillation_mode(2, 1.0, 1.0, 1.0, 1e-9, 1e-9, 0.25) == pytest.approx(
        1j * inviscid, abs=1e-4 * inviscid)
    # a drop in vacuum, small viscosity: gamma = 2 m (m - 1) nu / R^2, omega unchanged
    for m, nu in ((2, 1e-4), (3, 1e-4)):
        s = drop_oscillation_mode(m, 1.0, 1.0, 1e-5, nu, 1e-9, 0.25)
        assert -s.real == pytest.approx(2 * m * (m - 1) * nu / 0.25 ** 2, rel=0.02)
        assert s.imag == pytest.approx(drop_oscillation_omega(m, 1.0, 1.0, 1e-5, 0.25),
                                       rel=1e-3)
    # between two fluids the boundary layer slows and damps it: the study's case
    s = drop_oscillation_mode(2, 1.0, 1.0, 1.0, 0.01, 0.01, 0.25)
    assert s.imag == pytest.approx(0.9238 * inviscid, rel=1e-3)
    assert -s.real == pytest.approx(1.2137, rel=1e-3)
    with pytest.raises(ValueError, match="mu_out"):
        drop_oscillation_mode(2, 1.0, 1.0, 1.0, 0.01, 0.0, 0.25)


def _inside(eps, m, spacing=1e-3, radius=0.25, centre=(0.3, -0.2)):
    """A fine lattice's points inside r = R (1 + eps cos(m theta))."""
    g = np.arange(-1.5 * radius, 1.5 * radius, spacing)
    x, y = np.meshgrid(g, g)
    r, theta = np.hypot(x, y), np.arctan2(y, x)
    keep = r <= radius * (1 + eps * np.cos(m * theta))
    return np.column_stack([x[keep] + centre[0], y[keep] + centre[1]])


@pytest.mark.parametrize("m", [2, 3])
def test_the_shape_moment_reads_the_mode(m):
    # (m + 2) eps / 2 to first order in eps; zero for a circle, wherever it sits
    for eps in (0.02, 0.05):
        assert shape_moment(_inside(eps, m), m) == pytest.approx((m + 2) * eps / 2, rel=0.03)
    assert abs(shape_moment(_inside(0.0, m), m)) < 1e-3


def test_the_fit_finds_a_damped_cosine():
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 1.0, 300)
    signal = 0.1 * np.cos(13.0 * t + 0.3) * np.exp(-0.5 * t) + 0.004
    fit = fit_oscillation(t, signal + 1e-3 * rng.standard_normal(t.size), 14.0)
    assert fit["omega"] == pytest.approx(13.0, rel=2e-3)
    assert fit["gamma"] == pytest.approx(0.5, abs=0.05)
    assert fit["amplitude"] == pytest.approx(0.1, rel=0.02)
    assert fit["offset"] == pytest.approx(0.004, abs=5e-4)


@pytest.mark.parametrize("options, message", [
    (dict(resolution=3), "resolution"), (dict(eps=0.5), "eps"), (dict(mode=1), "mode"),
    (dict(density_ratio=0.0), "density_ratio"), (dict(viscosity=-1.0), "viscosity"),
    (dict(periods=math.nan), "periods")])
def test_the_scene_names_a_bad_argument(options, message):
    options = {"resolution": 12, **options}
    with pytest.raises(ValueError, match=message):
        oscillating_drop_scene(**options)


def test_the_scene_holds_the_perturbed_drop():
    scene = oscillating_drop_scene(12, 10.0)
    assert scene.domain[2] == pytest.approx(6 * 0.25) and scene.phases[1].density == 10.0
    assert all(p.viscosity == 0.01 for p in scene.phases)
    # two periods of the viscous theory
    assert scene.t_end == pytest.approx(4 * math.pi / drop_oscillation_mode(
        2, 1.0, 10.0, 1.0, 0.01, 0.01, 0.25).imag)
    assert oscillating_drop_scene(12, viscosity=0.0).t_end == pytest.approx(
        4 * math.pi / drop_oscillation_omega(2, 1.0, 1.0, 1.0, 0.25))
    particles = scene.initial_particles()
    drop = particles.x[(particles.kind == FLUID) & (particles.phase == 1)]
    # the lattice's staircase holds the mode to about 10 % at R/dx = 12
    assert shape_moment(drop, 2) == pytest.approx(2 * EPS, rel=0.15)


@pytest.mark.slow  # in CI's smoke run: 40 s
@pytest.mark.smoke
def test_the_drop_oscillates_at_the_viscous_frequency():
    """R/dx = 12, equal densities, mu = 0.01, 1.25 periods: the frequency within 2 %
    of the exact viscous mode (measured -1.1 % over two periods, docs/validation.md,
    "A drop that oscillates"), and the drop passes through the circle and back without
    gaining amplitude.  Inviscid, the same drop oscillates 5.9 % slower than Rayleigh's
    frequency: the negative control, 1.25 periods too."""
    row = run_case(12, 1.0, periods=1.25, progress=False)
    assert abs(row["omega_ratio"] - 1) < 0.02
    moment = np.asarray(row["series"]["moment"])
    assert moment.min() < -0.5 * moment[0]  # through the circle and beyond
    assert np.abs(moment).max() <= 1.02 * moment[0]
    inviscid = run_case(12, 1.0, periods=1.25, progress=False, viscosity=0.0)
    assert inviscid["omega_ratio"] < 0.96
