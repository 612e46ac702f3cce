"""NeighborList against an O(N^2) NumPy brute force.

The brute force applies the package's own acceptance rule in the same floating-point
arithmetic: d = x_j - x_i (minimum image in periodic x), accept j != i when
d_x * d_x + d_y * d_y <= h * h.  Every comparison is exact set equality per particle,
plus "no duplicates", so a single missed, extra or repeated neighbour fails.

Kernel instantiations cost ~0.5 s each, so one state and two lists (bounded and
periodic box) are allocated per module and refilled by every test; the radius is changed
with ``set_radius`` (the bounded list is created with its finest radius first, so the
cell tables never need to grow except where a test wants exactly that).
"""

import numpy as np
import pytest

from fpm_taichi.engine import clouds
from fpm_taichi.engine.domain import Box
from fpm_taichi.engine.neighbors import NeighborList, NonFinitePosition
from fpm_taichi.engine.state import ParticleState

CAP = 4096
H = 0.05  # default radius of the shared lists
H_FINE = 0.03  # finest radius any test uses on the shared bounded list


# -- helpers ------------------------------------------------------------------------
def brute_force(x, h, period=0.0):
    """Neighbour sets by the definition: j != i, |x_j - x_i| <= h (minimum image)."""
    x = np.asarray(x, np.float64)
    d = x[None, :, :] - x[:, None, :]  # d[i, j] = x_j - x_i, as the kernels compute it
    if period > 0.0:
        d[..., 0] -= period * np.round(d[..., 0] / period)
    r2 = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
    near = r2 <= h * h
    np.fill_diagonal(near, False)
    return [np.flatnonzero(row) for row in near]


def assert_exact(nl, x, period=0.0):
    """The list equals the brute force, particle by particle, without duplicates."""
    lists = nl.to_lists()
    assert len(lists) == len(x)
    expected = brute_force(x, nl.h, period)
    counts = nl.counts()
    bad = []
    for i, (got, want) in enumerate(zip(lists, expected)):
        assert counts[i] == len(got)
        if len(np.unique(got)) != len(got) or not np.array_equal(np.sort(got), want):
            bad.append(i)
    if bad:
        i = bad[0]
        raise AssertionError(
            f"{len(bad)} particles have wrong neighbour sets; first: particle {i} at "
            f"{tuple(x[i])}: got {sorted(lists[i].tolist())}, want {expected[i].tolist()}")
    return expected


def build(state, nl, x, h=None):
    if h is not None and h != nl.h:
        nl.set_radius(h)
    state.set_particles(x)
    nl.build(state.x, len(x))


# -- fixtures -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def state():
    return ParticleState(CAP)


@pytest.fixture(scope="module")
def box():
    return Box(0.0, 0.0, 1.0, 1.0)


@pytest.fixture(scope="module")
def nl(box):
    # built with the finest radius first so later set_radius calls reuse the tables;
    # room for 64 a particle leaves room for every cloud below, so growth happens only
    # where tested
    lst = NeighborList(CAP, box, H_FINE, room=64)
    lst.set_radius(H)
    return lst


@pytest.fixture(scope="module")
def pbox():
    return Box(0.0, 0.0, 1.0, 0.5, periodic_x=True)


@pytest.fixture(scope="module")
def pnl(pbox):
    return NeighborList(CAP, pbox, H, room=64)


# -- (a) uniform random clouds ------------------------------------------------------
@pytest.mark.parametrize("n, seed", [(1500, 0), (3000, 1), (7, 2), (1, 3)])
def test_uniform_random_cloud(state, nl, n, seed):
    x = np.random.default_rng(seed).uniform(0.0, 1.0, (n, 2))
    build(state, nl, x, H)
    expected = assert_exact(nl, x)
    if n > 1000:  # the data really exercises the search
        assert sum(len(e) for e in expected) > 10 * n


def test_empty_build(state, nl):
    build(state, nl, np.zeros((0, 2)), H)
    assert nl.n == 0
    assert nl.to_lists() == []


def test_n_out_of_range(state, nl):
    with pytest.raises(ValueError, match="n must be in"):
        nl.build(state.x, CAP + 1)
    with pytest.raises(ValueError, match="n must be in"):
        nl.build(state.x, -1)


# -- (b) jittered lattices with walls -----------------------------------------------
@pytest.mark.parametrize("m, factor, jitter",
                         [(40, 2.0, 0.3), (50, 2.5, 0.45), (30, 1.2, 0.0)])
