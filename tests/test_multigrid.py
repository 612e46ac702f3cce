"""The multigrid preconditioner of the pressure solve (fpm_taichi.engine.multigrid).

* the graph Laplacian: symmetric, its rows summing to the 1e-6 shift, on the lattice
  the ring r <= sqrt(2) dx with its weights, the periodic seam joined like the
  interior; a cloud stretched across the ring joined in every direction (the ring
  alone leaves a chain per column); wall particles joined within their ring only, one
  far from the others to its whole stencil; the density weights;
* the device V-cycle against a NumPy transcription of the module doc's cycle on the
  same hierarchy, and after follow() (a particle merged away, one inserted);
* the pressure systems of the static drop: multigrid-preconditioned BiCGSTAB reaches
  the Jacobi solve's answer in fewer iterations; slow: its iterations grow at most 1.3x
  from 2,496 to 9,600 particles and from 37,632 to 148,992 (the issue's target), where
  Jacobi's grow at least 1.6x, and are at most half Jacobi's from 9,600 up;
* a build is repeatable bit for bit and leaves NumPy's global generator as it was;
* Numerics.pressure_preconditioner: its choices, "auto", and the errors;
* slow (a Stepper each, about 10 to 25 s): a Stepper with it steps the drop as with
  Jacobi to the solver's tolerance; a resumed run is bitwise the uninterrupted one; the
  hierarchy is kept through the rising bubble's particle management.  The default
  suite drives a multigrid Stepper through ``bench step`` (tests/test_cli.py).
"""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("pyamg")

from fpm_taichi.engine import krylov, multigrid  # noqa: E402
from fpm_taichi.engine.krylov import KrylovSolver  # noqa: E402
from fpm_taichi.engine.renumbering import Renumbering  # noqa: E402
from fpm_taichi.engine.state import load_padded  # noqa: E402
from fpm_taichi.flow.projection import MULTIGRID_WALL_RING  # noqa: E402
from fpm_taichi.flow.scene import MULTIGRID_ABOVE, pressure_preconditioner  # noqa: E402


def _drop(size, preconditioner="jacobi", **numerics):
    from fpm_taichi.studies.scenes.laplace import laplace_scene

    scene = laplace_scene(radius=0.25, sigma=1.0, density_ratio=10.0, viscosity=0.1,
                          dx=0.25 / size)
    return dataclasses.replace(scene, numerics=dataclasses.replace(
        scene.numerics, pressure_preconditioner=preconditioner, **numerics))


def _lattice(m, spacing=1.0):
    g = (np.arange(m) + 0.5) * spacing
    return np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)


def _all_pairs_table(x, reach, periodic=True):
    """(index, count, start, period): a compact neighbour table of every pair closer
    than ``reach``, periodic in x with the period of the caller's lattice (or not:
    period 0)."""
    from scipy.spatial import cKDTree

    period = x[:, 0].max() + x[:, 0].min() if periodic else 0.0
    tree = cKDTree(x, boxsize=[period, 1e9]) if periodic else cKDTree(x)
    lists = tree.query_ball_point(x, reach)
    lists = [[j for j in nb if j != i] for i, nb in enumerate(lists)]
    count = np.array([len(nb) for nb in lists], np.int32)
    start = np.concatenate([[0], np.cumsum(count)]).astype(np.int32)
    index = np.concatenate(lists).astype(np.int32)
    return index, count, start, period


def _proxy(x, index, count, start, period, sector_from=0, ring=1.5, rho=None,
           spacing=0.0):
    """The proxy Laplacian with the tests' h = 3 and alpha = 6.25."""
    return multigrid.proxy_laplacian(index, count, start, x, len(x), 3.0, 6.25, period,
                                     ring, sector_from, rho, spacing)


