"""Laplace's law in a minute: a static drop relaxes to equilibrium.

Runs a drop of radius 0.25 (12 particle spacings per radius, sigma = 1, equal densities)
for 300 steps on the CPU, writes frames and PNG images to ``out/laplace_demo/png`` and
prints the computed pressure jump next to Laplace's sigma / R.

    python demos/laplace_demo.py [--arch cpu|cuda] [--steps N] [--out DIR]
"""

import argparse
from pathlib import Path

import fpm_taichi as fpm
from fpm_taichi.studies.laplace_study import run_laplace
from fpm_taichi.io.render import render_run


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="cpu", choices=("cpu", "cuda", "auto"))
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path("out/laplace_demo"))
    args = parser.parse_args()
    fpm.init(args.arch, "f64")
    summary = run_laplace(radius=0.25, sigma=1.0, density_ratio=1.0, dx=0.25 / 12,
                          out_dir=args.out, max_steps=args.steps, frame_every=25)
    for color in ("phase", "pressure"):
        render_run(args.out, color)
    print(f"pressure jump {summary['jump']:.4f}, Laplace's law sigma/R = "
          f"{summary['exact']:.4f}: error {100 * summary['relative_error']:+.2f} %")
    print(f"spurious currents: max|u| = {summary['max_speed']:.2e}, capillary number "
          f"{summary['capillary_number']:.1e}; drop area changed by "
          f"{100 * summary['area_change']:.2f} %")
    print(f"images: {args.out / 'png'}  (phase_*.png, pressure_*.png)")


if __name__ == "__main__":
    main()
