"""ParaView output: a run's frames as VTK point data and a time series.

:func:`write_vtk` turns every frame of a run directory (``DIR/frames/frame_*.npz``) into
``DIR/vtk/frame_<step>.vtu``, an unstructured grid of one vertex cell per particle,
written by meshio, and ``DIR/vtk/run.pvd``, the collection that ParaView opens as one
time series (each entry a frame's file and its time t).  Point data per particle:

    velocity   (v_x, v_y, 0)
    pressure   p (the reported pressure, hydrostatic part included)
    phase      phase index (-1 on wall particles)
    kind       0 fluid, 1 wall
    area       the particle's Voronoi area (diagnostics; 0 where not measured)
    colour     c~, the smoothed phase indicator (two-phase scenes)
    curvature  kappa after the band average (scenes with surface tension; NaN in the
               frame at t = 0, before the first step computes it)

Open ``DIR/vtk/run.pvd`` in ParaView and show it as "Points" (or "Point Gaussian").
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from .output import list_frames, read_frame

VTK_DIR = "vtk"
SERIES_FILE = "run.pvd"
# frame array -> point-data name, for the scalar fields written when the frame has them
SCALARS = {"p": "pressure", "phase": "phase", "kind": "kind", "volume": "area",
           "colour": "colour", "kappa": "curvature"}


def frame_mesh(frame: dict):
    """The meshio mesh of one frame (:func:`fpm_taichi.io.output.read_frame`)."""
    import meshio

    x = np.asarray(frame["x"], dtype=np.float64)
    n = len(x)
    planar = np.zeros((n, 3))
    planar[:, :2] = x
    velocity = np.zeros((n, 3))
    velocity[:, :2] = frame["v"]
    data = {"velocity": velocity}
    for key, name in SCALARS.items():
        if key in frame:
            values = np.asarray(frame[key])
            data[name] = values.astype(np.int32 if values.dtype.kind in "iu"
                                       else np.float64)
    return meshio.Mesh(planar, [("vertex", np.arange(n, dtype=np.int64)[:, None])],
                       point_data=data)


def write_vtk(run_dir) -> list[Path]:
    """Write the VTK files of every frame of ``run_dir`` and the .pvd series (module
    doc); returns their paths, the series last.  ValueError when it holds no frames."""
    run_dir = Path(run_dir)
    frames = list_frames(run_dir)
    if not frames:
        raise ValueError(f"{run_dir} holds no frames (frames/frame_*.npz) to export")
    out = run_dir / VTK_DIR
    out.mkdir(parents=True, exist_ok=True)
    root = ElementTree.Element("VTKFile", type="Collection", version="0.1")
    collection = ElementTree.SubElement(root, "Collection")
    paths = []
    for path in frames:
        frame = read_frame(path)
        target = out / f"{path.stem}.vtu"
        frame_mesh(frame).write(target)
        ElementTree.SubElement(collection, "DataSet", timestep=repr(frame["t"]),
                               group="", part="0", file=target.name)
        paths.append(target)
    series = out / SERIES_FILE
    ElementTree.ElementTree(root).write(series, xml_declaration=True, encoding="utf-8")
    return paths + [series]


def read_series(path) -> list[tuple[float, Path]]:
    """(t, file) of every entry of a .pvd series, in its order."""
    path = Path(path)
    root = ElementTree.parse(path).getroot()
    return [(float(d.get("timestep")), path.parent / d.get("file"))
            for d in root.iter("DataSet")]
