"""Kernel benchmark: what each stage of the FPM elliptic pipeline costs, against SciPy.

Problem
-------
The ``dirichlet`` problem of :mod:`fpm_taichi.studies.verify` (same exact solution and loader):
the Poisson problem on the unit square with Dirichlet walls,

    lap psi = f  in (0, 1)^2,        psi = u  on the boundary,

with the exact solution (smooth, not a polynomial, so the stencils' truncation error
shows)

    u(x, y)   = sin(2x + 1/2) cosh(y) + x y^2,
    f = lap u = -3 sin(2x + 1/2) cosh(y) + 2x,

on the cloud ``clouds.jittered_box(Box(0, 0, 1, 1), m)``: m^2 jittered interior points and
4m wall particles, so N(m) = m^2 + 4m; m is the integer whose N(m) is closest to the
requested size.  dx = 1/m and h = ``h_factor`` dx.  The FPM system (see
:mod:`fpm_taichi.engine.elliptic`) is

    psi_i - sum_j beta_ij psi_j = c_i   (interior),     psi_i = u_i   (walls),

i.e. (I - beta) psi = c, sparse and nonsymmetric, with unit diagonal.

What is timed
-------------
Per precision (one ``runtime.init`` each; one ParticleState / NeighborList /
DerivativeOperators / EllipticSolver allocated for the largest size and reused for every
size, largest first, so every kernel compiles once per precision) and per size, each
measurement is one warm-up call, then the median of ``repeats`` timed calls, each ended
by ``ti.sync()``:

* ``neighbors_ms``: ``NeighborList.build`` (cell list, counting sort, fill);
* ``stencil_ms``: ``EllipticSolver.assemble`` (6x6 weighted least squares per particle,
  with the PDE row); ``derivative_stencil_ms``: ``DerivativeOperators.build``;
* ``matvec_ms``: one application of (I - beta), ``solver.apply_stencil(psi, out)``.
  One call is far shorter than the timer's resolution is useful for, so a timed sample
  is a batch of calls (enough for about 30 ms) divided by the batch length: the
  throughput cost of a call as the Krylov loop pays it, launch included.
  ``matvec_min_ms`` is the fastest batch (less disturbed by other work on a shared
  machine), ``matvec_single_ms`` one call plus ``ti.sync()`` (latency).
* ``solve_s``: BiCGSTAB (the package's, Jacobi right preconditioner, which is the
  identity here) from psi = 0 to ||b - A psi|| <= rtol ||b||, at most ``maxiter``
  iterations (warm-up: a 20-iteration solve, which compiles every kernel; a solve
  that does not converge is timed once, since it only measures the iteration cap);
  ``iterations``, ``converged``, ``residual`` (true relative residual at exit),
  ``reason`` and ``restarts`` are the solver's own report, recorded whatever they are
  (float32 typically does not reach a tight rtol: that is recorded, not hidden).
  ``ms_per_iteration`` = solve / iterations; ``matvecs_per_iteration_equiv`` =
  ms_per_iteration / matvec_ms (a BiCGSTAB iteration launches 5 kernels: 2 matvecs
  and the 3 fused vector kernels of :mod:`fpm_taichi.engine.krylov`, which hold 5 blocked
  dot products, about 16 offloaded tasks in all; a value well above 2 means fixed
  per-launch / per-task costs matter).
* ``copy_gbs``: a plain copy kernel y_i = x_i over ``copy_length`` =
  max(``copy_min``, N) floats of the running precision (the matvec's vectors have
  length N; ``copy_min`` = 4 Mi by default so that small caches do not flatter it);
  bandwidth = 2 * fp_bytes * copy_length / time.
* ``launch_us``: a copy kernel over one element (per precision): the fixed cost of a
  kernel launch from Python.

Traffic model of the matvec (an upper bound: every psi_j counted as a memory read,
though neighbours' values mostly come from cache)::

    bytes = n * (4 [count] + 4 [bc] + 2 fp [read psi_i, write out_i])
          + nnz * (4 [index] + fp [beta] + fp [psi_j])

with fp = 4 or 8 and nnz = the neighbour entries of the non-Dirichlet rows (Dirichlet
rows read no neighbours).  Padding slots of the neighbour table are not counted.
``matvec_gbs`` = bytes / matvec time and ``bandwidth_ratio`` = matvec_gbs / copy_gbs.
A ratio above one means the matvec's data sits in cache (small N), not that it beats
memory.

SciPy, same run, same system
----------------------------
The Taichi stencils are copied into a ``scipy.sparse.csr_matrix`` in the precision's
dtype (float32 or float64): Dirichlet rows are identity rows; other rows have 1 on the
diagonal and -beta_ij at the neighbour columns (``solver.matrix().to_scipy(dtype)``;
right-hand side ``solver.rhs``).  ``csr_matvec_diff`` =
max |A_csr psi - matvec(psi)| checks the copy.  Then

* ``scipy.sparse.linalg.spsolve`` on the CSC form (SuperLU, COLAMD ordering; factor
  and solve timed, the CSR -> CSC conversion not), skipped when
  N > ``scipy_direct_max`` (recorded as "skipped" with the reason);
* ``scipy.sparse.linalg.bicgstab`` with the same ``rtol``, ``atol=0`` (so the same
  stopping rule ||r|| <= rtol ||b||), x0 = 0, the same iteration cap, and **no
  preconditioner** (M = None): the diagonal is exactly one, so Jacobi would be the
  identity.  Iterations are counted by the callback.

each timed as the median of ``repeats`` calls (no warm-up: nothing compiles), with
OpenBLAS held to ``scipy_blas_threads`` threads (default 1; see :class:`_BlasThreads`),
``*_ratio`` = scipy time / our time (above one: we are faster), ``*_diff`` =
max |psi_scipy - psi_ours| and ``*_l2_error`` against the exact solution.  ``l2_error`` =
sqrt(mean_i (psi_i - u(x_i))^2) over all particles, of our solution.

The 1/5/15-minute load averages at the start and end are recorded in ``machine``
(the benchmark itself adds about 1): a load well above that means other work shared the
cores and the timings are pessimistic.

Long measurements: once the timed runs of one measurement have used
``measure_budget_s`` seconds, no further repeat is started (at least one is always
done); the number actually used is recorded (``solve_repeats``, ...).
"""


