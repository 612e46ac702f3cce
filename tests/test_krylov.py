"""KrylovSolver (CG, BiCGSTAB) and the deterministic reductions of fpm_taichi.engine.vectors.

The test operator is a tridiagonal matrix with a strongly varying diagonal,

    (A x)_i = d_i x_i + lower x_{i-1} + upper x_{i+1},   d_i = 2.2 + 200 (i / n)^2,

held as a :class:`~fpm_taichi.engine.krylov.SlotMatrix` (two neighbour slots per row).  With lower = upper = -1 it is symmetric and
strictly diagonally dominant, hence SPD; lower != upper adds an advection-like skew
part.  The dense copy is solved with numpy.linalg.solve for reference, and NumPy
re-implementations of Jacobi-preconditioned CG / right-preconditioned BiCGSTAB give
the iteration counts that the package's iterations must reproduce.

One solver and one set of fields are allocated per module (kernel instantiations are
per field combination).
"""

import dataclasses
import math

import numpy as np
import pytest
import taichi as ti

from fpm_taichi.engine import krylov, vectors
from fpm_taichi.engine.krylov import KrylovSolver, SlotMatrix, SolveInfo

CAP = 4096
N = 300


class Tridiagonal(SlotMatrix):
    """The test matrix as a SlotMatrix on fields shared by every instance: slot 0
    holds x_{i-1} (x_{i+1} on row 0), slot 1 x_{i+1}."""

    def __init__(self, fields, d, lower, upper, shift=0.0):
        super().__init__(len(d), fields["diag"], fields["off"], fields["index"],
                         fields["count"], fields["start"], shift)
        self.d = np.asarray(d, np.float64)
        self.lower, self.upper = float(lower), float(upper)
        self.load()

    def load(self):
        """Write this matrix into the shared fields."""
        n = self.n
        index = np.zeros((CAP, 2), np.int32)
        off = np.zeros((CAP, 2))
        count = np.zeros(CAP, np.int32)
        rows = np.arange(1, n - 1)
        index[rows, 0], index[rows, 1] = rows - 1, rows + 1
        off[rows, 0], off[rows, 1] = self.lower, self.upper
        count[rows] = 2
        index[0, 0], off[0, 0], count[0] = 1, self.upper, 1
        index[n - 1, 0], off[n - 1, 0], count[n - 1] = n - 2, self.lower, 1
        self.index.from_numpy(index.ravel())  # row i's slots at 2 i, 2 i + 1
        self.off.from_numpy(off.ravel())
        self.count.from_numpy(count)
        self.start.from_numpy(2 * np.arange(CAP + 1, dtype=np.int32))
        self.diag.from_numpy(pad(self.d))

    def dense(self):
        n = self.n
        return (np.diag(self.d) + self.lower * np.eye(n, k=-1)
                + self.upper * np.eye(n, k=1) + self.shift * np.ones((n, n)))


def pad(values, cap=CAP):
    out = np.zeros(cap)
    out[: len(values)] = values
    return out


def diagonal_values(n=N):
    return 2.2 + 200.0 * (np.arange(n) / n) ** 2


def new_fields():
    """x, b and a Tridiagonal's fields for up to CAP unknowns."""
    out = {name: ti.field(float, CAP) for name in ("x", "b", "diag")}
    out["off"] = ti.field(float, 2 * CAP)
    out["index"] = ti.field(ti.i32, 2 * CAP)
    out["count"] = ti.field(ti.i32, CAP)
    out["start"] = ti.field(ti.i32, CAP + 1)
    return out


@pytest.fixture(scope="module")
def fields():
    return new_fields()


@pytest.fixture(scope="module", params=[0, 10 ** 9], ids=["parallel", "serial"])
def solver(request):
    """A solver that runs every step on the parallel kernels, or (the CPU's path
    below SERIAL_BELOW_CPU) its start, iterations and true residual on one thread."""
    return KrylovSolver(CAP, serial_below=request.param)


@pytest.fixture(scope="module")
def spd(fields):
    return Tridiagonal(fields, diagonal_values(), -1.0, -1.0)


@pytest.fixture
def nonsym(fields, spd):
    op = Tridiagonal(fields, diagonal_values(), -1.6, -0.4)
    yield op
    spd.load()  # the fields are shared


def rhs(seed, n=N):
    return np.random.default_rng(seed).normal(size=n)


