"""The rising bubble's width against its rise velocity, from the frames of runs.

    python benchmarks/bubble_width.py LABEL=DIR [LABEL=DIR ...] [--times 0.9,1.1,1.3,1.5]
        [--json FILE] [--figure FILE]

Each DIR is the output of ``fpm-taichi run rising-bubble ... --frame-every K
--measure-every 1``.  At the frame nearest each time the bubble's width W and height H
are the extents in x and y of its c~ = 1/2 contour (the contour of the circularity,
:mod:`fpm_taichi.studies.bubble_metrics`), and V_c is the area-weighted rise velocity of
its particles.  The figure draws V_c(t) of every run (from its series.csv) with the
benchmark's reference, W(t), and V_c against W at the times given.  Numbers measured
with it: docs/validation.md, "The bubble's width sets the middle of the ascent".
"""

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from fpm_taichi.engine.state import FLUID
from fpm_taichi.io.output import list_frames, read_frame
from fpm_taichi.studies.bubble_metrics import (GRID_PER_DX, colour_on_grid, contour_lines,
                                               volume_average)
from fpm_taichi.studies.bubble_study import reference_series

BUBBLE_PHASE = 1


def frame_extents(frame: dict) -> dict:
    """t, W, H, y_c and V_c of one frame (module doc)."""
    scene = frame["meta"]["scene"]
    dx = float(scene["dx"])
    h = float(scene["h_factor"]) * dx
    alpha = float(scene["numerics"]["alpha"])
    x, fluid = frame["x"], frame["kind"] == FLUID
    bubble = fluid & (frame["phase"] == BUBBLE_PHASE)
    y_c = volume_average(x[:, 1], frame["volume"], bubble)
    v_c = volume_average(frame["v"][:, 1], frame["volume"], bubble)
    near = fluid & (np.abs(x[:, 1] - y_c) < 0.45)
    x0, _, x1, _ = scene["domain"]
    gx, gy, values = colour_on_grid(x[near], frame["colour"][near], h, alpha,
                                    dx / GRID_PER_DX, (x0, y_c - 0.4, x1, y_c + 0.4))
    points = np.concatenate(contour_lines(gx, gy, values))
    return {"t": frame["t"], "width": float(np.ptp(points[:, 0])),
            "height": float(np.ptp(points[:, 1])), "y_c": y_c, "V_c": v_c}


def run_extents(run_dir, times) -> list[dict]:
    """:func:`frame_extents` at the frame nearest each of ``times``."""
    paths = list_frames(run_dir)
    if not paths:
        raise SystemExit(f"{run_dir} holds no frames")
    frame_times = np.array([float(np.load(p)["t"]) for p in paths])
    return [frame_extents(read_frame(paths[int(np.argmin(abs(frame_times - t)))]))
            for t in times]


def read_series(run_dir) -> dict:
    with open(Path(run_dir) / "series.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in ("t", "V_c")}


def figure(runs: dict, extents: dict, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = reference_series()
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(15, 4.2))
    keep = ref["t"] <= 1.6
    a.plot(ref["t"][keep], ref["V_c"][keep], "k-", lw=2, label="reference")
    for label, run_dir in runs.items():
        s = read_series(run_dir)
        line, = a.plot(s["t"], s["V_c"], lw=1, label=label)
        e = extents[label]
        b.plot([r["t"] for r in e], [r["width"] for r in e], "o-", color=line.get_color(),
               ms=3, label=label)
        c.plot([r["width"] for r in e], [r["V_c"] for r in e], "o", color=line.get_color(),
               ms=4, label=label)
    a.set(xlabel="t", ylabel="V_c", xlim=(0.6, 1.55), ylim=(0.2, 0.25),
          title="rise velocity")
    b.set(xlabel="t", ylabel="width of the c~ = 1/2 contour", title="width")
    c.set(xlabel="width", ylabel="V_c", title="V_c against width, at the frames of (b)")
    for ax in (a, b, c):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="LABEL=DIR")
    parser.add_argument("--times", default="0.9,1.1,1.2,1.3,1.4,1.5")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--figure", type=Path)
    args = parser.parse_args()
    runs = dict(item.split("=", 1) for item in args.runs)
    times = [float(t) for t in args.times.split(",")]
    extents = {label: run_extents(d, times) for label, d in runs.items()}
    for label, rows in extents.items():
        print(label)
        for r in rows:
            print(f"  t {r['t']:.3f}  W {r['width']:.4f}  H {r['height']:.4f}  "
                  f"y_c {r['y_c']:.4f}  V_c {r['V_c']:.4f}")
    if args.json:
        args.json.write_text(json.dumps({"runs": runs, "extents": extents}, indent=1))
    if args.figure:
        figure(runs, extents, args.figure)


if __name__ == "__main__":
    main()
