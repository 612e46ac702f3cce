"""How much of a Rayleigh-Taylor mode's curvature and buoyancy potential the interface
force carries (docs/validation.md, "The potential's tails").

The interface force is s grad c~ with s = sigma kappa^ - [rho] Phi^
(:mod:`fpm_taichi.flow.projection`).  On the interface y = y0 + a cos(k x) the exact
curvature is a k^2 cos(k x) and the exact potential g a cos(k x) (both to first order
in k a).  The transfers are the amplitudes of the cos(k x) mode of kappa^ and Phi^ over
these:

    T_kappa = |A_kappa| / (a k^2),      T_Phi = |A_Phi| / (g a),

A the coefficient of cos(k x) in the least-squares fit A cos(k x) + B sin(k x) + C to
the band particles' values, weighted by |grad c~|.  In the inviscid limit the growth rate
obeys n^2 = A_t g k (T_Phi - (sigma / sigma_c) T_kappa) (A_t the Atwood number), so the
discrete force's critical surface tension is sigma_c T_Phi / T_kappa
(``critical_ratio``): near sigma_c a mismatch of 1 % moves the growth rate at
0.9 sigma_c by about 5 %.

:func:`mode_transfer` measures them at t = 0, without a step, on the scene of
:mod:`fpm_taichi.studies.rt_study` (amplitude a = 1e-3 wavelengths, far below dx).
"""

import math

import numpy as np

from ..engine.state import FLUID
from ..flow.scene import Numerics
from .curvature_study import mode_fit
from .rt_study import AMPLITUDE, case_scene


def mode_transfer(divisions: int, *, wavelength: float = 0.2, sides: str = "periodic",
                  numerics: Numerics | None = None) -> dict:
    """The transfers (module doc) at spacing wavelength / ``divisions``: kappa_raw
    (-div n), kappa (after its band filter), phi_raw (the potential at the nearest
    interface point), phi (after its band average) and critical_ratio = T_phi / T_kappa."""
    from ..flow.projection import Stepper

    scene = case_scene(1.0, divisions, wavelength=wavelength, sides=sides,
                       numerics=numerics)  # any sigma > 0 does
    stepper = Stepper(scene)
    fields = stepper.interface_fields()
    x = stepper.state.x.to_numpy()[:stepper.n]
    kind = stepper.state.kind.to_numpy()[:stepper.n]
    band = (fields["has_normal"] == 1) & (kind == FLUID)
    weights = np.linalg.norm(fields["grad_c"][band], axis=-1)
    k = 2 * math.pi / wavelength
    a = AMPLITUDE * wavelength
    g = -scene.gravity[1]
    exact = {"kappa_raw": a * k * k, "kappa": a * k * k, "phi_raw": g * a, "phi": g * a}
    row = {"divisions": divisions, "sides": sides, "particles": stepper.n,
           "band_particles": int(band.sum())}
    for name, value in exact.items():
        cosine = mode_fit(k * x[band, 0], fields[name][band], 1, weights)[1]
        row[name] = abs(cosine) / value
    row["critical_ratio"] = row["phi"] / row["kappa"]
    return row
