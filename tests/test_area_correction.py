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
from fpm_taichi.flow.voronoi_sampling import FAR, SAMPLES_PER_DX, phase_shares


@ti.kernel
def _shares_kernel(square: ti.types.ndarray(), out: ti.types.ndarray(), nph: ti.template(),
                   width: float):
    for i in range(square.shape[0]):
        w = phase_shares(ti.Vector([square[i, k] for k in ti.static(range(nph))]), width)
        for k in ti.static(range(nph)):
            out[i, k] = w[k]


def _phase_shares(dist, width):
    """The device's shares (voronoi_sampling.phase_shares) of samples at distances
    ``dist`` (samples x phases; inf for a phase with no particle)."""
    square = np.where(np.isfinite(dist), dist ** 2, FAR)
    out = np.zeros_like(square)
    _shares_kernel(np.ascontiguousarray(square), out, square.shape[1], width)
    return out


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
    """Diagnostics.phase_areas gives the phases the shares of the full measurement's
    volumes, the same bits with the search skipped where one phase is near, and every
    sample the share that measuring it against each phase's nearest particle gives (a
    k-d tree; a walled box, and one periodic in x), on a cloud that has moved off its
    lattice."""
    from scipy.spatial import cKDTree

    from fpm_taichi.engine.state import FLUID
    from fpm_taichi.studies.scenes.rayleigh_taylor import rayleigh_taylor_scene
    from fpm_taichi.studies.scenes.rising_bubble import rising_bubble_scene

    scene = rising_bubble_scene(dx=1 / 24) if scene_name == "rising-bubble" else \
        rayleigh_taylor_scene()
    stepper = Stepper(scene)
    rng = np.random.default_rng(3)
    state, n, nw = stepper.state, stepper.n, stepper.n_walls
    x = state.x.to_numpy()
    x[nw:n] += rng.uniform(-0.3, 0.3, (n - nw, 2)) * scene.dx
    state.x.from_numpy(x)
    row = stepper.diagnostics.measure()
    areas = stepper.diagnostics.phase_areas()
    volumes = stepper.diagnostics.volumes
    phase = state.phase.to_numpy()[:n]
    for k, ph in enumerate(scene.phases):
        assert areas[k] == pytest.approx(row[f"area_{ph.name}"], rel=1e-13)
        assert areas[k] == pytest.approx(volumes[phase == k].sum(), rel=1e-13)
    assert 0 < areas[1] < areas.sum()
    sampler = stepper.diagnostics.sampler
    searched = sampler.volumes(state.x, state.kind, state.phase, n,
                               stepper.diagnostics.volume)
    assert np.array_equal(areas, searched)
    # every sample against a k-d tree of each phase
    box = scene.box
    fluid = state.kind.to_numpy()[:n] == FLUID
    pts = x[:n][fluid] - [box.x0, box.y0]
    if box.periodic_x:
        pts[:, 0] %= box.width
    gx = (np.arange(sampler.nx) + 0.5) * box.width / sampler.nx
    gy = (np.arange(sampler.ny) + 0.5) * box.height / sampler.ny
    samples = np.column_stack([c.ravel() for c in np.meshgrid(gx, gy)])
    size = [box.width, 1e6] if box.periodic_x else None
    dist = np.column_stack([cKDTree(pts[phase[fluid] == k], boxsize=size).query(samples)[0]
                            for k in range(len(scene.phases))])
    every_sample = _phase_shares(dist, scene.dx * scene.dx / SAMPLES_PER_DX).sum(axis=0)
    assert np.allclose(areas, every_sample * sampler.sample_area, rtol=1e-12, atol=0)


def test_the_search_is_skipped_only_where_it_would_find_one_phase():
    """Two particles of two phases, a in a cell's lower-left corner and b just inside the
    second ring of cells to its right: a sample in a's cell near its upper-right corner
    is nearly as close to b, so b gets a share, and the areas alone (which skip the
    search in cells with one phase within two rings) must find it as the search does.
    A shortcut that looked one ring out only would give the sample whole to a."""
    from scipy.spatial.distance import cdist

    from fpm_taichi.engine.domain import Box
    from fpm_taichi.engine.state import FLUID
    from fpm_taichi.flow.voronoi_sampling import SampledVoronoi

    box, dx = Box(0.0, 0.0, 1.0, 1.0), 0.1
    sampler = SampledVoronoi(box, dx, 2, 2)  # 9 x 9 cells of 1/9, 40 x 40 samples
    points = np.array([[4 / 9 + 0.002, 4 / 9 + 0.002], [6 / 9 + 0.001, 0.5375]])
    x = ti.Vector.field(2, float, 2)
    kind, phase = ti.field(ti.i32, 2), ti.field(ti.i32, 2)
    x.from_numpy(points)
    kind.from_numpy(np.full(2, FLUID, np.int32))
    phase.from_numpy(np.array([0, 1], np.int32))
    volume = ti.field(float, 2)
    areas = sampler.areas(x, kind, phase, 2)
    assert np.array_equal(areas, sampler.volumes(x, kind, phase, 2, volume))
    grid = (np.arange(40) + 0.5) / 40
    samples = np.column_stack([c.ravel() for c in np.meshgrid(grid, grid)])
    shares = _phase_shares(cdist(samples, points), dx * dx / SAMPLES_PER_DX)
    corner = np.flatnonzero(np.all(np.isclose(samples, 0.5375), axis=1))
    assert 0.3 < shares[corner, 1] < 0.5  # the sample the shortcut must not take whole
    assert np.allclose(areas, shares.sum(axis=0) / 1600, rtol=1e-9, atol=0)


