"""What binning the particles into cells costs, in parallel and on one thread.

    python benchmarks/cell_binning.py [--sizes 12,24,48,96] [--threads K]

For each size (particles per radius of the static drop of ``fpm-taichi bench step
--scene laplace``) the drop is stepped once, then ``CellGrid.bin`` (the cell of each
particle, the cells' counts and their prefix sum, each cell's members sorted by
index: :mod:`fpm_taichi.engine.neighbors`) is timed 50 times in parallel and 50 times
on one thread, alternately, two rounds each.  docs/benchmarks.md, "The band passes and
the solves' starts on one thread", has the numbers behind
``neighbors.SERIAL_CELLS_BELOW_CPU``.
"""

import argparse
import tempfile
import time

import fpm_taichi as fpm

REPEATS = 50


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="12,24,48,96")
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as cache:
        fpm.init("cpu", "f64", threads=args.threads, cache_dir=cache)
        import taichi as ti

        from fpm_taichi.bench.step_bench import step_scene
        from fpm_taichi.engine import runtime
        from fpm_taichi.flow.projection import FIELD_TREES, Stepper

        print("| size | particles | ms per binning, parallel | ms per binning, one thread |")
        print("|---|---|---|---|")
        for size in (int(z) for z in args.sizes.split(",")):
            runtime.make_room(FIELD_TREES)
            stepper = Stepper(step_scene("laplace", size))
            stepper.step()
            grid, x, n = stepper.neighbors, stepper.state.x, stepper.n
            ms = {False: [], True: []}
            for serial in (False, True) * 2:
                grid.bin(x, n, serial)  # compiled
                ti.sync()
                start = time.perf_counter()
                for _ in range(REPEATS):
                    grid.bin(x, n, serial)
                ti.sync()
                ms[serial].append(1e3 * (time.perf_counter() - start) / REPEATS)
            cells = [", ".join(f"{t:.3f}" for t in ms[key]) for key in (False, True)]
            print(f"| {size} | {n:,} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