def test_the_graph_laplacian_is_symmetric_with_rows_summing_to_the_shift():
    x = _lattice(12)
    index, count, start, period = _all_pairs_table(x, 3.0)
    L, degree = _proxy(x, index, count, start, period)
    assert abs(L - L.T).max() == 0.0
    # L 1 = D 1 - W 1: a difference of terms 1e6 times larger, so relative rounding
    # of about 1e6 eps
    np.testing.assert_allclose(L @ np.ones(len(x)),
                               degree * multigrid.DIAGONAL_SHIFT / (1 + multigrid.DIAGONAL_SHIFT),
                               rtol=1e-8)
    # inside the lattice the nearest in each sector is the ring r <= sqrt(2), joined
    # both ways, with the weights exp(-alpha r^2 / h^2) / r^2
    dense = L.toarray()
    inner = 5 * 12 + 5
    r = np.hypot(*(x - x[inner]).T)
    ring = np.flatnonzero(r < 1.5)
    np.testing.assert_array_equal(np.flatnonzero(dense[inner]), ring)
    others = ring[ring != inner]
    np.testing.assert_allclose(-dense[inner, others],
                               np.exp(-6.25 * r[others] ** 2 / 9.0) / r[others] ** 2,
                               rtol=1e-14)
    # periodic in x: every column of the lattice (fixed x) is joined like every other,
    # the seam's too
    per_row = (np.diff(L.indptr) - 1).reshape(12, 12)
    assert (per_row == per_row[5]).all()
    np.testing.assert_allclose(degree.reshape(12, 12), np.tile(degree.reshape(12, 12)[5],
                                                                (12, 1)), rtol=1e-12)
    # without the seam the columns at both ends lose the three neighbours across it
    L_walls, _ = _proxy(x, index, count, start, 0.0)
    walls = (np.diff(L_walls.indptr) - 1).reshape(12, 12)
    np.testing.assert_array_equal(walls[0], per_row[0] - np.r_[2, [3] * 10, 2])


def test_a_cloud_stretched_across_the_ring_stays_joined_in_every_direction():
    """Columns 1.6 apart of particles 0.6 apart (the rising bubble's cloud beside its
    side walls at t = 1, in dx): the ring r < 1.5 joins each column only to itself, a
    chain per column; the nearest in each sector joins every particle to the columns
    beside it, and the graph is one piece."""
    from scipy.sparse.csgraph import connected_components

    gx, gy = np.arange(8) * 1.6, np.arange(20) * 0.6
    x = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    index, count, start, _ = _all_pairs_table(x, 3.0, periodic=False)
    ring_only, _ = _proxy(x, index, count, start, 0.0, sector_from=len(x))
    assert connected_components(ring_only, directed=False)[0] == len(gx)
    L, _ = _proxy(x, index, count, start, 0.0)
    assert connected_components(L, directed=False)[0] == 1
    dense = L.toarray()
    inner = 3 * len(gy) + 10  # column 3, row 10
    for step in (-1, 1):  # the particles 1.6 to the left and to the right
        assert dense[inner, inner + step * len(gy)] < 0


def test_wall_particles_are_joined_within_the_ring_only():
    """Walls first: a row of wall particles 1.58 below a lattice, offset by half a
    spacing (the static drop's walls): a pair with a wall particle is one closer than
    the ring, so the wall row is joined to itself but not to the fluid (which the
    sectors would do), and with a ring of 1.6 it is joined to the fluid too."""
    fluid = _lattice(8)
    walls = np.stack([np.arange(8) + 1.0, np.full(8, 0.5 - 1.5)], axis=1)
    x = np.concatenate([walls, fluid])
    index, count, start, _ = _all_pairs_table(x, 3.0, periodic=False)
    L, _ = _proxy(x, index, count, start, 0.0, sector_from=len(walls))
    dense = L.toarray()
    assert (dense[:8, 8:] == 0).all() and (dense[8:, :8] == 0).all()
    assert (np.diag(dense[:8, :8], 1) < 0).all()
    wider, _ = _proxy(x, index, count, start, 0.0, sector_from=len(walls), ring=1.6)
    assert (wider.toarray()[:8, 8:] < 0).sum() >= 14  # two fluid particles each, ends one


def test_the_density_weight_is_two_over_the_sum_of_the_densities():
    """The proxy of the variable-density operator div(grad p / rho): each weight times
    2 / (rho_i + rho_j), the face density the arithmetic mean."""
    x = _lattice(10)
    index, count, start, period = _all_pairs_table(x, 3.0)
    rho = np.where(x[:, 0] < 5.0, 1.0, 10.0)
    plain, _ = _proxy(x, index, count, start, period)
    weighted, degree = _proxy(x, index, count, start, period, rho=rho)
    W0, W1 = (-(M - np.diag(M.diagonal())) for M in (plain.toarray(), weighted.toarray()))
    face = 2.0 / (rho[:, None] + rho[None, :])
    np.testing.assert_allclose(W1, W0 * face, rtol=1e-14, atol=0)
    np.testing.assert_allclose(degree, (1 + multigrid.DIAGONAL_SHIFT) * W1.sum(axis=1),
                               rtol=1e-14)


