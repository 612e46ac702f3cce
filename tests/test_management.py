"""Hole filling on stretched lattices (``Numerics.hole_radius``, :mod:`fpm_taichi.management`).

A flow that stretches the cloud along one axis and compresses it along the other keeps
the area per particle but not its shape: a lattice with columns 2 dx apart and rows
dx / 2 apart has no empty disc of radius 1.2 dx (the largest is about 1.03 dx), so a
hole radius of 0.4 h = 1.2 dx never refills it, while its least-squares stencils see
three columns.  The default 0.33 h = 0.99 dx finds those holes, between the columns,
and none in the unstretched or jittered lattice (nor below a stretch of about 1.95)."""

import numpy as np
import pytest

from fpm_taichi.domain import Box
from fpm_taichi.management import ParticleManager
from fpm_taichi.neighbors import NeighborList
from fpm_taichi.scene import Numerics
from fpm_taichi.state import ParticleState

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


def _inserted(x, hole_radius):
    """(how many particles hole filling inserts more than 2 dx inside the box, where
    they are); the lattices do not fit the box exactly, so its edges have gaps."""
    box = Box(0.0, 0.0, 1.0, 1.0)
    state = ParticleState(CAP)
    state.set_particles(x)
    neighbors = NeighborList(CAP, box, H)
    neighbors.build(state.x, state.n)
    manager = ParticleManager(CAP, neighbors, Numerics(hole_radius=hole_radius), H, DX, 1)
    n = state.n
    inserted, merged = manager.manage(state)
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
