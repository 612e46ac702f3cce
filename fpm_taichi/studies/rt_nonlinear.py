"""The long Rayleigh-Taylor run: from the linear regime to bubbles, spikes and roll-up
(``demos/rayleigh_taylor_demo.py``).

:func:`run_long` runs the preset of :mod:`fpm_taichi.studies.scenes.rayleigh_taylor` and records
after every step

* the first Fourier mode a of the interface
  (:func:`fpm_taichi.studies.interface_amplitude.mode_amplitude`),
* the spike tip (lowest heavy particle) and the bubble tip (highest light particle),
* each phase's area and the smallest and largest neighbour count (from the diagnostics).

It writes ``summary.json``, ``tracks.csv`` and ``amplitude.png`` (a against time, the
linear theory A exp(n t) beside it with A from the fit of the early, linear part) into
the run directory, beside the frames and ``diagnostics.csv`` of every run.  The summary
gives the time the spike reaches the lower quarter of the box, the largest change of
each phase's area, and the neighbour-count range over the run.
"""

import json
import math
import time
from pathlib import Path

import numpy as np

from ..flow.scene import Numerics
from .interface_amplitude import fit_growth_rate, sample_interface
from .scenes.rayleigh_taylor import linear_growth_rate, rayleigh_taylor_scene


def run_long(divisions: int = 64, amplitude: float = 0.002, t_end: float = 1.0,
             sigma: float = 0.0, sides: str = "free-slip", out_dir="out/rt_long", *,
             wavelength: float = 0.2, frame_every: int = 20,
             numerics: Numerics | None = None, progress: bool = True) -> dict:
    """Run the scene to ``t_end`` and write the summary, tracks and plot (module doc)."""
    from ..flow.projection import Stepper
    from ..flow.simulation import run_scene

    scene = rayleigh_taylor_scene(wavelength=wavelength, sigma=sigma, amplitude=amplitude,
                                  sides=sides, dx=wavelength / divisions, t_end=t_end,
                                  numerics=numerics)
    box, k = scene.box, 2 * math.pi / wavelength
    stepper = Stepper(scene)
    tracks = []

    def record(st, row=None):
        tracks.append((st.t, *sample_interface(st, k)))

    record(stepper)
    start = time.perf_counter()
    result = run_scene(scene, out_dir, frame_every=frame_every, progress=progress,
                       stepper=stepper, on_step=record)
    t, a, spike, bubble = (np.array(c) for c in zip(*tracks))
    rows = result.rows
    quarter = box.y0 + box.height / 4
    reached = np.nonzero(spike <= quarter)[0]
    theory = linear_growth_rate(scene, wavelength)
    try:
        fit = fit_growth_rate(t, a, k)
    except ValueError as exc:  # a run too short to leave the linear regime
        fit = {"rate": None, "amp_grow": None, "error": str(exc)}
    summary = {
        "divisions": divisions, "amplitude": amplitude, "sigma": sigma, "sides": sides,
        "t_end": scene.t_end, "steps": result.steps, "particles_start": int(stepper.initial
                                                                         ["n_particles"]),
        "particles_end": stepper.n, "seconds": time.perf_counter() - start,
        "theory_rate": theory, "linear_rate": fit["rate"],
        "linear_rate_error": fit["rate"] / theory - 1 if fit["rate"] else None,
        "linear_fit_problem": fit.get("error"),
        "t_spike_lower_quarter": float(t[reached[0]]) if reached.size else None,
        "spike_end": float(spike[-1]), "bubble_end": float(bubble[-1]),
        "min_neighbours": int(min(r["min_neighbours"] for r in rows)),
        "max_neighbours": int(max(r["max_neighbours"] for r in rows)),
        "inserted": int(sum(r["inserted"] for r in rows)),
        "merged": int(sum(r["merged"] for r in rows)),
    }
    for ph in scene.phases:
        area = np.array([r[f"area_{ph.name}"] for r in rows])
        summary[f"area_change_{ph.name}"] = float(np.nanmax(np.abs(  # measured rows
            area / stepper.initial[f"area_{ph.name}"] - 1)))
    out = Path(out_dir)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    np.savetxt(out / "tracks.csv", np.column_stack([t, a, spike, bubble]), delimiter=",",
               header="t,amplitude,spike_y,bubble_y", comments="")
    amplitude_figure(t, a, spike, bubble, fit["amp_grow"], theory, scene,
                     out / "amplitude.png")
    return summary


def amplitude_figure(t, a, spike, bubble, amp_grow, rate, scene, path):
    """a(t) and half the bubble-to-spike height, with A exp(n t) of linear theory (when
    ``amp_grow``, the fitted A, is known)."""
    from ..io.plotting import pyplot, save

    plt = pyplot()

    y_mid = scene.box.y0 + scene.box.height / 2
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.semilogy(t, a, label="first Fourier mode a")
    # the interface lies about dx/2 beyond the outermost particle of each phase
    ax.semilogy(t, (bubble - spike) / 2 + scene.dx / 2,
                label="half bubble-to-spike height")
    if amp_grow is not None:
        theory = amp_grow * np.exp(rate * t)
        keep = theory < 4 * np.abs(a).max()
        ax.semilogy(t[keep], theory[keep], "k:",
                    label=f"linear theory, n = {rate:.3f} 1/s")
    ax.axhline(y_mid - (scene.box.y0 + scene.box.height / 4), color="grey", ls="--", lw=1,
               label="depth of the lower quarter")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("amplitude")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)
