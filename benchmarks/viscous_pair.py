"""The viscous step's two solves side by side, each way solve_together can run them, on the
same systems, in one process.

    python benchmarks/viscous_pair.py [--sizes 48,96,192] [--rounds 12]

For each size, the static drop of ``fpm-taichi bench step --scene laplace`` takes 2
steps; then both viscous systems of the last step are solved again from the same start
(the velocity after the step) with :func:`~fpm_taichi.engine.krylov.solve_together`,
``--rounds`` times in each way, the ways taking turns to go first.  The parallel
iterations (``serial_below`` 0, the CPU's way from 40,000 unknowns):

* ``thread_each``: blocks of ten iterations as serial blocks that run every iteration,
  a thread each (the default on the CPU below ``krylov.SERIAL_PAIR_BELOW``; here at
  every size);
* ``launches``: two solves to each parallel launch, the repeated rows read once (the
  default on a GPU, on one CPU thread, and from ``SERIAL_PAIR_BELOW``);
* ``one_by_one``: one solve after the other (v0.31's way);

and ``serial``: the serial iterations, whose blocks stop at the iteration that
converged (the CPU's way below 40,000 unknowns), a thread each.

It prints the iterations, whether the three parallel ways give the same solutions bit
for bit, and the shortest and median time of each way.  On a machine whose speed drifts
within minutes the ratio of the medians measured in one run is the number to compare.
Not part of the package.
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
    pairs_launches, thread_each_below = krylov._shares_launches, krylov.SERIAL_PAIR_BELOW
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
        ways = ["thread_each", "launches", "one_by_one", "serial"]
        seconds = {way: [] for way in ways}
        results = {}
        for round_ in range(args.rounds):
            for way in ways if round_ % 2 == 0 else ways[::-1]:
                krylov._shares_launches = (lambda first, second: False) \
                    if way == "one_by_one" else pairs_launches
                krylov.SERIAL_PAIR_BELOW = n + 1 if way == "thread_each" else 0
                krylov.set_serial_below(n + 1 if way == "serial" else 0)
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
        krylov.SERIAL_PAIR_BELOW = thread_each_below
        krylov.set_serial_below(None)
        median = {way: sorted(t)[len(t) // 2] * 1e3 for way, t in seconds.items()}
        times = " | ".join(f"{way} {min(t) * 1e3:.1f} / {median[way]:.1f} ms"
                           for way, t in seconds.items())
        same = results["thread_each"][1] == results["launches"][1] == results["one_by_one"][1]
        print(f"size {size}, {n} unknowns, iterations {results['launches'][0]} (serial "
              f"{results['serial'][0]}), parallel ways the same bits {same} | shortest / "
              f"median: {times} | one by one / thread each, / launches (medians) "
              f"{median['one_by_one'] / median['thread_each']:.2f}x, "
              f"{median['one_by_one'] / median['launches']:.2f}x", flush=True)


if __name__ == "__main__":
    main()
