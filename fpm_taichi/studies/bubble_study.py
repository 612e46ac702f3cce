"""The rising bubble against the benchmark (``fpm-taichi run rising-bubble`` and
``fpm-taichi validate rising-bubble``).

One run (:func:`run_bubble`) steps the preset of :mod:`fpm_taichi.studies.scenes.rising_bubble`
and measures after every step (:func:`fpm_taichi.studies.bubble_metrics.bubble_state`) the
centroid y_c, the rise velocity V_c, the circularity and the bubble's area.  Its
summary holds

* ``min_circularity`` and ``t_min_circularity``, ``max_rise_velocity`` and
  ``t_max_rise_velocity``, ``y_c_end`` (y_c at the end time, t = 3 for the benchmark),
  ``area_change`` = max |A(t) / A(0) - 1|;
* for the benchmark's fluids, ``reference``: the same quantities of the reference run
  (:func:`reference_series`, the published curves of ``fpm_taichi/data``, over the
  same time interval; its area change is 0), and ``errors``: measured / reference - 1
  (for the area, the change itself);
* ``initial_circularity``, what the circularity reads on the initial, circular bubble
  (the staircase of the lattice makes it slightly below 1);
* ``shape_end``: the c~ = 1/2 contour at the end time (loops of (x, y) points).

With an output directory it writes frames, ``diagnostics.csv``, ``series.csv`` (step,
t, y_c, V_c, circularity, area; a row per step, flushed as it comes) and
``summary.json``.

The validation (:func:`validate`) runs t in [0, 3] at several resolutions.  Targets: the
minimum circularity, the maximum rise velocity and y_c(3) within 2 % of the reference at
dx = 1/80 and within 1 % at dx = 1/160 and finer; at those resolutions also the times of
both extrema within 5 % and the area within 1 %.  Coarser runs are reported without a
check.  As in ``validate rt-growth`` the finest resolution's checks decide the result.
"""

from __future__ import annotations

import json
import time
from importlib import resources
from pathlib import Path

import numpy as np

from ..flow.scene import Numerics
from .bubble_metrics import bubble_state
from .scenes.rising_bubble import rising_bubble_scene

SERIES_FILE = "hysing_case1_series.txt"
SHAPE_FILE = "hysing_case1_shape_t3.txt"
QUANTITIES = ("min_circularity", "t_min_circularity", "max_rise_velocity",
              "t_max_rise_velocity", "y_c_end", "area_change")
SERIES = ("t", "y_c", "V_c", "circularity", "area")  # series.csv, after its step column
TIME_TOLERANCE = 0.05     # times of the extrema
AREA_TOLERANCE = 0.01     # largest relative area change


def reference_series() -> dict:
    """The reference curves: arrays t, circularity, y_c, V_c (see fpm_taichi/data)."""
    text = resources.files("fpm_taichi.studies").joinpath("data", SERIES_FILE).read_text()
    t, _, circ, y_c, v_c = np.loadtxt(text.splitlines()).T
    return {"t": t, "circularity": circ, "y_c": y_c, "V_c": v_c}


def reference_shape() -> np.ndarray:
    """The reference interface at t = 3, (m, 2) points (segment end points)."""
    text = resources.files("fpm_taichi.studies").joinpath("data", SHAPE_FILE).read_text()
    return np.loadtxt(text.splitlines())


def extrema(t, circularity, y_c, v_c, t_end: float) -> dict:
    """The compared quantities of a series over [0, t_end] (y_c_end interpolated at
    t_end); ``area_change`` is left to the caller."""
    t = np.asarray(t)
    keep = t <= t_end * (1 + 1e-9)
    i = int(np.argmin(np.asarray(circularity)[keep]))
    j = int(np.argmax(np.asarray(v_c)[keep]))
    return {"min_circularity": float(np.asarray(circularity)[keep][i]),
            "t_min_circularity": float(t[keep][i]),
            "max_rise_velocity": float(np.asarray(v_c)[keep][j]),
            "t_max_rise_velocity": float(t[keep][j]),
            "y_c_end": float(np.interp(t_end, t, y_c))}


