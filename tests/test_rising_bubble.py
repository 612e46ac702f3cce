"""The rising bubble (Hysing et al. 2009, case 1): the preset's checks, the benchmark's
measures against exact answers, a short coarse run against the reference curves, and
(slow) the whole validation of ``fpm-taichi validate rising-bubble``."""

import math

import numpy as np
import pytest

from fpm_taichi.studies.bubble_metrics import circularity, colour_on_grid, contour_lines, \
    contour_measures, volume_average
from fpm_taichi.studies.scenes.rising_bubble import rising_bubble_scene


ALPHA = 6.25  # the solver's default weight exponent


def ramanujan_perimeter(a, b):
    return math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))


def particle_colour(a, b, dx, width=0.08, jitter=0.0):
    """Particles on a (jittered) lattice of [0, 1] x [0, 1] with c~ a ramp across the
    ellipse (x-0.5)^2/a^2 + (y-0.5)^2/b^2 = 1: c~ = 1/2 on it, 0 and 1 a ramp width
    away (a smooth field, as the solver's c~ is)."""
    g = (np.arange(round(1 / dx)) + 0.5) * dx
    x = np.array(np.meshgrid(g, g)).reshape(2, -1).T
    x += jitter * dx * np.random.default_rng(3).uniform(-1, 1, x.shape)
    rho = np.hypot((x[:, 0] - 0.5) / a, (x[:, 1] - 0.5) / b)
    distance = (rho - 1) * min(a, b)  # about the distance to the ellipse near it
    return x, np.clip(0.5 - distance / width, 0.0, 1.0)


def test_contour_measures_of_a_square():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [0, 0]], float)
    assert contour_measures([square]) == (8.0, 4.0)
    assert circularity(8.0, 4.0) == pytest.approx(2 * math.sqrt(math.pi) / 4)


@pytest.mark.parametrize("a, b", [(0.25, 0.25), (0.3, 0.18)])
def test_contour_of_a_gridded_circle_and_ellipse(a, b):
    """The 1/2 contour of 3/2 - sqrt((x/a)^2 + (y/b)^2) on a grid of spacing 1/160:
    length against 2 pi R or Ramanujan's perimeter, area against pi a b, circularity
    against 2 pi sqrt(a b) / P, to 1e-4 (the area to 3e-4)."""
    g = np.arange(-0.4, 0.4 + 1e-9, 1 / 160)
    X, Y = np.meshgrid(g, g)
    lines = contour_lines(g, g, 1.5 - np.hypot(X / a, Y / b))
    length, area = contour_measures(lines)
    perimeter = ramanujan_perimeter(a, b)
    assert len(lines) == 1 and np.array_equal(lines[0][0], lines[0][-1])   # closed
    assert length == pytest.approx(perimeter, rel=1e-4)
    assert area == pytest.approx(math.pi * a * b, rel=3e-4)
    assert circularity(length, area) == pytest.approx(2 * math.pi * math.sqrt(a * b)
                                                      / perimeter, rel=1e-4)


@pytest.mark.parametrize("a, b, jitter", [(0.25, 0.25, 0.0), (0.25, 0.25, 0.3),
                                          (0.3, 0.18, 0.0), (0.3, 0.18, 0.3)])
def test_circularity_from_particles(a, b, jitter):
    """From particle values (spacing 1/40, h = 3 dx, as in a run) through the grid and
    the contour: circularity within 0.25 % of 2 pi sqrt(a b) / P.  The smoothing moves
    the contour inwards by about s^2 kappa / 2 (s = h / sqrt(2 alpha) = 0.85 dx), which
    shortens it by 0.4-0.6 % and shrinks its area by 0.7-1 %, together, so the ratio
    keeps 0.1 %; the jitter's noise costs up to 0.2 %."""
    dx = 1 / 40
    x, c = particle_colour(a, b, dx, jitter=jitter)
    gx, gy, grid = colour_on_grid(x, c, 3 * dx, ALPHA, dx / 4, (0.1, 0.1, 0.9, 0.9))
    length, area = contour_measures(contour_lines(gx, gy, grid))
    perimeter = ramanujan_perimeter(a, b)
    assert length == pytest.approx(perimeter, rel=0.007)
    assert area == pytest.approx(math.pi * a * b, rel=0.012)
    assert circularity(length, area) == pytest.approx(2 * math.pi * math.sqrt(a * b)
                                                      / perimeter, rel=2.5e-3)


