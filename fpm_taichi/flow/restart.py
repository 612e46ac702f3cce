"""Checkpoints and resumed runs (``fpm-taichi run ... --resume``).

Every frame a run writes is a checkpoint.  Beside the particles (x, v, p, phase, kind)
it holds what the next step needs and cannot recompute from them:

* ``normal``: the wall normals; ``side``: the wall-side bits of the wall particles
  (0 for fluid), from which the wall conditions of each velocity component follow;
* ``q``: the pressure unknown, the warm start of the next pressure solve (the reported
  pressure p also holds the hydrostatic part);
* ``volume``: each particle's Voronoi area at the last full measurement (the quick
  diagnostics weight the kinetic energy with it);
* in ``meta["restart"]``: the capacity of the particle fields, the speed that sets the
  next dt (max |u| after the step), the diagnostics at t = 0 (``Stepper.initial``,
  against which the studies measure area changes) and, with
  ``Numerics.area_correction``, the areas at t = 0 it holds and the drift it has
  learnt (:class:`~.area_control.AreaControl`).

The frames also hold c~ (``colour``, two-phase scenes) and kappa (``kappa``, with
surface tension; NaN at t = 0, before a step computes it) for viewing
(:mod:`fpm_taichi.io.vtk_output`).  A step recomputes those two, and everything else
(neighbours, stencils, rho, mu, normals), from the arrays above, so on the CPU a run
continued from a frame is bitwise the run that was not stopped (tested), with the same
precision; on another arch or precision it continues, but not bitwise.

:func:`restore` builds the :class:`~fpm_taichi.flow.projection.Stepper` of a frame after
checking that the scene is the one that wrote it (its ``t_end`` may differ, to extend
a run).  :func:`prepare_run_dir` is the rule of the ``run`` commands: a directory that
already holds a run is only overwritten with ``--overwrite`` and only continued with
``--resume``.

:func:`branch_run` starts a new run directory from one frame of another run
(``fpm-taichi run ... --branch FRAME --out DIR``): the frame and the run's CSVs are
copied, the frame marked in its ``meta["branch"]``, and the run goes on from it as a
resumed one (the CSV rows after the frame are dropped then).  The scene's physics must
be the frame's; its numerics may differ (the question a branch asks: what would another
choice do from here), and only at that frame: the frames the branch writes carry its
own numerics, and resuming from them is strict again.  With the same numerics the
branch is, on the CPU, bitwise the run it was copied from (tested).
"""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import numpy as np

from ..engine.runtime import current
from ..engine.state import load_padded
from ..io.output import list_frames, read_frame, write_frame
from .scene import InitialParticles, Scene

# the files a run writes into its directory (what --overwrite removes)
RUN_CSVS = ("diagnostics.csv", "series.csv")  # rows per step, kept up to a frame
RUN_FILES = (*RUN_CSVS, "summary.json")
RUN_DIRS = ("frames", "png")
_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")


def checkpoint(stepper) -> tuple[dict, dict]:
    """(arrays, restart metadata) of the stepper's current state (module doc)."""
    n, nw = stepper.n, stepper.n_walls
    arrays = stepper.state.to_numpy()
    side = np.zeros(n, np.int32)
    side[:nw] = stepper.wall_side
    arrays["side"] = side
    arrays["q"] = stepper.pressure_unknown.to_numpy()[:n]
    arrays["volume"] = stepper.diagnostics.volume.to_numpy()[:n]
    # for viewing only (module doc)
    if stepper.features.interface:
        arrays["colour"] = stepper.fields.colour.to_numpy()[:n]
    if stepper.features.surface_tension:
        kappa = stepper.fields.kappa.to_numpy()[:n]
        arrays["kappa"] = kappa if stepper.step_index else np.full(n, np.nan)
    meta = {"capacity": stepper.capacity, "max_speed": stepper.max_speed,
            "initial": stepper.initial}
    if stepper.area_control:
        meta["area_initial"] = stepper.area_control.initial.tolist()
        meta["area_drift"] = stepper.area_control.drift.tolist()
    return arrays, meta


def last_frame(out_dir) -> Path:
    """The run directory's last frame; ValueError if it has none."""
    frames = list_frames(out_dir)
    if not frames:
        raise ValueError(f"--resume: {out_dir} holds no frames (frames/frame_*.npz) to "
                         f"continue from")
    return frames[-1]


def _comparable(description: dict) -> dict:
    """A scene description as JSON reads it back, without t_end, and with the memory
    addresses of functions (initial velocity, displacement, regions) left out of their
    reprs: a function is compared by its name."""
    def strip(value):
        if isinstance(value, str):
            return _ADDRESS.sub("", value)
        if isinstance(value, list):
            return [strip(v) for v in value]
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items()}
        return value

    out = strip(json.loads(json.dumps(description)))
    out.pop("t_end", None)
    return out


