"""Algebraic multigrid against the package's Jacobi BiCGSTAB on the same pressure systems.

    python benchmarks/amg_preconditioner.py [--sizes 48,96] [--density-ratio 10]

For each size (particles per radius of the static drop of ``fpm-taichi bench step
--scene laplace``) the scene is stepped three times; the pressure system of the third
step, (I - beta) psi = c with its rank-one null-space term, is copied to SciPy
(``EllipticSolver.matrix().to_scipy()``) and solved to the same relative residual
(``Numerics.rtol``) by

* the package: Jacobi-preconditioned BiCGSTAB, as the step ran it (iterations, time);
* PyAMG smoothed aggregation built on the FPM matrix itself (``symmetry=
  "nonsymmetric"``), as the preconditioner of SciPy's restarted GMRES;
* PyAMG smoothed aggregation built on a symmetric proxy: the graph Laplacian
  L = D - W of near pairs, w_ij = exp(-alpha r^2 / h^2) / r^2 (times
  2 / (rho_i + rho_j) in the package's proxy) symmetrised, D its degrees (times
  1 + 1e-6, so that L is definite) (:func:`fpm_taichi.engine.multigrid.proxy_laplacian`).
  Since the FPM rows have unit diagonal and rows that sum to zero, I - beta ~ D^-1 L,
  and the preconditioner is M^-1 r = L^-1 (D r), one V-cycle for L^-1.  Three graphs:
  every pair of the stencil (r < h); the nearest ring (r < 1.5 dx) for every particle,
  the package's graph up to v0.25; the package's graph since v0.26 (a fluid particle's
  nearest in each of 8 sectors, a wall particle's ring) with the density weights;
* the package's own multigrid preconditioner (its proxy, its V-cycle on the device)
  inside its BiCGSTAB, from a zero start like the others.

It prints setup time, time per V-cycle, iterations and solve time for each, with the
machine; docs/benchmarks.md has the measured table.
"""

import argparse
import dataclasses
import time

import numpy as np


def _package_system(size, density_ratio):
    from fpm_taichi.flow.projection import Stepper
    from fpm_taichi.studies.scenes.laplace import laplace_scene

    scene = laplace_scene(radius=0.25, sigma=1.0, density_ratio=density_ratio,
                          viscosity=0.1, dx=0.25 / size)
    scene = dataclasses.replace(scene, numerics=dataclasses.replace(
        scene.numerics, pressure_preconditioner="jacobi"))
    st = Stepper(scene)
    if st.pressure is None:
        raise SystemExit("this comparison is for the FPM pressure form (density ratio < 100)")
    for _ in range(3):
        report = st.step()
    es, n = st.pressure, st.n
    matrix = es.matrix()
    A, _ = matrix.to_scipy()
    return {"A": A.tocsr(), "b": es.rhs.to_numpy()[:n], "shift": matrix.shift,
            "x": st.state.x.to_numpy()[:n], "h": scene.h, "dx": scene.dx,
            "alpha": scene.numerics.alpha, "rtol": scene.numerics.rtol,
            "ours": report.solves["pressure"], "stepper": st}


def _gmres(system, preconditioner):
    import scipy.sparse.linalg as spla

    A, b, shift = system["A"], system["b"], system["shift"]
    n = A.shape[0]
    ones = np.ones(n)
    op = spla.LinearOperator((n, n), matvec=lambda v: A @ v + shift * v.sum() * ones)
    calls = [0]

    def count(_):
        calls[0] += 1

    start = time.perf_counter()
    x, _ = spla.gmres(op, b, x0=np.zeros(n), rtol=system["rtol"], M=preconditioner,
                      restart=80, maxiter=5, callback=count, callback_type="pr_norm")
    seconds = time.perf_counter() - start
    residual = np.linalg.norm(b - op.matvec(x)) / np.linalg.norm(b)
    return calls[0], seconds, residual


