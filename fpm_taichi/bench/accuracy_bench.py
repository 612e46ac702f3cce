"""Run time against error (``fpm-taichi bench accuracy``): what accuracy a run time buys.

For each scene a sweep of points, each one run of a validation case: the scene's
resolutions with the default numerics, and at its middle resolution one change at a
time of the numerics that trade time for accuracy (h/dx, the solver tolerance, the time
step's safety factors, the smoothing passes, float32).  Every point records its wall
time, particle-steps per second and its errors against the exact or reference answer;
the Pareto front is the set of points that no faster point beats on the error.

Scenes, their resolution and their error (``error``, the front's axis):

* ``poisson``: the ``dirichlet`` manufactured problem of :mod:`fpm_taichi.studies.verify`
  (unit square, lattice jittered by 0.3 dx); resolution = points per side; error = the
  L2 error of psi.
* ``laplace``: the static drop of the step benchmark (radius 0.25, sigma 1, density
  ratio 10, mu 0.1) to its default end time (2 viscous times); resolution = particles
  per radius; error = |relative error of the pressure jump|; the row also holds the
  capillary number Ca = mu max|u| / sigma (the largest of the last half of the run).
* ``rayleigh-taylor``: the periodic single mode without surface tension
  (:func:`fpm_taichi.studies.rt_study.run_growth_case`); resolution = particles per
  wavelength; error = |relative error of the fitted growth rate| against the exact
  viscous theory.
* ``rising-bubble``: test case 1 of Hysing et al. (2009) to t = 3
  (:func:`fpm_taichi.studies.bubble_study.run_bubble`); resolution = particles per unit
  length; error = the largest |relative error| of the minimum circularity, the maximum
  rise velocity and the centroid at t = 3 (each in the row, with the area change).

The wall time is the whole run's, as a user with a warm kernel cache waits for it: the
scene and its particles built, the solver's fields allocated, its kernels loaded from the
offline cache (compiled before by an untimed run of the same point, ``WARMUP_STEPS``
long), every step and the measurement of the error.
``quick`` runs two small points per scene (a few steps each, timed with their
compilation), for the test suite: the machinery, not the numbers.
"""

import math
import time
from dataclasses import dataclass

from ..flow.float32_limits import F32_RTOL, F32_VISCOUS_PDE_WEIGHT

SCENES = ("poisson", "laplace", "rayleigh-taylor", "rising-bubble")


@dataclass(frozen=True)
class Point:
    """One run of a sweep: the resolution, the changes of ``Numerics`` over its
    defaults as (name, value) pairs, h/dx and the precision."""

    resolution: int
    numerics: tuple = ()
    h_factor: float = 3.0
    precision: str = "f64"

    @property
    def label(self) -> str:
        """What differs from the defaults, e.g. ``rtol=1e-06`` or ``default``."""
        parts = [f"{name}={value:g}" for name, value in self.numerics]
        if self.h_factor != 3.0:
            parts.append(f"h/dx={self.h_factor:g}")
        if self.precision != "f64":
            parts.append(self.precision)
        return ", ".join(parts) or "default"


@dataclass(frozen=True)
class Sweep:
    """A scene's resolutions (``middle`` the one the variants are run at) and the
    variants: each a Point's fields other than the resolution."""

    resolutions: tuple
    middle: int
    variants: tuple = ()
    quick: tuple = ()

    def points(self, quick: bool = False) -> list:
        if quick:
            return [Point(r) for r in self.quick]
        return [Point(r) for r in self.resolutions] + [
            Point(self.middle, **variant) for variant in self.variants]


def _each(name: str, *values) -> tuple:
    """One variant per value of the Numerics field ``name``."""
    return tuple({"numerics": ((name, value),)} for value in values)


# the numerics every scene varies at its middle resolution, and float32 where it works
# (docs/precision.md: up to about 20k particles with rtol >= 1e-6; a flow also with the
# viscous weight float32 can hold)
_COMMON = ({"h_factor": 2.5}, {"h_factor": 3.5}) + _each("rtol", 1e-6, 1e-10)
_FLOAT32 = ({"precision": "f32", "numerics": (("rtol", 1e-6),)},)
_FLOAT32_FLOW = ({"precision": "f32", "numerics": (
    ("rtol", F32_RTOL), ("viscous_pde_weight", F32_VISCOUS_PDE_WEIGHT))},)
