"""Theory functions against the check values of validation.md."""

import math

import pytest

from fpm_taichi.studies.theory import _rt_viscous_residual, laplace_jump, rt_critical_sigma, \
    rt_damped_mode, rt_growth_rate, rt_inviscid_n2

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


def test_rt_damped_mode_above_the_critical_surface_tension():
    sc = rt_critical_sigma(3.0, 1.0, G, K)
    omega = math.sqrt(-rt_inviscid_n2(3.0, 1.0, G, K, 1.5 * sc))
    assert rt_damped_mode(3.0, 1.0, 0.0, 0.0, G, K, 1.5 * sc) == 1j * omega
    # the inviscid limit, approached like sqrt(nu) (the vortical boundary layers)
    weak, weaker = (rt_damped_mode(3.0, 1.0, nu, nu, G, K, 1.5 * sc) for nu in (1e-8, 1e-10))
    assert weaker.imag == pytest.approx(omega, rel=1e-4)
    assert weak.real / weaker.real == pytest.approx(10.0, rel=0.01)
    assert omega - weak.imag == pytest.approx(10 * (omega - weaker.imag), rel=0.02)
    n = rt_damped_mode(3.0, 1.0, NU, NU, G, K, 1.5 * sc)
    assert n.real < 0 and 0 < n.imag < omega
    assert abs(_rt_viscous_residual(n, 3.0, 1.0, NU, NU, G, K, 1.5 * sc)) < 1e-9 * K
    with pytest.raises(ValueError, match="does not stabilise"):
        rt_damped_mode(3.0, 1.0, NU, NU, G, K, 0.9 * sc)
