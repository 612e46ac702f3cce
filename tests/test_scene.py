"""Scenes as data: validation at build time, shapes, TOML files, initial particles."""

import numpy as np
import pytest

from fpm_taichi.flow.scene import Numerics, Phase, Scene, scene_from_dict, scene_from_toml, \
    wall_components
from fpm_taichi.flow.shapes import Circle, Function, HalfPlane, Rectangle, Union
from fpm_taichi.engine.state import WALL

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def drop(**changes):
    base = dict(name="drop", domain=(0, 0, 1, 1), dx=0.05, t_end=1.0, sigma=1.0,
                phases=(Phase("gas", 1.0, 0.1),
                        Phase("liquid", 2.0, 0.1, region=Circle(0.5, 0.5, 0.25))))
    base.update(changes)
    return Scene(**base)


@pytest.mark.parametrize("changes, message", [
    (dict(phases=(Phase("gas", 1.0), Phase("liquid", 1.0, region=Circle(0.5, 0.5, 0.2)),
                  Phase("oil", 1.0, region=Circle(0.2, 0.2, 0.1)))), "exactly two phases"),
    (dict(dx=0.03), "whole number"),
    (dict(h_factor=1.5), "h_factor"),
    (dict(phases=(Phase("gas", 1.0), Phase("liquid", 1.0, region=Circle(3, 3, 0.2)))),
     "outside the domain"),
    (dict(walls={"left": "periodic"}), "both be periodic"),
    (dict(walls={"top": "periodic"}), "only left/right"),
    (dict(walls={"front": "no-slip"}), "unknown side"),
    (dict(walls={"left": "sticky"}), "must be one of"),
    (dict(gravity=(0, float("nan"))), "gravity"),
    (dict(sigma=-1.0), "sigma"),
    (dict(t_end=0.0), "t_end"),
    (dict(phases=(Phase("gas", 1.0), Phase("gas", 1.0, region=Circle(0.5, 0.5, 0.2)))),
     "unique"),
    (dict(phases=(Phase("gas", 1.0), Phase("liquid", 1.0))), "needs a region"),
    (dict(wall_velocity={"top": (1.0, 0.5)}), "normal component must be 0"),
    (dict(wall_velocity={"top": (1.0,)}), r"wall_velocity\['top'\] must be \(u, v\)"),
    (dict(wall_velocity={"front": (1.0, 0.0)}), "unknown side"),
    (dict(walls={"top": "free-slip"}, wall_velocity={"top": (1.0, 0.0)}),
     r"only a no-slip wall can move; Scene.walls\['top'\] is 'free-slip'"),
    (dict(wall_velocity={"left": (0.0, float("inf"))}), "finite"),
    # found by tests/test_fuzz_scenes.py
    (dict(domain=(0, 0, 0, 1)), r"Scene.domain = \(0.0, 0.0, 0.0, 1.0\): Box needs x1 > x0"),
    (dict(dx=1e-300), "dx = 1e-300 makes about inf particles"),
    (dict(dx=1e-5), r"dx = 1e-05 makes about 1e\+10 particles in the domain; at most 1e\+08"),
    (dict(seed=-1), "seed must be an integer >= 0"),
])
def test_bad_scene_parameters_are_named(changes, message):
    with pytest.raises(ValueError, match=message):
        drop(**changes)


@pytest.mark.parametrize("kwargs, message", [
    (dict(name="w", density=-1.0), "density"),
    (dict(name="w", density=1.0, viscosity=-0.1), "viscosity"),
    (dict(name="", density=1.0), "name"),
])
def test_bad_phase_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Phase(**kwargs)


def test_bad_numerics_are_named():
    with pytest.raises(ValueError, match="cfl"):
        Numerics(cfl=2.0)
    with pytest.raises(ValueError, match="manage_every"):
        Numerics(manage_every=-1)
    with pytest.raises(ValueError, match="curvature_passes"):
        Numerics(curvature_passes=0)
    for passes in (0, 5, 1.5, True):
        with pytest.raises(ValueError, match=r"pressure_passes must be an integer in \[1, 4\]"):
            Numerics(pressure_passes=passes)
    with pytest.raises(ValueError, match="curvature_filter must be one of gaussian, flat"):
        Numerics(curvature_filter="box")
    with pytest.raises(ValueError,
                       match="potential_weight must be one of gradient, inverse-variance"):
        Numerics(potential_weight="square")
    with pytest.raises(ValueError, match="force_weight must be one of volume, density"):
        Numerics(force_weight="mass")


