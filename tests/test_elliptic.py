"""The FPM elliptic solver: manufactured solutions, null space, reproducibility."""

import numpy as np
import pytest

from fpm_taichi.engine.clouds import jittered_box
from fpm_taichi.engine.elliptic import EllipticSolver
from fpm_taichi.engine.neighbors import NeighborList
from fpm_taichi.engine.operators import DerivativeOperators
from fpm_taichi.engine.state import ParticleState
from fpm_taichi.studies.verify import PROBLEMS, UNIT_SQUARE, load_problem, fitted_order, \
    run_poisson_verification

MIN_ORDER = 1.8  # issue 2: fitted L2 order of every problem


@pytest.fixture(scope="module")
def fast_study():
    """The default-suite study: 16, 32, 64 points per side (up to 4352 particles)."""
    return run_poisson_verification(levels=3, base=16)


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_fitted_order_at_least_1_8(fast_study, name):
    rows = fast_study["problems"][name]
    assert all(rows["converged"]), rows
    assert max(rows["residual"]) <= 1e-12
    assert rows["order_l2"] >= MIN_ORDER, (name, rows["l2_error"], rows["order_l2"])
    # the error really falls at every refinement (no lucky fit through a bump)
    assert all(b < a / 3 for a, b in zip(rows["l2_error"], rows["l2_error"][1:]))


def test_errors_are_small_in_absolute_terms(fast_study):
    """Second order with a sane constant: below 1e-4 at 64 points per side."""
    for name, rows in fast_study["problems"].items():
        assert rows["l2_error"][-1] < 1e-4, (name, rows["l2_error"])


def test_fitted_order_recovers_a_known_slope():
    dx = np.array([0.1, 0.05, 0.025])
    assert fitted_order(dx, 3.0 * dx**2) == pytest.approx(2.0)
    assert fitted_order(dx, 0.5 * dx) == pytest.approx(1.0)


@pytest.fixture(scope="module")
def setup_32():
    cloud = jittered_box(UNIT_SQUARE, 32, seed=3)
    state = ParticleState(cloud.n)
    state.set_particles(cloud.x, kind=cloud.kind, normal=cloud.normal)
    neighbors = NeighborList(cloud.n, UNIT_SQUARE, 3.0 * cloud.dx)
    neighbors.build(state.x, cloud.n)
    return cloud, state, neighbors, EllipticSolver(neighbors)


def _solve(setup, name, **kwargs):
    cloud, state, _, solver = setup
    exact = load_problem(solver, PROBLEMS[name], cloud, cloud.n)
    solver.assemble(state.x, state.normal)
    info = solver.solve(**kwargs)
    return exact, solver.psi.to_numpy()[: cloud.n].copy(), info


def test_pure_neumann_is_detected_and_has_zero_mean(setup_32):
    exact, psi, info = _solve(setup_32, "neumann")
    solver = setup_32[3]
    assert solver.constant_null_space
    assert info.converged
    assert abs(psi.mean()) < 1e-12
    assert np.sqrt(np.mean((psi - (exact - exact.mean())) ** 2)) < 5e-4


def test_pure_neumann_without_null_space_treatment_fails(setup_32):
    """The rank-one fix is what makes the singular problem solvable."""
    cloud, state, neighbors, _ = setup_32
    plain = EllipticSolver(neighbors, null_space="none")
    load_problem(plain, PROBLEMS["neumann"], cloud, cloud.n)
    plain.assemble(state.x, state.normal)
    assert not plain.constant_null_space
    info = plain.solve(rtol=1e-10, maxiter=400)
    assert not info.converged  # incompatible singular system: no solution to converge to
    # the control: the same system, with the null space treated, converges in the same
    # budget
    _, _, info = _solve(setup_32, "neumann", rtol=1e-10, maxiter=400)
    assert info.converged


def test_dirichlet_problem_has_no_null_space(setup_32):
    _, _, info = _solve(setup_32, "dirichlet")
    assert not setup_32[3].constant_null_space and info.converged


def test_warm_start_from_solution_needs_no_iterations(setup_32):
    _solve(setup_32, "mixed", rtol=1e-12)
    solver = setup_32[3]
    info = solver.solve(rtol=1e-10)
    assert info.converged and info.iterations == 0