def test_colour_on_grid_is_the_shepard_average_in_the_band():
    """In the band the grid value is the weighted mean of the particles within h; away
    from it the value of the nearest particle (exactly 0 or 1)."""
    dx, h = 1 / 20, 3 / 20
    x, c = particle_colour(0.25, 0.25, dx, width=0.1, jitter=0.2)
    gx, gy, grid = colour_on_grid(x, c, h, ALPHA, dx / 4, (0.0, 0.0, 1.0, 1.0))
    node = np.array([gx[40], gy[20]])             # (0.5, 0.25): on the circle's rim
    d = np.hypot(*(x - node).T)
    near = d <= h
    w = np.exp(-ALPHA * d[near] ** 2 / h ** 2)
    assert grid[20, 40] == pytest.approx((w * c[near]).sum() / w.sum(), rel=1e-12)
    assert grid[40, 40] == 1.0 and grid[0, 0] == 0.0


def test_volume_average_is_the_centroid_of_a_known_cloud():
    y = np.array([0.0, 1.0, 2.0, 5.0])
    v = np.array([1.0, 1.0, 2.0, 9.0])
    volumes = np.array([1.0, 3.0, 4.0, 2.0])
    selected = np.array([True, True, True, False])
    assert volume_average(y, volumes, selected) == pytest.approx(11 / 8)
    assert volume_average(v, volumes, selected) == pytest.approx(12 / 8)
    assert math.isnan(volume_average(y, volumes, np.zeros(4, bool)))


def test_preset_defaults_are_case_1():
    scene = rising_bubble_scene()
    liquid, bubble = scene.phases
    assert (liquid.density, liquid.viscosity, bubble.density, bubble.viscosity) == \
        (1000.0, 10.0, 100.0, 1.0)
    assert scene.sigma == 24.5 and scene.gravity == (0.0, -0.98)
    assert scene.domain == (0.0, 0.0, 1.0, 2.0) and scene.dx == 1 / 40
    assert scene.t_end == 3.0
    assert scene.walls == {"left": "free-slip", "right": "free-slip",
                           "bottom": "no-slip", "top": "no-slip"}
    assert (bubble.region.cx, bubble.region.cy, bubble.region.radius) == (0.5, 0.5, 0.25)


