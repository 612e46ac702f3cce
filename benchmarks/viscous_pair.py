"""The viscous step's two solves run in the same launches, one after the other, and (below
the serial size) a thread each: their times on the same systems, in one process.

    python benchmarks/viscous_pair.py [--sizes 48,96,192] [--rounds 12]

For each size, the static drop of ``fpm-taichi bench step --scene laplace`` takes 2
steps; then both viscous systems of the last step are solved again from the same start
(the velocity after the step) with :func:`~fpm_taichi.engine.krylov.solve_together`,
``--rounds`` times in each way, the ways taking turns to go first:

* ``paired``: the parallel iterations, two solves to each launch, the repeated rows read
  once (the default from 40,000 unknowns);
* ``one_by_one``: the parallel iterations, one solve after the other (v0.31's way);
* ``serial_pair``: below ``krylov.SERIAL_BELOW_CPU`` unknowns only, the serial blocks a
  thread each (the default there).

It prints the iterations, whether the paired and one-by-one solutions are the same bit
for bit, and the shortest and median time of each way.  On a machine whose speed
drifts within minutes the ratio of the medians measured in one run is the number to
compare.  Not part of the package.
"""

import argparse
import time


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="48,96,192", help="particles per radius")
    parser.add_argument("--rounds", type=int, default=12, help="solves in each way")
    args = parser.parse_args(argv)

    import taichi as ti

    import fpm_taichi as ft
    from fpm_taichi.bench.step_bench import step_scene
    from fpm_taichi.engine import krylov
    from fpm_taichi.flow.projection import Stepper

    ft.init("cpu", "f64")
    pairs_launches = krylov._shares_launches
    for size in (int(s) for s in args.sizes.split(",")):
        stepper = Stepper(step_scene("laplace", size))
        for _ in range(2):
            stepper.step()
        solvers, n = stepper.viscous, stepper.n
        velocity = stepper.state.v.to_numpy()[:n]
        starts = []
        for component, solver in enumerate(solvers):
            start = solver.psi.to_numpy()
            start[:n] = velocity[:, component]
            starts.append(start)
        ways = ["paired", "one_by_one"] + (["serial_pair"]
                                           if n < krylov.SERIAL_BELOW_CPU else [])
        seconds = {way: [] for way in ways}
        results = {}
        for round_ in range(args.rounds):
            for way in ways if round_ % 2 == 0 else ways[::-1]:
                krylov._shares_launches = pairs_launches if way == "paired" \
                    else (lambda first, second: False)
                krylov.set_serial_below(None if way == "serial_pair" else 0)
                for solver, start in zip(solvers, starts):
                    solver.psi.from_numpy(start)
                ti.sync()
                began = time.perf_counter()
                infos = krylov.solve_together(
                    solver.steps(rtol=stepper.scene.numerics.rtol) for solver in solvers)
                ti.sync()
                seconds[way].append(time.perf_counter() - began)
                results[way] = ([info.iterations for info in infos],
                                [solver.psi.to_numpy()[:n].tobytes() for solver in solvers])
        krylov._shares_launches = pairs_launches
        krylov.set_serial_below(None)
        median = {way: sorted(t)[len(t) // 2] * 1e3 for way, t in seconds.items()}
        times = " | ".join(f"{way} {min(t) * 1e3:.1f} / {median[way]:.1f} ms"
                           for way, t in seconds.items())
        print(f"size {size}, {n} unknowns, iterations {results['paired'][0]}, same bits "
              f"{results['paired'] == results['one_by_one']} | shortest / median: {times} "
              f"| one by one / paired (medians) {median['one_by_one'] / median['paired']:.2f}x",
              flush=True)


if __name__ == "__main__":
    main()
