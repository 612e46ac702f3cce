"""Rayleigh-Taylor growth: the amplitude measure, the rate fit, a short run against the
exact linear theory, and (slow) the whole validation of ``fpm-taichi validate rt-growth``."""

import math

import numpy as np
import pytest

from fpm_taichi.studies.interface_amplitude import (LINEAR_LIMIT, fit_growth_rate, linear_window,
                                            mode_amplitude, oscillation)
from fpm_taichi.studies.scenes.rayleigh_taylor import rayleigh_taylor_scene


K = 2 * math.pi / 0.2


@pytest.mark.parametrize("sides", ["free-slip", "periodic"])
@pytest.mark.parametrize("amplitude", [1e-3, 0.05])
def test_mode_amplitude_of_the_initial_interface(sides, amplitude):
    scene = rayleigh_taylor_scene(amplitude=amplitude, sides=sides, dx=0.2 / 32)
    p, box = scene.initial_particles(), scene.box
    a = mode_amplitude(p.x, p.phase, p.kind, K, box.width, box.width * box.height,
                       x0=box.x0)
    assert a == pytest.approx(amplitude * 0.2, rel=0.002)


def test_seeding_displacement_is_divergence_free_without_slip_and_still_at_walls():
    """The lattice is moved by a divergence-free field that is continuous across the
    interface (no tangential slide there) and zero at the no-slip walls."""
    scene = rayleigh_taylor_scene(amplitude=0.01, sides="periodic", dx=0.2 / 32)
    move, (x0, y0, x1, y1) = scene.displacement, scene.domain
    x, y = np.meshgrid(np.linspace(x0, x1, 41), np.linspace(y0, y1, 81))
    e = 1e-7
    divergence = (move(x + e, y)[0] - move(x - e, y)[0]
                  + move(x, y + e)[1] - move(x, y - e)[1]) / (2 * e)
    assert np.abs(divergence).max() < 1e-6 * 0.002 / 0.2
    middle = (y0 + y1) / 2
    below, above = move(x[0], middle - 1e-12), move(x[0], middle + 1e-12)
    assert np.allclose(below, above, rtol=0, atol=1e-12)  # the old seeding: 4e-3 apart
    assert np.abs(move(x[0], middle)[0]).max() < 1e-15
    for wall in (y0, y1):
        assert np.abs(np.array(move(x[0], np.full_like(x[0], wall)))).max() < 1e-15


def test_mode_amplitude_follows_a_shift_of_the_heavy_phase():
    """Moving the heavy particles where cos(k x) > 0 down by dy raises -a by the area
    they leave, which a flat-interface formula predicts exactly."""
    scene = rayleigh_taylor_scene(amplitude=1e-3, dx=0.2 / 32)
    p, box = scene.initial_particles(), scene.box
    args = (K, box.width, box.width * box.height)
    a0 = mode_amplitude(p.x, p.phase, p.kind, *args)
    phase = p.phase.copy()
    # relabel one light row under the interface as heavy: the interface goes down by dx
    light_rows = np.unique(np.round(p.x[(p.phase == 0) & (p.kind == 0), 1], 12))
    row = np.isclose(p.x[:, 1], light_rows[-1]) & (p.kind == 0)
    phase[row] = 1
    a1 = mode_amplitude(p.x, phase, p.kind, *args)
    volume = box.width * box.height / np.count_nonzero(p.kind == 0)
    expected = -2 * volume / box.width * np.cos(K * p.x[row, 0]).sum()
    assert a1 - a0 == pytest.approx(expected, rel=1e-12)


def test_fit_measures_the_rate_after_the_start_transient():
    """A growing mode plus a damped oscillation (as with viscosity and surface tension):
    the slope over the last e-fold of the linear regime is the growing mode's rate."""
    n, a0 = 5.3, 2e-4
    t = np.arange(0.0, 1.0, 0.002)
    a = a0 * (0.4 * np.exp(n * t) + 0.6 * np.exp(-6.0 * t) * np.cos(6.5 * t))
    a *= 1 + 1e-3 * np.random.default_rng(1).standard_normal(len(t))
    fit = fit_growth_rate(t, a, K)
    assert fit["rate"] == pytest.approx(n, rel=0.01)
    tw, aw = linear_window(t, a, K)
    assert K * aw.max() < LINEAR_LIMIT and K * a[len(tw)] >= LINEAR_LIMIT
    assert K * a[np.searchsorted(t, fit["fit_t_start"])] >= LINEAR_LIMIT / math.e
    # a log slope over the whole linear window would be biased low by the start
    assert np.polyfit(tw, np.log(aw), 1)[0] < 0.9 * n


