"""Particle management (:mod:`fpm_taichi.flow.management`): hole filling on stretched
lattices (``Numerics.hole_radius``), what a filled hole and a merged pair carry.

A flow that stretches the cloud along one axis and compresses it along the other keeps
the area per particle but not its shape: a lattice with columns 2 dx apart and rows
dx / 2 apart has no empty disc of radius 1.2 dx (the largest is about 1.03 dx), so a
hole radius of 0.4 h = 1.2 dx never refills it, while its least-squares stencils see
three columns.  The default 0.33 h = 0.99 dx finds those holes, between the columns,
and none in the unstretched or jittered lattice (nor below a stretch of about 1.95)."""

import numpy as np
import pytest

from fpm_taichi.engine.domain import Box
from fpm_taichi.flow.management import ParticleManager
from fpm_taichi.engine.neighbors import NeighborList
from fpm_taichi.flow.scene import Numerics
from fpm_taichi.engine.state import ParticleState

DX = 1 / 32
H = 3 * DX
CAP = 4096


def _lattice(stretch: float, jitter: float = 0.0):
    """Fluid particles on [0, 1]^2: columns stretch dx apart, rows dx / stretch apart,
    each moved by a uniform random offset of up to ``jitter`` dx."""
    xs = np.arange(0.5 * stretch * DX, 1.0, stretch * DX)
    ys = np.arange(0.5 * DX / stretch, 1.0, DX / stretch)
    x = np.array(np.meshgrid(xs, ys)).reshape(2, -1).T
    return x + np.random.default_rng(3).uniform(-jitter, jitter, x.shape) * DX


def _manage(x, box=Box(0.0, 0.0, 1.0, 1.0), hole_radius=None, n_phases=1, **fields):
    """(state after one management pass, inserted, merged) for fluid particles at x
    with the NumPy ``fields`` (v, p, phase) of ParticleState.set_particles."""
    state = ParticleState(CAP)
    state.set_particles(x, **fields)
    neighbors = NeighborList(CAP, box, H)
    neighbors.build(state.x, state.n)
    numerics = Numerics() if hole_radius is None else Numerics(hole_radius=hole_radius)
    manager = ParticleManager(CAP, neighbors, numerics, H, DX, n_phases)
    inserted, merged = manager.manage(state)
    return state, inserted, merged


def _inserted(x, hole_radius):
    """(how many particles hole filling inserts more than 2 dx inside the box, where
    they are); the lattices do not fit the box exactly, so its edges have gaps."""
    n = len(x)
    state, _, merged = _manage(x, hole_radius=hole_radius)
    assert merged == 0
    new = state.x.to_numpy()[n:state.n]
    interior = np.all((new > 2 * DX) & (new < 1 - 2 * DX), axis=1)
    return int(interior.sum()), new[interior]


@pytest.mark.parametrize("stretch, jitter", [(1.0, 0.0), (1.0, 0.2), (1.6, 0.0),
                                             (1.95, 0.0)])
def test_no_holes_in_a_lattice_that_is_not_stretched_twofold(stretch, jitter):
    inserted, _ = _inserted(_lattice(stretch, jitter), Numerics().hole_radius)
    assert inserted == 0


def test_a_twofold_stretched_lattice_is_refilled_between_its_columns():
    x = _lattice(2.0)
    old, _ = _inserted(x, 0.4)
    assert old == 0  # what the old default did: nothing
    inserted, new = _inserted(x, Numerics().hole_radius)
    assert inserted > 20  # (the candidates one step takes are capped)
    # between two columns (columns at odd multiples of dx), not on them
    offset = np.abs((new[:, 0] / DX) % 2.0 - 1.0)
    assert np.all(offset > 0.9)


def _lattice_with_a_hole(centre, radius):
    """The regular lattice of spacing DX on [0, 1]^2 without the particles closer than
    ``radius`` to ``centre``."""
    x = _lattice(1.0)
    return x[np.linalg.norm(x - centre, axis=1) >= radius]


def _shepard_at_candidates(new, x, fields, r_hole):
    """The values hole filling should give the new particles at ``new``: each is a
    candidate x_i + r_hole (cos t, sin t), t = 0, 60, ..., 300 degrees, of a particle
    i (the first in the order i, t when several give it), and takes the Shepard average
    sum_j w_j f_j / sum_j w_j over i and its neighbours (|x_j - x_i| <= h), with
    w_j = exp(-alpha |c - x_j|^2 / h^2) taken from the candidate c."""
    alpha = Numerics().alpha
    angles = np.arange(6) * (2 * np.pi / 6)
    out = {name: [] for name in fields}
    for c in new:
        sources = []
        for k, t in enumerate(angles):
            source = c - r_hole * np.array([np.cos(t), np.sin(t)])
            hit = np.flatnonzero(np.abs(x - source).max(axis=1) < 1e-12)
            sources += [(int(i), k) for i in hit]
        i, _ = min(sources)
        near = np.linalg.norm(x - x[i], axis=1) <= H
        w = np.exp(-alpha * np.sum((x[near] - c) ** 2, axis=1) / H ** 2)
        for name, f in fields.items():
            out[name].append(np.tensordot(w, f[near], axes=1) / w.sum())
    return {name: np.array(values) for name, values in out.items()}


