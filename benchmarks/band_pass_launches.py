"""What the band average's passes cost to compile and to run, by passes per launch,
and on one thread against in parallel, by the band's size.

    python benchmarks/band_pass_launches.py [--counts 1,2,3,4,6,8,10,12,30] [--threads K]
    python benchmarks/band_pass_launches.py --serial-sizes 12,24,48,96 [--threads K]

A pass of the band average (:func:`fpm_taichi.flow.interface.band_average`) is one
parallel loop over the band; a launch of k passes (``interface.band_pass_launch``)
unrolls them at compile time.  On the Rayleigh-Taylor demo's scene (wavelength / 64,
free-slip sides, so the passes add the mirror images at the walls) after one step,
this times the first call of each count k (compilation, into an empty kernel cache,
and one run) and the calls after it, then 30 passes (the curvature's count) split into
launches of k.  docs/benchmarks.md, "The band average's passes in launches of six",
has the numbers and why ``interface.PASSES_PER_LAUNCH`` is 6.

With ``--serial-sizes`` it steps the static drop of ``fpm-taichi bench step --scene
laplace`` at each size (particles per radius) three times and then times launches of
``PASSES_PER_LAUNCH`` passes over its band, in parallel (``interface.band_pass_launch``)
and on one thread (``interface.band_passes_serial``), alternately (two rounds each):
the numbers behind ``interface.SERIAL_BAND_BELOW_CPU``
(docs/benchmarks.md, "The band passes and the solves' starts on one thread").
"""

import argparse
import tempfile
import time

import taichi as ti

import fpm_taichi as fpm

REPEATS = 100


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--counts", default="1,2,3,4,6,8,10,12,30")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--serial-sizes", default=None,
                        help="time serial against parallel passes at these drop sizes")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as cache:
        fpm.init("cpu", "f64", threads=args.threads, cache_dir=cache)
        if args.serial_sizes:
            serial_against_parallel([int(z) for z in args.serial_sizes.split(",")])
        else:
            launches_of([int(c) for c in args.counts.split(",")])


def pass_launcher(stepper, along_normal: int):
    """launch(count, serial=False): ``count`` band passes over the stepper's band in
    one launch, between its two work fields (``along_normal`` the weight's kind, as in
    ``interface.band_weights``)."""
    from fpm_taichi.flow import interface

    s, f = stepper.state, stepper.fields
    nb = stepper.neighbors.neighborhood(s.x, s.kind)
    weights = stepper._band_weight_fields()

    def launch(count, serial=False):
        kernel = interface.band_passes_serial if serial else interface.band_pass_launch
        kernel(nb, stepper._band, f.band_work, f.scratch, weights, 1, along_normal,
               stepper.h, stepper.alpha, stepper.period, *stepper._mirror, count)

    return launch


def seconds(launch, calls, *args):
    """Wall time of ``calls`` launches ``launch(*args)``, the device synchronised."""
    start = time.perf_counter()
    for _ in range(calls):
        launch(*args)
    ti.sync()
    return time.perf_counter() - start


def serial_against_parallel(sizes):
    """ms per pass of launches of PASSES_PER_LAUNCH passes, parallel and serial."""
    from fpm_taichi.bench.step_bench import step_scene
    from fpm_taichi.engine import runtime
    from fpm_taichi.flow import interface
    from fpm_taichi.flow.projection import FIELD_TREES, Stepper

    k = interface.PASSES_PER_LAUNCH
    print("| size | particles | band members | ms per pass, parallel | ms per pass, one thread |")
    print("|---|---|---|---|---|")
    for size in sizes:
        runtime.make_room(FIELD_TREES)
        stepper = Stepper(step_scene("laplace", size))
        for _ in range(3):
            stepper.step()
        launch = pass_launcher(stepper, 0)
        per_pass = {False: [], True: []}
        for serial in (False, True) * 2:
            seconds(launch, 1, k, serial)  # compiled
            per_pass[serial].append(1e3 * seconds(launch, REPEATS, k, serial) / REPEATS / k)
        cells = [", ".join(f"{t:.3f}" for t in per_pass[key]) for key in (False, True)]
        print(f"| {size} | {stepper.n:,} | {stepper._band.size[None]:,} | {cells[0]} | "
              f"{cells[1]} |")


def launches_of(counts):
    """The first table of the module doc: compilation and run time by passes per launch."""
    from fpm_taichi.flow import interface
    from fpm_taichi.flow.projection import Stepper
    from fpm_taichi.studies.scenes.rayleigh_taylor import rayleigh_taylor_scene

    stepper = Stepper(rayleigh_taylor_scene(dx=0.2 / 64, t_end=1.0))
    stepper.step()  # its potential's 12 passes: launches of PASSES_PER_LAUNCH
    in_step = {interface.PASSES_PER_LAUNCH, 12 % interface.PASSES_PER_LAUNCH}
    launch = pass_launcher(stepper, 2)
    print(f"{stepper.n} particles, {stepper._band.size[None]} in the band, mirror walls "
          f"{bool(stepper._mirror[1])}")
    print("| passes per launch | first call (compilation) | a call after it | per pass |")
    print("|---|---|---|---|")
    for k in counts:
        first = seconds(launch, 1, k)
        compiled = "(compiled by the step)" if k in in_step else f"{first:.2f} s"
        call = seconds(launch, REPEATS, k) / REPEATS
        print(f"| {k} | {compiled} | {1e3 * call:.3f} ms | {1e3 * call / k:.3f} ms |")
    print("\n| 30 passes as | ms |")
    print("|---|---|")
    for k in counts:
        if 30 % k == 0:
            per = sum(seconds(launch, 30 // k, k) for _ in range(REPEATS)) / REPEATS
            print(f"| {30 // k} launch{'es' if k < 30 else ''} of {k} | {1e3 * per:.3f} |")


if __name__ == "__main__":
    main()
