"""The lid-driven cavity: one fluid in the unit square, the top wall moving at U along
itself, the other three walls at rest (all no-slip).

Re = U L / nu with L = 1, U = 1 and density 1, so the viscosity is 1 / Re.  From rest,
the flow spins up into one primary vortex below the lid (and corner eddies at higher
Re); it is steady after some tens of L / U at Re = 100.  The lid's corners are wall
particles at rest (:func:`fpm_taichi.flow.projection.wall_speeds`), the usual regularisation
of the corner singularity.
"""

from ...flow.checks import checked_number
from ...flow.scene import Numerics, Phase, Scene

NAME = "lid-driven-cavity"
CAVITY_DX = 1 / 40  # the preset's spacing


def lid_driven_cavity_scene(reynolds: float = 100.0, dx: float = CAVITY_DX,
                            t_end: float = 20.0,
                            numerics: Numerics | None = None) -> Scene:
    """The cavity (module doc) at Reynolds number ``reynolds``, spacing ``dx`` (it must
    divide 1) and end time ``t_end``."""
    o = "lid_driven_cavity_scene"
    checked_number(o, "reynolds", reynolds, low=0.0, low_open=True, high=1e5)
    return Scene(name=NAME, domain=(0.0, 0.0, 1.0, 1.0), dx=dx, t_end=t_end,
                 wall_velocity={"top": (1.0, 0.0)},
                 phases=(Phase("liquid", 1.0, 1.0 / reynolds),),
                 numerics=numerics or Numerics())
