"""Fuzzed scenes: generated scenes in the TOML layout (:func:`scene_from_dict`), and TOML
text, valid and invalid.  Each one either builds (and then lays out its particles) or
fails with a ValueError that names what is wrong; a few valid ones also run steps.

The invalid scenes are a valid base scene with one thing changed: a value replaced by
another (a number of any size or sign, NaN, infinity, a string, a list, a table,
nothing), a key or table removed, an unknown one added, a table replaced by a value.
The error must name the changed key (or its table), so that a user knows where to
look.  Budgets: 1000 changed scenes and 100 TOML texts per run in the default suite;
10,000 and 1,000 under ``slow``, with 60 valid scenes that run three steps each (a
new stepper compiles its kernels: about 10 s each)."""

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpm_taichi.flow.scene import Numerics, scene_from_dict, scene_from_toml
from fpm_taichi.flow.simulation import SimulationUnstable

BASE = {
    "name": "fuzz",
    "domain": {"x": [0.0, 1.0], "y": [0.0, 0.5]},
    "walls": {"left": "free-slip", "right": "free-slip", "bottom": "no-slip",
              "top": "no-slip"},
    "particles": {"dx": 0.05, "h_factor": 3.0, "jitter": 0.0, "seed": 0},
    "phases": [{"name": "gas", "density": 1.0, "viscosity": 0.05},
               {"name": "liquid", "density": 10.0, "viscosity": 0.05,
                "region": [{"circle": [0.5, 0.25, 0.15]}]}],
    "physics": {"sigma": 1.0, "gravity": [0.0, -1.0], "velocity": [0.0, 0.0]},
    "wall_velocity": {"top": [0.5, 0.0]},
    "run": {"t_end": 1.0},
    "numerics": {},
}

NUMERICS_KEYS = sorted(Numerics.__dataclass_fields__)

# every leaf that a user writes, with the words an error about it must contain (any one)
LEAVES = (
    [(("name",), ["name"]),
     (("domain", "x"), ["domain"]), (("domain", "y"), ["domain"]),
     (("particles", "dx"), ["dx"]), (("particles", "h_factor"), ["h_factor"]),
     (("particles", "jitter"), ["jitter"]), (("particles", "seed"), ["seed"]),
     (("physics", "sigma"), ["sigma"]), (("physics", "gravity"), ["gravity"]),
     (("physics", "velocity"), ["velocity"]), (("run", "t_end"), ["t_end"])]
    + [(("walls", side), ["walls"]) for side in ("left", "right", "bottom", "top")]
    + [(("wall_velocity", "top"), ["wall_velocity"])]
    + [(("phases", k, key), [key, "phase"]) for k in (0, 1)
       for key in ("name", "density", "viscosity")]
    + [(("phases", 1, "region"), ["region"])]
    + [(("numerics", key), [key]) for key in NUMERICS_KEYS]
)
TABLES = ["domain", "walls", "wall_velocity", "particles", "phases", "physics", "run",
          "numerics"]

NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10 ** 12, max_value=10 ** 12),
    st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.5, 3, 1e-300, 1e300, -1e300, 5e-324]),
)
VALUES = st.one_of(
    NUMBERS, st.none(), st.booleans(), st.text(max_size=6),
    st.lists(NUMBERS, max_size=5), st.dictionaries(st.text(max_size=4), NUMBERS,
                                                    max_size=2),
    st.sampled_from(["periodic", "no-slip", "free-slip", "flux", "fpm", "auto", "flat",
                     "gaussian", "implicit", "phase"]),
    st.lists(st.dictionaries(st.sampled_from(["circle", "rectangle", "half_plane"]),
                             st.lists(NUMBERS, max_size=5), min_size=1, max_size=1),
             max_size=2),
)


def _set(data, path, value):
    for key in path[:-1]:
        data = data[key]
    data[path[-1]] = value


def _delete(data, path):
    for key in path[:-1]:
        data = data[key]
    del data[path[-1]]


@st.composite
def changed_scenes(draw):
    """(scene data with one change, the words its error must contain)."""
    data = copy.deepcopy(BASE)
    kind = draw(st.sampled_from(["value", "value", "value", "delete", "unknown key",
                                 "unknown table", "table"]))
    if kind in ("value", "delete"):
        path, words = draw(st.sampled_from(LEAVES))
        if kind == "value":
            if path[0] == "numerics":
                data["numerics"][path[1]] = None  # make the key exist, then replace
            _set(data, path, draw(VALUES))
        elif path[0] != "numerics":
            _delete(data, path)
        return data, words
    if kind == "unknown key":
        table = draw(st.sampled_from(["domain", "walls", "wall_velocity", "particles",
                                      "physics", "run", "numerics"]))
        data[table]["bogus_key"] = draw(VALUES)
        return data, ["bogus_key"] if table != "walls" else ["bogus_key", "walls"]
    if kind == "unknown table":
        data["bogus_table"] = draw(VALUES)
        return data, ["bogus_table"]
    table = draw(st.sampled_from(TABLES))
    data[table] = draw(VALUES)
    return data, [table, "phase"] if table == "phases" else [table]


def _builds_or_names(data, words):
    """Build the scene and lay out its particles; a ValueError must name ``words``."""
    try:
        scene = scene_from_dict(data, source="fuzz.toml")
    except ValueError as err:
        message = str(err)
        assert any(w in message for w in words), (message, words)
        return None
    try:
        particles = scene.initial_particles()
    except ValueError as err:  # a region that covers nothing or everything
        assert "Phase" in str(err) or "displacement" in str(err), str(err)
        return None
    assert np.isfinite(particles.x).all() and np.isfinite(particles.v).all()
    return scene


