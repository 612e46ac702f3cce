"""Theory functions against the check values of validation.md."""

import math

import pytest

from fpm_taichi.theory import laplace_jump, rt_critical_sigma, rt_growth_rate, \
    rt_inviscid_n2

LAM, G = 0.2, 9.81
K = 2 * math.pi / LAM
NU = LAM * math.sqrt(LAM * G) / 76  # Re = 76


def test_laplace_jump():
    assert laplace_jump(2.0, 0.5) == 4.0
    with pytest.raises(ValueError, match="radius"):
        laplace_jump(1.0, 0.0)


def test_rt_viscous_check_value():
    n = rt_growth_rate(3.0, 1.0, NU, NU, G, K)  # A = 0.5
    assert n == pytest.approx(8.372, abs=5e-4)
    assert n / (G * G / NU) ** (1 / 3) == pytest.approx(0.282, abs=5e-4)


def test_rt_inviscid_limit():
    exact = math.sqrt(0.5 * G * K)
    assert exact == pytest.approx(12.41, abs=5e-3)
    assert rt_growth_rate(3.0, 1.0, 1e-10, 1e-10, G, K) == pytest.approx(exact, rel=1e-4)
    assert rt_growth_rate(3.0, 1.0, 0.0, 0.0, G, K) == exact


def test_rt_surface_tension_suppresses_growth():
    sc = rt_critical_sigma(3.0, 1.0, G, K)
    assert rt_inviscid_n2(3.0, 1.0, G, K, sc) == pytest.approx(0.0, abs=1e-9)
    assert rt_growth_rate(3.0, 1.0, NU, NU, G, K, 1.1 * sc) == 0.0
    half = rt_growth_rate(3.0, 1.0, 0.0, 0.0, G, K, 0.5 * sc)
    assert half == pytest.approx(math.sqrt(0.5 * 0.5 * G * K), rel=1e-12)
    assert 0 < rt_growth_rate(3.0, 1.0, NU, NU, G, K, 0.5 * sc) < half
    assert rt_growth_rate(3.0, 1.0, NU, NU, G, K, 0.9 * sc) > 0
