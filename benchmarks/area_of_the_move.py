"""How much of a rising bubble's area change is the move's second-order term.

    python benchmarks/area_of_the_move.py [--density-ratio 10] [--form fpm|flux]
        [--move-jacobian] [--steps 30]

Runs the rising bubble of ``fpm-taichi run rising-bubble`` at dx = 1/40 (density ratio
10: test case 1; 1000: bubble density 1, viscosity 0.1) with particle management off,
for ``--steps`` steps, then takes three more steps, and for each splits the area change
of the bubble's Voronoi cells (exact cells,
:func:`fpm_taichi.studies.bubble_metrics.voronoi_area`) over the step, A(x + d) - A(x) with
d the particles' displacement, into its parts linear and quadratic in d, from
A(x + d/2) and A(x + d):

    linear = 4 A(x + d/2) - A(x + d) - 3 A(x),   quadratic = 2 A(x + d) - 4 A(x + d/2) + 2 A(x).

For x -> x + d with a smooth d the area change is the integral of
div d + det(grad d) (exact in 2D): the linear part is the divergence of the velocity
that moved the particles, the quadratic part dt^2 det(grad v), which a velocity with
div v = 0 leaves.  Numbers measured with it: docs/validation.md, "Area drift of the move".
"""

import argparse

from fpm_taichi.engine import runtime
from fpm_taichi.studies.bubble_metrics import voronoi_area


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--density-ratio", type=float, choices=(10.0, 1000.0), default=10.0)
    parser.add_argument("--form", choices=("fpm", "flux"), default="flux")
    parser.add_argument("--move-jacobian", action="store_true")
    parser.add_argument("--steps", type=int, default=30)
    args = parser.parse_args()
    runtime.init("cpu", "f64")
    from fpm_taichi.flow.projection import Stepper
    from fpm_taichi.flow.scene import Numerics
    from fpm_taichi.studies.scenes.rising_bubble import rising_bubble_scene
    from fpm_taichi.engine.state import FLUID

    fluids = dict(rho_bubble=1.0, mu_bubble=0.1) if args.density_ratio == 1000 else {}
    numerics = Numerics(manage_every=0, pressure_form=args.form,
                        move_jacobian=args.move_jacobian)
    stepper = Stepper(rising_bubble_scene(numerics=numerics, **fluids))
    for _ in range(args.steps):
        stepper.step()
    print(f"density ratio {args.density_ratio:g}, {args.form} form, move_jacobian "
          f"{args.move_jacobian}; area changes per step, over the bubble's area:")
    start = None
    for _ in range(3):
        n = stepper.n
        x0 = stepper.state.x.to_numpy()[:n]
        bubble = (stepper.state.kind.to_numpy()[:n] == FLUID) & \
            (stepper.state.phase.to_numpy()[:n] == 1)
        stepper.step()
        d = stepper.state.x.to_numpy()[:n] - x0
        a0, a_half, a1 = (voronoi_area(x0 + e * d, bubble) for e in (0.0, 0.5, 1.0))
        start = start or a0
        linear = 4 * a_half - a1 - 3 * a0
        quadratic = 2 * a1 - 4 * a_half + 2 * a0
        print(f"  t = {stepper.t:.3f}: total {(a1 - a0) / start:+.2e}, linear "
              f"{linear / start:+.2e}, quadratic {quadratic / start:+.2e}")


if __name__ == "__main__":
    main()