import math
import os
import platform
import statistics
import time

import numpy as np
import taichi as ti

from ..engine import runtime
from ..engine.clouds import jittered_box
from ..engine.elliptic import EllipticSolver
from ..engine.neighbors import NeighborList
from ..engine.operators import DerivativeOperators
from ..engine.state import ParticleState
from ..studies.verify import PROBLEMS, UNIT_SQUARE, load_problem, pad_to

BOX = UNIT_SQUARE
COPY_MIN = 4 * 1024 * 1024  # floats in the bandwidth reference copy, at least
MATVEC_BATCH_S = 0.03  # a timed matvec / copy sample lasts about this long


def points_across(n: int) -> int:
    """The m >= 2 whose jittered_box particle count m^2 + 4m is closest to n."""
    if n < 12:
        return 2
    guess = int(math.sqrt(n + 4.0)) - 2
    return min((m for m in range(max(2, guess - 1), guess + 3)),
               key=lambda m: (abs(m * m + 4 * m - n), m))


@ti.kernel
def _copy(src: ti.template(), dst: ti.template(), n: ti.i32):
    for i in range(n):
        dst[i] = src[i]


def machine_info() -> dict:
    """Platform, CPU model, core count and library versions."""
    import scipy

    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_model": cpu,
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "taichi": ".".join(str(v) for v in ti.__version__),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }


def _timed(fn, repeats: int, budget_s: float, warmup: bool = True):
    """(median seconds, runs) of ``fn`` ended by ti.sync(), after one warm-up call."""
    if warmup:
        fn()
        ti.sync()
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        ti.sync()
        times.append(time.perf_counter() - t0)
        if sum(times) >= budget_s:
            break
    return statistics.median(times), len(times)


def _timed_batch(fn, repeats: int):
    """Median per-call seconds of ``fn`` over batches lasting about MATVEC_BATCH_S."""
    fn()
    ti.sync()
    t0 = time.perf_counter()
    fn()
    ti.sync()
    single = time.perf_counter() - t0
    batch = max(1, min(10000, int(MATVEC_BATCH_S / max(single, 1e-7))))
    samples = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        ti.sync()
        samples.append((time.perf_counter() - t0) / batch)
    return statistics.median(samples), single, batch, min(samples)


def _timed_plain(fn, repeats: int, budget_s: float):
    """(median seconds, runs, last result) of a host (SciPy) call, no warm-up."""
    times, out = [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
        if sum(times) >= budget_s:
            break
    return statistics.median(times), len(times), out


_BLAS_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                 "openblas_set_num_threads64_", "openblas_set_num_threads")
_BLAS_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
                 "openblas_get_num_threads64_", "openblas_get_num_threads")