def test_jittered_box(state, nl, box, m, factor, jitter):
    cloud = clouds.jittered_box(box, m, jitter=jitter, seed=m)
    h = factor * cloud.dx
    build(state, nl, cloud.x, h)
    expected = assert_exact(nl, cloud.x)
    # wall particles (on x = 0, 1 and y = 0, 1) must be found too
    walls = np.flatnonzero(cloud.kind == 1)
    assert all(len(expected[i]) > 0 for i in walls)


# -- (c) particles exactly on cell borders, pairs at distance exactly h ---------------
def border_lines(box, ncx, ncy, spacing):
    """Points on every cell border line of an ncx x ncy grid over ``box`` (the far
    walls included), ``spacing`` apart along each line."""
    bx = box.x0 + np.arange(ncx + 1) * (box.width / ncx)
    by = box.y0 + np.arange(ncy + 1) * (box.height / ncy)
    along_x = np.arange(box.x0, box.x1 + spacing / 2, spacing)
    along_y = np.arange(box.y0, box.y1 + spacing / 2, spacing)
    pts = [np.column_stack([np.full_like(along_y, b), along_y]) for b in bx]
    pts += [np.column_stack([along_x, np.full_like(along_x, b)]) for b in by]
    return np.concatenate(pts)


def test_cell_borders_dyadic(state, nl, box):
    """h = 1/8 in the unit box: every coordinate of the 1/32 lattice is exact in
    binary, the lattice contains the cell borders of an 8 x 8 grid of cells exactly h
    wide, the far walls (x = 1, y = 1), and pairs at distance exactly h (4 spacings).
    Points on the borders of the grid actually in use are added in case the list chose
    other cells."""
    g = np.arange(33) / 32.0
    X, Y = np.meshgrid(g, g)
    nl.set_radius(0.125)
    x = np.concatenate([np.column_stack([X.ravel(), Y.ravel()]),
                        border_lines(box, nl.ncx, nl.ncy, 0.125)])
    x = np.unique(x, axis=0)
    build(state, nl, x, 0.125)
    expected = assert_exact(nl, x)
    # the particle at (0.25, 0.25) (a cell corner) sees (0.375, 0.25) at exactly h
    i = int(np.flatnonzero((x[:, 0] == 0.25) & (x[:, 1] == 0.25))[0])
    j = int(np.flatnonzero((x[:, 0] == 0.375) & (x[:, 1] == 0.25))[0])
    assert j in expected[i]


def test_cell_borders_diagonal_exact_h(state):
    """3-4-5 pairs: h = 5/16, d = (3/16, 4/16) has |d| = h exactly in binary.  The box
    is 4 h wide, so a 4 x 4 grid has its borders on the 1/16 lattice; border points of
    the grid actually in use are added as well."""
    box = Box(0.0, 0.0, 1.25, 1.25)
    lst = NeighborList(CAP, box, 0.3125, room=64)
    g = np.arange(21) / 16.0
    X, Y = np.meshgrid(g, g)
    x = np.concatenate([np.column_stack([X.ravel(), Y.ravel()]),
                        border_lines(box, lst.ncx, lst.ncy, 0.3125 / 5)])
    x = np.unique(x, axis=0)
    build(state, lst, x)
    expected = assert_exact(lst, x)
    i = int(np.flatnonzero((x[:, 0] == 0.3125) & (x[:, 1] == 0.3125))[0])
    j = int(np.flatnonzero((x[:, 0] == 0.5) & (x[:, 1] == 0.5625))[0])  # d = (3, 4)/16
    assert j in expected[i]


def _straddling_pairs(h, ncells, axis, other=0.5, ulps=3):
    """Points within a few ulps of every interior border k / ncells of a unit-length
    axis, and of border + h; ``other`` is the constant other coordinate."""
    xs = []
    for k in range(1, ncells):
        border = k / ncells
        a_values = [border]
        for direction in (-np.inf, np.inf):
            a = border
            for _ in range(ulps):
                a = np.nextafter(a, direction)
                a_values.append(a)
        for a in a_values:
            xs.append(a)
            b = a + h
            xs.append(b)
            for direction in (-np.inf, np.inf):
                bb = b
                for _ in range(2):
                    bb = np.nextafter(bb, direction)
                    xs.append(bb)
    xs = np.unique(np.array(xs))
    x = np.column_stack([xs, np.full_like(xs, other)])
    return x[:, ::-1].copy() if axis == 1 else x


