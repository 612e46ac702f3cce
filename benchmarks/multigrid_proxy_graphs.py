"""The multigrid preconditioner's proxy graphs on the rising bubble's pressure systems.

    python benchmarks/multigrid_proxy_graphs.py [--dx 0.0125] [--times 0.05,0.5,1,1.5,2,3]

The rising bubble (Hysing et al. case 1) is stepped with the Jacobi preconditioner (the
validated run); at each of ``--times`` the pressure system of the step just taken is
solved again from zero to ``Numerics.rtol`` by the package's BiCGSTAB

* with Jacobi;
* with the package's multigrid cycle built on three proxies
  (:func:`fpm_taichi.engine.multigrid.proxy_laplacian`), each built afresh for this
  system: "ring", every particle joined to the particles closer than 1.5 dx, no density
  weight (the package's graph up to v0.25); "sectors", a fluid particle joined to its
  nearest in each of 8 sectors, a wall particle to its ring; "sectors + 1/rho", the
  same with the density weights 2 / (rho_i + rho_j) (the package's since v0.26).

Each multigrid row is built and solved twice (the second time with its kernels
compiled) and prints iterations, set-up and solve time; the run's own solution is
restored after, so the stepping is the validated run's.  docs/benchmarks.md has the
measured table.
"""

import argparse
import dataclasses
import time


def _solve(stepper, preconditioner=None):
    """SolveInfo of the stepper's pressure system from a zero start."""
    es, rtol = stepper.pressure, stepper.scene.numerics.rtol
    es.psi.fill(0.0)
    if preconditioner is None:
        return es.solve(rtol=rtol)
    from fpm_taichi.flow.projection import MULTIGRID_CHECK_EVERY

    return es.solve(rtol=rtol, preconditioner=preconditioner,
                    check_every=MULTIGRID_CHECK_EVERY)


def _graph_row(stepper, walls_first: int, weighted: bool):
    """(iterations, set-up s, solve s) of the multigrid cycle on one proxy."""
    mg = stepper.new_pressure_multigrid(walls_first)
    for _ in range(2):
        mg.invalidate()
        start = time.perf_counter()
        mg.prepare(stepper.pressure.matrix(), stepper.state.x,
                   stepper.fields.rho if weighted else None)
        setup = time.perf_counter() - start
        info = _solve(stepper, mg)
    if not info.converged:
        raise SystemExit(f"the multigrid solve did not converge: {info}")
    return info.iterations, setup, info.seconds


def main(argv=None):
    import fpm_taichi as ft
    from fpm_taichi.bench.kernel_bench import machine_info
    from fpm_taichi.flow.projection import Stepper
    from fpm_taichi.studies.scenes.rising_bubble import rising_bubble_scene

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dx", type=float, default=1 / 80)
    parser.add_argument("--times", default="0.05,0.5,1,1.5,2,3")
    args = parser.parse_args(argv)
    ft.init("cpu", "f64")
    m = machine_info()
    print(f"{m['cpu_model']}, {m['usable_cores']} cores; rising bubble, dx = {args.dx:g}")
    scene = rising_bubble_scene(dx=args.dx)
    scene = dataclasses.replace(scene, numerics=dataclasses.replace(
        scene.numerics, pressure_preconditioner="jacobi"))
    stepper = Stepper(scene)
    print("| t | particles | Jacobi | ring | sectors | sectors + 1/rho |")
    print("|---|---|---|---|---|---|")
    for t_at in (float(t) for t in args.times.split(",")):
        while stepper.t < t_at:
            stepper.step()
        saved = stepper.pressure.psi.to_numpy()
        jacobi = _solve(stepper)
        cells = [f"{jacobi.iterations} ({1e3 * jacobi.seconds:.0f} ms)"]
        for walls_first, weighted in ((stepper.capacity, False),
                                      (stepper.n_walls, False), (stepper.n_walls, True)):
            its, setup, seconds = _graph_row(stepper, walls_first, weighted)
            cells.append(f"{its} ({1e3 * setup:.0f} + {1e3 * seconds:.0f} ms)")
        stepper.pressure.psi.from_numpy(saved)
        print(f"| {stepper.t:.3f} | {stepper.n:,} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
