"""Laplace's law: a static circular drop with no gravity (docs/validation.md).

Drop of radius R (phase 1, density ``density_ratio`` rho_out) at the centre of a closed
box of side ``box_radii`` R with no-slip walls, surrounding fluid of density rho_out;
both fluids have viscosity mu.  At equilibrium the velocity is zero and

    p_in - p_out = sigma / R.

:func:`measure_jump` takes the mean pressure of the fluid particles with
r < R - 2h (inside) and r > R + 2h (outside), leaving out the interface band, as
validation.md prescribes.
"""

from __future__ import annotations

import numpy as np

from ...engine.state import FLUID
from ...flow.scene import Numerics, Phase, Scene
from ...flow.shapes import Circle
from ..theory import laplace_jump


def laplace_scene(radius: float = 0.25, sigma: float = 1.0, density_ratio: float = 1.0,
                  dx: float | None = None, viscosity: float = 0.1,
                  density_out: float = 1.0, box_radii: float = 4.0,
                  t_end: float | None = None, h_factor: float = 3.0,
                  numerics: Numerics | None = None) -> Scene:
    """The static-drop scene.  ``dx`` defaults to R / 12 (12 spacings per radius);
    ``t_end`` defaults to 2 viscous times rho R^2 / mu, or 20 capillary times
    sqrt(rho R^3 / sigma) when that is longer (at least enough to relax), with rho the
    larger of the two densities: the heavier fluid carries the inertia, inside a drop
    or around a bubble."""
    for name, value in (("radius", radius), ("sigma", sigma),
                        ("density_ratio", density_ratio), ("density_out", density_out),
                        ("box_radii", box_radii)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number; got {value!r}")
    if not sigma > 0:
        raise ValueError("sigma must be positive for a Laplace drop")
    dx = radius / 12 if dx is None else dx
    side = box_radii * radius
    cells = side / dx
    if abs(cells - round(cells)) > 1e-6 * cells:
        # keep the box a whole number of spacings: round the box, not the spacing
        side = round(cells) * dx
    rho_in = density_ratio * density_out
    if t_end is None:
        rho = max(rho_in, density_out)
        viscous = rho * radius ** 2 / viscosity if viscosity > 0 else 0.0
        capillary = np.sqrt(rho * radius ** 3 / sigma)
        t_end = max(2.0 * viscous, 20.0 * capillary)
    return Scene(name="laplace", domain=(0.0, 0.0, side, side),
                 phases=(Phase("outside", density=density_out, viscosity=viscosity),
                         Phase("drop", density=rho_in, viscosity=viscosity,
                               region=Circle(side / 2, side / 2, radius))),
                 sigma=sigma, dx=dx, h_factor=h_factor, t_end=float(t_end),
                 numerics=numerics or Numerics())


def measure_jump(scene: Scene, particles: dict, radius: float) -> dict:
    """Computed and exact pressure jump from one frame's particle arrays."""
    x, p, kind = particles["x"], particles["p"], particles["kind"]
    cx, cy = (scene.domain[0] + scene.domain[2]) / 2, (scene.domain[1] + scene.domain[3]) / 2
    fluid = kind == FLUID
    r = np.hypot(x[:, 0] - cx, x[:, 1] - cy)
    band = 2 * scene.h
    inside = fluid & (r < radius - band)
    outside = fluid & (r > radius + band)
    if not inside.any() or not outside.any():
        raise ValueError(f"no particle inside r < R - 2h or outside r > R + 2h "
                         f"(R = {radius}, h = {scene.h}): refine dx or enlarge the box")
    p_in, p_out = float(p[inside].mean()), float(p[outside].mean())
    exact = laplace_jump(scene.sigma, radius)
    jump = p_in - p_out
    return {"jump": jump, "exact": exact, "relative_error": (jump - exact) / exact,
            "p_in_std": float(p[inside].std()), "p_out_std": float(p[outside].std()),
            "n_inside": int(inside.sum()), "n_outside": int(outside.sum())}
