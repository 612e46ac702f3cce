"""A drop that oscillates under surface tension (``fpm-taichi validate
oscillating-drop``): the dynamic check of the interface force on a curved interface,
against linear inviscid theory.

**Scene** (:func:`oscillating_drop_scene`): a drop r(theta) = R (1 + eps cos(m theta))
(phase 1, density ``density_ratio`` rho_out) at rest at the centre of a closed box of
side BOX_RADII R (no-slip walls), in a fluid of density rho_out = 1; sigma = 1, no
gravity, both fluids of viscosity VISCOSITY.  The lattice cloud, phase 1 on the
particles inside the curve (:class:`~fpm_taichi.studies.curvature_study.PerturbedCircle`).

**Theory**: a small perturbation eta cos(m theta) of a circular interface between two
inviscid fluids oscillates at Rayleigh's

    omega_m^2 = m (m^2 - 1) sigma / ((rho_in + rho_out) R^3)

(:func:`~fpm_taichi.studies.theory.drop_oscillation_omega`; potentials r^m inside and
r^-m outside, the curvature's perturbation (m^2 - 1) eta / R^2).  Between two fluids
the inviscid flow slips along the interface (a vortex sheet); with viscosity that
sheet is a boundary layer of thickness sqrt(2 nu / omega), and the mode is
eta e^(s t), s = -gamma + i omega, the exact root of the linear viscous problem
(:func:`~fpm_taichi.studies.theory.drop_oscillation_mode`): at VISCOSITY = 0.01,
R = 0.25 and equal densities omega = 0.924 omega_m and gamma = 1.21 1/s, with the layer
1.9 spacings thick at R/dx = 12.  ``viscosity=0`` compares with omega_m (no viscous
solve; the particles cannot hold the sheet, so the comparison measures that too).
The box's walls at 3R (BOX_RADII = 6) slow the mode by about (R / 3R)^(2m) / 2 of the
outer fluid's share of the inertia: 0.3 % for m = 2 (measured with an 8R box,
docs/validation.md).

**Measured** (:func:`shape_moment`): the mode's moment of the drop's particles about
their centroid, M = sum Re(z^m) / sum |z|^m (z = x + i y), which reads (m + 2) eps / 2
for the curve above to first order in eps; a fit of M(t) = A cos(omega t + phi)
exp(-gamma t) + c over the run (:func:`fit_oscillation`) gives omega and the damping
gamma.  The check (:func:`targets_met`): |omega / omega_theory - 1| <= TARGET at the
finest resolution, for every density ratio.
"""

from __future__ import annotations

import math
import time
from functools import partial

import numpy as np

from ..engine.state import FLUID
from ..flow.scene import Numerics, Phase, Scene
from ..flow.shapes import Function
from .curvature_study import MIN_RESOLUTION, PerturbedCircle, check_resolutions, signed_distance
from .theory import drop_oscillation_mode, drop_oscillation_omega

RADIUS = 0.25
EPS = 0.05                 # the perturbation's amplitude over R
MODE = 2
SIGMA = 1.0
DENSITY_OUT = 1.0
VISCOSITY = 0.01           # both fluids, Pa s
BOX_RADII = 6.0            # box side / R
PERIODS = 2.0              # the run's length in periods of the theory
DENSITY_RATIOS = (1.0, 10.0)
RESOLUTIONS = (12, 25)     # particles per radius R/dx
TARGET = 0.02              # |omega / omega_theory - 1| at the finest resolution


