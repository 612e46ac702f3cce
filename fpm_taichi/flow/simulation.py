"""Run a scene: step to the end time, write frames and diagnostics, watch stability
(docs/method.md section 11.2).

:func:`run_scene` writes into ``out_dir``

* ``frames/frame_NNNNNN.npz`` every ``frame_every`` steps, and the first and last,
* ``diagnostics.csv``: one row per step (t, dt and the limit that set it, iterations,
  residual and convergence of every solve, max |u|, kinetic energy, each phase's area
  and centroid, particle and neighbour counts, particles inserted, merged, put back).
  Areas and centroids need the particles on the host (:mod:`.diagnostics`), so they are
  measured at each frame, every ``measure_every`` steps and on the last step, and are
  NaN in the other rows; everything else is measured on every step.

A run that goes unstable (a non-finite velocity, position or solve, a degenerate
least-squares cloud, a particle moving more than h in one step, or, in a closed box, a
kinetic energy above :data:`ENERGY_MARGIN` times what the forces can supply from the
state the run starts from, :func:`~.diagnostics.energy_budget`) stops with
:class:`SimulationUnstable`, which names the step, the time and the particle where it
happened, after writing the last frame; everything written so far stays.

The energy check catches a blow-up that grows by less than the one-step test can see
while the advective limit shrinks dt with it (the stress matrix's Rayleigh-Taylor case
at density ratio 1000, docs/stability.md: stopped at step 14 with |v| = 426, where
before it ran to step 300 and |v| = 3e73).  Its margin keeps the measurement from
stopping a sound run: the kinetic energy is summed with the Voronoi volumes of the last
full measurement, and L_0 comes from the smoothed colour (2 % to 11 % low on the stress
scenes at t = 0).  A scene whose budget is zero (no force, at rest) is not checked.

A progress line goes to stderr every few seconds.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..engine.krylov import serial_below
from ..engine.lsq import IllConditionedStencil
from ..engine.neighbors import NonFinitePosition
from ..engine.runtime import current
from ..io.output import MEASURE_EVERY, DiagnosticsWriter, frame_path, write_frame
from . import restart
from .diagnostics import energy_budget, interface_length
from .particle_order import sort_interval
from .projection import Stepper
from .scene import Scene


class SimulationUnstable(RuntimeError):
    """The run blew up; the message says where and when."""


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the run after a step, with a last frame; the message says where."""


