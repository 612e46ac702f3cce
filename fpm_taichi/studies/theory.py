"""Exact and theoretical results the scenes are checked against (validation.md):
Laplace's law, the Rayleigh-Taylor growth rate (inviscid and exact viscous, with
surface tension; Chandrasekhar 1961, ch. X), the two-layer channel, and the frequency of
a drop's capillary oscillation (Rayleigh 1879)."""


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


def drop_oscillation_omega(mode: int, sigma: float, rho_in: float, rho_out: float,
                           radius: float) -> float:
    """Angular frequency of the small-amplitude mode ``mode`` of a circular interface
    of radius R between two inviscid fluids in 2D (Rayleigh's planar oscillation):
    omega^2 = m (m^2 - 1) sigma / ((rho_in + rho_out) R^3)."""
    _check_drop_mode(mode, sigma=sigma, rho_in=rho_in, rho_out=rho_out, radius=radius)
    return (mode * (mode * mode - 1) * sigma / ((rho_in + rho_out) * radius ** 3)) ** 0.5


def _check_drop_mode(mode, **positive):
    if not (isinstance(mode, int) and mode >= 2):
        raise ValueError(f"mode must be a whole number >= 2; got {mode!r}")
    for name, value in positive.items():
        if not value > 0:
            raise ValueError(f"{name} must be positive; got {value!r}")


def _drop_mode_matrix(s, m, sigma, rho_in, rho_out, mu_in, mu_out, radius):
    """The 5 x 5 system of the viscous mode e^(s t) (:func:`drop_oscillation_mode`)
    in the unknowns (a_in, b_in, a_out, b_out, eta), each of a and b its value at r = R."""
    import cmath

    import numpy as np
    from scipy.special import ive, kve

    R = radius
    k_in, k_out = cmath.sqrt(s * rho_in / mu_in), cmath.sqrt(s * rho_out / mu_out)
    # b'/b at R: I_n' = (I_(n-1) + I_(n+1)) / 2, K_n' = -(K_(n-1) + K_(n+1)) / 2 (the
    # exponential scalings of ive and kve cancel in the ratios)
    zi, zo = k_in * R, k_out * R
    d_in = k_in * (ive(m - 1, zi) + ive(m + 1, zi)) / (2 * ive(m, zi))
    d_out = -k_out * (kve(m - 1, zo) + kve(m + 1, zo)) / (2 * kve(m, zo))

    def columns(k, db, da, dda):
        """(U, V, U', V') at R per unit a (first) and unit b (second): a'/a = da,
        a''/a = dda; b'/b = db, b''/b from the modified Bessel equation."""
        ddb = -db / R + k * k + m * m / R ** 2
        return ((da, m / R), (-m / R, -db), (dda, m / R * db - m / R ** 2),
                (-m / R * da + m / R ** 2, -ddb))

    U_i, V_i, dU_i, dV_i = columns(k_in, d_in, m / R, m * (m - 1) / R ** 2)
    U_o, V_o, dU_o, dV_o = columns(k_out, d_out, -m / R, m * (m + 1) / R ** 2)

    def shear(mu, U, V, dV, j):
        return mu * (dV[j] - V[j] / R - m * U[j] / R)

    return np.array([
        [U_i[0], U_i[1], -U_o[0], -U_o[1], 0.0],
        [V_i[0], V_i[1], -V_o[0], -V_o[1], 0.0],
        [U_i[0], U_i[1], 0.0, 0.0, -s],
        [shear(mu_in, U_i, V_i, dV_i, 0), shear(mu_in, U_i, V_i, dV_i, 1),
         -shear(mu_out, U_o, V_o, dV_o, 0), -shear(mu_out, U_o, V_o, dV_o, 1), 0.0],
        [-rho_in * s - 2 * mu_in * dU_i[0], -2 * mu_in * dU_i[1],
         rho_out * s + 2 * mu_out * dU_o[0], 2 * mu_out * dU_o[1],
         -sigma * (m * m - 1) / R ** 2]], dtype=complex)


def drop_oscillation_mode(mode: int, sigma: float, rho_in: float, rho_out: float,
                          mu_in: float, mu_out: float, radius: float) -> complex:
    """The exact small-amplitude mode eta cos(m theta) e^(s t) of a circular interface
    of radius R between two viscous fluids in 2D, s = -gamma + i omega (the damping
    gamma and the angular frequency omega), the root of det M(s) = 0 that continues
    Rayleigh's inviscid i omega_m (:func:`drop_oscillation_omega`) as the viscosities
    grow from zero.

    With u = grad phi + curl(psi e_z), phi harmonic and p = -rho s phi, psi solving
    s psi = nu lap psi: inside phi = a (r/R)^m cos(m theta), psi = b I_m(k r) / I_m(k R)
    sin(m theta); outside phi = a (r/R)^-m ..., psi = b K_m(k r) / K_m(k R) ...;
    k^2 = s / nu.  M(s) holds the conditions at r = R: u_r and u_theta continuous,
    s eta = u_r, the shear stress mu (r d(u_theta / r)/dr + (1/r) du_r/dtheta) continuous,
    and the normal stress's jump (-p + 2 mu du_r/dr)_out - (...)_in = sigma (m^2 - 1)
    eta / R^2.  In the limit of a drop in vacuum and small viscosity it gives the
    damping gamma = 2 m (m - 1) nu / R^2 (tests/test_oscillating_drop.py)."""
    import numpy as np
    from scipy.optimize import newton

    _check_drop_mode(mode, sigma=sigma, rho_in=rho_in, rho_out=rho_out, radius=radius,
                     mu_in=mu_in, mu_out=mu_out)
    s = 1j * drop_oscillation_omega(mode, sigma, rho_in, rho_out, radius)
    for scale in np.geomspace(1e-6, 1.0, 25):  # continuation from nearly inviscid
        s = newton(lambda z: np.linalg.det(_drop_mode_matrix(
            z, mode, sigma, rho_in, rho_out, scale * mu_in, scale * mu_out, radius)),
            s, tol=1e-12, maxiter=200)
    return complex(s)
