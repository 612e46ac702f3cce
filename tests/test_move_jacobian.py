"""The area error of the move, and the two remedies: ``Numerics.move_jacobian`` and
``Numerics.area_correction`` (:mod:`fpm_taichi.flow.area_control`).

x -> x + dt v has the Jacobian 1 + dt div v + dt^2 det(grad v) in 2D, so a velocity with
div v = 0 gains the area dt^2 det(grad v) per step where the flow turns.  The check: a
Taylor-Green vortex u = (sin pi x cos pi y, -cos pi x sin pi y) in a free-slip unit box
(the walls are streamlines), a disc of radius 1/4 at its centre marked as a second phase
of the same fluid (no interface force); det(grad v) = pi^2 at the centre.  The exact
flow keeps the disc's area; its particles' exact Voronoi area is measured (not the
sampled areas the area correction holds).
"""

import numpy as np
import pytest

from fpm_taichi.studies.bubble_metrics import voronoi_area
from fpm_taichi.flow.projection import Stepper
from fpm_taichi.flow.scene import Numerics, Phase, Scene
from fpm_taichi.flow.shapes import Circle
from fpm_taichi.engine.state import FLUID

T_END = 0.4


def _taylor_green(x, y):
    return np.sin(np.pi * x) * np.cos(np.pi * y), -np.cos(np.pi * x) * np.sin(np.pi * y)


def _marked_area(stepper) -> float:
    """Sum of the Voronoi cells of the marked (phase 1) fluid particles (the disc is far
    from the box's edge, so every cell is bounded)."""
    n = stepper.n
    marked = (stepper.state.kind.to_numpy()[:n] == FLUID) & \
        (stepper.state.phase.to_numpy()[:n] == 1)
    return voronoi_area(stepper.state.x.to_numpy()[:n], marked)


def _area_change(**numerics) -> float:
    scene = Scene(name="taylor-green", domain=(0.0, 0.0, 1.0, 1.0), dx=1 / 32,
                  walls={side: "free-slip" for side in ("left", "right", "bottom", "top")},
                  phases=(Phase("outer", 1.0, 0.01),
                          Phase("marked", 1.0, 0.01, region=Circle(0.5, 0.5, 0.25))),
                  velocity=_taylor_green, t_end=T_END,
                  numerics=Numerics(**numerics))
    stepper = Stepper(scene)
    start = _marked_area(stepper)
    while stepper.t < T_END - 1e-12:
        stepper.step(T_END - stepper.t)
    assert stepper.last["max_speed"] > 0.8  # the vortex is still turning
    return _marked_area(stepper) / start - 1.0


# slow (two 20-step vortex runs, about 30 s with a cold kernel cache): the term is
# off by default
@pytest.fixture(scope="module")
def changes():
    return {flag: _area_change(move_jacobian=flag, area_correction=False)
            for flag in (False, True)}


@pytest.fixture(scope="module")
def corrected():
    return {flag: _area_change(area_correction=flag) for flag in (False, True)}


def test_the_vortex_gains_area_without_the_area_correction(corrected):
    # the negative control of the next test: measured +5.1 % in 21 steps
    assert corrected[False] > 0.03


def test_the_area_correction_holds_the_disc_area(corrected):
    # measured -0.09 % (+0.88 % with its proportional term alone)
    assert abs(corrected[True]) < 0.1 * corrected[False]


@pytest.mark.slow
def test_the_move_gains_area_in_a_vortex_without_the_jacobian_term(changes):
    # measured: +5.1 % in 21 steps (dt about 0.015; (pi dt)^2 = 0.2 % a step at the centre)
    assert changes[False] > 0.03


@pytest.mark.slow
def test_the_jacobian_term_removes_most_of_that_gain(changes):
    # measured: +0.52 %
    assert abs(changes[True]) < 0.2 * changes[False]


def test_numerics_checks_move_jacobian():
    with pytest.raises(ValueError, match="move_jacobian"):
        Numerics(move_jacobian=1)