def test_pairs_closer_than_the_spacing_couple_as_if_a_spacing_apart():
    """1 / r^2 floored at dx: a pair brought to 0.3 dx is no stronger than two lattice
    neighbours (scaled by the Gaussian of its own distance), the others unchanged."""
    x = _lattice(10)
    x[55] = x[54] + (0.3, 0.0)  # squeezed beside its left neighbour
    index, count, start, period = _all_pairs_table(x, 3.0)
    plain, _ = _proxy(x, index, count, start, period)
    floored, _ = _proxy(x, index, count, start, period, spacing=1.0)
    W0, W1 = (-(M - np.diag(M.diagonal())) for M in (plain.toarray(), floored.toarray()))
    gauss = np.exp(-6.25 * 0.3 ** 2 / 3.0 ** 2)
    assert W0[54, 55] == pytest.approx(gauss / 0.3 ** 2, rel=1e-12)
    assert W1[54, 55] == pytest.approx(gauss, rel=1e-12)
    far = np.linalg.norm(x[:, None] - x[None, :], axis=2) >= 1.0
    np.testing.assert_array_equal(W1[far], W0[far])


def test_a_wall_particle_without_a_neighbour_in_its_ring_is_joined_to_its_whole_stencil():
    x = _lattice(6)
    x[0] = (-1.0, -1.0)  # 2.9 from the nearest particles, inside the stencil's reach 3
    index, count, start, _ = _all_pairs_table(x, 3.0, periodic=False)
    L, _ = _proxy(x, index, count, start, 0.0, sector_from=1)  # particle 0 a wall
    per_row = np.diff(L.indptr) - 1
    assert count[0] >= 1 and per_row[0] == count[0]  # every stencil neighbour
    reached = index[start[0]:start[0] + count[0]]
    dense = L.toarray()
    assert (dense[0, reached] < 0).all() and (dense[reached, 0] < 0).all()  # both ways
    x[0] = (100.0, 100.0)  # a particle with an empty stencil is an error
    index, count, start, _ = _all_pairs_table(x, 3.0, periodic=False)
    with pytest.raises(ValueError, match="particle 0 has no neighbour"):
        _proxy(x, index, count, start, 0.0, sector_from=1)


def _numpy_cycle(levels, coarse, scale, r):
    """The module doc's V-cycle, transcribed with SciPy's matrices."""
    def cycle(level, b):
        if level == len(levels):
            return coarse @ b
        lv = levels[level]
        x0 = lv.omega * lv.dinv * b
        x = x0 + lv.P @ cycle(level + 1, lv.R @ (b - lv.L @ x0))
        return x + lv.omega * lv.dinv * (b - lv.L @ x)

    return cycle(0, scale * r)


@pytest.fixture(scope="module")
def drop_system():
    """The pressure system of the static drop at R/dx = 12 after two steps (2,496
    particles; the shapes of the other drops here, so that their kernels compile once),
    with its Stepper."""
    from fpm_taichi.flow.projection import Stepper

    scene = _drop(12)
    stepper = Stepper(scene)
    for _ in range(2):
        stepper.step()
    return scene, stepper


def _prepared(stepper):
    """A preconditioner for the stepper's pressure system, built as the stepper builds
    its own (walls first, the density weights)."""
    mg = stepper.new_pressure_multigrid()
    mg.prepare(stepper.pressure.matrix(), stepper.state.x, stepper.fields.rho)
    return mg


def _host_hierarchy(scene, stepper):
    """(levels, coarse inverse, sizes, the matrix's diagonal, D diag(A)^-1) built on
    the host from the stepper's assembled pressure system, as prepare() builds it."""
    A, n = stepper.pressure.matrix(), stepper.n
    L, degree = multigrid.proxy_laplacian(A.index.to_numpy(), A.count.to_numpy(),
                                          A.start.to_numpy(), stepper.state.x.to_numpy()[:n],
                                          n, scene.h, scene.numerics.alpha, 0.0,
                                          MULTIGRID_WALL_RING * scene.dx, stepper.n_walls,
                                          stepper.fields.rho.to_numpy()[:n], scene.dx)
    diag = A.diag.to_numpy()[:n]
    return (*multigrid.hierarchy(L), diag, degree / diag)


