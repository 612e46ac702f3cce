"""Channel flow driven along a periodic axis: the exact two-layer profile and start-up
series, the split of gravity into its reduced and body-force parts, the single-fluid
Poiseuille channel, a coarse two-layer run, and (slow) the whole validation of
``fpm-taichi validate channel``."""

import numpy as np
import pytest

from fpm_taichi.flow.projection import Features, Stepper, gravity_parts
from fpm_taichi.flow.scene import Numerics, Phase, Scene
from fpm_taichi.studies.scenes.channel import exact_velocity, poiseuille_scene, \
    two_layer_channel_scene
from fpm_taichi.studies.theory import poiseuille_startup_velocity, two_layer_channel_velocity


# H, a, mu_1, mu_2, rho_1, rho_2, f
LAYERS = (1.0, 0.4, 5.0, 0.1, 10.0, 1.0, 2.0)


def test_two_layer_profile_is_continuous_in_u_and_stress_with_no_slip():
    height, a, mu1, mu2, rho1, rho2, f = LAYERS
    u = lambda y: two_layer_channel_velocity(y, *LAYERS)  # noqa: E731
    eps = 1e-7
    assert u(0.0) == 0.0 and abs(u(height)) < 1e-14
    assert u(a - eps) == pytest.approx(u(a + eps), abs=1e-6)
    slope_below = (u(a) - u(a - eps)) / eps
    slope_above = (u(a + 2 * eps) - u(a + eps)) / eps
    assert mu1 * slope_below == pytest.approx(mu2 * slope_above, rel=1e-5)
    assert slope_above == pytest.approx(mu1 / mu2 * slope_below, rel=1e-5)


def test_two_layer_profile_solves_the_momentum_balance_in_each_layer():
    """mu_k u'' = -rho_k f: the second difference of the quadratic is exact."""
    height, a, mu1, mu2, rho1, rho2, f = LAYERS
    d = 1e-3
    for y, mu, rho in ((0.2, mu1, rho1), (0.7, mu2, rho2)):
        u = two_layer_channel_velocity(np.array([y - d, y, y + d]), *LAYERS)
        assert mu * (u[0] - 2 * u[1] + u[2]) / d ** 2 == pytest.approx(-rho * f,
                                                                       rel=1e-6)


def test_equal_fluids_give_poiseuille_wherever_the_interface_is():
    y = np.linspace(0.0, 2.0, 41)
    for a in (0.3, 1.0, 1.7):
        u = two_layer_channel_velocity(y, 2.0, a, 0.5, 0.5, 2.0, 2.0, 3.0)
        np.testing.assert_allclose(u, 3.0 * y * (2.0 - y) / (2 * 0.25), atol=1e-12)


def test_startup_series_from_rest_to_poiseuille_and_its_equation():
    """u(y, 0) = 0, u -> Poiseuille, and du/dt = nu u_yy + f at an interior point."""
    height, nu, f = 1.0, 0.5, 2.0
    y = np.linspace(0.0, height, 21)
    np.testing.assert_allclose(poiseuille_startup_velocity(y, 0.0, height, nu, f), 0.0,
                               atol=1e-7)
    np.testing.assert_allclose(poiseuille_startup_velocity(y, 20.0, height, nu, f),
                               f * y * (height - y) / (2 * nu), atol=1e-12)
    t, dt, dy = 0.05, 1e-6, 1e-3
    u = lambda y, t: poiseuille_startup_velocity(np.asarray(y), t, height, nu, f)  # noqa
    dudt = (u(0.3, t + dt) - u(0.3, t - dt)) / (2 * dt)
    uyy = (u(0.3 - dy, t) - 2 * u(0.3, t) + u(0.3 + dy, t)) / dy ** 2
    assert dudt == pytest.approx(nu * uyy + f, rel=1e-5)