class _Interrupt:
    """While installed (in the main thread only), the first Ctrl-C sets ``requested``
    so that the run stops after the step under way; a second one interrupts at once."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def install(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)

    def _handle(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("\nstopping after this step (Ctrl-C again to stop at once)", file=sys.stderr)

    def restore(self):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


@dataclass
class RunResult:
    stepper: Stepper
    steps: int
    seconds: float
    out_dir: Path | None
    rows: list = field(default_factory=list)
    frames: list = field(default_factory=list)


def frame_meta(scene: Scene) -> dict:
    info = current()
    return {"scene": scene.describe(), "version": __version__,
            "arch": info.arch if info else None,
            "precision": info.precision if info else None}


def run_scene(scene: Scene, out_dir=None, *, frame_every: int = 50,
              max_steps: int | None = None, progress: bool = True,
              stepper: Stepper | None = None, on_step=None,
              measure_every: int = MEASURE_EVERY, resume: bool = False) -> RunResult:
    """Run ``scene`` to ``scene.t_end`` (or ``max_steps``, counted from step 0); see
    the module doc.

    ``out_dir=None`` writes nothing (diagnostics rows are still returned).
    ``on_step(stepper, row)`` is called after every step; when it returns True the run
    stops there (with a last frame), as at the end time.  ``resume`` continues the run
    in ``out_dir`` from its last frame (:mod:`.restart`; ``stepper``, if given, must be
    the one :func:`~fpm_taichi.flow.restart.restore` made of it): diagnostics.csv keeps its
    rows up to that frame and gets the new ones appended, and ``rows`` of the result
    starts with the kept ones (read back from the CSV, to its 9 digits).  Ctrl-C stops
    the run after the step under way with a last frame and raises
    :class:`RunInterrupted`.
    """
    if isinstance(frame_every, bool) or not isinstance(frame_every, int) or frame_every < 1:
        raise ValueError(f"frame_every must be a positive integer; got {frame_every!r}")
    if max_steps is not None and (not isinstance(max_steps, int) or max_steps < 1):
        raise ValueError(f"max_steps must be a positive integer; got {max_steps!r}")
    if isinstance(measure_every, bool) or not isinstance(measure_every, int) \
            or measure_every < 1:
        raise ValueError(f"measure_every must be a positive integer; got "
                         f"{measure_every!r}")
    if resume and out_dir is None:
        raise ValueError("resume needs the run directory (out_dir)")
    start = time.perf_counter()
    out = Path(out_dir) if out_dir is not None else None
    if resume and stepper is None:
        stepper = restart.restore(scene, restart.last_frame(out))
    stepper = stepper or Stepper(scene)
    stepper.measure_every = measure_every
    meta = {**frame_meta(scene), "pressure_form": stepper.pressure_form}
    result = RunResult(stepper, 0, 0.0, out)
    if resume:
        result.rows = restart.truncate_rows(out / "diagnostics.csv", "step",
                                            stepper.step_index)
    writer = DiagnosticsWriter(out / "diagnostics.csv", append=resume) if out else None

    def frame():
        if out is not None:
            arrays, restart_meta = restart.checkpoint(stepper)
            result.frames.append(write_frame(out, stepper.step_index, stepper.t, arrays,
                                             {**meta, "restart": restart_meta}))
            if stepper.pressure_multigrid:
                # a run resumed from this frame builds its hierarchy at its first step:
                # so does this one, and the two stay bitwise the same
                stepper.pressure_multigrid.invalidate()

    def final_frame():
        """The frame of the current step, unless it was written already."""
        if out is not None and (not result.frames
                                or result.frames[-1] != frame_path(out, stepper.step_index)):
            frame()

    if not resume:
        frame()
    budget = closed_box_energy_budget(stepper)
    if progress:
        limit = serial_below()
        krylov = "parallel, multigrid-preconditioned" if stepper.pressure_multigrid else \
            f"serial (below {limit} particles)" if stepper.n < limit else "parallel"
        every = sort_interval(scene.numerics, stepper.n)
        order = f"by cell every {every} steps" if every else "as seeded"
        print(f"[{scene.name}] {stepper.n} particles; stages: "
              f"{', '.join(stepper.features.stage_names())}; pressure: "
              f"{stepper.pressure_form} form; Krylov iterations: {krylov}; particle order: "
              f"{order}", file=sys.stderr)
    last_print = time.perf_counter()
    t_start = stepper.t  # a resumed run's ETA counts from here
    interrupt = _Interrupt()
    try:
        interrupt.install()
        while stepper.t < scene.t_end * (1 - 1e-12):
            if max_steps is not None and stepper.step_index >= max_steps:
                break
            try:
                last = max_steps is not None and stepper.step_index + 1 >= max_steps
                report = stepper.step(remaining=scene.t_end - stepper.t, measure=last or (
                    (stepper.step_index + 1) % frame_every == 0))
            except (NonFinitePosition, IllConditionedStencil) as exc:
                frame()
                raise SimulationUnstable(
                    f"unstable at step {stepper.step_index + 1}, t = {stepper.t:.6g}: "
                    f"{exc}") from exc
            row = _row(report)
            result.rows.append(row)
            if writer:
                writer.write(row)
            _check_stable(stepper, report, frame, budget)
            stop = on_step is not None and on_step(stepper, row)
            if stepper.step_index % frame_every == 0:
                frame()
            if interrupt.requested:
                final_frame()
                raise RunInterrupted(
                    f"interrupted at step {stepper.step_index}, t = {stepper.t:.6g}"
                    + (f"; the last frame is {result.frames[-1]}: continue with the "
                       f"same command and --resume" if out is not None else ""))
            if stop:
                break
            now = time.perf_counter()
            if progress and now - last_print > 5.0:
                last_print = now
                _progress(scene, stepper, row, now - start, t_start)
        final_frame()
    finally:
        interrupt.restore()
        if writer:
            writer.close()
    result.steps = stepper.step_index
    result.seconds = time.perf_counter() - start
    if progress:
        print(f"[{scene.name}] done: {result.steps} steps to t = {stepper.t:.6g} in "
              f"{result.seconds:.1f} s", file=sys.stderr)
    return result


def _row(report) -> dict:
    row = {"step": report.step, "t": report.t, "dt": report.dt, "dt_limit": report.limit}
    for name, info in report.solves.items():
        row[f"{name}_iterations"] = info.iterations
        row[f"{name}_residual"] = info.residual
        row[f"{name}_converged"] = int(info.converged)
    row.update(report.measured)
    row.update({"inserted": report.inserted, "merged": report.merged,
                "put_back": report.put_back})
    return row


ENERGY_MARGIN = 2.0  # the stop above: kinetic energy over ENERGY_MARGIN x the budget


def closed_box_energy_budget(stepper: Stepper) -> float:
    """The energy the forces of the stepper's scene can supply from its current state
    on (:func:`~.diagnostics.energy_budget`, masses rho_i V_i with the phases' densities
    and the volumes of the last full measurement), or infinity where the box is not
    closed: a moving wall, or gravity along a periodic axis, does work without bound.
    The positions, phases and volumes are the host copies that measurement made; only
    the velocities (and c~, with surface tension) are copied here, since every copy of
    a new field compiles a kernel."""
    scene = stepper.scene
    if scene.wall_velocity or (scene.box.periodic_x and scene.gravity[0] != 0):
        return math.inf
    d, n = stepper.diagnostics, stepper.n
    if d.fluid is None or len(d.fluid) != n:  # no full measurement of these particles
        d.measure()
    fluid = d.fluid
    volume = d.volumes[fluid]
    mass = scene.densities[d.phases[fluid]] * volume
    length = 0.0
    if scene.sigma > 0:
        colour = stepper.fields.colour.to_numpy()[:n][fluid]
        length = interface_length(colour, volume, stepper.h, stepper.alpha)
    return energy_budget(scene, d.positions[fluid], stepper.state.v.to_numpy()[:n][fluid],
                         mass, length)


def _check_stable(stepper: Stepper, report, write_last_frame, budget: float = math.inf):
    m = report.measured
    bad = None
    if not (math.isfinite(m["max_speed"]) and math.isfinite(m["kinetic_energy"])):
        bad = "a non-finite velocity"
    elif m["max_speed"] * report.dt > stepper.h:
        bad = (f"a particle moving {m['max_speed'] * report.dt:.3g} > h = "
               f"{stepper.h:.3g} in one step")
    elif budget > 0 and m["kinetic_energy"] > ENERGY_MARGIN * budget:
        bad = (f"kinetic energy {m['kinetic_energy']:.3g}, more than {ENERGY_MARGIN:g} x "
               f"the {budget:.3g} that the forces can supply (the initial kinetic and "
               f"interface energy, and every particle falling to the lowest corner)")
    else:
        for name, info in report.solves.items():
            if not math.isfinite(info.residual):
                bad = f"a non-finite residual in the {name} solve"
    if bad is None:
        return
    v = stepper.state.v.to_numpy()[: stepper.n]
    x = stepper.state.x.to_numpy()[: stepper.n]
    speed = np.where(np.isfinite(v).all(axis=1), np.linalg.norm(v, axis=1), np.inf)
    i = int(np.argmax(speed))
    write_last_frame()
    raise SimulationUnstable(
        f"unstable at step {report.step}, t = {report.t:.6g} (dt = {report.dt:.3g}): "
        f"{bad}; fastest particle {i} at ({x[i, 0]:.4g}, {x[i, 1]:.4g}) with |v| = "
        f"{speed[i]:.3g}")


def _progress(scene, stepper, row, elapsed, t_start: float):
    """A progress line; the ETA extrapolates the rate since ``t_start`` (where the run
    or its resumed part began) to ``t_end``."""
    done = stepper.t - t_start
    eta = elapsed * (scene.t_end - stepper.t) / done if done > 0 else math.nan
    iters = row.get("pressure_iterations", 0)
    print(f"[{scene.name}] step {stepper.step_index}  t = {stepper.t:.4g}/{scene.t_end:.4g}"
          f"  dt = {row['dt']:.3g} ({row['dt_limit']})  max|u| = {row['max_speed']:.3g}"
          f"  p-iters = {iters}  elapsed {elapsed:.0f} s, ETA {eta:.0f} s",
          file=sys.stderr)