def run(solver, fields, op, b, x0, **kwargs):
    fields["b"].from_numpy(pad(b))
    fields["x"].from_numpy(pad(x0))
    info = solver.solve(op, fields["b"], fields["x"], **kwargs)
    return info, fields["x"].to_numpy()[: op.n]


def assert_solved(info, x, op, b, method, rtol):
    A = op.dense()
    x_ref = np.linalg.solve(A, b)
    residual = np.linalg.norm(b - A @ x) / np.linalg.norm(b)
    assert isinstance(info, SolveInfo)
    assert info.method == method
    assert info.converged is True and info.reason == "converged"
    assert 0 < info.iterations <= 10 * op.n + 100
    assert info.restarts >= 0 and info.seconds > 0
    assert residual <= rtol
    assert info.residual <= rtol
    # the reported value is the true residual (rounding of b - A x is ~ eps ||A|| ||x||)
    assert abs(info.residual - residual) <= 1e-13
    # forward error bound: ||x - x*|| / ||x*|| <= cond(A) * relative residual
    err = np.linalg.norm(x - x_ref) / np.linalg.norm(x_ref)
    assert err <= np.linalg.cond(A) * residual * (1 + 1e-6) + 1e-15


# -- NumPy references (same stopping rule on the recurrence residual) ------------------
def numpy_pcg_iterations(A, b, rtol):
    inv = 1.0 / np.diag(A)
    x = np.zeros_like(b)
    r = b.copy()
    z = inv * r
    p = z.copy()
    rz = r @ z
    for it in range(1, 10 * len(b)):
        q = A @ p
        alpha = rz / (p @ q)
        x += alpha * p
        r -= alpha * q
        if np.linalg.norm(r) <= rtol * np.linalg.norm(b):
            return it
        z = inv * r
        rz, rz_old = r @ z, rz
        p = z + (rz / rz_old) * p
    raise AssertionError("reference PCG did not converge")


def numpy_cg_iterations(A, b, rtol):
    """Unpreconditioned CG, to show that the preconditioner matters here."""
    x, r = np.zeros_like(b), b.copy()
    p, rr = r.copy(), r @ r
    for it in range(1, 10 * len(b)):
        q = A @ p
        alpha = rr / (p @ q)
        x += alpha * p
        r -= alpha * q
        if np.linalg.norm(r) <= rtol * np.linalg.norm(b):
            return it
        rr, rr_old = r @ r, rr
        p = r + (rr / rr_old) * p
    raise AssertionError("reference CG did not converge")


def numpy_bicgstab_iterations(A, b, rtol):
    inv = 1.0 / np.diag(A)
    x = np.zeros_like(b)
    r = b.copy()
    r0 = r.copy()
    p, v = np.zeros_like(b), np.zeros_like(b)
    rho_old = alpha = omega = 1.0
    for it in range(1, 10 * len(b)):
        rho = r0 @ r
        beta = (rho / rho_old) * (alpha / omega)
        p = r + beta * (p - omega * v)
        phat = inv * p
        v = A @ phat
        alpha = rho / (r0 @ v)
        s = r - alpha * v
        shat = inv * s
        t = A @ shat
        omega = (t @ s) / (t @ t)
        x += alpha * phat + omega * shat
        r = s - omega * t
        rho_old = rho
        if np.linalg.norm(r) <= rtol * np.linalg.norm(b):
            return it
    raise AssertionError("reference BiCGSTAB did not converge")


# -- convergence ------------------------------------------------------------------
@pytest.mark.parametrize("method", ["cg", "bicgstab"])
@pytest.mark.parametrize("rtol", [1e-6, 1e-10])
def test_spd_converges_to_numpy_solution(solver, fields, spd, method, rtol):
    b = rhs(1)
    info, x = run(solver, fields, spd, b, np.zeros(N), method=method, rtol=rtol)
    assert_solved(info, x, spd, b, method, rtol)


def test_nonsymmetric_converges_with_bicgstab(solver, fields, nonsym):
    A = nonsym.dense()
    assert not np.allclose(A, A.T)
    b = rhs(2)
    info, x = run(solver, fields, nonsym, b, np.zeros(N), method="bicgstab", rtol=1e-10)
    assert_solved(info, x, nonsym, b, "bicgstab", 1e-10)


def test_default_method_is_bicgstab(solver, fields, nonsym):
    b = rhs(3)
    info, x = run(solver, fields, nonsym, b, np.zeros(N))
    assert_solved(info, x, nonsym, b, "bicgstab", 1e-10)


