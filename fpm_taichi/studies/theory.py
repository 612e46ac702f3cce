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


def two_layer_channel_velocity(y, height: float, interface: float, mu_lower: float,
                               mu_upper: float, rho_lower: float, rho_upper: float,
                               accel: float):
    """Steady velocity u(y) of two layers in a channel 0 < y < H (no slip at both walls)
    driven along x by the body acceleration f (force per unit volume rho_k f), fluid 1
    (mu_1, rho_1) below the flat interface y = a, fluid 2 above.

    The shear stress tau = mu du/dy obeys d tau / dy = -rho f, and tau and u are
    continuous at y = a, so tau = C - f R(y) with R(y) = integral_0^y rho, and

        u = (C y - rho_1 f y^2 / 2) / mu_1                                   (y <= a)
        u = u(a) + (C (y - a) - rho_1 f a (y - a) - rho_2 f (y - a)^2 / 2) / mu_2
                                                                             (y >= a)
        C = f (rho_1 a^2 / (2 mu_1) + (rho_1 a b + rho_2 b^2 / 2) / mu_2)
              / (a / mu_1 + b / mu_2),          b = H - a   (from u(H) = 0).

    Piecewise quadratic; equal fluids give Poiseuille, u = f y (H - y) / (2 nu).
    """
    import numpy as np

    for name, value in (("height", height), ("mu_lower", mu_lower),
                        ("mu_upper", mu_upper), ("rho_lower", rho_lower),
                        ("rho_upper", rho_upper)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive; got {value!r}")
    if not 0 < interface < height:
        raise ValueError(f"interface must lie in (0, {height}); got {interface!r}")
    a, b, f = interface, height - interface, accel
    c = f * (rho_lower * a * a / (2 * mu_lower)
             + (rho_lower * a * b + rho_upper * b * b / 2) / mu_upper) \
        / (a / mu_lower + b / mu_upper)
    y = np.asarray(y, dtype=float)
    lower = (c * y - rho_lower * f * y * y / 2) / mu_lower
    s = y - a
    upper = (c * a - rho_lower * f * a * a / 2) / mu_lower \
        + (c * s - rho_lower * f * a * s - rho_upper * f * s * s / 2) / mu_upper
    return np.where(y <= a, lower, upper)


def poiseuille_startup_velocity(y, t: float, height: float, nu: float, accel: float,
                                terms: int = 2000):
    """u(y, t) of a single fluid in the channel 0 < y < H, at rest at t = 0 and driven
    by the body acceleration f from then on (no slip at both walls):

        u = f y (H - y) / (2 nu)
            - sum_{n odd} 4 f H^2 / (nu n^3 pi^3) sin(n pi y / H) exp(-nu (n pi / H)^2 t),

    the steady Poiseuille profile minus the sine series of its start-up transient
    (``terms`` odd n; the series is truncated at n^-3, below 1e-7 of the peak)."""
    import numpy as np

    if not (height > 0 and nu > 0):
        raise ValueError(f"height and nu must be positive; got {height!r}, {nu!r}")
    if t < 0:
        raise ValueError(f"t must be >= 0; got {t!r}")
    y = np.asarray(y, dtype=float)
    n = 2 * np.arange(terms) + 1.0
    k = n * np.pi / height
    amplitude = 4 * accel * height ** 2 / (nu * np.pi ** 3 * n ** 3) \
        * np.exp(-nu * k * k * t)
    series = np.sin(np.multiply.outer(y, k)) @ amplitude
    return accel * y * (height - y) / (2 * nu) - series