def _openblas_libs():
    """(set, get) function pairs of every OpenBLAS loaded in this process (Linux)."""
    import ctypes

    paths = set()
    try:
        with open("/proc/self/maps") as fh:
            for line in fh:
                part = line.split()
                if len(part) >= 6 and "openblas" in os.path.basename(part[-1]).lower():
                    paths.add(part[-1])
    except OSError:
        return []
    pairs = []
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for set_name, get_name in zip(_BLAS_SETTERS, _BLAS_GETTERS):
            setter = getattr(lib, set_name, None)
            getter = getattr(lib, get_name, None)
            if setter is not None and getter is not None:
                setter.argtypes = [ctypes.c_int]
                getter.restype = ctypes.c_int
                pairs.append((setter, getter))
                break
    return pairs


class _BlasThreads:
    """Context manager limiting OpenBLAS (NumPy's and SciPy's) to ``k`` threads.

    SciPy's bicgstab does its dot products with np.dot, which OpenBLAS threads above
    10,000 entries; when other processes hold the cores, those spinning BLAS threads
    made one solve 30x slower in our runs.  ``k=None`` changes nothing.
    ``self.applied`` tells whether a limit could be set.
    """

    def __init__(self, k):
        self.k = k
        self.applied = False
        self._saved = []

    def __enter__(self):
        if self.k is not None:
            for setter, getter in _openblas_libs():
                self._saved.append((setter, getter()))
                setter(int(self.k))
            self.applied = bool(self._saved)
        return self

    def __exit__(self, *exc):
        for setter, old in self._saved:
            setter(old)
        self._saved = []
        return False


