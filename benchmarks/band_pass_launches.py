"""What the band average's passes cost to compile and to run, by passes per launch.

    python benchmarks/band_pass_launches.py [--counts 1,2,3,4,6,8,10,12,30] [--threads K]

A pass of the band average (:func:`fpm_taichi.flow.interface.band_average`) is one
parallel loop over the band; a launch of k passes (``interface.band_pass_launch``)
unrolls them at compile time.  On the Rayleigh-Taylor demo's scene (wavelength / 64,
free-slip sides, so the passes add the mirror images at the walls) after one step,
this times the first call of each count k (compilation, into an empty kernel cache,
and one run) and the calls after it, then 30 passes (the curvature's count) split into
launches of k.  docs/benchmarks.md, "The band average's passes in launches of six",
has the numbers and why ``interface.PASSES_PER_LAUNCH`` is 6.
"""

import argparse
import tempfile
import time

import fpm_taichi as fpm

REPEATS = 100


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--counts", default="1,2,3,4,6,8,10,12,30")
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)
    counts = [int(c) for c in args.counts.split(",")]
    with tempfile.TemporaryDirectory() as cache:
        fpm.init("cpu", "f64", threads=args.threads, cache_dir=cache)
        import taichi as ti

        from fpm_taichi.flow import interface
        from fpm_taichi.flow.projection import Stepper
        from fpm_taichi.studies.scenes.rayleigh_taylor import rayleigh_taylor_scene

        stepper = Stepper(rayleigh_taylor_scene(dx=0.2 / 64, t_end=1.0))
        stepper.step()  # its potential's 12 passes: launches of PASSES_PER_LAUNCH
        in_step = {interface.PASSES_PER_LAUNCH, 12 % interface.PASSES_PER_LAUNCH}
        s, f = stepper.state, stepper.fields
        nb = stepper.neighbors.neighborhood(s.x, s.kind)
        weights = stepper._band_weight_fields()

        def launch(k):
            interface.band_pass_launch(nb, stepper._band, f.band_work, f.scratch, weights,
                                       1, 2, stepper.h, stepper.alpha, stepper.period,
                                       *stepper._mirror, k)

        def seconds(calls, k):
            start = time.perf_counter()
            for _ in range(calls):
                launch(k)
            ti.sync()
            return time.perf_counter() - start

        print(f"{s.n} particles, {stepper._band.size[None]} in the band, mirror walls "
              f"{bool(stepper._mirror[1])}")
        print("| passes per launch | first call (compilation) | a call after it | per pass |")
        print("|---|---|---|---|")
        for k in counts:
            first = seconds(1, k)
            compiled = "(compiled by the step)" if k in in_step else f"{first:.2f} s"
            call = seconds(REPEATS, k) / REPEATS
            print(f"| {k} | {compiled} | {1e3 * call:.3f} ms | {1e3 * call / k:.3f} ms |")
        print("\n| 30 passes as | ms |")
        print("|---|---|")
        for k in counts:
            if 30 % k == 0:
                per = sum(seconds(30 // k, k) for _ in range(REPEATS)) / REPEATS
                print(f"| {30 // k} launch{'es' if k < 30 else ''} of {k} | {1e3 * per:.3f} |")


if __name__ == "__main__":
    main()