def test_a_hole_is_filled_inside_it_with_the_shepard_values_and_phase_around_it():
    """A disc of radius 2 dx emptied in the middle of the phase-1 half, with linear
    velocity and pressure fields.  The new particles lie in the disc, at least
    hole_radius h from every particle; their velocity and pressure are the Shepard
    averages around their candidate points (to rounding), so within |grad f| h of the
    linear fields (the average is the field at the weighted centroid of the
    neighbours, within h of the new particle); their phase is the one around the
    hole."""
    centre, radius = np.array([0.7, 0.5]), 2.0 * DX
    x = _lattice_with_a_hole(centre, radius)
    grad_v = np.array([[0.4, -0.3], [0.2, 0.5]])
    v = np.array([0.3, -0.2]) + x @ grad_v.T
    grad_p = np.array([1.5, -0.5])
    p = 2.0 + x @ grad_p
    phase = (x[:, 0] > 0.5).astype(np.int32)
    state, inserted, merged = _manage(x, n_phases=2, v=v, p=p, phase=phase)
    assert merged == 0
    data = state.to_numpy()
    n = len(x)
    in_hole = np.linalg.norm(data["x"][n:] - centre, axis=1) < radius
    new = data["x"][n:][in_hole]
    assert len(new) >= 4  # the disc held 12 lattice points
    r_hole = Numerics().hole_radius * H
    gaps = np.linalg.norm(new[:, None, :] - x[None, :, :], axis=-1).min(axis=1)
    assert np.all(gaps >= r_hole * (1 - 1e-12))
    expected = _shepard_at_candidates(new, x, {"v": v, "p": p}, r_hole)
    np.testing.assert_allclose(data["v"][n:][in_hole], expected["v"], rtol=0, atol=1e-13)
    np.testing.assert_allclose(data["p"][n:][in_hole], expected["p"], rtol=0, atol=1e-13)
    exact_v = np.array([0.3, -0.2]) + new @ grad_v.T
    assert np.all(np.linalg.norm(data["v"][n:][in_hole] - exact_v, axis=1)
                  <= np.linalg.norm(grad_v, 2) * H)
    exact_p = 2.0 + new @ grad_p
    assert np.all(np.abs(data["p"][n:][in_hole] - exact_p) <= np.linalg.norm(grad_p) * H)
    assert np.all(data["phase"][n:][in_hole] == 1)
    # everything else is untouched
    np.testing.assert_array_equal(data["x"][:n], x)
    np.testing.assert_array_equal(data["p"][:n], p)


def test_no_hole_is_found_in_the_full_lattice():
    """The negative control of the test above: the same lattice without the hole."""
    x = _lattice(1.0)
    state, inserted, merged = _manage(x)
    interior = np.all((state.x.to_numpy()[len(x):state.n] > 2 * DX)
                      & (state.x.to_numpy()[len(x):state.n] < 1 - 2 * DX), axis=1)
    assert merged == 0 and interior.sum() == 0


def _lattice_with_a_pair(centre, period=None):
    """The regular lattice without its particles within 0.6 dx of ``centre`` (two),
    and two particles 0.1 h apart there, centre -+ (0.05 h, 0) (wrapped into the
    period), last."""
    x = _lattice(1.0)
    d = x - centre
    if period:
        d[:, 0] -= period * np.round(d[:, 0] / period)
    x = x[np.linalg.norm(d, axis=1) > 0.6 * DX]
    pair = centre + np.array([[-0.05 * H, 0.0], [0.05 * H, 0.0]])
    if period:
        pair[:, 0] %= period
    return np.vstack([x, pair])


@pytest.mark.parametrize("periodic", [False, True])
def test_a_merged_pair_keeps_its_centroid_mean_velocity_and_pressure(periodic):
    """Two particles of one phase 0.1 h apart (across the periodic seam when periodic)
    become one at their centroid (the minimum-image midpoint, wrapped into the box)
    with their mean velocity and pressure: for particles of equal mass, the pair's
    centre of mass and momentum are kept exactly.  Every other particle is untouched,
    and the cloud's sum of velocities loses exactly one mean of the pair."""
    box = Box(0.0, 0.0, 1.0, 1.0, periodic_x=periodic)
    centre = np.array([1.0 if periodic else 0.5, 0.5 + 0.5 * DX])
    x = _lattice_with_a_pair(centre, box.period if periodic else None)
    rng = np.random.default_rng(4)
    v = rng.normal(size=x.shape)
    p = rng.normal(size=len(x))
    a, b = len(x) - 2, len(x) - 1
    state, inserted, merged = _manage(x, box=box, v=v, p=p)
    assert (inserted, merged) == (0, 1)
    data = state.to_numpy()
    assert len(data["x"]) == len(x) - 1
    offset = data["x"][a] - centre
    offset[0] -= round(offset[0])  # the midpoint of a pair across the seam: 0 or 1
    assert np.abs(offset).max() < 1e-15 and 0.0 <= data["x"][a, 0] < 1.0
    np.testing.assert_allclose(data["v"][a], 0.5 * (v[a] + v[b]), rtol=0, atol=1e-15)
    assert data["p"][a] == pytest.approx(0.5 * (p[a] + p[b]), abs=1e-15)
    for name, values in (("x", x), ("v", v), ("p", p)):
        np.testing.assert_array_equal(data[name][:a], values[:a])
    np.testing.assert_allclose(data["v"].sum(axis=0), v.sum(axis=0) - 0.5 * (v[a] + v[b]),
                               rtol=0, atol=1e-12)


def test_a_pair_of_two_phases_is_never_merged():
    """The negative control: the same close pair, one particle of each phase."""
    x = _lattice_with_a_pair(np.array([0.5, 0.5 + 0.5 * DX]))
    phase = np.zeros(len(x), np.int32)
    phase[-1] = 1
    _, _, merged = _manage(x, n_phases=2, phase=phase)
    assert merged == 0
    phase[-1] = 0
    _, _, merged = _manage(x, n_phases=2, phase=phase)
    assert merged == 1