def _proxy_laplacian(system, ring, sector_from, weighted):
    """The proxy on the drop's pairs: a particle from ``sector_from`` on takes its
    nearest in each sector, one below it its pairs closer than ``ring``; with the
    density weights if ``weighted``."""
    from fpm_taichi.engine.multigrid import proxy_laplacian

    st = system["stepper"]
    A = st.pressure.matrix()
    rho = st.fields.rho.to_numpy()[:A.n] if weighted else None
    return proxy_laplacian(A.index.to_numpy(), A.count.to_numpy(), A.start.to_numpy(),
                           system["x"], A.n, system["h"], system["alpha"],
                           st.neighbors.box.period, ring, sector_from, rho)


def _package_row(system):
    from fpm_taichi.flow.projection import MULTIGRID_CHECK_EVERY

    st, es = system["stepper"], system["stepper"].pressure
    mg = st.new_pressure_multigrid()
    for _ in range(2):  # the second build and solve: kernels compiled
        mg.invalidate()
        start = time.perf_counter()
        mg.prepare(es.matrix(), st.state.x, st.fields.rho)
        setup_s = time.perf_counter() - start
        es.psi.fill(0.0)
        info = es.solve(rtol=system["rtol"], preconditioner=mg,
                        check_every=MULTIGRID_CHECK_EVERY)
    print(f"  package multigrid (its proxy, device V-cycle) in BiCGSTAB: levels "
          f"{mg.level_sizes}, setup {1e3 * setup_s:.0f} ms, iterations {info.iterations}, "
          f"solve {1e3 * info.seconds:.0f} ms, residual {info.residual:.1e}")


def _amg_row(name, hierarchy, setup_s, system, scale=None):
    import scipy.sparse.linalg as spla

    cycle = hierarchy.aspreconditioner(cycle="V")
    n = system["A"].shape[0]
    apply = cycle.matvec if scale is None else (lambda v: cycle.matvec(scale * v))
    start = time.perf_counter()
    for _ in range(3):
        apply(system["b"])
    v_cycle = (time.perf_counter() - start) / 3
    its, seconds, residual = _gmres(system, spla.LinearOperator((n, n), matvec=apply))
    print(f"  {name}: setup {1e3 * setup_s:.0f} ms, V-cycle {1e3 * v_cycle:.1f} ms, "
          f"GMRES iterations {its}, solve {1e3 * seconds:.0f} ms, residual {residual:.1e}")


def main(argv=None):
    import pyamg

    import fpm_taichi as ft
    from fpm_taichi.bench.kernel_bench import machine_info

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="48,96")
    parser.add_argument("--density-ratio", type=float, default=10.0)
    args = parser.parse_args(argv)
    ft.init("cpu", "f64")
    m = machine_info()
    print(f"{m['cpu_model']}, {m['usable_cores']} cores; PyAMG {pyamg.__version__}")
    for size in (int(s) for s in args.sizes.split(",")):
        system = _package_system(size, args.density_ratio)
        ours = system["ours"]
        print(f"size {size}: {system['A'].shape[0]} unknowns; package Jacobi BiCGSTAB "
              f"{ours.iterations} iterations, {1e3 * ours.seconds:.0f} ms, residual "
              f"{ours.residual:.1e}")
        start = time.perf_counter()
        direct = pyamg.smoothed_aggregation_solver(system["A"], symmetry="nonsymmetric")
        _amg_row("SA on the FPM matrix", direct, time.perf_counter() - start, system)
        n = system["A"].shape[0]
        for name, ring, sector_from, weighted in (
                ("every stencil pair", system["h"], n, False),
                ("the nearest ring", 1.5 * system["dx"], n, False),
                ("the package's graph, density-weighted", 1.5 * system["dx"],
                 system["stepper"].n_walls, True)):
            L, degree = _proxy_laplacian(system, ring, sector_from, weighted)
            start = time.perf_counter()
            proxy = pyamg.smoothed_aggregation_solver(L, symmetry="symmetric")
            _amg_row(f"SA on the proxy Laplacian of {name}", proxy,
                     time.perf_counter() - start, system, scale=degree)
        _package_row(system)


if __name__ == "__main__":
    main()