@pytest.mark.parametrize("method, reference", [("cg", numpy_pcg_iterations),
                                               ("bicgstab", numpy_bicgstab_iterations)])
def test_iterations_match_numpy_reference(solver, fields, spd, method, reference):
    """With check_every=1 the iteration count is that of the textbook Jacobi-
    preconditioned method (rounding may shift it by one); for CG it is far below the
    unpreconditioned count, which shows the diagonal is really used."""
    b = rhs(4)
    rtol = 1e-8
    info, x = run(solver, fields, spd, b, np.zeros(N), method=method, rtol=rtol,
                  check_every=1)
    assert_solved(info, x, spd, b, method, rtol)
    want = reference(spd.dense(), b, rtol)
    assert abs(info.iterations - want) <= 1, (info.iterations, want)
    if method == "cg":
        assert info.iterations < 0.5 * numpy_cg_iterations(spd.dense(), b, rtol)


@pytest.mark.parametrize("method", ["cg", "bicgstab"])
def test_check_every_rounds_parallel_iterations_up_and_serial_ones_not(solver, fields,
                                                                        spd, method):
    """The parallel iterations stop at the first check after convergence; a serial
    block stops at the first iteration that meets the tolerance, bit for bit the
    iterate of a check after every iteration."""
    b = rhs(4)
    info1, x1 = run(solver, fields, spd, b, np.zeros(N), method=method, rtol=1e-8,
                    check_every=1)
    info7, x7 = run(solver, fields, spd, b, np.zeros(N), method=method, rtol=1e-8,
                    check_every=7)
    assert info1.converged and info7.converged
    if solver.is_serial(N):
        assert info7.iterations == info1.iterations and np.array_equal(x7, x1)
    else:
        assert info7.iterations % 7 == 0
        assert info1.iterations <= info7.iterations < info1.iterations + 7


@pytest.mark.parametrize("method", ["cg", "bicgstab"])
@pytest.mark.parametrize("shift", [0.0, 0.05])
def test_serial_and_parallel_iterations_are_bitwise_identical(fields, spd, method, shift):
    """The serial blocks (one launch per check) and the parallel kernels do the same
    arithmetic in the same order; with a shift the rank-one term is solved too.  The
    serial blocks stop at the first iteration that meets the tolerance, so they are
    the parallel iterations checked after every one (and at most check_every - 1
    fewer than those checked every 10)."""
    n = 3 * vectors.BLOCK + 17  # several blocks in every sum
    op = Tridiagonal(fields, diagonal_values(n), -1.0, -1.0, shift=shift)
    b, x0 = rhs(10, n), rhs(11, n)
    results = []
    for limit, check_every in ((0, 1), (10 ** 9, 10), (0, 10)):  # parallel, serial
        solver = KrylovSolver(CAP, serial_below=limit)
        assert solver.is_serial(n) == bool(limit)
        results.append(run(solver, fields, op, b, x0, method=method, rtol=1e-10,
                           check_every=check_every))
    spd.load()
    (info_p, x_p), (info_s, x_s), (info_10, _) = results
    assert info_p.converged and info_p.iterations == info_s.iterations
    assert info_p.residual == info_s.residual and np.array_equal(x_p, x_s)
    assert info_s.iterations <= info_10.iterations < info_s.iterations + 10
    assert_solved(info_s, x_s, op, b, method, 1e-10)


def test_solve_is_bitwise_reproducible(solver, fields, nonsym):
    b = rhs(5)
    x0 = rhs(6)
    info1, x1 = run(solver, fields, nonsym, b, x0, rtol=1e-10)
    info2, x2 = run(solver, fields, nonsym, b, x0, rtol=1e-10)
    assert info1.iterations == info2.iterations
    assert info1.residual == info2.residual
    assert np.array_equal(x1, x2)


# -- special starts and right-hand sides ----------------------------------------------
@pytest.mark.parametrize("method", ["cg", "bicgstab"])
def test_warm_start_from_exact_solution(solver, fields, spd, method):
    b = rhs(7)
    x_ref = np.linalg.solve(spd.dense(), b)
    info, x = run(solver, fields, spd, b, x_ref, method=method, rtol=1e-10)
    assert info.converged and info.reason == "converged"
    assert info.iterations == 0 and info.restarts == 0
    assert info.residual <= 1e-10
    assert np.array_equal(x, x_ref)  # untouched


