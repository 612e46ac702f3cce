"""The fitted seeding (fpm_taichi.flow.seeding): rows along the interface's level sets,
spacing, where it applies, and its errors."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from fpm_taichi.engine.state import WALL
from fpm_taichi.flow import seeding
from fpm_taichi.flow.scene import Numerics, Phase, Scene
from fpm_taichi.flow.shapes import Circle, Function, Union, signed_distance
from fpm_taichi.studies.scenes.channel import two_layer_channel_scene
from fpm_taichi.studies.scenes.rayleigh_taylor import rayleigh_taylor_scene

DX = 0.25 / 12


def scene(region, seeding="fitted", walls=None, jitter=0.0, side=1.0):
    return Scene(name="seeded", domain=(0, 0, side, side), dx=DX, t_end=1.0,
                 walls=walls or {}, jitter=jitter, sigma=1.0,
                 phases=(Phase("out", 1.0, 0.1), Phase("in", 1.0, 0.1, region=region)),
                 numerics=Numerics(seeding=seeding))


def fluid_positions(s):
    p = s.initial_particles()
    fluid = p.kind != WALL
    return p, p.x[fluid], p.phase[fluid]


def test_rows_lie_on_the_level_sets_half_a_spacing_apart():
    circle = Circle(0.5, 0.5, 0.25)
    _, x, phase = fluid_positions(scene(circle))
    d = circle.distance(x[:, 0], x[:, 1]) / DX
    band = np.abs(d) < seeding.LAYERS
    # every particle of the band sits on a level (k + 1/2) dx, to the Newton steps' rounding
    assert np.abs(np.abs(d[band]) - np.floor(np.abs(d[band])) - 0.5).max() < 1e-9
    for k in range(seeding.LAYERS):
        for sign in (-1, 1):
            on = np.abs(d - sign * (k + 0.5)) < 1e-6
            assert on.sum() == round(2 * math.pi * (0.25 + sign * (k + 0.5) * DX) / DX)
            assert np.all(phase[on] == (1 if sign < 0 else 0))
    # the lattice keeps the rest, none of it within LAYERS dx of the interface
    assert band.sum() > 8 * 2 * math.pi * 12 * 0.9
    assert np.abs(d[~band]).min() >= seeding.LAYERS - 1e-9


def test_fitted_cloud_keeps_its_particles_apart_and_its_rows_at_dx():
    circle = Circle(0.5, 0.5, 0.25)
    p, x, _ = fluid_positions(scene(circle))
    nearest = cKDTree(p.x).query(p.x, k=2)[0][:, 1]
    assert nearest.min() >= seeding.MIN_GAP * DX - 1e-12
    d = circle.distance(x[:, 0], x[:, 1]) / DX
    row = x[np.abs(d - 0.5) < 1e-6] - 0.5
    angles = np.sort(np.arctan2(row[:, 1], row[:, 0]))
    steps = np.diff(np.concatenate([angles, angles[:1] + 2 * math.pi])) * (0.25 + DX / 2)
    assert np.allclose(steps, steps.mean(), rtol=1e-3) and abs(steps.mean() / DX - 1) < 0.05


@pytest.mark.parametrize("make", [rayleigh_taylor_scene, two_layer_channel_scene],
                         ids=["rayleigh-taylor", "channel"])
def test_straight_interfaces_keep_the_lattice_bitwise(make):
    """Half planes have no signed distance: the lattice already runs along them."""
    fitted, lattice = make(), make()
    lattice = replace(lattice, numerics=Numerics(seeding="lattice"))
    a, b = fitted.initial_particles(), lattice.initial_particles()
    for name in ("x", "v", "kind", "phase", "normal", "side"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_union_of_circles_is_fitted_along_its_outline_and_phases_follow_the_region():
    drops = Union(Circle(0.3, 0.5, 0.15), Circle(0.7, 0.5, 0.15))
    distance = signed_distance(drops)
    assert distance(np.array([0.5]), np.array([0.5]))[0] == pytest.approx(0.05)
    _, x, phase = fluid_positions(scene(drops))
    assert np.array_equal(phase == 1, drops.contains(x[:, 0], x[:, 1]))
    d = distance(x[:, 0], x[:, 1]) / DX
    band = np.abs(d) < seeding.LAYERS
    assert np.abs(np.abs(d[band]) - np.floor(np.abs(d[band])) - 0.5).max() < 1e-9


def test_jitter_moves_the_rows_too():
    circle = Circle(0.5, 0.5, 0.25)
    _, x, _ = fluid_positions(scene(circle, jitter=0.2))
    d = circle.distance(x[:, 0], x[:, 1]) / DX
    band = np.abs(d) < seeding.LAYERS - 0.5
    off_level = np.abs(np.abs(d[band]) - np.floor(np.abs(d[band])) - 0.5)
    assert off_level.max() > 0.05 and off_level.max() <= 0.2 * math.sqrt(2) + 1e-9


def test_regions_without_a_distance_and_the_lattice_option_keep_the_lattice():
    circle = Circle(0.5, 0.5, 0.25)
    lattice = scene(circle, seeding="lattice").initial_particles()
    plain = scene(Function(circle.contains)).initial_particles()
    assert np.array_equal(lattice.x, plain.x) and np.array_equal(lattice.phase, plain.phase)
    assert signed_distance(Union(circle, Function(circle.contains))) is None


def test_an_interface_at_a_periodic_seam_is_refused():
    with pytest.raises(ValueError, match="periodic seam"):
        scene(Circle(0.05, 0.5, 0.2), walls={"left": "periodic", "right": "periodic"}
              ).initial_particles()


@pytest.mark.parametrize("distance, message", [
    (lambda x, y: np.full(np.shape(x), np.nan), "one finite value per point"),
    (lambda x, y: 1.0, "one finite value per point"),
])
def test_a_bad_distance_is_a_clear_error(distance, message):
    region = Function(Circle(0.5, 0.5, 0.25).contains, distance)
    with pytest.raises(ValueError, match=message):
        scene(region).initial_particles()


def test_bad_seeding_and_distance_values_name_the_parameter():
    with pytest.raises(ValueError, match="Numerics.seeding must be one of lattice, fitted"):
        Numerics(seeding="hexagonal")
    with pytest.raises(ValueError, match="Function.distance"):
        Function(lambda x, y: x > 0, distance=3.0)