def test_gravity_along_a_periodic_axis_is_a_body_force():
    """g_x cannot be absorbed into a periodic pressure: it is the body force; g_y stays
    reduced.  Without periodic sides all of g is reduced (one or two phases)."""
    channel = Scene(name="c", domain=(0, 0, 1, 1), dx=0.1, t_end=1.0,
                    walls={"left": "periodic", "right": "periodic"},
                    gravity=(2.0, -9.81), phases=(Phase("f", 1.0, 0.1),))
    assert gravity_parts(channel) == ((0.0, -9.81), (2.0, 0.0))
    features = Features.of(channel)
    assert features.body_gravity and features.reduced_gravity
    box = Scene(name="b", domain=(0, 0, 1, 1), dx=0.1, t_end=1.0, gravity=(2.0, -9.81),
                phases=(Phase("f", 1.0, 0.1),))
    assert gravity_parts(box) == ((2.0, -9.81), (0.0, 0.0))
    assert not Features.of(box).body_gravity
    assert not Features.of(two_layer_channel_scene(divisions=16)).reduced_gravity


def test_scene_parameters_are_checked():
    with pytest.raises(ValueError, match="between particle rows"):
        two_layer_channel_scene(divisions=15)
    with pytest.raises(ValueError, match="viscosity_ratio"):
        two_layer_channel_scene(viscosity_ratio=0.0)
    with pytest.raises(ValueError, match="divisions"):
        poiseuille_scene(divisions=4)
    with pytest.raises(ValueError, match="start-up"):
        exact_velocity(two_layer_channel_scene(divisions=16), np.zeros(2), t=1.0)


# The steady state does not depend on dt (the body force is in the viscous solve):
# 3 times the study's dt takes a third of the steps to the same error (measured:
# 6.40 % against 6.36 %, and 17.98 % against 17.98 %), still below the advection limit.
STEADY_DT = 0.03

# the Poiseuille runs are under -m slow (the suite's time), the FPM form's in CI's smoke
# run (27 s); the flux form's viscosity-jump tests below stay in the suite
@pytest.mark.parametrize("form", [
    pytest.param("fpm", marks=[pytest.mark.slow, pytest.mark.smoke]),
    pytest.param("flux", marks=pytest.mark.slow)])
def test_single_fluid_channel_reaches_the_exact_poiseuille_profile(form):
    """From rest to steady state (nu = 1: 15 decay times of the slowest mode), in either
    viscous form.  The body force is on the right-hand side of the viscous solve, so the
    steady state of the scheme is v~, the discrete steady solution, whatever dt.
    Poiseuille is quadratic, which the least-squares Laplacian (full or difference fit)
    reproduces exactly, so u is the exact profile to the solver tolerance (measured
    8e-7 of the peak in both forms)."""
    dt = 0.01
    scene = poiseuille_scene(16, viscosity=1.0, accel=8.0, t_end=1.5,
                             numerics=Numerics(dt_max=dt, viscous_form=form))
    st = Stepper(scene)
    while st.t < scene.t_end * (1 - 1e-12):
        st.step(remaining=scene.t_end - st.t)
    s = st.state.to_numpy()
    fluid = s["kind"] == 0
    y, u = s["x"][fluid, 1], s["v"][fluid, 0]
    exact = exact_velocity(scene, y)
    assert exact.max() == pytest.approx(1.0, rel=0.01)
    assert np.abs(u - exact).max() < 1e-4 * exact.max()
    # the no-slip walls' shear stress, mu du/dy = -+ f H / 2 (f = rho accel = 8, H = 1),
    # from the particles' profile
    height = scene.box.height
    slope = np.polyval(np.polyder(np.polyfit(y - scene.box.y0, u, 2)), [0.0, height])
    assert slope * 1.0 == pytest.approx([8.0 * height / 2, -8.0 * height / 2], rel=1e-3)
    assert np.abs(s["v"][fluid, 1]).max() < 1e-4
    assert np.ptp(s["p"][fluid]) < 1e-3  # no pressure gradient along the channel


