"""Where a step's time goes, kernel by kernel: Taichi's kernel profiler over the steps of
``fpm-taichi bench step``'s static drop.

    python benchmarks/kernel_profile.py [--size 48] [--steps 6] [--warmup 3] [--top 25]

The package is the one on the import path, so another version runs with
``PYTHONPATH`` set to a tree of it (``git archive REV fpm_taichi | tar -x -C DIR``).
For each kernel (its name without Taichi's compile counter, so that versions compare)
the table gives its launches per step, its shortest and median launch in ms, and its
floor, the shortest launch times the launches per step; the floors add up to the
step's **kernel floor**.  On a machine whose speed drifts within minutes the shortest
launch is the steadiest number for comparing a kernel between versions, since a busy
machine only ever adds time; the wall time per step is printed too.  The profiler
synchronises after every kernel, so that time is above ``bench step``'s.  Not part of
the package.
"""

import argparse
import re
import statistics
import time
from collections import defaultdict

import taichi as ti


def kernel_records():
    """(name, ms) of every kernel launch since the profiler was last cleared."""
    program = ti.lang.impl.get_runtime().prog
    program.sync_kernel_profiler()
    program.update_kernel_profiler()
    return [(re.sub(r"_c\d+_(\d+)_kernel", r"_\1_kernel", r.name), r.kernel_time)
            for r in program.get_kernel_profiler_records()]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=48, help="particles per radius")
    parser.add_argument("--steps", type=int, default=6, help="profiled steps")
    parser.add_argument("--warmup", type=int, default=3, help="steps before them")
    parser.add_argument("--top", type=int, default=25, help="kernels listed")
    args = parser.parse_args(argv)

    import fpm_taichi as ft
    from fpm_taichi.bench.step_bench import step_scene
    from fpm_taichi.flow.projection import Stepper

    try:
        ft.init("cpu", "f64", kernel_profiler=True)
    except TypeError:  # before v0.31 init had no kernel_profiler: add it to Taichi's
        taichi_init = ti.init
        ti.init = lambda *a, **k: taichi_init(*a, **{**k, "kernel_profiler": True})
        ft.init("cpu", "f64")
    stepper = Stepper(step_scene("laplace", args.size))
    for _ in range(args.warmup):
        stepper.step()
    ti.sync()
    ti.profiler.clear_kernel_profiler_info()
    start = time.perf_counter()
    for _ in range(args.steps):
        stepper.step()
    ti.sync()
    elapsed = time.perf_counter() - start
    launches = defaultdict(list)
    for name, ms in kernel_records():
        launches[name].append(ms)
    floors = {name: min(t) * len(t) / args.steps for name, t in launches.items()}
    print(f"static drop, size {args.size}: {stepper.n} particles, "
          f"{1e3 * elapsed / args.steps:.1f} ms/step under the profiler, kernel floor "
          f"{sum(floors.values()):.1f} ms/step, kernels "
          f"{sum(sum(t) for t in launches.values()) / args.steps:.1f} ms/step")
    print("| kernel | launches per step | shortest ms | median ms | floor ms/step |")
    print("|---|---|---|---|---|")
    for name in sorted(floors, key=floors.get, reverse=True)[:args.top]:
        t = launches[name]
        print(f"| {name} | {len(t) / args.steps:.1f} | {min(t):.3f} | "
              f"{statistics.median(t):.3f} | {floors[name]:.2f} |")


if __name__ == "__main__":
    main()
