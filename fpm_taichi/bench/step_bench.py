"""The cost of a time step against the particle count (``fpm-taichi bench step``).

For each size the scene is built, stepped ``warmup`` times (kernel compilation; keep
at least 2: a scene that starts at rest skips its viscous solves on the first step,
their right-hand side being zero, so their kernels compile on the second), then
``steps`` timed steps (``repeat`` blocks of them: the fastest block's numbers, with the
median block's time beside them): wall time per step, microseconds per
particle-step, each stage's share of the step (``Stepper.stage_seconds``; what is
left is the diagnostics and the time-step choice), the diagnostics' own share
(``Stepper.diagnostics_seconds``), the mean iterations of every solve,
whether the Krylov iterations ran serially (:mod:`fpm_taichi.engine.krylov`), and the
pressure solve's preconditioner with the builds of its multigrid hierarchy
(:mod:`fpm_taichi.engine.multigrid`).  Steps are
taken as :func:`~fpm_taichi.flow.simulation.run_scene` takes them, with the full
measurement every ``MEASURE_EVERY`` steps (the default 10 timed steps hold one).

Scenes and what a size means:

* ``laplace``: the static drop of the issue's table (radius 0.25, sigma 1, density
  ratio 10, mu 0.1 in both phases); size = particles per radius;
* ``rayleigh-taylor``: the demo's Rayleigh-Taylor scene (free-slip sides); size =
  particles per wavelength.
"""

import dataclasses
import math
import time

import numpy as np

from ..engine import runtime

SCENES = ("laplace", "rayleigh-taylor")


def step_scene(name: str, size: int, preconditioner: str = "auto"):
    """The benchmark scene ``name`` at resolution ``size`` (module doc), its pressure
    solve preconditioned as ``preconditioner`` says (``Numerics.pressure_preconditioner``)."""
    if name == "laplace":
        from ..studies.scenes.laplace import laplace_scene

        scene = laplace_scene(radius=0.25, sigma=1.0, density_ratio=10.0, viscosity=0.1,
                              dx=0.25 / size)
    elif name == "rayleigh-taylor":
        from ..studies.scenes.rayleigh_taylor import rayleigh_taylor_scene

        scene = rayleigh_taylor_scene(dx=0.2 / size)
    else:
        raise ValueError(f"scene must be one of {', '.join(SCENES)}; got {name!r}")
    numerics = dataclasses.replace(scene.numerics, pressure_preconditioner=preconditioner)
    return dataclasses.replace(scene, numerics=numerics)


def time_steps(stepper, steps: int, warmup: int, repeat: int = 1) -> dict:
    """Time ``repeat`` blocks of ``steps`` steps of ``stepper`` after ``warmup``
    untimed ones: the fastest block's ms/step, microseconds per particle-step and stage
    shares (a busy machine only ever adds time to a block), the median block's ms/step
    beside them, and every block's; the solves' mean iterations over all blocks."""
    for _ in range(warmup):
        stepper.step()
    iterations, blocks = {}, []
    for _ in range(repeat):
        stepper.stage_seconds = {k: 0.0 for k in stepper.stage_seconds}
        stepper.diagnostics_seconds = 0.0
        start = time.perf_counter()
        for _ in range(steps):
            report = stepper.step()
            for solve, info in report.solves.items():
                iterations.setdefault(solve, []).append(info.iterations)
        total = time.perf_counter() - start
        blocks.append((total, {k: v / total for k, v in stepper.stage_seconds.items()},
                       stepper.diagnostics_seconds / total, stepper.n))
    total, stages, diagnostics, n = min(blocks, key=lambda block: block[0])
    return {"particles": int(n), "ms_per_step": 1e3 * total / steps,
            "us_per_particle_step": 1e6 * total / steps / n,
            "ms_per_step_median": 1e3 * float(np.median([b[0] for b in blocks])) / steps,
            "ms_per_step_blocks": [1e3 * b[0] / steps for b in blocks],
            "stage_share": stages, "outside_stages_share": 1.0 - sum(stages.values()),
            "diagnostics_share": diagnostics,
            "iterations": {k: float(np.mean(v)) for k, v in iterations.items()}}