def _applied(mg, stepper, r):
    """mg.apply to the vector r (through the pressure solver's fields, restored)."""
    es, n = stepper.pressure, stepper.n
    saved = es.rhs.to_numpy()
    src = saved.copy()
    src[:n] = r
    es.rhs.from_numpy(src)
    mg.apply(es.rhs, es.psi, n)
    es.rhs.from_numpy(saved)
    return es.psi.to_numpy()[:n]


def test_the_device_cycle_is_the_numpy_cycle(drop_system):
    scene, stepper = drop_system
    mg = _prepared(stepper)
    assert len(mg.level_sizes) >= 2 and mg.level_sizes[-1] <= multigrid.MAX_COARSE
    levels, coarse, sizes, _, scale = _host_hierarchy(scene, stepper)
    assert sizes == mg.level_sizes
    r = np.random.default_rng(3).standard_normal(stepper.n)
    expected = _numpy_cycle(levels, coarse, scale, r)
    got = _applied(mg, stepper, r)
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())
    # a cycle is not the identity, nor a scaling: the test can tell a broken level
    assert np.abs(got - r).max() > 0.1 * np.abs(r).max()


def test_a_build_is_repeatable_and_leaves_numpy_s_generator_alone(drop_system):
    scene, stepper = drop_system
    n = stepper.n
    np.random.seed(5)
    before = np.random.random(3)
    np.random.seed(5)
    outputs = []
    for _ in range(2):
        mg = _prepared(stepper)
        mg.apply(stepper.pressure.rhs, stepper.pressure.psi, n)
        outputs.append(stepper.pressure.psi.to_numpy()[:n].copy())
    np.testing.assert_array_equal(outputs[0], outputs[1])
    np.testing.assert_array_equal(np.random.random(3), before)


def _solve_both(scene, stepper):
    """(Jacobi SolveInfo, multigrid SolveInfo, their two solutions) of the stepper's
    assembled pressure system, each from a zero start."""
    es = stepper.pressure
    results = []
    for pre in (None, _prepared(stepper)):
        es.psi.fill(0.0)
        info = es.solve(rtol=scene.numerics.rtol, preconditioner=pre,
                        check_every=10 if pre is None else 1)
        results.append((info, es.psi.to_numpy()[:stepper.n].copy()))
    return results


def test_multigrid_reaches_the_jacobi_answer_in_fewer_iterations(drop_system):
    """At 2,496 particles 26 iterations against Jacobi's 50 (read every 10); the gap
    grows with the size (the slow tests: at most half from 9,600 particles up)."""
    scene, stepper = drop_system
    (jacobi, psi_j), (mg, psi_m) = _solve_both(scene, stepper)
    assert jacobi.converged and mg.converged
    assert mg.iterations < jacobi.iterations, (mg.iterations, jacobi.iterations)
    scale = np.abs(psi_j).max()
    assert np.abs(psi_m - psi_j).max() < 1e-5 * scale


def _iterations(size):
    from fpm_taichi.flow.projection import Stepper

    scene = _drop(size)
    stepper = Stepper(scene)
    for _ in range(2):
        stepper.step()
    (jacobi, _), (mg, _) = _solve_both(scene, stepper)
    return jacobi.iterations, mg.iterations


@pytest.mark.slow
def test_multigrid_iterations_grow_less_than_jacobi_s():
    (j12, m12), (j24, m24) = _iterations(12), _iterations(24)
    assert j24 >= 1.6 * j12, (j12, j24)  # Jacobi: about 2x per halving of dx
    assert m24 <= 1.3 * m12, (m12, m24)
    assert m24 <= 0.5 * j24, (m24, j24)


@pytest.mark.slow
def test_multigrid_iterations_grow_at_most_1_3x_from_37k_to_149k_particles():
    (j48, m48), (j96, m96) = _iterations(48), _iterations(96)
    assert j96 >= 1.6 * j48, (j48, j96)
    assert m96 <= 1.3 * m48, (m48, m96)
    assert m48 <= 0.5 * j48 and m96 <= 0.5 * j96, (m48, j48, m96, j96)