@pytest.mark.parametrize("method", ["cg", "bicgstab"])
def test_zero_rhs_gives_zero(solver, fields, spd, method):
    info, x = run(solver, fields, spd, np.zeros(N), rhs(8), method=method)
    assert info.converged and info.reason == "converged"
    assert info.iterations == 0 and info.residual == 0.0
    assert np.array_equal(x, np.zeros(N))


@pytest.mark.parametrize("method", ["cg", "bicgstab"])
def test_maxiter_one_reports_not_converged(solver, fields, spd, method):
    b = rhs(9)
    info, x = run(solver, fields, spd, b, np.zeros(N), method=method, rtol=1e-10,
                  maxiter=1)
    assert info.converged is False
    assert info.reason == "max_iterations"
    assert info.iterations == 1
    A = spd.dense()
    true = np.linalg.norm(b - A @ x) / np.linalg.norm(b)
    assert info.residual > 1e-10
    assert abs(info.residual - true) <= 1e-12 * max(1.0, true)
    control, _ = run(solver, fields, spd, b, np.zeros(N), method=method, rtol=1e-10)
    assert control.converged  # the same system with the default budget


# -- argument checking ----------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    (dict(method="foo"), "method"),
    (dict(method="CG"), "method"),
    (dict(rtol=2.0), "rtol"),
    (dict(rtol=0.0), "rtol"),
    (dict(rtol=1.0), "rtol"),
    (dict(rtol=-1e-8), "rtol"),
    (dict(check_every=0), "check_every"),
])
def test_bad_arguments(solver, fields, spd, kwargs, match):
    with pytest.raises(ValueError, match=match):
        solver.solve(spd, fields["b"], fields["x"], **kwargs)


def test_operator_larger_than_capacity(fields, spd):
    small = KrylovSolver(N - 1)  # no kernel runs: the check comes first
    with pytest.raises(ValueError, match="capacity"):
        small.solve(spd, fields["b"], fields["x"])


def test_zero_diagonal_is_an_error(solver, fields, spd):
    d = spd.d.copy()
    d[7] = 0.0
    try:
        fields["diag"].from_numpy(pad(d))
        with pytest.raises(ZeroDivisionError, match=r"row 7\b"):
            solver.solve(spd, fields["b"], fields["x"])
    finally:
        fields["diag"].from_numpy(pad(spd.d))


# -- deterministic reductions ---------------------------------------------------------
@pytest.fixture(scope="module")
def reduce_fields():
    return ti.field(float, CAP), ti.field(float, CAP), ti.field(float, 4)


@pytest.fixture(scope="module")
def reducer():
    return vectors.Reducer(CAP)


@pytest.mark.parametrize("n", [1, 511, 512, 513, 3001, CAP])
def test_reducer_dot_and_sum(reducer, reduce_fields, n):
    fa, fb, out = reduce_fields
    rng = np.random.default_rng(n)
    a = rng.normal(size=n) * np.exp(rng.uniform(-5, 5, n))  # varied magnitudes
    b = rng.normal(size=n)
    fa.from_numpy(pad(a))
    fb.from_numpy(pad(b))
    reducer.dot(fa, fb, n, out, 1)
    first = out[1]
    reducer.dot(fa, fb, n, out, 2)
    assert out[2] == first  # bitwise reproducible
    exact = math.fsum((a * b).tolist())
    # blocked summation: at most BLOCK + nblocks additions in any chain
    chain = vectors.BLOCK + n // vectors.BLOCK + 2
    bound = chain * np.finfo(np.float64).eps * np.abs(a * b).sum()
    assert abs(first - exact) <= bound
    assert abs(first - np.dot(a, b)) <= 2 * bound
    reducer.sum(fa, n, out, 3)
    assert abs(out[3] - math.fsum(a.tolist())) <= chain * np.finfo(np.float64).eps \
        * np.abs(a).sum()
    assert out[0] == 0.0  # other slots untouched


def test_reducer_ignores_entries_past_n(reducer, reduce_fields):
    fa, fb, out = reduce_fields
    a = np.arange(1.0, CAP + 1.0)
    fa.from_numpy(a)
    fb.from_numpy(np.ones(CAP))
    reducer.dot(fa, fb, 1000, out, 1)
    assert out[1] == 1000 * 1001 / 2  # integers: exact
    reducer.sum(fa, 513, out, 1)
    assert out[1] == 513 * 514 / 2


# -- solves side by side --------------------------------------------------------------

