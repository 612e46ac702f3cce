"""What a run writes: frames (``.npz``) and the per-step ``diagnostics.csv``.

A frame holds the particles at one instant: ``x`` (n, 2), ``v`` (n, 2), ``p`` (n,),
``phase`` (n,; -1 on walls), ``kind`` (n,), the time ``t``, the ``step``, and ``meta``,
a JSON string with the scene's parameters, the package version, arch and precision.
The frames of a run are also its checkpoints: they hold ``normal``, ``side``, ``q`` and
``volume`` too, and ``meta["restart"]`` (:mod:`fpm_taichi.flow.restart`).
Frames are written as ``frames/frame_000123.npz`` (the number is the step).
The CSV is flushed after every row, so a run that stops keeps what it measured.
Its area and centroid columns are filled every :data:`MEASURE_EVERY` steps by default
(and at frames), NaN in between (:func:`fpm_taichi.flow.simulation.run_scene`).
"""

import csv
import json
from pathlib import Path

import numpy as np

MEASURE_EVERY = 10  # default steps between full measurements (areas, centroids)


def frame_path(out_dir, step: int) -> Path:
    return Path(out_dir) / "frames" / f"frame_{step:06d}.npz"


def write_frame(out_dir, step: int, t: float, particles: dict, meta: dict) -> Path:
    """Write one frame; ``particles`` holds at least the arrays x, v, p, phase, kind
    (module doc), and every array in it is written."""
    missing = [k for k in ("x", "v", "p", "phase", "kind") if k not in particles]
    if missing:
        raise ValueError(f"a frame needs the arrays {', '.join(missing)}")
    path = frame_path(out_dir, step)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, t=np.float64(t), step=np.int64(step),
                        meta=np.array(json.dumps(meta)), **particles)
    return path


def read_frame(path) -> dict:
    """A frame as a dict of arrays, with ``meta`` parsed and ``t``, ``step`` as numbers."""
    with np.load(path) as data:
        out = {k: data[k] for k in data.files}
    out["t"] = float(out["t"])
    out["step"] = int(out["step"])
    out["meta"] = json.loads(str(out["meta"]))
    return out


def list_frames(out_dir) -> list[Path]:
    """The frames of a run directory, in step order."""
    return sorted((Path(out_dir) / "frames").glob("frame_*.npz"))


class DiagnosticsWriter:
    """Write rows (dicts with the same keys) to a CSV file, flushing each one; with
    ``append``, after the rows already there (a resumed run; same columns)."""

    def __init__(self, path, append: bool = False):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._header = not (append and self.path.exists() and self.path.stat().st_size)
        self._fh = open(self.path, "a" if append else "w", newline="")
        self._writer = None

    def write(self, row: dict):
        if self._writer is None:
            self._writer = csv.DictWriter(self._fh, fieldnames=list(row))
            if self._header:
                self._writer.writeheader()
        self._writer.writerow({k: _cell(v) for k, v in row.items()})
        self._fh.flush()

    def close(self):
        self._fh.close()


def _cell(value):
    if isinstance(value, float):
        return f"{value:.9g}"
    return value


def read_diagnostics(path) -> dict[str, np.ndarray]:
    """The columns of a ``diagnostics.csv`` (numbers as floats, others as strings)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    out = {}
    for key in rows[0]:
        values = [r[key] for r in rows]
        try:
            out[key] = np.array([float(v) for v in values])
        except ValueError:
            out[key] = np.array(values)
    return out