def check_scene(scene: Scene, meta: dict, where):
    """ValueError naming what differs if ``scene`` is not the one of the frame's
    ``meta`` (t_end aside), or if the precision differs."""
    if "restart" not in meta:
        raise ValueError(f"--resume: the frames in {where} carry no restart data (they "
                         f"were written before v0.8); rerun from the start")
    ours, theirs = _comparable(scene.describe()), _comparable(meta["scene"])
    if "branch" in meta:  # a branch point (branch_run): its numerics may differ
        ours.pop("numerics", None)
        theirs.pop("numerics", None)
    if ours != theirs:
        keys = sorted(k for k in set(ours) | set(theirs) if ours.get(k) != theirs.get(k))
        detail = "; ".join(f"{k}: {ours.get(k)!r} here, {theirs.get(k)!r} in the run"
                           for k in keys)
        raise ValueError(f"--resume: the scene differs from the one that wrote {where} "
                         f"({detail}); give the same scene parameters as that run")
    info = current()
    if info is not None and meta.get("precision") not in (None, info.precision):
        raise ValueError(f"--resume: the run in {where} was written in "
                         f"{meta['precision']}; this one runs in {info.precision} (pass "
                         f"--precision {meta['precision']})")


def restore(scene: Scene, path):
    """The :class:`~fpm_taichi.flow.projection.Stepper` of the frame at ``path``, ready to
    take the step after it (module doc)."""
    from .projection import Stepper

    frame = read_frame(path)
    meta = frame["meta"]
    check_scene(scene, meta, Path(path).parent.parent)
    restart = meta["restart"]
    particles = InitialParticles(x=frame["x"], v=frame["v"], kind=frame["kind"],
                                 phase=frame["phase"], normal=frame["normal"],
                                 side=frame["side"])
    stepper = Stepper(scene, particles, capacity=restart["capacity"])
    for field, values in ((stepper.state.p, frame["p"]),
                          (stepper.pressure_unknown, frame["q"]),
                          (stepper.diagnostics.volume, frame["volume"])):
        load_padded(field, values)
    stepper.t = frame["t"]
    stepper.step_index = frame["step"]
    stepper.max_speed = restart["max_speed"]
    stepper.initial = restart["initial"]
    if stepper.area_control:
        stepper.area_control.resume(restart["area_initial"], restart["area_drift"])
    return stepper


def truncate_rows(path, step_column: str, last) -> list[dict]:
    """Keep the rows of the CSV at ``path`` whose ``step_column`` is at most ``last``
    (what a resumed run appends to); returns them with numbers as floats."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        names = reader.fieldnames or []
        rows = [r for r in reader if float(r[step_column]) <= last]
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=names)
        writer.writeheader()
        writer.writerows(rows)
    return [{k: _number(v) for k, v in r.items()} for r in rows]


def branch_run(frame_path, out_dir, *, overwrite: bool = False) -> Path:
    """Start the run directory ``out_dir`` from the frame at ``frame_path`` of another
    run (module doc): the frame, marked as a branch point, and the run's CSVs.
    ``out_dir`` follows the rule of :func:`prepare_run_dir`.  Returns the copied
    frame's path."""
    source = Path(frame_path)
    if not source.is_file():
        raise ValueError(f"--branch: {source} is not a frame file (a run's "
                         f"frames/frame_*.npz)")
    frame = read_frame(source)
    if "restart" not in frame["meta"]:
        raise ValueError(f"--branch: {source} carries no restart data (written before "
                         f"v0.8)")
    run = source.parent.parent
    out = Path(out_dir)
    if out.resolve() == run.resolve():
        raise ValueError("--branch: give another --out than the run the frame is from "
                         "(--resume continues that run)")
    prepare_run_dir(out, overwrite=overwrite)
    meta = dict(frame["meta"], branch={"frame": str(source)})
    arrays = {k: v for k, v in frame.items() if k not in ("t", "step", "meta")}
    copied = write_frame(out, frame["step"], frame["t"], arrays, meta)
    for name in RUN_CSVS:
        if (run / name).exists():
            shutil.copyfile(run / name, out / name)
    return copied


def _number(text):
    try:
        return float(text)
    except ValueError:
        return text


def holds_run(out_dir) -> bool:
    out = Path(out_dir)
    return any((out / name).exists() for name in RUN_FILES + RUN_DIRS)


def prepare_run_dir(out_dir, *, overwrite: bool = False, resume: bool = False):
    """The rule for a ``run`` command's directory (module doc): resuming needs a run
    there; otherwise one that holds a run is an error unless ``overwrite``, which
    removes that run's files (only those: frames, png, diagnostics.csv, series.csv,
    summary.json)."""
    out = Path(out_dir)
    if resume and overwrite:
        raise ValueError("--resume continues the run in the directory and --overwrite "
                         "replaces it: give one of them")
    if resume:
        last_frame(out)
        return
    if not holds_run(out):
        return
    if not overwrite:
        raise ValueError(f"{out} already holds a run (frames or diagnostics.csv): pass "
                         f"--overwrite to replace it, or --resume to continue it")
    for name in RUN_DIRS:
        shutil.rmtree(out / name, ignore_errors=True)
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)