def test_phase_shares_are_linear_in_the_distance_from_the_bisector_and_a_partition():
    from scipy.spatial import cKDTree

    dx, h = 1.0, 0.25
    a, b = np.array([0.0, 0.0]), np.array([1.3, 0.0])  # two particles of two phases
    t = np.linspace(-0.3, 0.3, 13)  # from the bisector, towards b
    for y in (0.0, 0.4, -0.7):  # on the segment and off it
        samples = np.column_stack([0.65 + t, np.full_like(t, y)])
        dist = np.column_stack([np.hypot(*(samples - p).T) for p in (a, b)])
        shares = _phase_shares(dist, dx * h)
        assert np.allclose(shares[:, 1], np.clip(0.5 + t * 1.3 / (dx * h), 0, 1),
                           rtol=0, atol=1e-12)
        assert np.allclose(shares.sum(axis=1), 1.0, rtol=0, atol=1e-15)
    # a phase with no particle gets nothing; three phases still share out the sample
    absent = _phase_shares(np.array([[1.0, np.inf], [np.inf, 2.0]]), dx * h)
    assert np.array_equal(absent, [[1.0, 0.0], [0.0, 1.0]])
    rng = np.random.default_rng(5)
    d = rng.uniform(1.0, 1.15, (200, 3))
    three = _phase_shares(d, dx * h)
    assert np.allclose(three.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    nudged = _phase_shares(d + rng.uniform(-1e-7, 1e-7, d.shape), dx * h)
    assert np.abs(nudged - three).max() < 1e-5  # continuous: no owner flips
    # two layers of 8 rows, the upper slid along the lower: exactly half the area each;
    # the samples see the zigzag of the edges between the rows within the tolerance
    side = 16
    grid = (np.arange(4 * side) + 0.5) * h
    samples = np.column_stack([c.ravel() for c in np.meshgrid(grid, grid)])
    xs, ys = np.meshgrid(np.arange(side) + 0.5, np.arange(side) + 0.5)
    upper = ys.ravel() > side / 2
    for slide in np.linspace(0.0, 0.5, 11):
        pts = np.column_stack([(xs.ravel() + slide * upper) % side, ys.ravel()])
        dist = np.column_stack([cKDTree(pts[upper == k], boxsize=[side, 1e6]).query(samples)[0]
                                for k in (False, True)])
        area = _phase_shares(dist, dx * h)[:, 1].sum() * h * h
        assert abs(area / (side * side / 2) - 1) < TOLERANCE


def test_a_drop_s_sampled_area_follows_its_particles_without_jumps():
    """Every particle of a drop on its lattice pushed outward by 0.01 dx a time: the
    sampled area grows with the exact area of the Voronoi cells (scipy's Voronoi
    diagram of the same cloud) at every push.  Samples given whole to the nearest
    particle kept the area for 0.2 dx and then jumped (growth 0, then several times
    the exact; docs/validation.md, "The sampled area's jumps")."""
    from scipy.spatial import Voronoi

    from fpm_taichi.studies.scenes.laplace import laplace_scene

    scene = laplace_scene(radius=0.25, dx=0.25 / 12)
    stepper = Stepper(scene)
    n, nw, dx = stepper.n, stepper.n_walls, scene.dx
    x0 = stepper.state.x.to_numpy()
    drop = np.zeros(len(x0), bool)
    drop[nw:n] = stepper.state.phase.to_numpy()[nw:n] == 1
    centre = x0[drop].mean(axis=0)
    sampled, exact = [], []
    for push in np.arange(26) * 0.01 * dx:
        x = x0.copy()
        r = x[drop] - centre
        x[drop] = centre + r * (1 + push / np.hypot(*r.T))[:, None]
        stepper.state.x.from_numpy(x)
        sampled.append(stepper.diagnostics.phase_areas()[1])
        cells = Voronoi(x[nw:n])
        area = 0.0
        for i in np.flatnonzero(drop[nw:n]):  # the drop's cells are bounded polygons
            p = cells.vertices[cells.regions[cells.point_region[i]]]
            area += 0.5 * abs(p[:, 0] @ np.roll(p[:, 1], 1) - p[:, 1] @ np.roll(p[:, 0], 1))
        exact.append(area)
    sampled, exact = np.array(sampled), np.array(exact)
    growth = np.diff(sampled) / np.diff(exact)
    assert growth.min() > 0.5 and growth.max() < 2.0, growth
    assert np.abs(sampled / exact - 1).max() < TOLERANCE


def test_phases_mixed_everywhere_share_out_the_box():
    """No block of samples is pure when the phases are mixed particle by particle (as
    in a run whose phases broke up): the areas still add up to the box."""
    from fpm_taichi.studies.scenes.laplace import laplace_scene

    scene = laplace_scene(radius=0.25, dx=0.25 / 12)
    stepper = Stepper(scene)
    n, nw = stepper.n, stepper.n_walls
    phase = stepper.state.phase.to_numpy()
    phase[nw:n] = np.random.default_rng(7).integers(0, 2, n - nw)
    stepper.state.phase.from_numpy(phase)
    areas = stepper.diagnostics.phase_areas()
    box = scene.box
    assert areas.sum() == pytest.approx(box.width * box.height, rel=1e-12)
    assert np.all(areas > 0.3 * box.width * box.height)
