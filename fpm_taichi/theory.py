"""Exact and theoretical results the scenes are checked against (validation.md):
Laplace's law, and the Rayleigh-Taylor growth rate (inviscid and exact viscous, with
surface tension; Chandrasekhar 1961, ch. X)."""


def laplace_jump(sigma: float, radius: float) -> float:
    """Pressure jump p_in - p_out = sigma / R across a circular interface in 2D."""
    if not radius > 0:
        raise ValueError(f"radius must be positive; got {radius!r}")
    return sigma / radius


def rt_critical_sigma(rho_heavy: float, rho_light: float, g: float, k: float) -> float:
    """Surface tension that stops the Rayleigh-Taylor mode k: (rho_h - rho_l) g / k^2."""
    return (rho_heavy - rho_light) * g / k ** 2


def rt_inviscid_n2(rho_heavy, rho_light, g, k, sigma=0.0) -> float:
    """n^2 = A g k - sigma k^3 / (rho_h + rho_l) (Chandrasekhar 1961, ch. X)."""
    total = rho_heavy + rho_light
    return (rho_heavy - rho_light) / total * g * k - sigma * k ** 3 / total


def _rt_viscous_residual(n, rho_heavy, rho_light, nu_heavy, nu_light, g, k, sigma):
    """Left side of the exact viscous dispersion relation (validation.md) at a real or
    complex n; fluid 1 is the lower (light) one, fluid 2 the upper (heavy) one.  q_j is
    the principal root (Re q_j > 0: the vorticity decays away from the interface)."""
    import cmath

    total = rho_heavy + rho_light
    a1, a2 = rho_light / total, rho_heavy / total
    nu1, nu2 = nu_light, nu_heavy
    q1, q2 = cmath.sqrt(k * k + n / nu1), cmath.sqrt(k * k + n / nu2)
    d = a1 * nu1 - a2 * nu2
    return (-((g * k / n ** 2) * (a1 - a2 + k * k * sigma / (g * total)) + 1)
            * (a2 * q1 + a1 * q2 - k)
            - 4 * k * a1 * a2
            + (4 * k * k / n) * d * (a2 * q1 - a1 * q2 + k * (a1 - a2))
            + (4 * k ** 3 / n ** 2) * d * d * (q1 - k) * (q2 - k))


def _check_rt(rho_heavy, rho_light, nu_heavy, nu_light, g, k, sigma):
    import math

    for name, value in (("rho_heavy", rho_heavy), ("rho_light", rho_light), ("g", g),
                        ("k", k)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive; got {value!r}")
    if not rho_heavy > rho_light:
        raise ValueError("rho_heavy must exceed rho_light for a Rayleigh-Taylor mode")
    if nu_heavy < 0 or nu_light < 0 or sigma < 0:
        raise ValueError("viscosities and sigma must be >= 0")
    if (nu_heavy == 0) != (nu_light == 0):
        raise ValueError("give both viscosities, or both zero (inviscid)")


def rt_growth_rate(rho_heavy: float, rho_light: float, nu_heavy: float, nu_light: float,
                   g: float, k: float, sigma: float = 0.0) -> float:
    """Growth rate n (1/s) of the Rayleigh-Taylor mode of wavenumber k, heavy fluid over
    light, from the exact viscous dispersion relation with surface tension (two
    semi-infinite fluids; validation.md).  Returns 0 for a stable mode (n^2 <= 0 in the
    inviscid relation: viscosity does not destabilise).  With both viscosities zero it
    is the inviscid sqrt(A g k - sigma k^3 / (rho_h + rho_l))."""
    import math

    from scipy.optimize import brentq

    _check_rt(rho_heavy, rho_light, nu_heavy, nu_light, g, k, sigma)
    n2 = rt_inviscid_n2(rho_heavy, rho_light, g, k, sigma)
    if n2 <= 0:
        return 0.0
    upper = math.sqrt(n2)
    if nu_heavy == 0:
        return upper
    args = (rho_heavy, rho_light, nu_heavy, nu_light, g, k, sigma)
    return brentq(lambda n: _rt_viscous_residual(n, *args).real, upper * 1e-9, upper,
                  xtol=1e-14 * upper, rtol=1e-13)


def rt_damped_mode(rho_heavy: float, rho_light: float, nu_heavy: float, nu_light: float,
                   g: float, k: float, sigma: float) -> complex:
    """The normal mode exp(n t) of a stabilised interface (sigma > sigma_c): the complex
    root n = -gamma + i omega of the exact viscous relation that continues the inviscid
    i sqrt(-n^2) (gamma the damping rate, omega the angular frequency).  Inviscid: the
    pure oscillation."""
    import math

    from scipy.optimize import root

    _check_rt(rho_heavy, rho_light, nu_heavy, nu_light, g, k, sigma)
    n2 = rt_inviscid_n2(rho_heavy, rho_light, g, k, sigma)
    if n2 >= 0:
        raise ValueError(f"sigma = {sigma} does not stabilise the mode (sigma_c = "
                         f"{rt_critical_sigma(rho_heavy, rho_light, g, k)})")
    omega = math.sqrt(-n2)
    if nu_heavy == 0:
        return complex(0.0, omega)
    args = (rho_heavy, rho_light, nu_heavy, nu_light, g, k, sigma)

    def parts(z):
        r = _rt_viscous_residual(complex(z[0], z[1]), *args) / k
        return [r.real, r.imag]

    sol = root(parts, [-nu_heavy * k * k, omega], tol=1e-13)
    n = complex(*sol.x)
    if not sol.success or n.imag <= 0 or n.real >= 0:
        raise RuntimeError(f"no damped oscillating root found (got n = {n:.6g})")
    return n
