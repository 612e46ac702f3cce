"""Channel flow driven along a periodic axis: two layers with a viscosity (and
density) jump, and the single-fluid Poiseuille channel.

The channel is 0 < y < H with no-slip bottom and top, periodic in x, ``width`` spacings
wide (at least 3 h), driven by the body acceleration f along x (given as gravity
(f, 0): along a periodic axis it is a body force, F = dt f e_x in v*, see
:mod:`fpm_taichi.flow.projection`).  In the two-layer channel fluid 1 fills y < a
(``interface`` = a / H, on a line between particle rows) with mu_1 = viscosity_ratio
mu_2 and rho_1 = density_ratio rho_2; fluid 2 fills the rest.  The interface is flat
and stays flat; the steady profile is
:func:`fpm_taichi.studies.theory.two_layer_channel_velocity`, the start-up of a single fluid
from rest :func:`fpm_taichi.studies.theory.poiseuille_startup_velocity`.
"""

from ...flow.checks import checked_number
from ...flow.scene import Numerics, Phase, Scene
from ...flow.shapes import HalfPlane
from ..theory import poiseuille_startup_velocity, two_layer_channel_velocity

NAME = "channel"


def two_layer_channel_scene(viscosity_ratio: float = 10.0, density_ratio: float = 10.0,
                            divisions: int = 64, *, height: float = 1.0,
                            interface: float = 0.5, density: float = 1.0,
                            viscosity: float = 0.1, accel: float = 1.0,
                            width: int = 12, t_end: float = 1.0, velocity=(0.0, 0.0),
                            numerics: Numerics | None = None) -> Scene:
    """The two-layer channel (module doc) with ``divisions`` particles across H; the
    upper fluid has ``density`` and dynamic ``viscosity``, the lower one those times
    the ratios.  ``velocity`` is the initial velocity (default: at rest)."""
    o = "two_layer_channel_scene"
    checked_number(o, "viscosity_ratio", viscosity_ratio, low=0.0, low_open=True)
    checked_number(o, "density_ratio", density_ratio, low=0.0, low_open=True)
    dx = _spacing(divisions, height)
    checked_number(o, "interface", interface, low=0.0, low_open=True, high=1.0)
    rows = interface * divisions
    if abs(rows - round(rows)) > 1e-9 or not 1 <= round(rows) < divisions:
        raise ValueError(f"{o}.interface = {interface} must put the interface between "
                         f"particle rows: interface * divisions a whole number in "
                         f"[1, {divisions - 1}]; got {rows:.6g}")
    checked_number(o, "density", density, low=0.0, low_open=True)
    checked_number(o, "viscosity", viscosity, low=0.0, low_open=True)
    lower = Phase("lower", density * density_ratio, viscosity * viscosity_ratio,
                  region=HalfPlane(0.0, 1.0, interface * height))
    return _channel(o, (Phase("upper", density, viscosity), lower), dx, height, accel,
                    width, t_end, velocity, numerics)


def poiseuille_scene(divisions: int = 64, *, height: float = 1.0, density: float = 1.0,
                     viscosity: float = 0.1, accel: float = 1.0, width: int = 12,
                     t_end: float = 1.0, numerics: Numerics | None = None) -> Scene:
    """One fluid in the channel, at rest at t = 0 (the start-up problem)."""
    o = "poiseuille_scene"
    dx = _spacing(divisions, height)
    checked_number(o, "density", density, low=0.0, low_open=True)
    checked_number(o, "viscosity", viscosity, low=0.0, low_open=True)
    return _channel(o, (Phase("fluid", density, viscosity),), dx, height, accel, width,
                    t_end, (0.0, 0.0), numerics)


def _spacing(divisions, height):
    if isinstance(divisions, bool) or not isinstance(divisions, int) or divisions < 8:
        raise ValueError(f"divisions (particles across the channel) must be an integer "
                         f">= 8; got {divisions!r}")
    return checked_number("channel", "height", height, low=0.0, low_open=True) \
        / divisions


def _channel(owner, phases, dx, height, accel, width, t_end, velocity, numerics):
    checked_number(owner, "accel", accel)
    if isinstance(width, bool) or not isinstance(width, int):
        raise ValueError(f"{owner}.width must be a whole number of spacings; got "
                         f"{width!r}")
    return Scene(name=NAME, domain=(0.0, 0.0, width * dx, height), dx=dx,
                 walls={"left": "periodic", "right": "periodic", "bottom": "no-slip",
                        "top": "no-slip"},
                 phases=phases, gravity=(accel, 0.0), velocity=velocity, t_end=t_end,
                 numerics=numerics or Numerics())


def exact_velocity(scene: Scene, y, t: float | None = None):
    """The exact u at heights ``y``: the steady profile (``t`` None), or the start-up
    from rest at time t (one fluid only)."""
    x0, y0, x1, y1 = scene.domain
    height, accel = y1 - y0, scene.gravity[0]
    if t is not None:
        if len(scene.phases) != 1:
            raise ValueError("the start-up solution is for a single fluid")
        fluid = scene.phases[0]
        return poiseuille_startup_velocity(y - y0, t, height,
                                           fluid.viscosity / fluid.density, accel)
    if len(scene.phases) == 2:
        upper, lower = scene.phases
        interface = lower.region.offset - y0
    else:  # one fluid: any interface height gives Poiseuille
        (upper,), (lower,), interface = scene.phases, scene.phases, height / 2
    return two_layer_channel_velocity(y - y0, height, interface, lower.viscosity,
                                      upper.viscosity, lower.density, upper.density,
                                      accel)