@pytest.mark.parametrize("axis", [0, 1])
def test_pairs_within_rounding_of_h_across_cell_borders(state, nl, axis):
    """Pairs at distance h (to within a few ulps) straddling the list's cell borders.

    With h = 0.05 in the unit box, int(1 / h) = 20 cells of exact width 1/20, which is
    *smaller* than the double 0.05 (= 0.05000000000000000277); so a pair at computed
    distance <= h can lie two cells apart (e.g. x = 0.09999999999999999 in cell 1 and
    x = 0.15 in cell 3) and a 3 x 3 cell scan misses it.  The list's cells are therefore
    wider than h by a rounding margin (this test caught the bug when they were not).
    """
    nl.set_radius(H)
    x = _straddling_pairs(H, nl.ncx if axis == 0 else nl.ncy, axis)
    build(state, nl, x, H)
    assert_exact(nl, x)


def test_pairs_within_rounding_of_h_across_cell_borders_periodic(state, pnl, pbox):
    """The same in periodic x (the borders include the seam's neighbours)."""
    x = _straddling_pairs(H, pnl.ncx, 0, other=0.25)
    x[:, 0] = np.where(x[:, 0] >= 1.0, x[:, 0] - 1.0, x[:, 0])
    build(state, pnl, x, H)
    assert_exact(pnl, x, pbox.period)


# -- (d) periodic x -----------------------------------------------------------------
def test_periodic_random_with_seam(state, pnl, pbox):
    rng = np.random.default_rng(5)
    bulk = rng.uniform([0.0, 0.0], [1.0, 0.5], (1200, 2))
    seam = np.concatenate([rng.uniform([0.0, 0.0], [0.03, 0.5], (100, 2)),
                           rng.uniform([0.97, 0.0], [1.0, 0.5], (100, 2))])
    exact = np.array([[0.0, 0.25], [1.0, 0.3], [0.999, 0.25], [0.05, 0.25],
                      [0.95, 0.25], [1.0 - 0.05, 0.4], [0.0, 0.4]])
    x = np.concatenate([bulk, seam, exact])
    build(state, pnl, x)
    expected = assert_exact(pnl, x, pbox.period)
    # the data has pairs that are neighbours only through the seam
    plain = brute_force(x, pnl.h)
    seam_pairs = sum(len(set(e) - set(p)) for e, p in zip(expected, plain))
    assert seam_pairs > 100
    # (0, 0.25) sees (0.999, 0.25) through the seam and (0.05, 0.25) at exactly h;
    # (1.0, 0.3), binned into the first cell column, sees (0.0, 0.25) only through
    # the seam (d_x = -1 wraps to 0)
    n0 = len(bulk) + len(seam)
    assert n0 + 2 in expected[n0] and n0 + 3 in expected[n0]
    assert n0 in expected[n0 + 1]


def test_periodic_jittered_box(state, pnl):
    box = Box(0.0, 0.0, 1.0, 0.5, periodic_x=True)
    cloud = clouds.jittered_box(box, 40, seed=7)
    build(state, pnl, cloud.x, 2.2 * cloud.dx)
    assert_exact(pnl, cloud.x, box.period)


def test_periodic_positions_outside_period(state, pnl, pbox):
    """Unwrapped x (one period either side) are binned by wrapping."""
    rng = np.random.default_rng(11)
    x = rng.uniform([-1.0, 0.0], [2.0, 0.5], (1500, 2))
    build(state, pnl, x, H)
    assert_exact(pnl, x, pbox.period)


def test_periodic_box_barely_3h_wide_has_no_duplicates(state, pnl, pbox):
    """Width 1 and h = 0.33333333333333337: 3 h == 1.0 in floating point, so the
    >= 3 h check passes, but int(1 / h) = int(2.9999999999999996) = 2 cells.  With two
    cells, the scan at offsets -1 and +1 visits the same cell twice and every neighbour
    in the other cell is listed twice.  The check is therefore on the number of cells,
    ncx >= 3 (this test caught the bug when it was on the width)."""
    h = 0.33333333333333337
    assert not pbox.width < 3 * h  # the constructor's check passes
    x = np.array([[0.4, 0.25], [0.7, 0.25], [0.1, 0.1]])
    build(state, pnl, x, h)
    try:
        assert_exact(pnl, x, pbox.period)
    finally:
        pnl.set_radius(H)


