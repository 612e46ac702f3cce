"""The interface force's transfer on a Rayleigh-Taylor mode
(:mod:`fpm_taichi.studies.rt_transfer`): with ``potential_weight = "inverse-variance"``
the band-averaged buoyancy potential follows the interface whatever the weight's alpha,
and at the defaults the discrete critical surface tension is that of theory."""

import pytest

from fpm_taichi.engine import runtime
from fpm_taichi.flow.projection import FIELD_TREES
from fpm_taichi.flow.scene import Numerics
from fpm_taichi.studies.rt_transfer import mode_transfer


def _transfer(**numerics):
    runtime.make_room(FIELD_TREES)
    return mode_transfer(64, numerics=Numerics(**numerics))


@pytest.mark.parametrize("alpha", [6.25, 4.0])
def test_inverse_variance_weight_keeps_the_potential_on_the_interface(alpha):
    """In the band's tails (c~ within a few 1e-3 of 0 or 1) the foot distance
    erfinv(2 c~ - 1) answers to the cloud's arrangement many times over: at alpha 4 the
    raw potential's mode reads 1.32 of the exact at wavelength/64.  Weighted by the
    inverse of its error variance (|grad c~|^2) the band average keeps it within 2.2 %
    (docs/validation.md, "The potential's tails")."""
    row = _transfer(alpha=alpha, potential_weight="inverse-variance")
    assert row["phi"] == pytest.approx(1.0, abs=0.03)


def test_gradient_weight_lets_the_tails_move_the_potential_at_alpha_4():
    """The negative control of the test above: the default weight |grad c~| passes the
    tails' error on (1.11 of the exact)."""
    assert _transfer(alpha=4.0)["phi"] > 1.05


def test_default_critical_surface_tension_is_theory_s():
    row = _transfer()
    assert row["kappa"] == pytest.approx(1.0, abs=0.02)
    assert row["critical_ratio"] == pytest.approx(1.0, abs=0.03)
