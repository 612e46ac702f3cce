"""Rayleigh-Taylor instability: heavy fluid over light under gravity (docs/validation.md).

The interface starts at y = H/2 + eta0 cos(k x), k = 2 pi / wavelength: the phases are
given on the flat interface y = H/2 and the lattice is then moved by a divergence-free
displacement, continuous across the interface and zero at the walls (so that amplitudes
below dx are represented too), in a box of
height H = 2 * wavelength (one wavelength of fluid on each side, validation.md), with
no-slip top and bottom.  With free-slip side walls the box is half a wavelength wide
(cos(k x) has zero slope at both walls: lambda = 2L); with periodic sides it is one
wavelength wide.  Both fluids have the kinematic viscosity nu = wavelength
sqrt(wavelength g) / reynolds.  The linear growth rate is
:func:`fpm_taichi.studies.theory.rt_growth_rate`.
"""

import math

import numpy as np

from ...flow.scene import Numerics, Phase, Scene
from ...flow.shapes import HalfPlane
from ..theory import rt_critical_sigma, rt_damped_mode, rt_growth_rate

SIDES = ("free-slip", "periodic")


def rayleigh_taylor_scene(wavelength: float = 0.2, rho_heavy: float = 3.0,
                          rho_light: float = 1.0, reynolds: float = 76.0,
                          gravity: float = 9.81, sigma: float = 0.0,
                          amplitude: float = 0.002, sides: str = "free-slip",
                          dx: float | None = None, t_end: float = 1.0,
                          numerics: Numerics | None = None, h_factor: float = 3.0) -> Scene:
    """The scene; ``amplitude`` is eta0 in wavelengths, ``dx`` defaults to
    wavelength / 64 (the demo's resolution; the validation's finer one), h = h_factor dx."""
    for name, value in (("wavelength", wavelength), ("rho_heavy", rho_heavy),
                        ("rho_light", rho_light), ("reynolds", reynolds),
                        ("gravity", gravity)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number; got {value!r}")
    if not rho_heavy > rho_light:
        raise ValueError(f"rho_heavy ({rho_heavy}) must exceed rho_light ({rho_light})")
    if not 0 < amplitude < 0.25:
        raise ValueError(f"amplitude must be in (0, 0.25) wavelengths; got {amplitude!r}")
    if sides not in SIDES:
        raise ValueError(f"sides must be one of {', '.join(SIDES)}; got {sides!r}")
    dx = wavelength / 64 if dx is None else dx
    width = wavelength / 2 if sides == "free-slip" else wavelength
    height = 2 * wavelength
    nu = wavelength * math.sqrt(wavelength * gravity) / reynolds
    k = 2 * math.pi / wavelength
    eta0 = amplitude * wavelength

    y0 = height / 2

    def displacement(x, y):
        """(d psi/dy, -d psi/dx), psi = -(eta0/k) sin(kx) cos^2(pi z / H), z = y - y0:
        a divergence-free field that lifts the interface to y0 + eta0 cos(kx), is
        continuous across it (zero along it there: the fluids do not slide past each
        other) and vanishes at the top and bottom walls (z = -/+ H/2).  Until v0.16
        the seeding was the potential flow grad phi, phi = -/+ (eta0/k) cos(kx)
        exp(-k|z|), which slides the fluids past each other by 2 eta0 sin(kx): that
        strain moves the level of c~ by a fraction of h and the buoyancy potential
        with it (docs/validation.md, "The seeding's slip")."""
        z = y - y0
        return ((eta0 / k) * (math.pi / height) * np.sin(k * x)
                * np.sin(2 * math.pi * z / height),
                eta0 * np.cos(k * x) * np.cos(math.pi * z / height) ** 2)

    return Scene(name="rayleigh-taylor", domain=(0.0, 0.0, width, height), dx=dx,
                 h_factor=h_factor,
                 walls={"left": sides, "right": sides, "bottom": "no-slip",
                        "top": "no-slip"},
                 phases=(Phase("light", rho_light, rho_light * nu),
                         Phase("heavy", rho_heavy, rho_heavy * nu,
                               region=HalfPlane(0.0, -1.0, -y0))),
                 displacement=displacement,
                 sigma=sigma, gravity=(0.0, -gravity), t_end=t_end,
                 numerics=numerics or Numerics())


def _mode_arguments(scene: Scene, wavelength: float):
    light, heavy = scene.phases
    return (heavy.density, light.density, heavy.viscosity / heavy.density,
            light.viscosity / light.density, -scene.gravity[1], 2 * math.pi / wavelength)


def linear_growth_rate(scene: Scene, wavelength: float) -> float:
    """The exact viscous growth rate of the scene's mode (validation.md); 0 when surface
    tension stabilises it."""
    return rt_growth_rate(*_mode_arguments(scene, wavelength), scene.sigma)


def damped_mode(scene: Scene, wavelength: float) -> complex:
    """n = -gamma + i omega of the scene's mode when sigma > sigma_c (exact viscous)."""
    return rt_damped_mode(*_mode_arguments(scene, wavelength), scene.sigma)


def critical_sigma(scene: Scene, wavelength: float) -> float:
    """sigma_c = (rho_h - rho_l) g / k^2 for the scene's fluids and mode."""
    rho_h, rho_l, _, _, g, k = _mode_arguments(scene, wavelength)
    return rt_critical_sigma(rho_h, rho_l, g, k)
