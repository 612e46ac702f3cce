"""What a flow run in float32 can do (docs/precision.md, "Flow runs in float32"), and the
check a :class:`~fpm_taichi.flow.projection.Stepper` makes in float32 before its first
step.

* The viscous PDE row's weight (``Numerics.viscous_pde_weight``, 1e6 by default)
  multiplies the condition of the viscous rows' least-squares fits, and float32's
  guard refuses 1 / cond below 100 eps = 1.2e-5 (:mod:`fpm_taichi.engine.lsq`).
  Measured on the static drop at R/dx 12 and 24, the Rayleigh-Taylor demo and the
  rising bubble at dx = 1/40 and 1/80, 5 steps each: 300 ran all five, 1,000 stopped
  the drop's first viscous assembly, the default stopped all five.
* A solve's relative tolerance (``Numerics.rtol``, 1e-8 by default) below what float32
  resolves: with 1e-6 every solve of those five runs converged, with 1e-8 the rising
  bubble's missed it from the first step on.

No taichi here, so that the benchmarks can name the limits without starting it.
"""

F32_VISCOUS_PDE_WEIGHT = 300.0  # the largest viscous_pde_weight float32 holds
F32_RTOL = 1e-6  # the smallest rtol float32's solves reach


def check_float32(numerics, fpm_viscous: bool):
    """Raise a ValueError that names every Numerics field outside the limits above
    (the viscous weight only where the scene has an FPM-form viscous solve,
    ``fpm_viscous``): in float32 the first step would stop on a stencil that the
    weight made singular, or the solves miss a tolerance below float32's
    resolution."""
    problems = []
    weight, rtol = numerics.viscous_pde_weight, numerics.rtol
    if fpm_viscous and weight > F32_VISCOUS_PDE_WEIGHT:
        problems.append(f"Numerics.viscous_pde_weight = {weight:g} must be at most "
                        f"{F32_VISCOUS_PDE_WEIGHT:g} (the weight multiplies the "
                        f"condition of the viscous rows' least-squares fits; the PDE row "
                        f"then holds to about 1 / weight)")
    if rtol < F32_RTOL:
        problems.append(f"Numerics.rtol = {rtol:g} must be at least {F32_RTOL:g}")
    if problems:
        raise ValueError(f"float32 cannot run these numerics: {'; '.join(problems)}. "
                         f"Set them so (not validated in float32) or run in float64, "
                         f"the default")