def kernel_benchmark(sizes, precisions=("f32", "f64"), arch="cpu", h_factor=3.0,
                     repeats=5, rtol=1e-8, scipy_direct_max=None, threads=None,
                     progress=None, maxiter=None, measure_budget_s=30.0,
                     scipy_blas_threads=1, copy_min=COPY_MIN) -> dict:
    """Time the FPM kernels and solve against SciPy (see the module docstring).

    Parameters
    ----------
    sizes : particle counts wanted (each rounded to the nearest jittered_box count).
    precisions : "f32" and/or "f64"; the runtime is restarted once per precision.
    arch : passed to :func:`fpm_taichi.engine.runtime.init`.
    h_factor : h = h_factor * dx.
    repeats : timed calls per measurement (median reported), after one warm-up.
    rtol : relative residual of both Krylov solves (ours and SciPy's).
    scipy_direct_max : largest N for ``spsolve`` (None: no limit).
    threads : CPU threads for Taichi (None: all cores).
    progress : callable taking a string, called after each measurement.
    maxiter : iteration cap of both BiCGSTAB solves; default max(500, 10 sqrt(N)),
        5-8x what float64 needs (about 1.3 sqrt(N) at rtol 1e-8), so that a float32
        solve that cannot reach ``rtol`` stops in reasonable time; it is then reported
        as not converged, with its residual, and timed once.
    measure_budget_s : stop repeating a measurement once its runs took this long.
    scipy_blas_threads : OpenBLAS threads during the SciPy solves (default 1: SciPy's
        sparse kernels are serial and BLAS threads on vectors of this length only add
        synchronisation; None leaves OpenBLAS as it is).  Recorded as
        ``scipy_blas_threads`` (None when no OpenBLAS limit could be applied).
    copy_min : fewest floats the reference copy moves (default 4 Mi = 32 MiB of f64
        per array); raise it above the last-level cache for a pure DRAM figure.

    Returns a dict ``{"machine", "arch", "threads", "h_factor", "rtol", "results"}``;
    ``results`` holds one dict per (precision, size), in the order of ``precisions``
    and, within one, ascending N.
    """
    import scipy

    say = progress if progress is not None else (lambda s: None)
    sizes = [int(s) for s in sizes]
    if not sizes or min(sizes) < 1:
        raise ValueError(f"sizes must be positive particle counts; got {sizes!r}")
    for p in precisions:
        if p not in runtime.PRECISIONS:
            raise ValueError(f"precision must be one of {runtime.PRECISIONS}; got {p!r}")
    ms = sorted({points_across(s) for s in sizes}, reverse=True)  # largest first
    requested = {m: [s for s in sizes if points_across(s) == m] for m in ms}
    clouds = {m: jittered_box(BOX, m) for m in ms}
    cap = clouds[ms[0]].n
    load_start = _loadavg()
    out = {"machine": machine_info(), "arch": None, "threads": None,
           "h_factor": float(h_factor), "rtol": float(rtol),
           "scipy_bicgstab_preconditioner": "none (diagonal is 1, Jacobi = identity)",
           "results": []}

    for precision in precisions:
        info = runtime.init(arch, precision, threads=threads)
        out["arch"], out["threads"] = info.arch, info.threads
        fp = 8 if precision == "f64" else 4
        fdt = np.float64 if precision == "f64" else np.float32
        t_setup = time.perf_counter()
        st = ParticleState(cap)
        nl = NeighborList(cap, BOX, h_factor / ms[0])
        dops = DerivativeOperators(nl)
        es = EllipticSolver(nl)
        vin = ti.field(float, cap)
        vout = ti.field(float, cap)
        copy_src = copy_dst = None
        rows = []
        launch_us = None
        for m in ms:
            c = clouds[m]
            n = c.n
            row = {"precision": precision, "n": n, "m": m, "requested": requested[m],
                   "dx": 1.0 / m, "h": h_factor / m}
            tag = f"[{precision} N={n}]"

            st.set_particles(c.x, kind=c.kind, normal=c.normal)
            u = load_problem(es, PROBLEMS["dirichlet"], c, cap)
            nl.set_radius(h_factor / m)

            row["neighbors_ms"] = 1e3 * _timed(lambda: nl.build(st.x, n), repeats,
                                               measure_budget_s)[0]
            counts = nl.counts()
            row.update(table_entries=nl.entries, mean_neighbors=float(counts.mean()),
                       max_neighbors=int(counts.max()), min_neighbors=int(counts.min()))
            say(f"{tag} neighbour build {row['neighbors_ms']:.2f} ms "
                f"(mean {row['mean_neighbors']:.1f}, max {row['max_neighbors']} "
                f"neighbours, table of {nl.entries} entries)")
            row["derivative_stencil_ms"] = 1e3 * _timed(lambda: dops.build(st.x),
                                                        repeats, measure_budget_s)[0]
            say(f"{tag} derivative stencils {row['derivative_stencil_ms']:.2f} ms")
            row["stencil_ms"] = 1e3 * _timed(lambda: es.assemble(st.x, st.normal),
                                             repeats, measure_budget_s)[0]
            say(f"{tag} elliptic stencils (assemble) {row['stencil_ms']:.2f} ms")

            # -- matvec -----------------------------------------------------------------
            A_csr, nnz = es.matrix(null_space_term=False).to_scipy(fdt)
            vin.from_numpy(pad_to(u.astype(fdt), cap))
            t_mv, t_single, batch, t_mv_min = _timed_batch(
                lambda: es.apply_stencil(vin, vout), repeats)
            mv_bytes = n * (4 + 4 + 2 * fp) + nnz * (4 + 2 * fp)
            row.update(nnz=nnz, matvec_ms=1e3 * t_mv, matvec_min_ms=1e3 * t_mv_min,
                       matvec_single_ms=1e3 * t_single,
                       matvec_batch=batch, matvec_bytes=mv_bytes,
                       matvec_gbs=mv_bytes / t_mv / 1e9)
            ours_mv = vout.to_numpy()[:n].astype(np.float64)
            ref_mv = A_csr.astype(np.float64) @ u.astype(fdt).astype(np.float64)
            row["csr_matvec_diff"] = float(np.abs(ours_mv - ref_mv).max())
            say(f"{tag} matvec {row['matvec_ms']:.4f} ms/call (single call + sync "
                f"{row['matvec_single_ms']:.4f} ms), {row['matvec_gbs']:.2f} GB/s modelled")

            # -- reference copy ---------------------------------------------------------
            if copy_src is None:
                copy_cap = max(int(copy_min), cap)
                copy_src = ti.field(float, copy_cap)
                copy_dst = ti.field(float, copy_cap)
                copy_src.fill(1.0)
                t_launch = _timed_batch(lambda: _copy(copy_src, copy_dst, 1), repeats)[0]
                launch_us = 1e6 * t_launch
            length = max(int(copy_min), n)
            t_copy = _timed_batch(lambda: _copy(copy_src, copy_dst, length), repeats)[0]
            row.update(copy_length=length, copy_gbs=2 * fp * length / t_copy / 1e9,
                       launch_us=launch_us)
            row["bandwidth_ratio"] = row["matvec_gbs"] / row["copy_gbs"]
            say(f"{tag} copy {row['copy_gbs']:.2f} GB/s over {length} floats; matvec/copy "
                f"= {row['bandwidth_ratio']:.2f}; kernel launch {launch_us:.1f} us")

            # -- our BiCGSTAB -----------------------------------------------------------
            cap_it = max(500, int(10 * math.sqrt(n))) if maxiter is None else int(maxiter)
            es.psi.fill(0.0)
            es.solve(method="bicgstab", rtol=rtol, maxiter=20)  # warm-up: compiles all
            ti.sync()
            times = []
            for _ in range(max(1, repeats)):
                es.psi.fill(0.0)
                ti.sync()
                t0 = time.perf_counter()
                si = es.solve(method="bicgstab", rtol=rtol, maxiter=cap_it)
                ti.sync()
                times.append(time.perf_counter() - t0)
                if not si.converged or sum(times) >= measure_budget_s:
                    break  # a solve that runs to maxiter is timed once
            t_solve, runs = statistics.median(times), len(times)
            psi = es.psi.to_numpy()[:n].astype(np.float64)
            row.update(solve_s=t_solve, solve_repeats=runs, iterations=si.iterations,
                       converged=bool(si.converged), residual=float(si.residual),
                       reason=si.reason, restarts=si.restarts, maxiter=cap_it,
                       l2_error=float(np.sqrt(np.mean((psi - u) ** 2))),
                       max_error=float(np.abs(psi - u).max()))
            it = max(si.iterations, 1)
            row["ms_per_iteration"] = 1e3 * t_solve / it
            row["matvecs_per_iteration_equiv"] = row["ms_per_iteration"] / row["matvec_ms"]
            say(f"{tag} BiCGSTAB {t_solve:.4f} s, {si.iterations} iterations "
                f"({row['ms_per_iteration']:.3f} ms/it = "
                f"{row['matvecs_per_iteration_equiv']:.1f} matvecs), {si.reason}, "
                f"residual {si.residual:.2e}, L2 error {row['l2_error']:.3e}")

            # -- SciPy ------------------------------------------------------------------
            b = es.rhs.to_numpy()[:n].astype(fdt)
            with _BlasThreads(scipy_blas_threads) as blas:
                _scipy_solves(row, A_csr, b, u, psi, t_solve, n, fdt, rtol, cap_it,
                              repeats, measure_budget_s, scipy_direct_max, say, tag)
            row["scipy_blas_threads"] = scipy_blas_threads if blas.applied else None
            rows.append(row)

        rows.sort(key=lambda r: r["n"])
        say(f"[{precision}] done in {time.perf_counter() - t_setup:.1f} s "
            f"(including compilation)")
        out["results"].extend(rows)
    out["machine"]["loadavg_start"] = load_start
    out["machine"]["loadavg_end"] = _loadavg()
    out["scipy"] = scipy.__version__
    return out