def test_the_preconditioner_choice():
    assert pressure_preconditioner(_drop(12), 10**6) == "jacobi"
    assert pressure_preconditioner(_drop(12, "multigrid"), 10) == "multigrid"
    auto = _drop(12, "auto")
    assert pressure_preconditioner(auto, MULTIGRID_ABOVE - 1) == "jacobi"
    assert pressure_preconditioner(auto, MULTIGRID_ABOVE) == "multigrid"
    flux = _drop(12, "auto", pressure_form="flux")
    assert pressure_preconditioner(flux, 10 * MULTIGRID_ABOVE) == "jacobi"
    with pytest.raises(ValueError, match="needs the FPM pressure form"):
        pressure_preconditioner(_drop(12, "multigrid", pressure_form="flux"), 10)
    with pytest.raises(ValueError, match="pressure_preconditioner must be one of"):
        _drop(12, "ilu")


@pytest.mark.slow
def test_a_stepper_with_multigrid_steps_the_drop_as_with_jacobi():
    from fpm_taichi.flow.projection import Stepper

    runs = {}
    for pre in ("jacobi", "multigrid"):
        stepper = Stepper(_drop(12, pre))
        assert stepper.pressure_preconditioner == pre
        x0 = stepper.state.x.to_numpy()[:stepper.n]
        for _ in range(3):
            report = stepper.step()
        assert report.solves["pressure"].converged
        runs[pre] = (stepper.state.x.to_numpy()[:stepper.n] - x0,
                     stepper.state.v.to_numpy()[:stepper.n],
                     stepper.pressure_multigrid)
    (moved_j, vj, _), (moved_m, vm, mg) = runs["jacobi"], runs["multigrid"]
    assert mg.builds >= 1
    # the same system solved to rtol = 1e-8 both ways: the moves and velocities agree
    # to far better than they are large (measured: 7e-10 of the velocity)
    assert np.abs(moved_m - moved_j).max() < 1e-6 * np.abs(moved_j).max()
    assert np.abs(vm - vj).max() < 1e-6 * np.abs(vj).max()


def _renumbering(origin, capacity):
    """A Renumbering of len(origin) particles given on the host."""
    r = Renumbering(capacity)
    load_padded(r.origin, origin)
    r.n = len(origin)
    return r


def test_follow_maps_the_cycle_onto_the_changed_particles(drop_system):
    scene, stepper = drop_system
    n = stepper.n
    mg = _prepared(stepper)
    levels, coarse, _, diag, scale = _host_hierarchy(scene, stepper)
    # particle 1500 merged away, one inserted at the end: n particles again
    origin = np.concatenate([np.delete(np.arange(n), 1500), [-1]])
    mg.follow(_renumbering(origin, stepper.capacity))
    assert mg.builds == 1 and mg.size == n
    r = np.random.default_rng(4).standard_normal(n)
    on_built = np.zeros(n)
    on_built[origin[:-1]] = r[:-1]
    y = _numpy_cycle(levels, coarse, scale, on_built)
    expected = np.concatenate([y[origin[:-1]], [r[-1] / diag[-1]]])
    np.testing.assert_allclose(_applied(mg, stepper, r), expected, rtol=1e-10,
                               atol=1e-10 * np.abs(expected).max())
    # a second change composes with the first; a new build forgets both
    mg.follow(_renumbering(np.arange(n - 1), stepper.capacity))
    np.testing.assert_array_equal(mg.built_of, origin[:-1])
    mg.invalidate()
    mg.prepare(stepper.pressure.matrix(), stepper.state.x, stepper.fields.rho)
    assert mg.builds == 2 and mg.built_of is None


def _solved(stepper, mg, serial_below):
    """(SolveInfo, psi) of the stepper's pressure system from a zero start with the
    preconditioner ``mg``, the Krylov iterations serial below ``serial_below``."""
    es = stepper.pressure
    krylov.set_serial_below(serial_below)
    try:
        es.psi.fill(0.0)
        info = es.solve(rtol=1e-8, preconditioner=mg, check_every=1)
    finally:
        krylov.set_serial_below(None)
    return info, es.psi.to_numpy()[:stepper.n].copy()