# -- (e) particles slightly outside the box -----------------------------------------
def test_particles_outside_box(state, nl):
    rng = np.random.default_rng(13)
    inside = rng.uniform(0.0, 1.0, (1200, 2))
    outside = rng.uniform(-0.1, 1.1, (800, 2))
    ring = np.array([[-0.02, 0.5], [0.01, 0.5], [1.03, 0.5], [0.99, 0.5], [0.5, -0.04],
                     [0.5, 0.005], [1.02, 1.02], [0.98, 0.99], [-0.03, -0.03],
                     [0.005, 0.01]])
    x = np.concatenate([inside, outside, ring])
    build(state, nl, x, H)
    expected = assert_exact(nl, x)
    out_idx = np.flatnonzero((x < 0).any(axis=1) | (x > 1).any(axis=1))
    # the data really has many neighbours of outside particles (the exactness above is
    # what matters; this guards against a cloud that tests nothing)
    assert len(out_idx) > 100 and sum(len(expected[i]) for i in out_idx) > 2 * len(out_idx)
    k = len(inside) + len(outside)
    assert k + 1 in expected[k] and k + 3 in expected[k + 2]  # across the wall line


# -- determinism, growth, errors, radius changes --------------------------------------
def test_order_is_deterministic(state, nl):
    rng = np.random.default_rng(17)
    x = rng.uniform(0.0, 1.0, (3000, 2))
    build(state, nl, x, H)
    first = nl.to_lists()
    other = rng.uniform(0.0, 1.0, (2500, 2))  # something else in between
    build(state, nl, other, H)
    build(state, nl, x, H)
    second = nl.to_lists()
    assert len(first) == len(second)
    assert all(np.array_equal(a, b) for a, b in zip(first, second))
    # and the stored order is the documented one: by cell (scan order), then index;
    # within one cell the indices are increasing
    cell = (np.clip(np.floor(x[:, 1] * nl.ncy), 0, nl.ncy - 1) * nl.ncx
            + np.clip(np.floor(x[:, 0] * nl.ncx), 0, nl.ncx - 1))
    for lst in first[:200]:
        for a, b in zip(lst[:-1], lst[1:]):
            if cell[a] == cell[b]:
                assert a < b


def test_table_grows_automatically(state, box):
    lst = NeighborList(CAP, box, H, room=4)
    gen0 = lst.generation
    x = np.random.default_rng(19).uniform(0.0, 1.0, (2500, 2))
    build(state, lst, x)
    assert lst.grown == 1
    assert lst.generation == gen0 + 1
    assert lst.entries >= lst.counts().sum() > 4 * CAP
    assert_exact(lst, x)


def test_a_crowded_particle_does_not_reallocate_the_table(state, box):
    """The table bounds the total, not a particle's count: a cluster where a few
    particles have 8 times the room per particle fits without a reallocation (which
    would compile every kernel that reads the table again)."""
    lst = NeighborList(CAP, box, H, room=8)
    rng = np.random.default_rng(31)
    sparse = rng.uniform(0.0, 1.0, (300, 2))
    cluster = 0.5 + rng.uniform(-0.2 * H, 0.2 * H, (80, 2))
    x = np.concatenate([sparse, cluster])
    gen0 = lst.generation
    build(state, lst, x)
    assert lst.counts().max() > 8 * 8
    assert lst.counts().sum() <= 8 * CAP
    assert lst.grown == 0 and lst.generation == gen0
    assert_exact(lst, x)


def test_nan_position_names_particle(state, nl):
    x = np.random.default_rng(23).uniform(0.0, 1.0, (500, 2))
    state.set_particles(x)  # set_particles rejects NaN: write into the field directly
    state.x[417] = [0.5, float("nan")]
    state.x[123] = [float("nan"), 0.5]
    with pytest.raises(NonFinitePosition, match=r"particle 123\b"):
        nl.build(state.x, 500)
    state.x[123] = [0.5, 0.5]
    state.x[417] = [float("inf"), 0.5]
    with pytest.raises(NonFinitePosition, match=r"particle 417\b"):
        nl.build(state.x, 500)
    state.x[417] = [0.5, -float("inf")]
    with pytest.raises(NonFinitePosition, match=r"particle 417\b"):
        nl.build(state.x, 500)


