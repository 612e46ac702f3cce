"""Laplace's-law runs and the validation sweep (``fpm-taichi run laplace`` and
``fpm-taichi validate laplace-sweep``).

One run (:func:`run_laplace`) steps the static drop of :mod:`fpm_taichi.studies.scenes.laplace`
to its end time and writes ``summary.json``:

* ``jump``, ``exact`` (sigma / R), ``relative_error``: the pressure jump at the end,
  measured by :func:`~fpm_taichi.studies.scenes.laplace.measure_jump`;
* ``max_speed`` and ``capillary_number`` mu max|u| / sigma at the end; ``speed_trend``,
  the mean of max|u| over the last quarter of the steps divided by that over the third
  quarter (above 1: the spurious currents are still growing);
* ``area_change``: the largest relative change of the drop's area over the run;
* steps, run time, particles, and the parameters.

The sweep runs a grid of radius x sigma x density ratio x resolution and writes JSON,
a Markdown table and a figure of the jump error against particles per radius.  A run
that goes unstable is recorded with its diagnostic, and the sweep goes on.
"""

import itertools
import json
import time
from pathlib import Path

import numpy as np

from ..engine import runtime
from ..flow.projection import FIELD_TREES
from ..flow.scene import Numerics
from ..flow.simulation import SimulationUnstable, run_scene
from ..io.output import MEASURE_EVERY
from .scenes.laplace import laplace_scene, measure_jump


def run_laplace(radius: float = 0.25, sigma: float = 1.0, density_ratio: float = 1.0,
                dx: float | None = None, out_dir=None, *, viscosity: float = 0.1,
                t_end: float | None = None, max_steps: int | None = None,
                frame_every: int = 100, numerics: Numerics | None = None,
                progress: bool = True, measure_every: int = MEASURE_EVERY,
                resume: bool = False, h_factor: float = 3.0) -> dict:
    """Run one static drop and return (and write, with ``out_dir``) its summary;
    ``resume`` continues the run in ``out_dir`` (:func:`~fpm_taichi.flow.simulation.run_scene`)."""
    scene = laplace_scene(radius=radius, sigma=sigma, density_ratio=density_ratio, dx=dx,
                          viscosity=viscosity, t_end=t_end, numerics=numerics,
                          h_factor=h_factor)
    start = time.perf_counter()
    result = run_scene(scene, out_dir, frame_every=frame_every, max_steps=max_steps,
                       progress=progress, measure_every=measure_every, resume=resume)
    seconds = time.perf_counter() - start
    stepper = result.stepper
    particles = stepper.state.to_numpy()
    jump = measure_jump(scene, particles, radius)
    speed = np.array([r["max_speed"] for r in result.rows])
    area = np.array([r["area_drop"] for r in result.rows])
    area0 = stepper.initial["area_drop"]
    q = max(1, len(speed) // 4)
    third = speed[-2 * q:-q] if len(speed) >= 2 * q else speed
    summary = {
        "radius": radius, "sigma": sigma, "density_ratio": density_ratio,
        "dx": scene.dx, "particles_per_radius": radius / scene.dx,
        "viscosity": viscosity, "t_end": scene.t_end, "steps": result.steps,
        "t": stepper.t, "particles": stepper.n, "seconds": seconds,
        **jump,
        "max_speed": float(speed[-1]),
        "capillary_number": float(viscosity * speed[-1] / sigma),
        "max_capillary_number_last_half": float(viscosity * speed[len(speed) // 2:].max()
                                                / sigma),
        "speed_trend": float(speed[-q:].mean() / third.mean()) if third.mean() > 0 else 1.0,
        "area_change": float(np.nanmax(np.abs(area / area0 - 1))),  # measured rows
        "inserted": int(sum(r["inserted"] for r in result.rows)),
        "merged": int(sum(r["merged"] for r in result.rows)),
    }
    if out_dir is not None:
        path = Path(out_dir) / "summary.json"
        path.write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def sweep(radii, sigmas, density_ratios, resolutions, out_dir, *, viscosity=0.1,
          max_steps=None, progress=True):
    """Run every combination; ``resolutions`` are particles per radius.  Returns rows.
    Between runs the Taichi runtime restarts when its room for fields runs out
    (:func:`fpm_taichi.engine.runtime.make_room`): objects built before are invalid then."""
    rows = []
    grid = list(itertools.product(radii, sigmas, density_ratios, resolutions))
    for k, (radius, sigma, ratio, ppr) in enumerate(grid, start=1):
        tag = f"R{radius:g}_s{sigma:g}_q{ratio:g}_n{ppr:g}"
        if progress:
            print(f"[sweep {k}/{len(grid)}] {tag}", flush=True)
        runtime.make_room(FIELD_TREES)  # the runs before hold no fields any more
        try:
            row = run_laplace(radius, sigma, ratio, radius / ppr, Path(out_dir) / tag,
                              viscosity=viscosity, max_steps=max_steps,
                              frame_every=10 ** 9, progress=progress)
            row["status"] = "ok"
        except SimulationUnstable as exc:  # recorded, and the sweep goes on
            row = {"radius": radius, "sigma": sigma, "density_ratio": ratio,
                   "particles_per_radius": ppr, "status": str(exc)}
            if progress:
                print(f"[sweep {k}/{len(grid)}] {tag}: {exc}", flush=True)
        rows.append(row)
    return rows


def table(rows) -> str:
    """A Markdown table of sweep rows."""
    head = ("| R | sigma | rho_in/rho_out | R/dx | particles | steps | jump error | "
            "Ca = mu max\\|u\\|/sigma (end) | speed trend | area change | run time |")
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        if r.get("status", "ok") != "ok":
            lines.append(f"| {r['radius']:g} | {r['sigma']:g} | {r['density_ratio']:g} | "
                         f"{r['particles_per_radius']:.0f} | | | **{r['status']}** "
                         f"| | | | |")
            continue
        lines.append(
            f"| {r['radius']:g} | {r['sigma']:g} | {r['density_ratio']:g} | "
            f"{r['particles_per_radius']:.0f} | {r['particles']} | {r['steps']} | "
            f"{100 * r['relative_error']:+.2f} % | {r['capillary_number']:.2e} | "
            f"{r['speed_trend']:.2f} | {100 * r['area_change']:.2f} % | "
            f"{r['seconds']:.0f} s |")
    return "\n".join(lines)


def figure(rows, path):
    """|jump error| against particles per radius, one line per (R, sigma, ratio)."""
    from ..io.plotting import pyplot, save

    plt = pyplot()
    import matplotlib.ticker

    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.set_prop_cycle(color=plt.cm.tab20.colors)  # 20 distinct colours
    rows = [r for r in rows if r.get("status", "ok") == "ok"]
    keys = sorted({(r["radius"], r["sigma"], r["density_ratio"]) for r in rows})
    for key in keys:
        sel = sorted((r for r in rows if (r["radius"], r["sigma"], r["density_ratio"])
                      == key), key=lambda r: r["particles_per_radius"])
        ax.loglog([r["particles_per_radius"] for r in sel],
                  [max(abs(r["relative_error"]), 1e-6) for r in sel], "o-",
                  label=f"R={key[0]:g}, sigma={key[1]:g}, ratio={key[2]:g}")
    ticks = sorted({r["particles_per_radius"] for r in rows})
    ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    ax.axhline(0.02, color="grey", ls=":", lw=1)
    ax.axhline(0.01, color="grey", ls="--", lw=1)
    ax.set_xlabel("particles per radius R/dx")
    ax.set_ylabel("|relative pressure-jump error|")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    return save(fig, path)