def step_benchmark(scene: str, sizes, steps: int = 10, warmup: int = 2,
                   preconditioner: str = "auto", progress=None, repeat: int = 1) -> dict:
    """One row per size (module doc); ``progress(message)`` is told of each;
    ``preconditioner`` as for :func:`step_scene`; ``repeat`` blocks of ``steps``
    timed steps per size (:func:`time_steps`).
    Between runs the Taichi runtime restarts when its room for fields runs out
    (:func:`fpm_taichi.engine.runtime.make_room`): objects built before are invalid then."""
    from ..engine.krylov import KrylovSolver
    from ..flow.projection import FIELD_TREES, Stepper
    from .kernel_bench import machine_info

    rows = []
    for size in sizes:
        runtime.make_room(FIELD_TREES)  # the sizes before hold no fields any more
        stepper = Stepper(step_scene(scene, size, preconditioner))
        multigrid = stepper.pressure_multigrid
        row = {"size": size, **time_steps(stepper, steps, warmup, repeat),
               "serial_krylov": KrylovSolver(1).is_serial(stepper.n, multigrid),
               "preconditioner": stepper.pressure_preconditioner,
               "multigrid_builds": multigrid.builds if multigrid else 0}
        rows.append(row)
        if progress:
            median = (f" (median of {repeat} blocks {row['ms_per_step_median']:.1f})"
                      if repeat > 1 else "")
            progress(f"{scene} size {size}: {row['particles']} particles, "
                     f"{row['ms_per_step']:.1f} ms/step{median}, "
                     f"{row['us_per_particle_step']:.1f} us per particle-step")
    return {"scene": scene, "steps": steps, "warmup": warmup, "repeat": repeat,
            "rows": rows,
            "growth_exponent": growth_exponent(rows), "machine": machine_info()}


def growth_exponent(rows) -> float | None:
    """d log(ms/step) / d log(particles) between the two largest sizes."""
    if len(rows) < 2:
        return None
    a, b = sorted(rows, key=lambda r: r["particles"])[-2:]
    return math.log(b["ms_per_step"] / a["ms_per_step"]) \
        / math.log(b["particles"] / a["particles"])


def format_step_table(result: dict) -> str:
    """A Markdown table of :func:`step_benchmark`'s rows."""
    repeat = result.get("repeat", 1)
    median = f" | ms/step, median of {repeat}" if repeat > 1 else ""
    lines = [f"| size | particles | ms/step{' (fastest block)' if repeat > 1 else ''}"
             f"{median} | us per particle-step | pressure iterations "
             "| pressure share | viscous share | outside the stages | diagnostics | Krylov "
             "| pressure preconditioner |",
             "|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if median else "")]
    for r in result["rows"]:
        share = r["stage_share"]
        median = f" {r['ms_per_step_median']:.1f} |" if repeat > 1 else ""
        lines.append(f"| {r['size']} | {r['particles']:,} | {r['ms_per_step']:.1f} |"
                     f"{median} "
                     f"{r['us_per_particle_step']:.1f} | "
                     f"{r['iterations'].get('pressure', 0):.0f} | "
                     f"{100 * share.get('pressure', 0):.0f} % | "
                     f"{100 * share.get('viscous', 0):.0f} % | "
                     f"{100 * r['outside_stages_share']:.1f} % | "
                     f"{100 * r.get('diagnostics_share', math.nan):.1f} % | "
                     f"{'serial' if r['serial_krylov'] else 'parallel'} | "
                     f"{_preconditioner_cell(r)} |")
    if result.get("growth_exponent") is not None:
        lines.append(f"\ncost growth between the two largest sizes: "
                     f"N^{result['growth_exponent']:.2f}")
    return "\n".join(lines)


def _preconditioner_cell(row) -> str:
    """"jacobi", or "multigrid (k builds)" with the hierarchy's builds in the run."""
    name = row.get("preconditioner", "jacobi")
    return f"{name} ({row['multigrid_builds']} builds)" if name == "multigrid" else name


def step_figure(result: dict, path):
    """Log-log ms/step and microseconds per particle-step against the particle count."""
    from ..io.plotting import pyplot, save

    plt = pyplot()
    rows = result["rows"]
    n = [r["particles"] for r in rows]
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.8))
    left.loglog(n, [r["ms_per_step"] for r in rows], "o-")
    left.set_ylabel("ms per step")
    right.loglog(n, [r["us_per_particle_step"] for r in rows], "o-")
    right.set_ylabel("microseconds per particle-step")
    for ax in (left, right):
        ax.set_xlabel("particles")
        ax.grid(True, which="both", alpha=0.3)
    machine = result["machine"]
    fig.suptitle(f"{result['scene']}: {machine['cpu_model']}, "
                 f"{machine['usable_cores']} cores", fontsize=9)
    return save(fig, path)
