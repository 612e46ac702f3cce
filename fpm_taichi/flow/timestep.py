"""The adaptive time step (docs/method.md section 9): the smallest of three limits.

    advection   dt <= C_adv h / max|v|    (fluid, and the speed of a moving wall)
    capillary   dt <= C_cap sqrt((rho_1 + rho_2) h^3 / (4 pi sigma))   (Brackbill et al.)
    gravity     dt <= C_g sqrt(h / |g|)

and ``dt_max`` (default t_end / 20).  The safety factors are ``Numerics.cfl``,
``capillary_safety`` and ``gravity_safety``.  Viscosity is implicit and sets no limit.
"""

import math

from .scene import Scene


class TimeStepLimits:
    """Evaluate the limits of a scene; :meth:`dt` returns (dt, name of the limit)."""

    def __init__(self, scene: Scene):
        num = scene.numerics
        h = scene.h
        self.h = h
        self.cfl = num.cfl
        fixed = {"dt_max": num.dt_max if num.dt_max is not None else scene.t_end / 20}
        if scene.sigma > 0:
            rho_sum = float(scene.densities.sum())
            fixed["capillary"] = num.capillary_safety * math.sqrt(
                rho_sum * h ** 3 / (4 * math.pi * scene.sigma))
        g = math.hypot(*scene.gravity)
        if g > 0:
            fixed["gravity"] = num.gravity_safety * math.sqrt(h / g)
        self.fixed = fixed

    def limits(self, max_speed: float) -> dict:
        """Every active limit for the current maximum speed."""
        out = dict(self.fixed)
        if max_speed > 0:
            out["advection"] = self.cfl * self.h / max_speed
        return out

    def dt(self, max_speed: float, remaining: float = math.inf):
        """The step: the smallest limit, shortened to land on the end time without
        leaving a sliver (the last two steps share what remains)."""
        limits = self.limits(max_speed)
        name = min(limits, key=limits.get)
        dt = limits[name]
        if remaining <= dt * (1 + 1e-9):
            return remaining, "end"
        if remaining < 2 * dt:
            return remaining / 2, name
        return dt, name