def test_the_serial_cycle_solves_bit_for_bit_as_the_parallel_one(drop_system):
    """The whole multigrid-preconditioned BiCGSTAB on one thread (the CPU below
    SERIAL_BELOW_CPU) against the parallel kernels, on the built particles and after
    a change of particles (follow: one merged away, one inserted)."""
    scene, stepper = drop_system
    n = stepper.n
    mg = _prepared(stepper)
    assert KrylovSolver(n).is_serial(n, mg)
    assert not KrylovSolver(n, serial_below=0).is_serial(n, mg)
    for change in (None, np.concatenate([np.delete(np.arange(n), 700), [-1]])):
        if change is not None:
            mg.follow(_renumbering(change, stepper.capacity))
        (parallel, psi_p), (serial, psi_s) = (_solved(stepper, mg, limit)
                                              for limit in (0, n + 1))
        assert parallel.converged and serial.converged
        assert serial.iterations == parallel.iterations
        np.testing.assert_array_equal(psi_s, psi_p)
    with pytest.raises(ValueError, match="the system has"):
        mg.serial_form(n - 1)


@pytest.mark.slow
def test_a_stepper_keeps_its_hierarchy_through_particle_management():
    """The rising bubble at dx = 1/20 manages particles from its tenth step on (five of
    its first 14 steps): the hierarchy follows them instead of being rebuilt each time,
    and every solve converges."""
    from fpm_taichi.flow.projection import Stepper
    from fpm_taichi.studies.scenes.rising_bubble import rising_bubble_scene

    scene = rising_bubble_scene(dx=1 / 20)
    scene = dataclasses.replace(scene, numerics=dataclasses.replace(
        scene.numerics, pressure_preconditioner="multigrid"))
    stepper = Stepper(scene)
    managed = 0
    for _ in range(14):
        report = stepper.step()
        assert report.solves["pressure"].converged
        managed += bool(report.inserted or report.merged)
    mg = stepper.pressure_multigrid
    assert managed >= 4
    assert mg.builds < managed
    assert mg.size == stepper.n


@pytest.mark.slow
def test_a_resumed_multigrid_run_is_bitwise_the_uninterrupted_one(tmp_path):
    """Each frame makes the next solve build the hierarchy afresh, as a run resumed
    from that frame does: the two runs stay bitwise the same (with the hierarchy built
    once and kept, the resumed run's solves differ in the last digits)."""
    from fpm_taichi.flow.simulation import run_scene
    from fpm_taichi.io.output import list_frames, read_frame

    scene = _drop(12, "multigrid")
    run_scene(scene, tmp_path / "whole", frame_every=3, max_steps=6, progress=False)
    run_scene(scene, tmp_path / "parts", frame_every=3, max_steps=3, progress=False)
    run_scene(scene, tmp_path / "parts", frame_every=3, max_steps=6, progress=False,
              resume=True)
    a, b = (read_frame(list_frames(tmp_path / name)[-1]) for name in ("whole", "parts"))
    assert a["step"] == b["step"] == 6
    for key in ("x", "v", "p"):
        assert np.array_equal(a[key], b[key]), key


def test_the_coarse_levels_in_one_serial_launch_are_the_parallel_cycle_bit_for_bit(
        drop_system, monkeypatch):
    """On the CPU the parallel cycle runs its levels from the first below
    SERIAL_LEVEL_BELOW rows in one launch on one thread (_coarse_levels): the same
    result, bit for bit, as every level's parallel launches, with the levels from 1
    on serial and from 2 on (a hierarchy of four levels: the coarsest cut to 30
    unknowns)."""
    scene, stepper = drop_system
    monkeypatch.setattr(multigrid, "MAX_COARSE", 30)
    mg = _prepared(stepper)
    levels = len(mg.level_sizes) - 1  # levels above the dense one
    assert levels >= 3 and mg._serial_from == 1  # 2,496 particles: all but the finest
    r = np.random.default_rng(5).standard_normal(stepper.n)
    results = {}
    for serial_from in (1, 2, levels):
        mg._serial_from = serial_from
        results[serial_from] = _applied(mg, stepper, r)
    for serial_from in (1, 2):
        np.testing.assert_array_equal(results[serial_from], results[levels])
    assert np.abs(results[levels] - r).max() > 0.1 * np.abs(r).max()  # not a copy