def test_solves_side_by_side_are_the_solves_alone_bit_for_bit(fields, spd, monkeypatch):
    """Two nonsymmetric systems of different sizes and a CG solve, each on fields and a
    solver of its own, run with solve_together: the two BiCGSTAB solves' serial blocks
    share launches (one thread each; PAIR_FROM lowered to their sizes), CG's run alone,
    and each result is the solve's alone, bit for bit (iterations, residual, x).  With
    the default PAIR_FROM systems this small are never paired, nor on one CPU
    thread."""
    second, third = new_fields(), new_fields()
    n1, n2 = 3 * vectors.BLOCK + 17, 2 * vectors.BLOCK + 5
    systems = [(Tridiagonal(fields, diagonal_values(n1), -1.6, -0.4), fields, "bicgstab",
                11),
               (Tridiagonal(second, 1.0 + diagonal_values(n2), -0.3, -1.2), second,
                "bicgstab", 12),
               (Tridiagonal(third, diagonal_values(n2), -1.0, -1.0), third, "cg", 13)]
    solvers = [KrylovSolver(CAP, serial_below=10 ** 9) for _ in systems]

    def start():
        for op, f, _, seed in systems:
            f["b"].from_numpy(pad(rhs(seed, op.n)))
            f["x"].from_numpy(pad(rhs(seed + 10, op.n)))

    start()
    alone = [(s.solve(op, f["b"], f["x"], method=m, rtol=1e-10),
              f["x"].to_numpy()[:op.n]) for s, (op, f, m, _) in zip(solvers, systems)]
    assert alone[0][0].iterations != alone[1][0].iterations  # one stops first
    pairs = []
    launch = krylov._bicg_serial_pair
    monkeypatch.setattr(krylov, "_bicg_serial_pair",
                        lambda *args: (pairs.append(args[0]), launch(*args)))
    runtime = krylov.current()
    one_thread = dataclasses.replace(runtime, threads=1)
    for pair_from, running, paired in ((n2, runtime, True),
                                       (krylov.PAIR_FROM, runtime, False),
                                       (n2, one_thread, False)):
        monkeypatch.setattr(krylov, "PAIR_FROM", pair_from)
        monkeypatch.setattr(krylov, "current", lambda running=running: running)
        pairs.clear()
        start()
        infos = krylov.solve_together(
            s.steps(op, f["b"], f["x"], method=m, rtol=1e-10)
            for s, (op, f, m, _) in zip(solvers, systems))
        assert bool(pairs) == paired
        for info, (op, f, _, _), (info_alone, x_alone) in zip(infos, systems, alone):
            assert info.converged and info.iterations == info_alone.iterations
            assert info.residual == info_alone.residual
            np.testing.assert_array_equal(f["x"].to_numpy()[:op.n], x_alone)
    spd.load()


def _two_systems_on_one_table(n, lower_upper_2, seeds, edit_second=None):
    """Two nonsymmetric tridiagonal systems of n unknowns on one neighbour table (the
    second's off-diagonals ``lower_upper_2``, then ``edit_second(its fields)``),
    parallel-path solvers for them, a function that loads their b and x0, and each
    solved alone: ([(op, fields, seed)], solvers, start, [(SolveInfo, x)])."""
    fields, second = new_fields(), new_fields()
    for name in ("index", "count", "start"):
        second[name] = fields[name]
    systems = [(Tridiagonal(fields, diagonal_values(n), -1.6, -0.4), fields, seeds[0]),
               (Tridiagonal(second, 1.0 + diagonal_values(n), *lower_upper_2), second,
                seeds[1])]
    if edit_second is not None:
        edit_second(second)
    solvers = [KrylovSolver(CAP, serial_below=0) for _ in systems]

    def start():
        for op, f, seed in systems:
            f["b"].from_numpy(pad(rhs(seed, n)))
            f["x"].from_numpy(pad(rhs(seed + 10, n)))

    start()
    alone = [(s.solve(op, f["b"], f["x"], rtol=1e-10), f["x"].to_numpy()[:n])
             for s, (op, f, _) in zip(solvers, systems)]
    return systems, solvers, start, alone


