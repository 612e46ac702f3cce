"""The particles put in the neighbour grid's cell order (``Numerics.sort_every``,
:mod:`fpm_taichi.flow.particle_order`): a sort is an exact permutation of everything a
step carries over, a sorted run is the unsorted one to rounding, a resumed sorted run is
bitwise the uninterrupted one, and the default sorts only from its size on."""

from dataclasses import replace

import numpy as np
import pytest
import taichi as ti
from scipy.spatial import cKDTree

from fpm_taichi.engine.field_pool import allocate
from fpm_taichi.engine.renumbering import Renumbering
from fpm_taichi.engine.state import load_padded
from fpm_taichi.flow import particle_order
from fpm_taichi.flow.projection import Stepper
from fpm_taichi.flow.scene import Numerics, Phase, Scene
from fpm_taichi.flow.shapes import Circle
from fpm_taichi.flow.simulation import run_scene
from fpm_taichi.io.output import list_frames, read_frame

CAP = 4096  # as in tests/test_flow.py: its kernels are compiled there


def _drop(sort_every, gravity=(0.0, 0.0), rtol=1e-8, preconditioner="auto"):
    """A moving heavy drop (tests/test_flow.py's), its particles sorted every
    ``sort_every`` steps; with gravity the pressure unknown is not the pressure."""
    return Scene(name="t", domain=(0, 0, 1, 1), dx=1 / 24, t_end=1.0, sigma=1.0,
                 gravity=gravity,
                 phases=(Phase("a", 1.0, 0.1),
                         Phase("b", 2.0, 0.2, region=Circle(0.5, 0.5, 0.25))),
                 velocity=lambda x, y: (0.1 * np.sin(np.pi * y), 0.05 * np.cos(np.pi * x)),
                 numerics=Numerics(manage_every=0, sort_every=sort_every, rtol=rtol,
                                   pressure_preconditioner=preconditioner))


def _cell_order(members, n, n_walls, capacity):
    """origin of cell_order from the i32 field ``members`` of n particles."""
    order = Renumbering(capacity)
    particle_order.cell_order(members, n, n_walls, order)
    assert order.n == n
    np.testing.assert_array_equal(order.absorbed.to_numpy()[:n], -1)
    return order.origin.to_numpy()[:n]


def test_the_cell_order_keeps_the_walls_first_and_takes_the_fluid_cell_by_cell():
    members = allocate(ti.i32, CAP)
    load_padded(members, [5, 0, 3, 1, 4, 2, 6])  # a cell list's order, walls 0 and 1
    np.testing.assert_array_equal(_cell_order(members, 7, 2, CAP), [0, 1, 5, 3, 4, 2, 6])
    load_padded(members, [5, 0, 3, 1, 4, 0, 6])  # 2 missing, a wall twice
    with pytest.raises(ValueError, match="members must hold each"):
        _cell_order(members, 7, 2, CAP)


def test_the_default_sorts_from_its_limit_only():
    auto = Numerics()
    limit = particle_order.SORT_FROM
    assert particle_order.sort_interval(auto, limit - 1) == 0
    assert particle_order.sort_interval(auto, limit) == particle_order.SORT_EVERY
    assert particle_order.sort_interval(Numerics(sort_every=0), 10 ** 7) == 0
    assert particle_order.sort_interval(Numerics(sort_every=3), 10) == 3
    assert [particle_order.sort_due(Numerics(sort_every=3), 10, s) for s in range(1, 7)] \
        == [False, False, True, False, False, True]
    for bad in (-1, 2.0, True, "20"):
        with pytest.raises(ValueError, match="sort_every"):
            Numerics(sort_every=bad)


def test_a_sort_permutes_everything_a_step_carries_over():
    """After two steps (so that the pressure unknown and the volumes are a step's), a
    sort is the permutation cell_order gives of x, v, p, phase, kind, normal, the
    pressure unknown and the diagnostics' volumes, the walls unchanged; the rebuilt
    cell list then holds the fluid particles in increasing index, cell by cell."""
    st = Stepper(_drop(0, gravity=(0.0, -1.0)), capacity=CAP)
    st.step()
    st.step()
    n, nw = st.n, st.n_walls
    before = st.state.to_numpy()
    unknown = st.pressure_unknown.to_numpy()[:n]
    volume = st.diagnostics.volume.to_numpy()[:n]
    st.neighbors.build(st.state.x, n)
    origin = _cell_order(st.neighbors.members, n, nw, st.capacity)
    assert not np.array_equal(origin, np.arange(n))  # the seeded order is not the cells'
    st._sort_particles()
    after = st.state.to_numpy()
    for name, values in before.items():
        np.testing.assert_array_equal(after[name], values[origin], err_msg=name)
    np.testing.assert_array_equal(origin[:nw], np.arange(nw))
    np.testing.assert_array_equal(st.pressure_unknown.to_numpy()[:n], unknown[origin])
    np.testing.assert_array_equal(st.diagnostics.volume.to_numpy()[:n], volume[origin])
    st.neighbors.build(st.state.x, n)
    members = st.neighbors.members.to_numpy()[:n]
    np.testing.assert_array_equal(members[members >= nw], np.arange(nw, n))