@pytest.mark.parametrize("kwargs, message", [
    ({"rho_bubble": 0.0}, "rho_bubble must be > 0"),
    ({"mu_liquid": -1.0}, "mu_liquid must be >= 0"),
    ({"sigma": float("nan")}, "sigma must be a finite number"),
    ({"rho_bubble": 2000.0}, "must be below rho_liquid"),
    ({"radius": 0.48}, "at least 2 dx"),
    ({"centre": (0.5, 1.9)}, "at least 2 dx"),
    ({"centre": (0.5,)}, "centre must be (x, y)"),
    ({"dx": 0.03}, "dx must be 1/N"),
    ({"t_end": 0.0}, "t_end must be > 0"),
])
def test_preset_input_errors_name_the_parameter(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        rising_bubble_scene(**kwargs)


def test_measures_of_the_initial_bubble():
    """t = 0 at dx = 1/20: the lattice disc's centroid and area, zero velocity, and the
    circularity of its c~ = 1/2 contour close to 1."""
    from fpm_taichi.studies.bubble_metrics import bubble_state
    from fpm_taichi.flow.projection import Stepper

    scene = rising_bubble_scene(dx=1 / 20)
    state = bubble_state(Stepper(scene))
    inside = scene.initial_particles()
    bubble = inside.phase == 1
    assert state["area"] == pytest.approx(bubble.sum() * scene.dx ** 2, rel=1e-9)
    assert state["y_c"] == pytest.approx(0.5, abs=1e-12) and state["V_c"] == 0.0
    assert 0.995 < state["circularity"] <= 1.0


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """dx = 1/24 to t = 0.5 (20 steps of 0.025; the benchmark's fluids), a frame at
    every step: (its directory, its summary)."""
    from fpm_taichi.studies.bubble_study import run_bubble

    out = tmp_path_factory.mktemp("short_bubble")
    return out, run_bubble(1 / 24, out, t_end=0.5, frame_every=1, progress=False)


def test_short_run_rises_like_the_reference(short_run):
    """The bubble rises, its rise velocity at t = 0.5 is near the reference's, its area
    is kept and it is still nearly round; series.csv and summary.json are written.
    Measured: V_c -8.7 % and the rise -12.5 % against the reference (at dx = 1/40 and
    1/80 in the validation V_c(0.5) is -5.8 % and -2.6 %), area change 0.89 %,
    circularity 0.998 (0.9996 in the reference)."""
    import json

    from fpm_taichi.studies.bubble_study import reference_series

    tmp_path, s = short_run
    series = np.loadtxt(tmp_path / "series.csv", delimiter=",", skiprows=1)
    assert series.shape == (s["steps"] + 1, 6)  # step, t, y_c, V_c, circularity, area
    assert np.array_equal(series[:, 0], np.arange(s["steps"] + 1))
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["y_c_end"] == s["y_c_end"] and "series" not in saved
    t, y_c, v_c = series[:, 1], series[:, 2], series[:, 3]
    ref = reference_series()
    assert np.all(np.diff(y_c[t > 0.2]) > 0)              # rising
    assert y_c[-1] - y_c[0] == pytest.approx(np.interp(0.5, ref["t"], ref["y_c"]) - 0.5,
                                             rel=0.18)
    assert v_c[-1] == pytest.approx(np.interp(0.5, ref["t"], ref["V_c"]), rel=0.12)
    assert s["area_change"] < 0.015
    assert s["min_circularity"] > 0.99


def test_short_run_keeps_its_energy_budget(short_run):
    """The work of gravity goes into kinetic energy and viscous dissipation
    (fpm_taichi.studies.energy_budget): from t = 0.2, when the flow has started (before,
    the step's gravity work lags the frames' by (dt / 2) dP_g/dt: -70 % at the first
    step), the residual stays within 5 % of the work rate (measured: -3.9 % to +3.4 %),
    and the viscous dissipation is a fifth to a third of it."""
    from fpm_taichi.studies.energy_budget import budget

    rows = budget(short_run[0], t_from=0.2 - 1e-9)
    assert len(rows) == 13
    for r in rows:
        assert abs(r["relative_residual"]) < 0.05, r
        assert 0.15 < r["dissipation"] / r["gravity_power"] < 0.35, r
    assert all(b["kinetic"] > a["kinetic"] for a, b in zip(rows, rows[1:]))


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the benchmark's targets are not met yet "
                   "(docs/validation.md, Rising bubble): remove this mark when they are")
def test_rising_bubble_validation():
    """The validation at dx = 1/40, 1/80, 1/160: every target at the finest."""
    from fpm_taichi.studies.bubble_study import table, targets_met, validate

    rows = validate((40, 80, 160), progress=False)
    assert targets_met(rows), table(rows)


def test_voronoi_area_of_lattice_cells_and_an_unbounded_cell():
    from fpm_taichi.studies.bubble_metrics import voronoi_area

    g = np.arange(6) * 0.1
    x = np.array([(a, b) for a in g for b in g])
    inner = (x > 0.05).all(1) & (x < 0.45).all(1)  # the 4 x 4 inner points
    assert voronoi_area(x, inner) == pytest.approx(16 * 0.01, rel=1e-12)
    with pytest.raises(ValueError, match="unbounded"):
        voronoi_area(x, ~inner)