def test_shapes_contain_the_right_points():
    x = np.array([0.5, 0.9, 0.1])
    y = np.array([0.5, 0.9, 0.9])
    assert Circle(0.5, 0.5, 0.1).contains(x, y).tolist() == [True, False, False]
    assert Rectangle(0.8, 0.8, 1.0, 1.0).contains(x, y).tolist() == [False, True, False]
    assert HalfPlane(0, 1, 0.6).contains(x, y).tolist() == [True, False, False]
    both = Union(Circle(0.5, 0.5, 0.1), Rectangle(0, 0.8, 0.2, 1))
    assert both.contains(x, y).tolist() == [True, False, True]
    assert Function(lambda a, b: a > 0.6).contains(x, y).tolist() == [False, True, False]
    with pytest.raises(ValueError, match="radius"):
        Circle(0, 0, -1)


def test_initial_particles_walls_first_and_phases_assigned():
    scene = drop()
    p = scene.initial_particles()
    n_walls = p.n_walls
    assert np.all(p.kind[:n_walls] == WALL) and not np.any(p.kind[n_walls:] == WALL)
    inside = np.hypot(p.x[:, 0] - 0.5, p.x[:, 1] - 0.5) <= 0.25
    fluid = p.kind != WALL
    assert np.all(p.phase[fluid & inside] == 1) and np.all(p.phase[fluid & ~inside] == 0)
    assert np.all(p.phase[~fluid] == -1)


@pytest.mark.parametrize("walls", ["periodic", "no-slip"])
def test_a_shape_across_the_periodic_seam_wraps_round_it(walls):
    """A circle centred at x = 0.95 claims the particles near x = 0 through the seam of
    a periodic domain, and only its own side of a walled one; a half plane is taken as
    given."""
    sides = {"left": walls, "right": walls}
    across = drop(walls=sides, phases=(Phase("gas", 1.0, 0.05),
                                       Phase("liquid", 10.0, 0.05,
                                             region=Circle(0.95, 0.5, 0.25))))
    p = across.initial_particles()
    fluid = p.kind != WALL
    d = p.x[:, 0] - 0.95
    if walls == "periodic":
        d -= np.round(d)
    inside = np.hypot(d, p.x[:, 1] - 0.5) <= 0.25
    assert np.array_equal(p.phase[fluid] == 1, inside[fluid])
    assert np.any(inside & fluid & (p.x[:, 0] < 0.2)) == (walls == "periodic")
    half = drop(walls=sides, phases=(Phase("gas", 1.0, 0.05),
                                     Phase("liquid", 10.0, 0.05, region=HalfPlane(1, 0, 0.9))))
    q = half.initial_particles()
    assert np.array_equal(q.phase[q.kind != WALL] == 1, q.x[q.kind != WALL, 0] <= 0.9)


def test_initial_velocity_function_and_its_errors():
    scene = drop(velocity=lambda x, y: (y, -x))
    p = scene.initial_particles()
    fluid = p.kind != WALL
    assert np.allclose(p.v[fluid, 0], p.x[fluid, 1])
    assert np.all(p.v[~fluid] == 0)
    with pytest.raises(ValueError, match="velocity"):
        drop(velocity=lambda x, y: (x,)).initial_particles()


def test_wall_components_free_slip_and_no_slip():
    from fpm_taichi.engine.clouds import BOTTOM, LEFT
    side = np.array([BOTTOM, LEFT, BOTTOM | LEFT])
    free = wall_components(side, {"left": "free-slip", "right": "free-slip",
                                  "bottom": "free-slip", "top": "free-slip"})
    # bottom wall: v_y fixed, v_x free; left wall: v_x fixed; a corner: both fixed
    assert free.tolist() == [[False, True], [True, False], [True, True]]
    noslip = wall_components(side, {s: "no-slip" for s in ("left", "right", "bottom", "top")})
    assert noslip.all()


def test_toml_scene_file_of_the_demo():
    scene = scene_from_toml(ROOT / "demos" / "two_drops.toml")
    assert scene.name == "two-drops" and scene.sigma == 1.0
    assert scene.walls["left"] == "free-slip" and scene.walls["bottom"] == "no-slip"
    p = scene.initial_particles()
    assert (p.phase == 1).sum() > 100


def test_a_lattice_with_jitter_minus_zero_is_the_regular_lattice():
    """-0.0 passes the check jitter >= 0; the lattice takes it as 0 (fuzzing found the
    random offsets' range reversed, clouds.jittered_box)."""
    p = drop(jitter=-0.0).initial_particles()
    assert np.array_equal(p.x, drop().initial_particles().x)