def test_coarse_two_layer_channel_against_the_exact_profile():
    """16 across, viscosity ratio 10, density ratio 10, nu = 1 in both fluids.  The
    smoothed viscosity jump costs 6 % of u at this resolution (docs/validation.md);
    gravity ignored or a layer at the wrong speed is far outside these bounds."""
    from fpm_taichi.studies.channel_study import run_steady_case

    row = run_steady_case(10.0, 16, viscosity=1.0, dt=STEADY_DT, progress=False)
    assert row["steady"] and row["max_abs_v"] < 1e-3
    assert row["error"] < 0.08
    p = row["profile"]
    peak = int(np.argmax(p["exact"]))
    assert p["u"][peak] == pytest.approx(p["exact"][peak], rel=0.08)


def test_viscous_form_is_checked():
    assert Numerics(viscous_form="flux").viscous_form == "flux"
    with pytest.raises(ValueError, match="viscous_form"):
        Numerics(viscous_form="conservative")


def test_flux_viscous_form_carries_the_stress_across_a_viscosity_ratio_of_100():
    """32 across, viscosity ratio 100, density ratio 10 (docs/validation.md, two-layer
    channel).  The FPM form's grad mu . grad u over the smoothed jump loses momentum in
    the band: measured 35.4 % error of u (and a dip in u above the band).  The flux
    form with harmonic pair viscosities: measured 18.0 %."""
    from fpm_taichi.studies.channel_study import run_steady_case

    row = run_steady_case(100.0, 32, numerics=Numerics(viscous_form="flux"),
                          dt=STEADY_DT, progress=False)
    assert row["steady"] and row["max_abs_v"] < 1e-3
    assert row["error"] < 0.22  # the FPM form: 0.354
    u, y = np.array(row["profile"]["u"]), np.array(row["profile"]["y"])
    upper = y > 0.5
    assert np.all(np.diff(u[upper][: int(upper.sum()) // 2]) > 0)  # no dip above the band


def test_implicit_transpose_with_sharp_pair_viscosities_at_a_viscosity_ratio_of_100():
    """16 across, viscosity ratio 100 (docs/validation.md, two-layer channel): the pair
    viscosities of the phases themselves, with the transpose term in the operator, are
    steady and measured 12.1 % off (the flux form with the smoothed mu: 28.3 %; the FPM
    form: 48.1 %).  With the explicit transpose term the same pairs drift."""
    from fpm_taichi.studies.channel_study import run_steady_case

    numerics = Numerics(viscous_form="flux", viscous_transpose="implicit",
                        pair_viscosity="phase")
    row = run_steady_case(100.0, 16, numerics=numerics, dt=STEADY_DT, progress=False)
    assert row["steady"] and row["max_abs_v"] < 1e-3
    assert row["error"] < 0.15


@pytest.mark.slow
def test_channel_validation_converges():
    """The whole study: steady everywhere, the error falls under refinement for both
    viscosity ratios, and the start-up error is first order in dt."""
    from fpm_taichi.studies.channel_study import observed_orders, validate

    rows = validate((16, 32, 64), progress=False)
    steady = [r for r in rows if r["case"] == "two-layer"]
    assert all(r["steady"] for r in steady)
    for (ratio, n), order in observed_orders(rows).items():
        assert order > 0.3, (ratio, n, order)
    startup = [r for r in rows if r["case"] == "start-up"]
    times = np.array(startup[0]["times"])
    coarse, fine = (np.array(r["errors"]) for r in startup)
    # while the flow starts (t <= 2 s) the backward-Euler error falls with dt (with a
    # part left that is spatial: 0.61 % and 0.39 % at t = 0.25 s); once steady, the
    # profile is exact whatever dt (the body force is in the viscous solve)
    assert np.all(coarse[times <= 2] > 1.3 * fine[times <= 2])
    assert coarse[-1] < 1e-3 and fine[-1] < 1e-3
