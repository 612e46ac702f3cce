"""Rayleigh-Taylor in a few minutes: heavy fluid falls into light, bubbles, spikes and
roll-up.

Runs the Rayleigh-Taylor preset (wavelength 0.2, density ratio 3, Re 76, sigma = 0,
free-slip sides, 32 x 128 fluid particles at wavelength / 64) from an amplitude of
0.002 wavelengths to t = 1.0 s: the spike passes the lower quarter of the box at about
0.74 s and is a few particle spacings above the bottom at the end (its impact, at
about 1.08 s, is left out: see docs/validation.md).  Writes frames and PNGs (``out/rt_demo/png``), the amplitude plot against
linear theory (``amplitude.png``) and ``summary.json``, and prints the linear growth
rate against the exact viscous theory, the phases' area changes and the neighbour-count
range.

    python demos/rayleigh_taylor_demo.py [--arch cpu|cuda] [--divisions N] [--t-end T]
"""

import argparse
from pathlib import Path

import fpm_taichi as fpm
from fpm_taichi.io.render import render_run
from fpm_taichi.studies.rt_nonlinear import run_long


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="cpu", choices=("cpu", "cuda", "auto"))
    parser.add_argument("--divisions", type=int, default=64,
                        help="particles per wavelength (default 64)")
    parser.add_argument("--t-end", type=float, default=1.0)
    parser.add_argument("--out", type=Path, default=Path("out/rt_demo"))
    args = parser.parse_args()
    fpm.init(args.arch, "f64")
    s = run_long(divisions=args.divisions, t_end=args.t_end, out_dir=args.out)
    render_run(args.out, "phase")
    if s["linear_rate"] is None:
        print(f"{s['steps']} steps in {s['seconds']:.0f} s; no linear growth rate: "
              f"{s['linear_fit_problem']}")
    else:
        print(f"{s['steps']} steps in {s['seconds']:.0f} s; linear growth rate "
              f"{s['linear_rate']:.3f} 1/s against the exact viscous theory "
              f"{s['theory_rate']:.3f} 1/s ({100 * s['linear_rate_error']:+.1f} %)")
    quarter = s["t_spike_lower_quarter"]
    print("spike reached the lower quarter at t = "
          + (f"{quarter:.3f} s" if quarter is not None else "(not reached)")
          + f"; area change light {100 * s['area_change_light']:.2f} %, heavy "
          f"{100 * s['area_change_heavy']:.2f} %; neighbours {s['min_neighbours']}.."
          f"{s['max_neighbours']}")
    print(f"images: {args.out / 'png'}; amplitude plot: {args.out / 'amplitude.png'}")


if __name__ == "__main__":
    main()
