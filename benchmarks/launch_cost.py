"""What one Taichi kernel launch costs on the CPU, parallel against serialized loops.

    python benchmarks/launch_cost.py [--threads K]

A kernel adds 1 to each of n float64 entries, once with Taichi's parallel range-for
and once with the loop serialized (``ti.loop_config(serialize=True)``), and an empty
kernel gives the bare launch; each is timed over 500 calls after a warm-up.  On the
2-core VM of docs/benchmarks.md a parallel loop costs about 0.1 ms more than a serial
one whatever its length (the thread pool's dispatch), which is why the Krylov
iterations of small systems run serially (:mod:`fpm_taichi.engine.krylov`).
"""

import argparse
import time

import taichi as ti


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--sizes", default="100,2500,10000,40000,150000")
    args = parser.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    options = {} if args.threads is None else {"cpu_max_num_threads": args.threads}
    ti.init(arch=ti.cpu, default_fp=ti.f64, **options)
    a = ti.field(float, max(sizes))

    @ti.kernel
    def parallel(n: ti.i32):
        for i in range(n):
            a[i] += 1.0

    @ti.kernel
    def serial(n: ti.i32):
        ti.loop_config(serialize=True)
        for i in range(n):
            a[i] += 1.0

    @ti.kernel
    def empty():
        pass

    def microseconds(call, *arguments, repeats=500):
        call(*arguments)
        ti.sync()
        start = time.perf_counter()
        for _ in range(repeats):
            call(*arguments)
        ti.sync()
        return 1e6 * (time.perf_counter() - start) / repeats

    print(f"empty kernel: {microseconds(empty):.1f} us per launch")
    print("| n | parallel loop (us) | serial loop (us) |")
    print("|---|---|---|")
    for n in sizes:
        print(f"| {n:,} | {microseconds(parallel, n):.1f} | {microseconds(serial, n):.1f} |")


if __name__ == "__main__":
    main()
