"""What the particles' order in memory costs a step, and how a run disorders it.

    python benchmarks/particle_order.py --size 48 [--steps 6] [--threads K]
    python benchmarks/particle_order.py --locality RUN_DIR --dx 0.0125

The first form steps the static drop of ``fpm-taichi bench step --scene laplace`` at
``--size`` particles per radius three times, each in a child process of its own (its
own kernel cache), one order after the other: the fluid particles as seeded (the
lattice, row by row), shuffled at random, and shuffled then sorted once into the cell
list's order after the 2 warm-up steps (``Stepper._sort_particles``); never sorted
otherwise (``sort_every = 0``).  It prints ms per step over ``--steps`` timed steps,
the pressure iterations and the sort's own time (a second sort, after the first has
compiled its copies).  Run it twice or more: the machine's
noise is as large as the smaller differences.

The second form reads the first and the last frame of a rising-bubble run (``fpm-taichi
run rising-bubble --dx DX --out RUN_DIR``) and prints, over every fluid particle's
neighbours j, the median and 90th percentile of the index distance |i - j| and the
share of pairs more than 2,000 apart, for the first frame, the last, and the last after
one sort.  docs/benchmarks.md, "Particles in cell order", has both tables.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ORDERS = ("seeded", "shuffled", "sorted")
FAR = 2000  # index distance counted as far in memory


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=48)
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--locality", type=Path, default=None, metavar="RUN_DIR")
    parser.add_argument("--dx", type=float, default=1 / 80)
    parser.add_argument("--child", choices=ORDERS, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.locality:
        locality_of_run(args.locality, args.dx, args.threads)
    elif args.child:
        print(json.dumps(time_order(args.size, args.child, args.steps, args.threads)))
    else:
        for order in ORDERS:
            command = [sys.executable, __file__, "--child", order, "--size",
                       str(args.size), "--steps", str(args.steps)]
            if args.threads:
                command += ["--threads", str(args.threads)]
            out = subprocess.run(command, check=True, capture_output=True, text=True)
            print(out.stdout.strip().splitlines()[-1], flush=True)


def _init(threads, cache):
    import fpm_taichi as fpm

    fpm.init("cpu", "f64", threads=threads, cache_dir=cache)


def time_order(size: int, order: str, steps: int, threads) -> dict:
    """ms per step of the drop with its fluid particles in ``order`` (module doc)."""
    import dataclasses

    with tempfile.TemporaryDirectory() as cache:
        _init(threads, cache)
        from fpm_taichi.bench.step_bench import step_scene
        from fpm_taichi.flow.projection import Stepper

        scene = step_scene("laplace", size)
        scene = dataclasses.replace(scene, numerics=dataclasses.replace(
            scene.numerics, sort_every=0))
        start = scene.initial_particles()
        index = np.arange(start.n)
        if order != "seeded":
            fluid = start.n - start.n_walls
            index[start.n_walls:] = start.n_walls + np.random.default_rng(1).permutation(fluid)
        start = start.reordered(index)
        stepper = Stepper(scene, particles=start)
        for _ in range(2):
            stepper.step()
        sort_ms = None
        if order == "sorted":
            for _ in range(2):  # the second sort's time, its copies compiled by the first
                begin = time.perf_counter()
                stepper._sort_particles()
                stepper.neighbors.build(stepper.state.x, stepper.n)
                sort_ms = 1e3 * (time.perf_counter() - begin)
        iterations = []
        begin = time.perf_counter()
        for _ in range(steps):
            iterations.append(stepper.step().solves["pressure"].iterations)
        seconds = (time.perf_counter() - begin) / steps
        return {"size": size, "particles": stepper.n, "order": order,
                "ms_per_step": round(1e3 * seconds, 1), "pressure_iterations": iterations,
                "sort_ms": sort_ms and round(sort_ms, 1)}


def locality(stepper) -> dict:
    """The index distances of every fluid particle's neighbours (module doc)."""
    stepper.neighbors.build(stepper.state.x, stepper.n)
    lists = stepper.neighbors.to_lists()
    distance = np.concatenate([np.abs(nbrs - i) for i, nbrs in enumerate(lists)
                               if i >= stepper.n_walls])
    return {"median": int(np.median(distance)), "p90": int(np.percentile(distance, 90)),
            "far": round(float((distance > FAR).mean()), 4)}


def locality_of_run(run_dir: Path, dx: float, threads):
    with tempfile.TemporaryDirectory() as cache:
        _init(threads, cache)
        from fpm_taichi.flow.restart import restore
        from fpm_taichi.io.output import list_frames
        from fpm_taichi.studies.scenes.rising_bubble import rising_bubble_scene

        scene = rising_bubble_scene(dx=dx)
        frames = list_frames(run_dir)
        for name, frame in (("first frame", frames[0]), ("last frame", frames[-1])):
            stepper = restore(scene, frame)
            print(json.dumps({"cloud": name, "t": stepper.t, "particles": stepper.n,
                              **locality(stepper)}), flush=True)
        stepper._sort_particles()
        print(json.dumps({"cloud": "last frame, sorted once", **locality(stepper)}))


if __name__ == "__main__":
    main()