def is_case_1(scene) -> bool:
    """Whether the scene has the benchmark's fluids, bubble and gravity."""
    case = rising_bubble_scene(dx=scene.dx)
    return (scene.phases, scene.sigma, scene.gravity, scene.domain) == \
        (case.phases, case.sigma, case.gravity, case.domain)


def run_bubble(dx: float = 1 / 40, out_dir=None, *, t_end: float = 3.0,
               max_steps: int | None = None, frame_every: int = 10 ** 9,
               numerics: Numerics | None = None, progress: bool = True,
               resume: bool = False, **physics) -> dict:
    """One run (see the module doc); ``physics`` are further arguments of
    :func:`~fpm_taichi.studies.scenes.rising_bubble.rising_bubble_scene`.  Returns its summary
    with the time series under ``series``.  ``resume`` continues the run in
    ``out_dir`` from its last frame (:mod:`fpm_taichi.flow.restart`), with the series.csv
    rows up to that frame (read back to their 9 digits)."""
    from ..flow.projection import Stepper
    from ..flow.restart import last_frame, restore, truncate_rows
    from ..flow.simulation import run_scene
    from ..io.output import DiagnosticsWriter

    scene = rising_bubble_scene(dx=dx, t_end=t_end, numerics=numerics, **physics)
    out = Path(out_dir) if out_dir is not None else None
    if resume:
        stepper = restore(scene, last_frame(out))
        records = truncate_rows(out / "series.csv", "step", stepper.step_index)
    else:
        stepper = Stepper(scene)
        records = []
    writer = DiagnosticsWriter(out / "series.csv", append=resume) if out else None
    shape = {}

    def record(st, row=None):
        state = bubble_state(st)
        shape["lines"] = state.pop("lines")
        entry = {"step": st.step_index, **{k: state[k] for k in SERIES}}
        records.append(entry)
        if writer:
            writer.write(entry)

    if not resume:
        record(stepper)
    start = time.perf_counter()
    # the benchmark quantities are volume averages: a full measurement every step
    try:
        result = run_scene(scene, out_dir, frame_every=frame_every, max_steps=max_steps,
                           progress=progress, stepper=stepper, on_step=record,
                           measure_every=1, resume=resume)
    finally:
        if writer:
            writer.close()
    if "lines" not in shape:  # resumed at the end: nothing was stepped
        shape["lines"] = bubble_state(stepper)["lines"]
    series = {key: np.array([r[key] for r in records]) for key in SERIES}
    summary = {"dx": scene.dx, "divisions": int(round(1 / scene.dx)), "t_end": scene.t_end,
               "t": stepper.t, "steps": result.steps, "particles": stepper.n,
               "seconds": time.perf_counter() - start,
               "initial_circularity": float(series["circularity"][0]),
               **extrema(series["t"], series["circularity"], series["y_c"],
                         series["V_c"], stepper.t),
               "area_change": float(np.abs(series["area"] / series["area"][0] - 1).max()),
               "inserted": int(sum(r["inserted"] for r in result.rows)),
               "merged": int(sum(r["merged"] for r in result.rows))}
    if is_case_1(scene):
        ref = reference_series()
        reference = {**extrema(ref["t"], ref["circularity"], ref["y_c"], ref["V_c"],
                               stepper.t), "area_change": 0.0}
        summary["reference"] = reference
        summary["errors"] = {q: summary[q] / reference[q] - 1 for q in QUANTITIES
                             if q != "area_change"}
        summary["errors"]["area_change"] = summary["area_change"]
    summary["shape_end"] = [loop.tolist() for loop in shape["lines"]]
    if out is not None:
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    summary["series"] = {k: v.tolist() for k, v in series.items()}
    return summary


def tolerance(divisions: int) -> float | None:
    """The target on min circularity, max rise velocity and y_c(3) at dx = 1/divisions
    (None: no target)."""
    return 0.01 if divisions >= 160 else 0.02 if divisions >= 80 else None


def checks(row) -> dict:
    """{quantity: passed} for a validation row (empty below dx = 1/80)."""
    tol = tolerance(row["divisions"])
    if tol is None:
        return {}
    limits = {"min_circularity": tol, "max_rise_velocity": tol, "y_c_end": tol,
              "t_min_circularity": TIME_TOLERANCE, "t_max_rise_velocity": TIME_TOLERANCE,
              "area_change": AREA_TOLERANCE}
    return {q: bool(abs(row["errors"][q]) <= limit) for q, limit in limits.items()}