def test_cg_is_not_reliable_on_the_nonsymmetric_operator(setup_32):
    """Documented trap: the FPM operator is nonsymmetric; CG does not reach 1e-10, and
    BiCGSTAB does on the same system in the same budget (the control)."""
    _, _, info = _solve(setup_32, "dirichlet", method="cg", rtol=1e-10, maxiter=300)
    assert not info.converged
    _, _, info = _solve(setup_32, "dirichlet", method="bicgstab", rtol=1e-10, maxiter=300)
    assert info.converged


def test_two_runs_are_bitwise_identical():
    """Same problem built from scratch twice: identical bits (fixed-order reductions)."""
    first = run_poisson_verification(levels=2, base=16, problems=["variable"], seed=5)
    second = run_poisson_verification(levels=2, base=16, problems=["variable"], seed=5)
    a, b = first["problems"]["variable"], second["problems"]["variable"]
    assert a["l2_error"] == b["l2_error"] and a["max_error"] == b["max_error"]
    assert a["iterations"] == b["iterations"] and a["residual"] == b["residual"]


def _rows(solver, n):
    return [a.to_numpy()[:n].copy() for a in (solver.diag, solver.off.field(), solver.rhs,
                                              solver.factors)]


@pytest.mark.parametrize("name", ["variable", "mixed"])
def test_rows_from_the_stencils_moments_are_the_same_bits(setup_32, name):
    """assemble(moments=ops) starts each row's fit from the moment matrices that the
    full-fit stencils summed, instead of summing them again: the same rows, bit for bit
    (Dirichlet, Neumann and interior rows, with A and B terms in "variable")."""
    cloud, state, neighbors, solver = setup_32
    load_problem(solver, PROBLEMS[name], cloud, cloud.n)
    solver.assemble(state.x, state.normal)
    summed = _rows(solver, cloud.n)
    ops = DerivativeOperators(neighbors, solver.alpha, moments=True)
    ops.build(state.x)
    solver.assemble(state.x, state.normal, moments=ops)
    for a, b in zip(summed, _rows(solver, cloud.n)):
        np.testing.assert_array_equal(a, b)
    # the control: the rows are built from the stored moments (doubled, they give
    # other rows)
    ops.moments.from_numpy(2.0 * ops.moments.to_numpy())
    solver.assemble(state.x, state.normal, moments=ops)
    assert not np.array_equal(summed[1], _rows(solver, cloud.n)[1])


def test_moments_of_another_build_or_weight_are_refused(setup_32):
    cloud, state, neighbors, solver = setup_32
    load_problem(solver, PROBLEMS["dirichlet"], cloud, cloud.n)
    ops = DerivativeOperators(neighbors, solver.alpha, moments=True)
    ops.build(state.x)
    neighbors.build(state.x, cloud.n)  # a new build: the moments are stale
    with pytest.raises(ValueError, match="latest build"):
        solver.assemble(state.x, state.normal, moments=ops)
    ops.build(state.x)
    for wrong in (DerivativeOperators(neighbors, solver.alpha),  # keeps none
                  DerivativeOperators(neighbors, 2.0 * solver.alpha, moments=True)):
        wrong.build(state.x)
        with pytest.raises(ValueError, match="keep their moments"):
            solver.assemble(state.x, state.normal, moments=wrong)
    with pytest.raises(ValueError, match="fit='full'"):
        DerivativeOperators(neighbors, solver.alpha, fit="difference", moments=True)
    solver.assemble(state.x, state.normal, moments=ops)  # the right ones are taken


def test_bad_parameters_are_rejected(setup_32):
    neighbors = setup_32[2]
    with pytest.raises(ValueError, match="pde_weight"):
        EllipticSolver(neighbors, pde_weight=-1.0)
    with pytest.raises(ValueError, match="null_space"):
        EllipticSolver(neighbors, null_space="sometimes")
    with pytest.raises(ValueError, match="levels"):
        run_poisson_verification(levels=1)
    with pytest.raises(ValueError, match="unknown problem"):
        run_poisson_verification(problems=["nope"])


@pytest.mark.slow
def test_full_verification_orders():
    """The full study: 16 to 256 points per side (up to 66k particles)."""
    result = run_poisson_verification(levels=5, base=16)
    for name, rows in result["problems"].items():
        assert all(rows["converged"]), name
        assert rows["order_l2"] >= MIN_ORDER, (name, rows["l2_error"], rows["order_l2"])