def oscillating_drop_scene(resolution: float, density_ratio: float = 1.0, *,
                           radius: float = RADIUS, eps: float = EPS, mode: int = MODE,
                           viscosity: float = VISCOSITY, periods: float = PERIODS,
                           numerics: Numerics | None = None) -> Scene:
    """The scene of the module doc at R/dx = ``resolution``, run for ``periods``
    periods of the theory (:func:`theory_mode`)."""
    if not resolution >= MIN_RESOLUTION:
        raise ValueError(f"resolution (R/dx) must be at least {MIN_RESOLUTION}; got "
                         f"{resolution!r}")
    if not 0 < eps < 0.3:
        raise ValueError(f"eps must lie in (0, 0.3) (a small perturbation); got {eps!r}")
    for name, value in (("density_ratio", density_ratio), ("periods", periods)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number; got {value!r}")
    if not (math.isfinite(viscosity) and viscosity >= 0):
        raise ValueError(f"viscosity must be zero or positive; got {viscosity!r}")
    omega = theory_mode(mode, density_ratio, viscosity, radius).imag  # checks mode
    dx = radius / resolution
    side = round(BOX_RADII * resolution) * dx
    shape = PerturbedCircle(radius, eps, mode, side / 2, side / 2)
    rho_in = density_ratio * DENSITY_OUT
    return Scene(name="oscillating-drop", domain=(0.0, 0.0, side, side),
                 phases=(Phase("outside", DENSITY_OUT, viscosity),
                         Phase("drop", rho_in, viscosity, region=Function(
                             shape.contains, partial(signed_distance, shape)))),
                 sigma=SIGMA, dx=dx, t_end=periods * 2 * math.pi / omega,
                 numerics=numerics or Numerics())


def theory_mode(mode: int = MODE, density_ratio: float = 1.0,
                viscosity: float = VISCOSITY, radius: float = RADIUS) -> complex:
    """s = -gamma + i omega of the scene's mode: the exact viscous root, or i omega_m
    when ``viscosity`` is zero."""
    rho_in = density_ratio * DENSITY_OUT
    if viscosity == 0:
        return 1j * drop_oscillation_omega(mode, SIGMA, rho_in, DENSITY_OUT, radius)
    return drop_oscillation_mode(mode, SIGMA, rho_in, DENSITY_OUT, viscosity, viscosity,
                                 radius)


def shape_moment(x, mode: int) -> float:
    """sum Re(z^m) / sum |z|^m over the points ``x`` (n x 2), z their offset from their
    centroid: (m + 2) eps / 2 for r = R (1 + eps cos(m theta)), to first order."""
    z = (x[:, 0] - x[:, 0].mean()) + 1j * (x[:, 1] - x[:, 1].mean())
    zm = z ** mode
    return float(zm.real.sum() / np.abs(zm).sum())


def fit_oscillation(t, m, omega_guess: float) -> dict:
    """Least-squares fit of m(t) = A cos(omega t + phi) exp(-gamma t) + c; omega,
    gamma, A, c and the standard error of omega."""
    from scipy.optimize import curve_fit

    t, m = np.asarray(t, float), np.asarray(m, float)

    def model(t, a, omega, phi, gamma, c):
        return a * np.cos(omega * t + phi) * np.exp(-gamma * t) + c

    p, cov = curve_fit(model, t, m, p0=[m[0], omega_guess, 0.0, 0.0, 0.0], maxfev=20000)
    a, omega, phi, gamma, c = p
    if a < 0:  # the same curve with A > 0
        a, phi = -a, phi + math.pi
    return {"omega": float(abs(omega)), "omega_error": float(np.sqrt(cov[1, 1])),
            "gamma": float(gamma), "amplitude": float(a), "offset": float(c)}


def _drop_points(stepper):
    n = stepper.n
    kind = stepper.state.kind.to_numpy()[:n]
    phase = stepper.state.phase.to_numpy()[:n]
    return stepper.state.x.to_numpy()[:n][(kind == FLUID) & (phase == 1)]


def run_case(resolution: float, density_ratio: float = 1.0, *,
             numerics: Numerics | None = None, progress: bool = True,
             **scene_options) -> dict:
    """One oscillation (module doc); its row, with the series of M under ``series``."""
    from ..flow.projection import Stepper
    from ..flow.simulation import run_scene

    scene = oscillating_drop_scene(resolution, density_ratio, numerics=numerics,
                                   **scene_options)
    mode = scene_options.get("mode", MODE)
    viscosity = scene_options.get("viscosity", VISCOSITY)
    theory = theory_mode(mode, density_ratio, viscosity,
                         scene_options.get("radius", RADIUS))
    stepper = Stepper(scene)
    times, moments = [0.0], [shape_moment(_drop_points(stepper), mode)]

    def record(st, row=None):
        times.append(st.t)
        moments.append(shape_moment(_drop_points(st), mode))

    start = time.perf_counter()
    result = run_scene(scene, None, frame_every=10 ** 9, progress=progress,
                       stepper=stepper, on_step=record)
    fit = fit_oscillation(times, moments, theory.imag)
    eps = scene_options.get("eps", EPS)
    return {"density_ratio": density_ratio, "viscosity": viscosity,
            "resolution": resolution, "dx": scene.dx, "mode": mode, "eps": eps,
            "particles": stepper.n, "steps": result.steps, "t_end": scene.t_end,
            "seconds": time.perf_counter() - start, "omega_theory": theory.imag,
            "gamma_theory": 0.0 - theory.real, **fit,  # 0.0, not -0.0, when inviscid
            "omega_ratio": fit["omega"] / theory.imag,
            "initial_moment": moments[0], "nominal_moment": (mode + 2) * eps / 2,
            "series": {"t": times, "moment": moments}}


def validate(resolutions=RESOLUTIONS, density_ratios=DENSITY_RATIOS, *,
             viscosity: float = VISCOSITY, numerics: Numerics | None = None,
             progress: bool = True) -> list:
    """Every density ratio at every resolution; the rows."""
    resolutions = check_resolutions(resolutions)
    plan = [(ratio, r) for ratio in density_ratios for r in resolutions]
    rows = []
    for j, (ratio, r) in enumerate(plan, start=1):
        if progress:
            print(f"[oscillating-drop {j}/{len(plan)}] density ratio {ratio:g}, "
                  f"R/dx = {r:g}", flush=True)
        rows.append(run_case(r, ratio, numerics=numerics, progress=progress,
                             viscosity=viscosity))
    return rows


def targets_met(rows) -> bool:
    """|omega / omega_theory - 1| <= TARGET for every density ratio at the finest
    resolution."""
    finest = max(r["resolution"] for r in rows)
    return all(abs(r["omega_ratio"] - 1) <= TARGET for r in rows
               if r["resolution"] == finest)


def table(rows) -> str:
    """Markdown table of the rows."""
    lines = ["| rho_in/rho_out | mu | R/dx | particles | steps | omega | theory | error | "
             "damping gamma (theory), 1/s | M at t = 0 (nominal) | run time | check |",
             "|" + "---|" * 12]
    finest = max(r["resolution"] for r in rows)
    for r in rows:
        err = r["omega_ratio"] - 1
        check = ("pass" if abs(err) <= TARGET else "FAIL") if r["resolution"] == finest \
            else ""
        lines.append(
            f"| {r['density_ratio']:g} | {r['viscosity']:g} | {r['resolution']:g} | "
            f"{r['particles']} | {r['steps']} | {r['omega']:.4f} +- {r['omega_error']:.4f} | "
            f"{r['omega_theory']:.4f} | {100 * err:+.2f} % | {r['gamma']:.3f} "
            f"({r['gamma_theory']:.3f}) | "
            f"{r['initial_moment']:.4f} ({r['nominal_moment']:.4f}) | "
            f"{r['seconds']:.0f} s | {check} |")
    return "\n".join(lines)


def figure(rows, path):
    """M(t) / M(0) of every run against the theory's e^(-gamma t) cos(omega t)."""
    from ..io.plotting import pyplot, save

    plt = pyplot()
    ratios = sorted({r["density_ratio"] for r in rows})
    fig, axes = plt.subplots(1, len(ratios), figsize=(5 * len(ratios), 3.6),
                             squeeze=False)
    for ax, ratio in zip(axes[0], ratios):
        sel = [r for r in rows if r["density_ratio"] == ratio]
        t_end = max(r["series"]["t"][-1] for r in sel)
        t = np.linspace(0, t_end, 400)
        ax.plot(t, np.cos(sel[0]["omega_theory"] * t) * np.exp(-sel[0]["gamma_theory"] * t),
                "k-", lw=1, label="theory")
        for r in sel:
            s = r["series"]
            ax.plot(s["t"], np.asarray(s["moment"]) / s["moment"][0], ".", ms=2,
                    label=f"R/dx = {r['resolution']:g} ({100 * (r['omega_ratio'] - 1):+.1f} %)")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("M(t) / M(0)")
        ax.set_title(f"mode {sel[0]['mode']}, density ratio {ratio:g}", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return save(fig, path)