def _matched(a, b):
    """Particles of state b matched to those of state a by position (a sort only
    reorders them): b's index for each of a's, and the largest distance."""
    distance, index = cKDTree(b["x"]).query(a["x"])
    assert len(set(index)) == len(index)
    return index, distance.max()


def _shuffled(scene):
    """The scene's initial particles with the fluid ones in a random order."""
    p = scene.initial_particles()
    order = np.arange(p.n)
    order[p.n_walls:] = p.n_walls + np.random.default_rng(5).permutation(p.n - p.n_walls)
    return p.reordered(order)


@pytest.mark.parametrize("preconditioner", ["jacobi", "multigrid"])
def test_a_sorted_run_is_the_unsorted_one_to_rounding(preconditioner):
    """Eight steps from a shuffled cloud, sorting every second step, against eight
    without, the solves converged to 1e-12 (the two runs' solves stop at iterates that
    differ within their tolerance): the same particles within 1e-11 (measured 7.7e-14
    with Jacobi, 8.8e-14 with multigrid; a sort that lost the pairing of x and v would
    be off by a step's motion, 1e-3), velocities within 1e-10 and pressures within
    1e-10 of the largest (measured 1.6e-12 to 2.0e-12).  With multigrid the hierarchy
    built in the first step, on the shuffled order, follows the particles through the
    sorts: it is not rebuilt (not told of the sorts, its solves pass 1.5 times the
    first one's iterations and it is), and the pressure solves take as many iterations
    as without sorting within 20 % over the run (measured 277 against 261, the
    per-step counts moving by up to 9 either way with the rounding)."""
    runs, iterations = [], []
    for every in (0, 2):
        scene = _drop(every, rtol=1e-12, preconditioner=preconditioner)
        st = Stepper(scene, particles=_shuffled(scene), capacity=CAP)
        its = [st.step().solves["pressure"].iterations for _ in range(8)]
        runs.append(st.state.to_numpy())
        iterations.append(np.array(its))
        if preconditioner == "multigrid":
            assert st.pressure_multigrid.builds == 1
    plain, sorted_ = runs
    index, far = _matched(plain, sorted_)
    assert far < 1e-11
    assert np.abs(sorted_["v"][index] - plain["v"]).max() < 1e-10
    assert np.abs(sorted_["p"][index] - plain["p"]).max() < 1e-10 * np.abs(plain["p"]).max()
    np.testing.assert_array_equal(sorted_["phase"][index], plain["phase"])
    assert abs(iterations[1].sum() / iterations[0].sum() - 1) < 0.2, iterations


def test_a_resumed_sorted_run_is_bitwise_the_uninterrupted_one(tmp_path):
    """Sorting every 2 steps with gravity: 6 steps at once, and 3 then resumed to 6
    (the resumed run sorts at steps 4 and 6 as the whole one does)."""
    scene = _drop(2, gravity=(0.0, -1.0))
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    run_scene(scene, whole, frame_every=10, max_steps=6, progress=False,
              stepper=Stepper(scene, capacity=CAP))
    run_scene(scene, parts, frame_every=10, max_steps=3, progress=False,
              stepper=Stepper(scene, capacity=CAP))
    run_scene(scene, parts, frame_every=10, max_steps=6, progress=False, resume=True)
    a, b = (read_frame(list_frames(d)[-1]) for d in (whole, parts))
    assert a["step"] == b["step"] == 6
    for key in ("x", "v", "p", "q", "phase"):
        assert np.array_equal(a[key], b[key]), key
    # and the runs did sort: the unsorted run's particles are in another order
    plain = tmp_path / "plain"
    unsorted = replace(scene, numerics=replace(scene.numerics, sort_every=0))
    run_scene(unsorted, plain, frame_every=10, max_steps=6, progress=False,
              stepper=Stepper(unsorted, capacity=CAP))
    assert not np.array_equal(read_frame(list_frames(plain)[-1])["x"], a["x"])