def test_fit_bias_from_a_start_at_rest_is_tanh():
    """a0 cosh(n t) from k a0 = 2 pi 1e-3: the window starts at 5.9 a0, bias 1.5 %."""
    n, a0 = 8.37, 1e-3 * 0.2
    t = np.arange(0.0, 0.6, 0.002)
    fit = fit_growth_rate(t, a0 * np.cosh(n * t), K)
    assert fit["start_ratio"] == pytest.approx(5.9, abs=0.1)
    assert fit["rate"] / n - 1 == pytest.approx(-0.01, abs=0.01)


def test_fit_refuses_an_amplitude_that_does_not_grow_or_starts_nonlinear():
    t = np.linspace(0, 1, 100)
    with pytest.raises(ValueError, match="did not grow"):
        fit_growth_rate(t, 1e-4 * np.cos(5 * t), K)
    with pytest.raises(ValueError, match="beyond the linear regime"):
        fit_growth_rate(t, 0.01 * np.exp(t), K)


def test_oscillation_frequency_and_bound():
    """A damped mode from rest: bounded by a0, first zero where tan(omega t) =
    -omega / gamma, first extremum at pi / omega."""
    gamma, omega = 3.0, 6.5
    t = np.linspace(0, 2, 4001)
    a = 1e-4 * np.exp(-gamma * t) * (np.cos(omega * t) + gamma / omega * np.sin(omega * t))
    info = oscillation(t, a)
    assert info["max_ratio"] == pytest.approx(1.0)
    assert info["sign_changes"] == 4
    assert info["first_zero"] == pytest.approx((math.pi - math.atan(omega / gamma)) / omega,
                                               rel=1e-4)
    assert info["omega"] == pytest.approx(omega, rel=2e-3)
    assert oscillation(t[:900], a[:900])["omega"] is None   # not turned back yet


@pytest.mark.slow  # in CI's smoke run: 20 s of the default suite's time
@pytest.mark.smoke
def test_short_run_grows_at_the_linear_rate():
    """sigma = 0 at 32 particles per wavelength (periodic, 39 steps): the fitted rate
    is within 2 % of the exact viscous theory (measured -0.6 %, docs/validation.md;
    the inviscid rate, 12.4 /s, is 48 % above the viscous 8.37 /s)."""
    from fpm_taichi.studies.rt_study import run_growth_case

    row = run_growth_case(0.0, 32, "rate", 1.0, progress=False)
    assert row["start_ratio"] > 5
    assert abs(row["relative_error"]) < 0.02, row["rate"]


@pytest.mark.slow
@pytest.mark.parametrize("sides", ["periodic", "free-slip"])
def test_rt_growth_validation(sides):
    """The whole validation: rates within 5 % at the finer resolution, 1.5 sigma_c
    bounded and oscillating, 0.9 sigma_c grows and 1.1 sigma_c does not; with free-slip
    sides too (the mirror treatment at walls, tests/test_wall_mirror.py)."""
    from fpm_taichi.studies.rt_study import table, targets_met, validate

    rows = validate((32, 64), sides=sides, progress=False)
    assert targets_met(rows), table(rows)


def test_long_run_writes_summary_tracks_and_plot(tmp_path):
    """The long-run driver on a coarse, short run: every output is there and the
    numbers are consistent with the diagnostics."""
    import json

    from fpm_taichi.studies.rt_nonlinear import run_long

    s = run_long(divisions=16, amplitude=0.02, t_end=0.3, out_dir=tmp_path,
                 frame_every=10, progress=False)
    assert json.loads((tmp_path / "summary.json").read_text()) == s
    tracks = np.loadtxt(tmp_path / "tracks.csv", delimiter=",", skiprows=1)
    assert tracks.shape == (s["steps"] + 1, 4)
    assert tracks[-1, 1] > tracks[0, 1] > 0          # the mode grew
    assert (tmp_path / "amplitude.png").stat().st_size > 0
    assert 0 < s["min_neighbours"] <= s["max_neighbours"]
    assert s["linear_rate"] is None and "beyond the linear regime" in \
        s["linear_fit_problem"]                       # k a0 = 0.13 starts nonlinear
    assert s["area_change_light"] < 0.01 and s["area_change_heavy"] < 0.01


@pytest.mark.slow
def test_rt_long_run_stays_stable_and_conserves_area(tmp_path):
    """The demo's run (wavelength/64, free-slip, to t = 1.0 s): well past the spike's
    arrival at the lower quarter, each phase's area within 1 %, every particle with at
    least 8 neighbours, and the linear phase within 5 % of theory."""
    from fpm_taichi.studies.rt_nonlinear import run_long

    s = run_long(out_dir=tmp_path, progress=False)
    assert s["t_spike_lower_quarter"] is not None
    assert s["t_end"] > 1.25 * s["t_spike_lower_quarter"]
    assert s["area_change_light"] <= 0.01 and s["area_change_heavy"] <= 0.01
    assert s["min_neighbours"] >= 8
    assert abs(s["linear_rate_error"]) <= 0.05