def test_parallel_solves_side_by_side_share_launches_bit_for_bit(monkeypatch):
    """Two BiCGSTAB solves on the parallel kernels, on one neighbour table, the second
    matrix repeating the first's rows from row 40 on (RepeatedRows, as the viscous
    step's second component does), run with solve_together: their iterations run two
    to a launch, reading the repeated rows once, and each result is the solve's alone,
    bit for bit.  Claiming rows that differ changes the second result, so the shared
    rows are what the paired launches read; a matrix on another table is not paired."""
    n, first_repeated = 2 * vectors.BLOCK + 37, 40

    def differ_below_first_repeated(fields):
        off = fields["off"].to_numpy()
        off[: 2 * first_repeated] *= 1.7  # rows below first_repeated differ from A's
        fields["off"].from_numpy(off)

    systems, solvers, start, alone = _two_systems_on_one_table(
        n, (-1.6, -0.4), (21, 22), differ_below_first_repeated)
    (A, _, _), (B, _, _) = systems
    assert alone[0][0].iterations != alone[1][0].iterations  # one stops first
    pairs = []
    launch = krylov._run_parallel_pair
    monkeypatch.setattr(krylov, "_run_parallel_pair",
                        lambda a, b: (pairs.append(a.iterations), launch(a, b)))

    def together(systems, order=(0, 1)):
        pairs.clear()
        start()
        infos = krylov.solve_together(
            solvers[k].steps(systems[k][0], systems[k][1]["b"], systems[k][1]["x"],
                             rtol=1e-10) for k in order)
        return [infos[order.index(k)] for k in (0, 1)], \
            [systems[k][1]["x"].to_numpy()[:n] for k in (0, 1)]

    B.repeats = krylov.RepeatedRows(A.off, first_repeated)
    for order in ((0, 1), (1, 0)):
        infos, xs = together(systems, order)
        assert sum(pairs) == min(info.iterations for info, _ in alone)
        for info, x, (info_alone, x_alone) in zip(infos, xs, alone):
            assert info.converged and info.iterations == info_alone.iterations
            assert info.residual == info_alone.residual
            np.testing.assert_array_equal(x, x_alone)
    B.repeats = krylov.RepeatedRows(A.off, 0)  # a false claim: rows 0-39 differ
    _, xs = together(systems)
    np.testing.assert_array_equal(xs[0], alone[0][1])
    assert not np.array_equal(xs[1], alone[1][1])
    other = new_fields()  # another table: the solves run one by one
    C = Tridiagonal(other, 1.0 + diagonal_values(n), -1.6, -0.4)
    together([systems[0], (C, other, 22)])
    assert not pairs


def test_parallel_blocks_side_by_side_a_thread_each_are_the_parallel_ones_bit_for_bit(
        monkeypatch):
    """On a CPU of two threads or more, two blocks of parallel iterations of PAIR_FROM
    to SERIAL_PAIR_BELOW unknowns run as serial blocks a thread each that run every
    iteration (WHOLE_BLOCK): the same iterations, residuals and solutions as the
    parallel kernels alone, bit for bit.  A serial solve, whose blocks stop at the
    iteration that converged, ends elsewhere, so the two kinds of block are told
    apart.  From SERIAL_PAIR_BELOW unknowns on, and on one thread, the blocks share
    launches instead."""
    n = 2 * vectors.BLOCK + 37
    systems, solvers, start, alone = _two_systems_on_one_table(n, (-0.3, -1.2), (31, 32))
    start()
    op, f, _ = systems[0]
    serial = KrylovSolver(CAP, serial_below=10 ** 9).solve(op, f["b"], f["x"], rtol=1e-10)
    assert serial.iterations != alone[0][0].iterations
    calls = []
    for name in ("_bicg_serial_pair", "_run_parallel_pair"):
        launch = getattr(krylov, name)
        monkeypatch.setattr(krylov, name, lambda *args, name=name, launch=launch:
                            (calls.append(name), launch(*args)))
    monkeypatch.setattr(krylov, "PAIR_FROM", n)
    runtime = krylov.current()
    one_thread = dataclasses.replace(runtime, threads=1)
    for below, running, route in ((n + 1, runtime, "_bicg_serial_pair"),
                                  (n, runtime, "_run_parallel_pair"),
                                  (n + 1, one_thread, "_run_parallel_pair")):
        monkeypatch.setattr(krylov, "SERIAL_PAIR_BELOW", below)
        monkeypatch.setattr(krylov, "current", lambda running=running: running)
        calls.clear()
        start()
        infos = krylov.solve_together(s.steps(op, f["b"], f["x"], rtol=1e-10)
                                      for s, (op, f, _) in zip(solvers, systems))
        assert calls and set(calls) == {route}
        for info, (op, f, _), (info_alone, x_alone) in zip(infos, systems, alone):
            assert info.converged and info.iterations == info_alone.iterations
            assert info.residual == info_alone.residual
            np.testing.assert_array_equal(f["x"].to_numpy()[:n], x_alone)
