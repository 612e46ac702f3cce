"""The parallel multigrid cycle with its coarse levels in one serial launch, against every
level's parallel launches: the time of one application and whether the two agree bit for
bit.

    python benchmarks/multigrid_coarse_levels.py [--sizes 96,192] [--rounds 40]

For each size the static drop of ``fpm-taichi bench step --scene laplace`` takes 2 steps;
then its pressure preconditioner (``Stepper.pressure_multigrid``) is applied to one
random vector five times per timing, ``--rounds`` timings in each way, the ways taking
turns: ``parallel`` (every level's four launches, as before v0.32), ``serial from 1``
and ``serial from 2`` (the levels from that one down to the dense solve and back in one
launch on one thread; the default starts at the first level below the finest with
fewer than ``multigrid.SERIAL_LEVEL_BELOW`` rows).  It prints the level sizes, the
default's first serial level, and the shortest and median time per application.  Not
part of the package.
"""

import argparse
import time


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="96,192", help="particles per radius")
    parser.add_argument("--rounds", type=int, default=40, help="timings in each way")
    args = parser.parse_args(argv)

    import numpy as np
    import taichi as ti

    import fpm_taichi as ft
    from fpm_taichi.bench.step_bench import step_scene
    from fpm_taichi.engine.field_pool import allocate
    from fpm_taichi.flow.projection import Stepper

    ft.init("cpu", "f64")
    for size in (int(s) for s in args.sizes.split(",")):
        stepper = Stepper(step_scene("laplace", size))
        for _ in range(2):
            stepper.step()
        mg = stepper.pressure_multigrid
        n, default = mg.size, mg._serial_from
        src, dst = allocate(float, n), allocate(float, n)
        src.from_numpy(np.random.default_rng(1).normal(size=n))
        ways = {"parallel": len(mg._plan), "serial from 1": 1, "serial from 2": 2}
        seconds = {way: [] for way in ways}
        results = {}
        for round_ in range(args.rounds):
            for way, first in ways.items() if round_ % 2 == 0 else reversed(ways.items()):
                mg._serial_from = min(first, len(mg._plan))
                ti.sync()
                began = time.perf_counter()
                for _ in range(5):
                    mg.apply(src, dst, n)
                ti.sync()
                seconds[way].append((time.perf_counter() - began) / 5)
                results[way] = dst.to_numpy().tobytes()
        mg._serial_from = default
        same = len(set(results.values())) == 1
        times = " | ".join(f"{way} {min(t) * 1e3:.3f} / {sorted(t)[len(t) // 2] * 1e3:.3f} ms"
                           for way, t in seconds.items())
        print(f"size {size}, {n} unknowns, levels {mg.level_sizes}, default serial from "
              f"{default}, the same bits {same} | shortest / median: {times}", flush=True)


if __name__ == "__main__":
    main()