def test_periodic_box_too_narrow_raises(state, pnl):
    with pytest.raises(ValueError, match="3 h"):
        pnl.set_radius(0.34)  # width 1 < 3 * 0.34
    assert pnl.h == H  # unchanged, still usable
    with pytest.raises(ValueError, match="3 h"):
        NeighborList(16, Box(0.0, 0.0, 0.12, 1.0, periodic_x=True), 0.05)
    # just over 3 h is allowed and correct
    x = np.random.default_rng(29).uniform([0.0, 0.0], [1.0, 0.5], (300, 2))
    build(state, pnl, x, 0.33)
    try:
        assert_exact(pnl, x, 1.0)
    finally:
        pnl.set_radius(H)


@pytest.mark.parametrize("h", [0.0, -0.1, float("nan"), float("inf"), "0.1", None])
def test_bad_radius_raises(nl, h):
    before = (nl.h, nl.ncx, nl.ncy)
    with pytest.raises(ValueError, match="h must be"):
        nl.set_radius(h)
    assert (nl.h, nl.ncx, nl.ncy) == before


def test_bad_radius_in_constructor(box):
    with pytest.raises(ValueError, match="h must be"):
        NeighborList(16, box, 0.0)
    for room in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="room must be"):
            NeighborList(16, box, 0.1, room=room)


@pytest.mark.parametrize("h", [0.08, H_FINE, 0.13, 0.02, H])
def test_set_radius_then_rebuild(state, nl, h):
    x = np.random.default_rng(31).uniform(0.0, 1.0, (2000, 2))
    build(state, nl, x, H)
    nl.set_radius(h)
    nl.build(state.x, len(x))
    assert nl.h == h
    assert 1.0 / nl.ncx >= h and 1.0 / nl.ncy >= h  # cells at least h wide
    assert_exact(nl, x)
    nl.set_radius(H)


@pytest.mark.parametrize("serial", [False, True])
def test_the_blocked_prefix_sum_matches_numpy_across_block_edges(serial):
    """exclusive_scan (the cells' and the table's starts) on counts of every size around
    the block edges: the last block filled partly or wholly; its loops in parallel or
    on one thread."""
    import taichi as ti

    from fpm_taichi.engine.neighbors import SCAN_BLOCK, exclusive_scan, scan_blocks

    top = 5 * SCAN_BLOCK + 3
    counts = ti.field(ti.i32, top)
    starts = ti.field(ti.i32, top + 1)
    blocks = ti.field(ti.i32, scan_blocks(top))
    values = np.random.default_rng(41).integers(0, 60, top).astype(np.int32)
    counts.from_numpy(values)
    for n in (0, 1, SCAN_BLOCK - 1, SCAN_BLOCK, SCAN_BLOCK + 1, 3 * SCAN_BLOCK, top):
        starts.fill(-1)
        exclusive_scan(counts, starts, blocks, n, serial)
        want = np.concatenate([[0], np.cumsum(values[:n])])
        np.testing.assert_array_equal(starts.to_numpy()[:n + 1], want)


def test_binning_on_one_thread_gives_the_parallel_table(state, nl):
    """CellGrid.bin on one thread (the CPU's way below SERIAL_CELLS_BELOW_CPU) and in
    parallel give the same cells, starts and members, each cell's members sorted by
    index, on a random cloud of many particles a cell; and serial_cells says which."""
    from fpm_taichi.engine import neighbors

    x = np.random.default_rng(53).uniform(0.0, 1.0, (CAP, 2))
    build(state, nl, x)
    assert neighbors.serial_cells(neighbors.SERIAL_CELLS_BELOW_CPU - 1)
    assert not neighbors.serial_cells(neighbors.SERIAL_CELLS_BELOW_CPU)
    tables = []
    for serial in (False, True):
        nl.members.fill(-1)
        nl.bin(state.x, CAP, serial)
        start = nl.cell_start.to_numpy()[:nl.ncell + 1]
        tables.append((nl.cell_of.to_numpy()[:CAP], start, nl.members.to_numpy()[:CAP]))
    (cell_p, start_p, members_p), (cell_s, start_s, members_s) = tables
    assert np.array_equal(cell_p, cell_s) and np.array_equal(start_p, start_s)
    assert np.array_equal(members_p, members_s)
    for c in range(nl.ncell):
        inside = members_s[start_s[c]:start_s[c + 1]]
        assert np.all(np.diff(inside) > 0) and np.all(cell_s[inside] == c)
    assert start_s[-1] == CAP