SWEEPS = {
    "poisson": Sweep(resolutions=(16, 32, 64, 128, 256), middle=64,
                     variants=_COMMON + _FLOAT32, quick=(8, 16)),
    "laplace": Sweep(resolutions=(8, 10, 12, 16, 24), middle=12,
                     variants=_COMMON + _each("cfl", 0.4)
                     + _each("capillary_safety", 1.0, 0.25)
                     + _each("curvature_passes", 10, 40) + _FLOAT32_FLOW,
                     quick=(8, 10)),
    "rayleigh-taylor": Sweep(resolutions=(16, 24, 32, 48, 64, 96), middle=32,
                             variants=_COMMON + _each("cfl", 0.4)
                             + _each("gravity_safety", 0.5, 0.125)
                             + _each("potential_passes", 6, 24),
                             quick=(12, 16)),
    "rising-bubble": Sweep(resolutions=(20, 30, 40, 60, 80), middle=40,
                           variants=_COMMON + _each("cfl", 0.4)
                           + _each("capillary_safety", 1.0, 0.25)
                           + _each("curvature_passes", 10, 40),
                           quick=(10, 12)),
}
QUICK_STEPS = 3    # steps of a quick flow point
WARMUP_STEPS = 12  # steps of the untimed run that compiles a point's kernels: the
                   # viscous solves from step 2, the full measurement at step 10
POISSON_RTOL = 1e-8  # the Poisson points' default tolerance (the flow solver's rtol)


def _numerics(point: Point):
    from ..flow.scene import Numerics

    return Numerics(**dict(point.numerics))


def run_point(scene: str, point: Point, max_steps: int | None = None) -> dict:
    """Run one point (flow scenes: ``max_steps`` at most); its row: the point, wall
    seconds, particles, steps, particle-steps per second, ``error`` and the scene's
    other errors (module doc)."""
    runner = {"poisson": _poisson, "laplace": _laplace, "rayleigh-taylor": _rayleigh_taylor,
              "rising-bubble": _rising_bubble}[scene]
    start = time.perf_counter()
    measured = runner(point, max_steps)
    seconds = time.perf_counter() - start
    return {"scene": scene, "resolution": point.resolution, "label": point.label,
            "numerics": dict(point.numerics), "h_factor": point.h_factor,
            "precision": point.precision, "seconds": seconds, **measured,
            "particle_steps_per_second": measured["particles"] * measured["steps"]
            / seconds}


def _poisson(point: Point, max_steps) -> dict:
    from ..engine.clouds import jittered_box
    from ..studies.verify import PROBLEMS, UNIT_SQUARE, ManufacturedSolver

    cloud = jittered_box(UNIT_SQUARE, point.resolution, jitter=0.3, seed=0)
    runner = ManufacturedSolver(cloud.n, point.h_factor * cloud.dx)
    rtol = dict(point.numerics).get("rtol", POISSON_RTOL)
    psi, u, info, _ = runner.solve(PROBLEMS["dirichlet"], cloud, point.h_factor, rtol=rtol)
    return {"particles": cloud.n, "steps": 1,
            "error": math.sqrt(float(((psi - u) ** 2).mean())),
            "iterations": info.iterations, "converged": info.converged}


def _laplace(point: Point, max_steps) -> dict:
    from ..studies.laplace_study import run_laplace

    s = run_laplace(radius=0.25, sigma=1.0, density_ratio=10.0, dx=0.25 / point.resolution,
                    viscosity=0.1, h_factor=point.h_factor, numerics=_numerics(point),
                    max_steps=max_steps, progress=False)
    return {"particles": s["particles"], "steps": s["steps"],
            "error": abs(s["relative_error"]), "jump_error": s["relative_error"],
            "capillary_number": s["max_capillary_number_last_half"],
            "area_change": s["area_change"]}


def _rayleigh_taylor(point: Point, max_steps) -> dict:
    from ..studies.rt_study import GROWTH_CASES, run_growth_case

    (fraction, check, t_end), = [case for case in GROWTH_CASES if case[0] == 0.0]
    row = run_growth_case(fraction, point.resolution, check, t_end,
                          h_factor=point.h_factor, numerics=_numerics(point),
                          progress=False, max_steps=max_steps)
    rate_error = row.get("relative_error")
    return {"particles": row["particles"], "steps": row["steps"],
            "error": abs(rate_error) if rate_error is not None else math.nan,
            "rate_error": rate_error}


def _rising_bubble(point: Point, max_steps) -> dict:
    from ..studies.bubble_study import run_bubble

    s = run_bubble(dx=1.0 / point.resolution, numerics=_numerics(point),
                   max_steps=max_steps, progress=False,
                   h_factor=point.h_factor)
    errors = s.get("errors", {})
    main = [errors[q] for q in ("min_circularity", "max_rise_velocity", "y_c_end")
            if q in errors]
    return {"particles": s["particles"], "steps": s["steps"],
            "error": max(abs(e) for e in main) if main else math.nan,
            "errors": errors, "area_change": s["area_change"]}


def failed_row(scene: str, point: Point, exc: Exception) -> dict:
    """The row of a point whose run stopped (unstable, or a stencil the guard refused):
    no error, and why in ``failed``; it is never on the front."""
    return {"scene": scene, "resolution": point.resolution, "label": point.label,
            "numerics": dict(point.numerics), "h_factor": point.h_factor,
            "precision": point.precision, "seconds": math.nan, "particles": 0,
            "steps": 0, "error": math.nan, "particle_steps_per_second": math.nan,
            "failed": str(exc)}