@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(changed_scenes())
def test_a_changed_scene_builds_or_its_error_names_the_change(case):
    _builds_or_names(*case)


@pytest.mark.slow
@settings(max_examples=10000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(changed_scenes())
def test_a_changed_scene_builds_or_its_error_names_the_change_long(case):
    _builds_or_names(*case)


def test_the_base_scene_builds():
    """The control: the unchanged base scene builds and has both phases."""
    scene = _builds_or_names(copy.deepcopy(BASE), [])
    assert scene is not None and len(scene.phases) == 2


TOML_BASE = """name = "fuzz"
[domain]
x = [0.0, 1.0]
y = [0.0, 0.5]
[particles]
dx = 0.05
[[phases]]
name = "gas"
density = 1.0
[[phases]]
name = "liquid"
density = 10.0
region = [{ circle = [0.5, 0.25, 0.15] }]
[physics]
sigma = 1.0
[run]
t_end = 1.0
"""


@st.composite
def toml_texts(draw):
    """The base TOML cut short, with a line dropped or doubled, or with random text in
    it."""
    lines = TOML_BASE.splitlines()
    kind = draw(st.sampled_from(["cut", "drop", "double", "insert"]))
    if kind == "cut":
        return TOML_BASE[:draw(st.integers(0, len(TOML_BASE) - 1))]
    k = draw(st.integers(0, len(lines) - 1))
    if kind == "drop":
        del lines[k]
    elif kind == "double":
        lines.insert(k, lines[k])
    else:
        lines.insert(k, draw(st.text(max_size=20)))
    return "\n".join(lines)


def _reads_or_fails_clearly(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("toml") / "scene.toml"
    path.write_text(text, encoding="utf-8")
    try:
        scene_from_toml(path)
    except ValueError as err:
        assert str(path) in str(err), str(err)  # every error names the file


@settings(max_examples=100, deadline=None,
          suppress_health_check=[HealthCheck.too_slow,
                                 HealthCheck.function_scoped_fixture])
@given(text=toml_texts())
def test_malformed_toml_fails_with_an_error_that_names_the_file(tmp_path_factory, text):
    _reads_or_fails_clearly(tmp_path_factory, text)


@pytest.mark.slow
@settings(max_examples=1000, deadline=None,
          suppress_health_check=[HealthCheck.too_slow,
                                 HealthCheck.function_scoped_fixture])
@given(text=toml_texts())
def test_malformed_toml_fails_with_an_error_that_names_the_file_long(tmp_path_factory,
                                                                      text):
    _reads_or_fails_clearly(tmp_path_factory, text)


# ------------------------------------------------------------- valid scenes run
@st.composite
def valid_scenes(draw):
    """Small valid two-phase scenes: densities 0.001 to 1000 times the outer one,
    viscosities 0 to 1, sigma 0 to 2, gravity up to 2, a drop anywhere that fits,
    jitter up to 0.2 dx, any wall kinds, a no-slip lid at rest or moving."""
    data = copy.deepcopy(BASE)
    data["particles"].update(dx=draw(st.sampled_from([0.05, 1 / 24])),
                             jitter=draw(st.sampled_from([0.0, 0.1, 0.2])),
                             seed=draw(st.integers(0, 100)))
    sides = draw(st.sampled_from(["free-slip", "no-slip", "periodic"]))
    data["walls"].update(left=sides, right=sides,
                         bottom=draw(st.sampled_from(["free-slip", "no-slip"])),
                         top=draw(st.sampled_from(["free-slip", "no-slip"])))
    lid = draw(st.sampled_from([0.0, 0.5])) if data["walls"]["top"] == "no-slip" else 0.0
    data["wall_velocity"] = {"top": [lid, 0.0]} if lid else {}
    ratio = draw(st.sampled_from([0.001, 0.1, 1.0, 10.0, 1000.0]))
    data["phases"][1].update(density=ratio,
                             viscosity=draw(st.sampled_from([0.0, 0.01, 1.0])))
    data["phases"][0]["viscosity"] = draw(st.sampled_from([0.0, 0.01, 1.0]))
    radius = draw(st.floats(0.08, 0.2))
    cx = draw(st.floats(0.0 if sides == "periodic" else radius, 1.0 - radius))
    cy = draw(st.floats(radius + 0.05, 0.45 - radius)) if radius < 0.2 else 0.25
    data["phases"][1]["region"] = [{"circle": [cx, cy, radius]}]
    data["physics"].update(sigma=draw(st.sampled_from([0.0, 0.1, 2.0])),
                           gravity=[0.0, -draw(st.sampled_from([0.0, 1.0, 2.0]))])
    return data


def _runs_a_few_steps(data, steps=3):
    from fpm_taichi.engine import runtime
    from fpm_taichi.flow.projection import FIELD_TREES, Stepper

    scene = scene_from_dict(data)
    runtime.make_room(FIELD_TREES)  # the steppers of the examples before hold fields
    stepper = Stepper(scene, capacity=2048)
    try:
        for _ in range(steps):
            stepper.step()
    except SimulationUnstable as err:  # a clean stop is allowed, never a NaN or a crash
        assert "step" in str(err)
        return
    s = stepper.state.to_numpy()
    assert np.isfinite(s["x"]).all() and np.isfinite(s["v"]).all()
    assert np.isfinite(s["p"]).all() and stepper.t > 0 and math.isfinite(stepper.t)


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(valid_scenes())
def test_a_valid_scene_runs_a_few_steps_long(data):
    _runs_a_few_steps(data)