def _loadavg():
    """1, 5 and 15 minute load averages: other work on the machine skews timings."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def _scipy_solves(row, A_csr, b, u, psi, t_solve, n, fdt, rtol, cap_it, repeats,
                  budget_s, scipy_direct_max, say, tag):
    """spsolve and bicgstab on the CSR copy of the system; results go into ``row``."""
    import scipy.sparse.linalg as spla

    if scipy_direct_max is not None and n > scipy_direct_max:
        row.update(scipy_spsolve_s="skipped", spsolve_ratio="skipped",
                   scipy_spsolve_skipped=f"N = {n} > scipy_direct_max = "
                                         f"{scipy_direct_max}")
        say(f"{tag} spsolve skipped (N > {scipy_direct_max})")
    else:
        A_csc = A_csr.tocsc()
        t_sp, runs_sp, x_sp = _timed_plain(
            lambda: spla.spsolve(A_csc, b), repeats, budget_s)
        x_sp = np.asarray(x_sp, np.float64)
        row.update(scipy_spsolve_s=t_sp, scipy_spsolve_repeats=runs_sp,
                   spsolve_ratio=t_sp / t_solve,
                   scipy_spsolve_diff=float(np.abs(x_sp - psi).max()),
                   scipy_spsolve_l2_error=float(np.sqrt(np.mean((x_sp - u) ** 2))))
        say(f"{tag} spsolve {t_sp:.4f} s (ratio {row['spsolve_ratio']:.2f}), "
            f"max |diff| {row['scipy_spsolve_diff']:.2e}")
    iters = [0]

    def scipy_bicgstab():
        iters[0] = 0

        def cb(_xk):
            iters[0] += 1

        return spla.bicgstab(A_csr, b, x0=np.zeros(n, fdt), rtol=rtol, atol=0.0,
                             maxiter=cap_it, callback=cb)

    t_bi, runs_bi, (x_bi, code) = _timed_plain(scipy_bicgstab, repeats, budget_s)
    x_bi = np.asarray(x_bi, np.float64)
    res_bi = float(np.linalg.norm(b.astype(np.float64)
                                  - A_csr.astype(np.float64) @ x_bi)
                   / np.linalg.norm(b.astype(np.float64)))
    row.update(scipy_bicgstab_s=t_bi, scipy_bicgstab_repeats=runs_bi,
               scipy_bicgstab_iterations=iters[0],
               scipy_bicgstab_converged=code == 0, scipy_bicgstab_info=int(code),
               scipy_bicgstab_residual=res_bi, bicgstab_ratio=t_bi / t_solve,
               scipy_bicgstab_diff=float(np.abs(x_bi - psi).max()),
               scipy_bicgstab_l2_error=float(np.sqrt(np.mean((x_bi - u) ** 2))))
    say(f"{tag} SciPy bicgstab {t_bi:.4f} s, {iters[0]} iterations, info {code} "
        f"(ratio {row['bicgstab_ratio']:.2f}), max |diff| "
        f"{row['scipy_bicgstab_diff']:.2e}")


COLUMNS = (
    ("prec", "precision", "{}"),
    ("N", "n", "{:d}"),
    ("nbr", "mean_neighbors", "{:.1f}"),
    ("nbrs ms", "neighbors_ms", "{:.2f}"),
    ("stencil ms", "stencil_ms", "{:.2f}"),
    ("deriv ms", "derivative_stencil_ms", "{:.2f}"),
    ("matvec ms", "matvec_ms", "{:.4f}"),
    ("mv min ms", "matvec_min_ms", "{:.4f}"),
    ("mv GB/s", "matvec_gbs", "{:.2f}"),
    ("copy GB/s", "copy_gbs", "{:.2f}"),
    ("mv/copy", "bandwidth_ratio", "{:.2f}"),
    ("solve s", "solve_s", "{:.4f}"),
    ("iters", "iterations", "{:d}"),
    ("ms/it", "ms_per_iteration", "{:.3f}"),
    ("conv", "converged", "{}"),
    ("resid", "residual", "{:.1e}"),
    ("L2 err", "l2_error", "{:.2e}"),
    ("spsolve s", "scipy_spsolve_s", "{:.4f}"),
    ("sp/ours", "spsolve_ratio", "{:.2f}"),
    ("sp bicg s", "scipy_bicgstab_s", "{:.4f}"),
    ("sp its", "scipy_bicgstab_iterations", "{:d}"),
    ("bicg/ours", "bicgstab_ratio", "{:.2f}"),
    ("max|diff|", "scipy_bicgstab_diff", "{:.1e}"),
)


def _cell(fmt, value):
    if value is None:
        return "-"
    if isinstance(value, str) and not fmt == "{}":
        return value
    try:
        return fmt.format(value)
    except (ValueError, TypeError):
        return str(value)


def format_table(result: dict) -> str:
    """A fixed-width text table of the main columns of :func:`kernel_benchmark`."""
    mach = result.get("machine", {})
    head = (f"# {mach.get('cpu_model', '?')}, {mach.get('cores', '?')} cores, "
            f"taichi {mach.get('taichi', '?')}, numpy {mach.get('numpy', '?')}, "
            f"scipy {mach.get('scipy', '?')}; arch {result.get('arch')}, threads "
            f"{result.get('threads')}, h = {result.get('h_factor')} dx, rtol "
            f"{result.get('rtol')}; load average {mach.get('loadavg_start')} -> "
            f"{mach.get('loadavg_end')}")
    table = [[title for title, _, _ in COLUMNS]]
    for r in result.get("results", []):
        table.append([_cell(fmt, r.get(key)) for _, key, fmt in COLUMNS])
    widths = [max(len(line[k]) for line in table) for k in range(len(COLUMNS))]
    lines = [head]
    for j, line in enumerate(table):
        lines.append("  ".join(cell.rjust(w) for cell, w in zip(line, widths)))
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)
