"""The area correction (``Numerics.area_correction``, :mod:`fpm_taichi.flow.area_control`):
its rates against hand computations and the phase areas it reads against the full
measurement.  A flow whose move gains area, run with and without it, is in
tests/test_move_jacobian.py.
"""

import numpy as np
import pytest
import taichi as ti

from fpm_taichi.flow.area_control import (INTEGRAL_STEPS, RELAXATION_STEPS, SPEED_SHARE,
                                          TOLERANCE, AreaControl)
from fpm_taichi.flow.projection import Stepper
from fpm_taichi.flow.scene import Numerics


def _control(areas):
    return AreaControl(areas, ti.field(float, len(areas)))


def test_rates_are_zero_within_the_tolerance():
    control = _control([1.8, 0.2])
    rates = control.update([1.8 + 0.5 * TOLERANCE * 0.2, 0.2 - 0.5 * TOLERANCE * 0.2], 0.01,
                           1.0)
    assert np.all(rates == 0.0)
    assert np.all(control.rates.to_numpy() == 0.0)


def test_rates_correct_the_share_beyond_the_tolerance_with_no_net_source():
    control = _control([1.8, 0.2, 0.0])  # the third phase holds nothing
    dt, e = 0.01, 0.02  # the small phase 2 % too large
    areas = np.array([1.8 - e * 0.2, 0.2 * (1 + e), 0.0])
    rates = control.update(areas, dt, 1e3)  # far from the speed limit
    excess = (1.0 - TOLERANCE / e) * (np.array([1.8, 0.2]) - areas[:2])
    drift = excess / (INTEGRAL_STEPS * dt)
    expected = (excess / (RELAXATION_STEPS * dt) + drift) / areas[:2]
    assert np.allclose(rates[:2], expected, rtol=1e-12)
    assert rates[1] < 0 < rates[0]  # the grown phase contracts
    assert rates[2] == 0.0
    assert abs((areas * rates).sum()) < 1e-12 * abs(areas[1] * rates[1])
    assert np.allclose(control.rates.to_numpy(), rates, rtol=1e-12)
    # the same error again: the drift learnt grows by as much, the rest is unchanged
    again = control.update(areas, dt, 1e3)
    assert np.allclose(control.drift[:2], 2 * drift, rtol=1e-12)
    assert np.allclose(again[:2], expected + drift / areas[:2], rtol=1e-12)


def test_rates_are_scaled_to_the_speed_limit_with_the_drift_learnt_alike():
    free, held = _control([1.8, 0.2]), _control([1.8, 0.2])
    areas, dt = np.array([1.8 - 0.004, 0.204]), 0.01
    unlimited = free.update(areas, dt, 1e3)
    speed = 1e-3
    rates = held.update(areas, dt, speed)
    interface_speed = np.abs(rates) * np.sqrt(areas / (4 * np.pi))
    assert interface_speed.max() == pytest.approx(SPEED_SHARE * speed, rel=1e-12)
    scale = rates[1] / unlimited[1]
    assert 0 < scale < 1e-2
    assert np.allclose(rates, scale * unlimited, rtol=1e-12)
    assert np.allclose(held.drift, scale * free.drift, rtol=1e-12)


def test_numerics_checks_area_correction():
    with pytest.raises(ValueError, match="area_correction"):
        Numerics(area_correction="yes")


@pytest.mark.parametrize("scene_name", ["rising-bubble", "rayleigh-taylor"])
def test_phase_areas_are_the_sums_of_the_measured_volumes(scene_name):
    """The block shortcut of Diagnostics.phase_areas gives every sample the owner the
    full measurement gives it (a walled box, and one periodic in x), on a cloud that
    has moved off its lattice."""
    from fpm_taichi.studies.scenes.rayleigh_taylor import rayleigh_taylor_scene
    from fpm_taichi.studies.scenes.rising_bubble import rising_bubble_scene

    scene = rising_bubble_scene(dx=1 / 24) if scene_name == "rising-bubble" else \
        rayleigh_taylor_scene()
    stepper = Stepper(scene)
    rng = np.random.default_rng(3)
    n, nw = stepper.n, stepper.n_walls
    x = stepper.state.x.to_numpy()
    x[nw:n] += rng.uniform(-0.3, 0.3, (n - nw, 2)) * scene.dx
    stepper.state.x.from_numpy(x)
    row = stepper.diagnostics.measure()
    areas = stepper.diagnostics.phase_areas()
    volumes = stepper.diagnostics.volumes
    phase = stepper.state.phase.to_numpy()[:n]
    for k, ph in enumerate(scene.phases):
        assert areas[k] == pytest.approx(row[f"area_{ph.name}"], rel=1e-13)
        assert areas[k] == pytest.approx(volumes[phase == k].sum(), rel=1e-13)
    assert 0 < areas[1] < areas.sum()
