"""The rising bubble of Hysing et al. (2009), test case 1 (validation.md).

A bubble of radius 0.25 centred at (0.5, 0.5) in a box [0, 1] x [0, 2] of liquid, no-slip
top and bottom, free-slip sides, gravity 0.98 downwards:

    liquid  rho_1 = 1000, mu_1 = 10,      bubble  rho_2 = 100, mu_2 = 1,
    sigma = 24.5,   t in [0, 3]           (Re = rho_1 sqrt(g (2R)) 2R / mu_1 = 35,
                                           Eo = rho_1 g (2R)^2 / sigma = 10).

The bubble is phase 1 (named ``bubble``), so the colour c~ is 1 inside it.  The
benchmark's quantities are measured by :mod:`fpm_taichi.studies.bubble_metrics`.
"""

import math

from ...flow.checks import checked_number
from ...flow.scene import Numerics, Phase, Scene
from ...flow.shapes import Circle

DOMAIN = (0.0, 0.0, 1.0, 2.0)


def rising_bubble_scene(rho_liquid: float = 1000.0, rho_bubble: float = 100.0,
                        mu_liquid: float = 10.0, mu_bubble: float = 1.0,
                        sigma: float = 24.5, gravity: float = 0.98, radius: float = 0.25,
                        centre: tuple = (0.5, 0.5), dx: float = 1 / 40,
                        t_end: float = 3.0, numerics: Numerics | None = None,
                        h_factor: float = 3.0) -> Scene:
    """The scene; the defaults are test case 1 at 40 spacings per unit length
    (``h_factor``: h / dx).

    ``gravity`` is |g| (it points down); the bubble, a circle of ``radius`` at
    ``centre``, must lie inside the box at least 2 dx from every wall.
    """
    owner = "rising_bubble_scene"
    for name, value in (("rho_liquid", rho_liquid), ("rho_bubble", rho_bubble),
                        ("radius", radius), ("dx", dx), ("t_end", t_end)):
        checked_number(owner, name, value, low=0.0, low_open=True)
    for name, value in (("mu_liquid", mu_liquid), ("mu_bubble", mu_bubble),
                        ("sigma", sigma), ("gravity", gravity)):
        checked_number(owner, name, value, low=0.0)
    if not rho_bubble < rho_liquid:
        raise ValueError(f"{owner}.rho_bubble ({rho_bubble!r}) must be below rho_liquid "
                         f"({rho_liquid!r}) for the bubble to rise")
    if not isinstance(centre, (tuple, list)) or len(centre) != 2:
        raise ValueError(f"{owner}.centre must be (x, y); got {centre!r}")
    cx, cy = (checked_number(owner, f"centre[{k}]", c) for k, c in enumerate(centre))
    x0, y0, x1, y1 = DOMAIN
    gap = min(cx - x0, x1 - cx, cy - y0, y1 - cy) - radius
    if gap < 2 * dx:
        raise ValueError(f"{owner}: the bubble (radius {radius!r} at {tuple(centre)!r}) "
                         f"must lie inside the box {DOMAIN} at least 2 dx = {2 * dx:.4g} "
                         f"from every wall")
    if not math.isclose(1 / dx, round(1 / dx), rel_tol=1e-4):
        raise ValueError(f"{owner}.dx must be 1/N for a whole number N (the box is "
                         f"1 x 2); got {dx!r}")
    return Scene(name="rising-bubble", domain=DOMAIN, dx=1 / round(1 / dx),
                 h_factor=h_factor,
                 walls={"left": "free-slip", "right": "free-slip", "bottom": "no-slip",
                        "top": "no-slip"},
                 phases=(Phase("liquid", rho_liquid, mu_liquid),
                         Phase("bubble", rho_bubble, mu_bubble,
                               region=Circle(cx, cy, radius))),
                 sigma=sigma, gravity=(0.0, -gravity), t_end=t_end,
                 numerics=numerics or Numerics())
