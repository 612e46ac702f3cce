"""The rising bubble of Hysing et al. (2009), test case 1, in about a minute.

A bubble (density 100, viscosity 1) of radius 0.25 starts at rest at (0.5, 0.5) in
liquid (density 1000, viscosity 10) in the box [0, 1] x [0, 2], sigma = 24.5, g = 0.98,
no-slip top and bottom, free-slip sides, dx = 1/40 (3,440 particles), to t = 3.
Writes frames and PNGs (``out/rising_bubble_demo/png``), ``series.csv`` (t, y_c, V_c,
circularity, area), ``summary.json`` and ``series.png`` (the curves and the shape at
t = 3 against the benchmark's), and prints each benchmark quantity against the
reference curves.  On the 2-core VM it prints (155 steps in 51-90 s, as the machine
is shared): min circularity 0.8011 at t = 2.985 against 0.9013 at 1.900 (-11.1 %), max
rise velocity 0.2538 at t = 1.553 against 0.2417 at 0.924 (+5.0 %), y_c(3) 1.1047
against 1.0818 (+2.1 %), largest area change 2.81 % (docs/validation.md explains them).

    python demos/rising_bubble_demo.py [--arch cpu|cuda] [--divisions N] [--t-end T]
"""

import argparse
from pathlib import Path

import fpm_taichi as fpm
from fpm_taichi.studies.bubble_study import LABELS, QUANTITIES, figure, run_bubble
from fpm_taichi.io.render import render_run


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="cpu", choices=("cpu", "cuda", "auto"))
    parser.add_argument("--divisions", type=int, default=40,
                        help="particles per unit length, dx = 1/N (default 40)")
    parser.add_argument("--t-end", type=float, default=3.0)
    parser.add_argument("--out", type=Path, default=Path("out/rising_bubble_demo"))
    args = parser.parse_args()
    fpm.init(args.arch, "f64")
    s = run_bubble(1 / args.divisions, args.out, t_end=args.t_end, frame_every=10)
    render_run(args.out, "phase")
    figure([s], args.out / "series.png")
    print(f"{s['steps']} steps to t = {s['t']:.3g} in {s['seconds']:.0f} s "
          f"({s['particles']} particles)")
    for q in QUANTITIES:
        value, ref = s[q], s["reference"][q]
        if q == "area_change":
            print(f"  {LABELS[q]:22s} {100 * value:.2f} % (the reference keeps the area)")
        else:
            print(f"  {LABELS[q]:22s} {value:.4f}  reference {ref:.4f}  "
                  f"({100 * s['errors'][q]:+.1f} %)")
    print(f"images: {args.out / 'png'}; curves: {args.out / 'series.png'}")


if __name__ == "__main__":
    main()