def pareto_front(rows) -> list:
    """Indices of the rows on the front, fastest first: each has a smaller error than
    every faster row (rows with no finite error are never on it)."""
    order = sorted((i for i, r in enumerate(rows) if math.isfinite(r["error"])),
                   key=lambda i: (rows[i]["seconds"], rows[i]["error"]))
    front, best = [], math.inf
    for i in order:
        if rows[i]["error"] < best:
            front.append(i)
            best = rows[i]["error"]
    return front


def accuracy_benchmark(scene: str, quick: bool = False, progress=None) -> dict:
    """The sweep of ``scene`` (module doc).  Before each point the runtime restarts (in
    the point's precision, with the running arch, threads and cache): a short untimed
    run of the same point compiles its kernels, a second restart writes them to the
    offline cache, and the timed run loads them from there.  At the end the runtime is
    restarted as it was; every object built before is invalid afterwards.  ``quick``
    points run in the running runtime, their times with their compilation."""
    from ..engine import runtime
    from ..engine.lsq import IllConditionedStencil
    from ..engine.neighbors import NonFinitePosition
    from ..flow.simulation import SimulationUnstable
    from .kernel_bench import machine_info

    if scene not in SWEEPS:
        raise ValueError(f"scene must be one of {', '.join(SCENES)}; got {scene!r}")
    info = runtime.current() or runtime.init()

    def restart(precision):
        runtime.init(info.requested_arch, precision, threads=info.threads,
                     cache_dir=info.cache_dir, quiet=True)

    points = SWEEPS[scene].points(quick)
    rows = []
    try:
        for j, point in enumerate(points, start=1):
            try:
                if not quick:  # (quick points are timed with their compilation)
                    restart(point.precision)
                    run_point(scene, point, WARMUP_STEPS)  # compiles; not timed
                    restart(point.precision)               # the kernels to the cache
                rows.append(run_point(scene, point, QUICK_STEPS if quick else None))
            except (SimulationUnstable, IllConditionedStencil, NonFinitePosition) as exc:
                rows.append(failed_row(scene, point, exc))
            if progress:
                r = rows[-1]
                progress(f"[{scene} {j}/{len(points)}] {point.resolution:4d} "
                         f"{point.label:28s} {r['seconds']:9.2f} s  error {r['error']:.3e}"
                         + (f"  FAILED: {r['failed']}" if "failed" in r else ""))
    finally:
        if not quick:
            restart(info.precision)
    return {"scene": scene, "quick": quick, "rows": rows, "front": pareto_front(rows),
            "arch": info.arch, "threads": info.threads, "machine": machine_info()}


def format_accuracy_table(result: dict) -> str:
    """A Markdown table of the points, the front marked."""
    front = set(result["front"])
    lines = ["| resolution | setting | particles | steps | wall s | particle-steps/s | "
             "error | front |", "|---|---|---|---|---|---|---|---|"]
    for i, r in enumerate(result["rows"]):
        if "failed" in r:
            lines.append(f"| {r['resolution']} | {r['label']} | failed: {r['failed']} "
                         f"| | | | | |")
            continue
        lines.append(f"| {r['resolution']} | {r['label']} | {r['particles']} | "
                     f"{r['steps']} | {r['seconds']:.2f} | "
                     f"{r['particle_steps_per_second']:.3g} | {r['error']:.3e} | "
                     f"{'yes' if i in front else ''} |")
    return "\n".join(lines)


def accuracy_figure(result: dict, path):
    """Error against wall time, log-log: the resolution sweep joined, the variants as
    labelled points, the Pareto front as a step line (for ``laplace`` a second panel:
    the capillary number against wall time)."""
    from ..io.plotting import pyplot, save

    plt = pyplot()
    rows = result["rows"]
    panels = [("error", "error")]
    if result["scene"] == "laplace":
        panels.append(("capillary_number", "capillary number Ca"))
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2),
                             squeeze=False)
    for ax, (key, name) in zip(axes[0], panels):
        shown = [r for r in rows if math.isfinite(r.get(key, math.nan)) and r[key] > 0]
        base = [r for r in shown if r["label"] == "default"]
        ax.loglog([r["seconds"] for r in base], [r[key] for r in base], "o-",
                  label="resolution, default numerics")
        for r in base:
            ax.annotate(str(r["resolution"]), (r["seconds"], r[key]),
                        textcoords="offset points", xytext=(4, 4), fontsize=7)
        for r in shown:
            if r["label"] != "default":
                ax.loglog(r["seconds"], r[key], "s", ms=4, color="0.45")
                ax.annotate(r["label"], (r["seconds"], r[key]), textcoords="offset points",
                            xytext=(4, -8), fontsize=6, color="0.3")
        if key == "error":
            front = [rows[i] for i in result["front"]]
            ax.step([r["seconds"] for r in front], [r["error"] for r in front], "--",
                    where="post", color="C3", label="Pareto front")
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel(name)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    machine = result["machine"]
    fig.suptitle(f"{result['scene']}: error against run time ({machine['cpu_model']}, "
                 f"{result['threads']} thread(s))", fontsize=9)
    return save(fig, path)