def test_a_toml_file_that_is_not_toml_or_not_a_scene_names_the_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[domain\nx = [0, 1]\n")
    with pytest.raises(ValueError, match="broken.toml: not valid TOML"):
        scene_from_toml(path)
    path.write_text("[domain]\nx = [0, 1]\ny = [0, 1]\n[particles]\ndx = 0.3\n"
                    "[run]\nt_end = 1\n[[phases]]\nname = 'a'\ndensity = 1\n")
    with pytest.raises(ValueError, match="broken.toml: Scene.dx = 0.3 must divide"):
        scene_from_toml(path)


def test_moving_walls_from_toml_and_their_corners():
    """[wall_velocity] in the TOML layout; a wall particle takes its side's velocity,
    except on components normal to one of its sides (the lid's corners stay put)."""
    from fpm_taichi.engine.clouds import BOTTOM, LEFT, TOP
    from fpm_taichi.flow.projection import wall_speeds

    data = {"domain": {"x": [0, 1], "y": [0, 1]}, "particles": {"dx": 0.1},
            "run": {"t_end": 1.0}, "phases": [{"name": "a", "density": 1.0}],
            "wall_velocity": {"top": [2.0, 0.0]}}
    scene = scene_from_dict(data)
    assert scene.wall_velocity == {"top": (2.0, 0.0)}
    assert scene.describe()["wall_velocity"] == {"top": [2.0, 0.0]}
    side = np.array([TOP, TOP | LEFT, BOTTOM])
    normal_axis = np.array([[0, 1], [1, 1], [0, 1]])
    speed = wall_speeds(side, normal_axis, scene.wall_velocity)
    assert speed.tolist() == [[2.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
    with pytest.raises(ValueError, match="unknown key"):
        scene_from_dict({**data, "wall_velocity": {"lid": [1.0, 0.0]}})


def test_toml_errors_name_the_key():
    good = {"domain": {"x": [0, 1], "y": [0, 1]}, "particles": {"dx": 0.1},
            "run": {"t_end": 1.0}, "phases": [{"name": "a", "density": 1.0}]}
    scene_from_dict(good)
    with pytest.raises(ValueError, match="unknown key"):
        scene_from_dict({**good, "particles": {"dx": 0.1, "spacing": 2}})
    with pytest.raises(ValueError, match="unknown table"):
        scene_from_dict({**good, "solver": {}})
    with pytest.raises(ValueError, match="circle"):
        scene_from_dict({**good, "phases": [{"name": "a", "density": 1.0},
                                            {"name": "b", "density": 1.0,
                                             "region": {"circle": [0.5, 0.5]}}]})


def test_displacement_moves_fluid_after_the_phases_are_assigned():
    base = drop().initial_particles()
    moved = drop(displacement=lambda x, y: (0 * x, 0.01 + 0 * y)).initial_particles()
    fluid = base.kind != WALL
    assert np.allclose(moved.x[fluid, 1] - base.x[fluid, 1], 0.01)
    assert np.array_equal(moved.x[~fluid], base.x[~fluid])
    assert np.array_equal(moved.phase, base.phase)
    with pytest.raises(ValueError, match="out of the domain"):
        drop(displacement=lambda x, y: (x, y)).initial_particles()
    with pytest.raises(ValueError, match="displacement"):
        drop(displacement=3)


def test_rayleigh_taylor_preset_lifts_the_interface_by_eta0():
    """Amplitudes far below dx are represented: the rows next to the flat interface
    (at +-dx/2) move by eta0 cos(kx) cos^2(pi (dx/2) / H), H the box height (the
    seeding's stream function, rayleigh_taylor.py)."""
    import math

    from fpm_taichi.studies.scenes.rayleigh_taylor import linear_growth_rate, rayleigh_taylor_scene

    scene = rayleigh_taylor_scene(amplitude=0.002)
    p = scene.initial_particles()
    k, eta0, y0 = 2 * math.pi / 0.2, 0.002 * 0.2, scene.domain[3] / 2
    near = (p.kind != WALL) & (np.abs(p.x[:, 1] - y0) < scene.dx)
    for row in (near & (p.x[:, 1] > y0), near & (p.x[:, 1] < y0)):
        A = np.column_stack([np.ones(row.sum()), np.cos(k * p.x[row, 0])])
        amplitude = np.linalg.lstsq(A, p.x[row, 1], rcond=None)[0][1]
        expected = eta0 * math.cos(math.pi * (scene.dx / 2) / scene.domain[3]) ** 2
        assert amplitude == pytest.approx(expected, rel=0.01)
    assert np.all(p.phase[near & (p.x[:, 1] > y0 + scene.dx)] == 1)
    assert linear_growth_rate(scene, 0.2) == pytest.approx(8.3724, abs=1e-3)