def validate(resolutions=(40, 80), out_dir=None, *, numerics=None, progress=True):
    """A run to t = 3 at dx = 1 / N for every N of ``resolutions`` (with ``numerics``,
    default Numerics()); rows with their checks."""
    rows = []
    for k, n in enumerate(resolutions, start=1):
        if progress:
            print(f"[rising-bubble {k}/{len(resolutions)}] dx = 1/{n}", flush=True)
        row = run_bubble(1 / n, Path(out_dir) / f"n{n}" if out_dir is not None else None,
                         progress=progress, numerics=numerics)
        row["checks"] = checks(row)
        rows.append(row)
    return rows


def targets_met(rows) -> bool:
    """The finest resolution has targets (dx <= 1/80) and meets every one."""
    finest = max(rows, key=lambda r: r["divisions"])
    return bool(finest["checks"]) and all(finest["checks"].values())


LABELS = {"min_circularity": "min circularity", "t_min_circularity": "t(min circularity)",
          "max_rise_velocity": "max rise velocity V_c",
          "t_max_rise_velocity": "t(max V_c)", "y_c_end": "y_c(3)",
          "area_change": "largest area change"}


def _target(q, divisions):
    tol = tolerance(divisions)
    if tol is None:
        return "(no target)"
    limit = {"t_min_circularity": TIME_TOLERANCE, "t_max_rise_velocity": TIME_TOLERANCE,
             "area_change": AREA_TOLERANCE}.get(q, tol)
    return f"{100 * limit:g} %"


def table(rows) -> str:
    """Markdown: each quantity at each resolution against the reference, then the runs."""
    lines = ["| quantity | reference | dx | measured | error | target | check |",
             "|" + "---|" * 7]
    for q in QUANTITIES:
        for r in rows:
            value, ref = r[q], r["reference"][q]
            fmt = (lambda v: f"{100 * v:.2f} %") if q == "area_change" else \
                (lambda v: f"{v:.4f}")
            check = r["checks"].get(q)
            verdict = "" if check is None else "pass" if check else "FAIL"
            lines.append(f"| {LABELS[q]} | {fmt(ref)} | 1/{r['divisions']} | {fmt(value)} "
                         f"| {100 * r['errors'][q]:+.2f} % | {_target(q, r['divisions'])} "
                         f"| {verdict} |")
    lines += ["", "| dx | particles at the end | steps | circularity at t = 0 | inserted | "
                  "merged | run time |", "|" + "---|" * 7]
    for r in rows:
        lines.append(f"| 1/{r['divisions']} | {r['particles']} | {r['steps']} | "
                     f"{r['initial_circularity']:.4f} | {r['inserted']} | {r['merged']} | "
                     f"{r['seconds']:.0f} s |")
    return "\n".join(lines)


def figure(rows, path):
    """y_c, V_c and circularity against t, and the shape at the end, with the
    reference (black)."""
    from ..io.plotting import pyplot, save

    plt = pyplot()
    ref, shape = reference_series(), reference_shape()
    fig, axes = plt.subplots(2, 2, figsize=(10, 8))
    panels = (("y_c", "centroid y_c"), ("V_c", "rise velocity V_c"),
              ("circularity", "circularity"))
    for ax, (key, label) in zip(axes.flat, panels):
        ax.plot(ref["t"], ref[key], "k-", lw=1.5, label="reference (Hysing et al. 2009)")
        for r in rows:
            ax.plot(r["series"]["t"], r["series"][key], lw=1, label=f"dx = 1/{r['divisions']}")
        ax.set_xlabel("t")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    ax = axes[1, 1]
    ax.plot(shape[:, 0], shape[:, 1], "k.", ms=2, label="reference, t = 3")
    for r in rows:
        colour = None
        for k, loop in enumerate(r["shape_end"]):
            loop = np.array(loop)
            line, = ax.plot(loop[:, 0], loop[:, 1], lw=1, color=colour,
                            label=f"dx = 1/{r['divisions']}, t = {r['t']:.3g}" if k == 0
                            else None)
            colour = line.get_color()
    ax.set_aspect("equal")
    ax.set_title("c~ = 1/2 at the end", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)
