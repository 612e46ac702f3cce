"""Renumberings built on the device (:mod:`fpm_taichi.engine.renumbering`) and the
particle management that uses them (:mod:`fpm_taichi.flow.management`), against NumPy
oracles: compaction keeps the flagged particles in order, and one management pass
gives bit for bit what the host algorithm it replaced gives from the same candidates
(holes accepted in key order and at least hole_radius h apart, pairs merged in index
order, each particle in at most one, the survivors in order and the new particles
last)."""

import numpy as np
import pytest
import taichi as ti

from fpm_taichi.engine.domain import Box
from fpm_taichi.engine.field_pool import allocate
from fpm_taichi.engine.neighbors import NeighborList
from fpm_taichi.engine.renumbering import Renumbering
from fpm_taichi.engine.state import FLUID, ParticleState, load_padded
from fpm_taichi.flow.management import ParticleManager
from fpm_taichi.flow.scene import Numerics

DX = 1 / 32
H = 3 * DX
CAP = 4096  # as in tests/test_management.py: its kernels are compiled there


@pytest.mark.parametrize("n, inserted", [(0, 0), (1, 2), (1000, 0), (3000, 37)])
def test_keep_flagged_keeps_the_flagged_in_order_and_appends_the_inserted(n, inserted):
    rng = np.random.default_rng(n)
    kept = (rng.random(n) < 0.8).astype(np.int32)
    partner = np.where(kept & (rng.random(n) < 0.1), rng.integers(0, max(n, 1), n), -1)
    r = Renumbering(CAP)
    load_padded(r.kept, kept)
    part = allocate(ti.i32, CAP)
    load_padded(part, partner)
    assert r.compact(n) == kept.sum()
    count = r.keep_flagged(n, part, inserted)
    assert count == r.n == kept.sum() + inserted
    stay = np.flatnonzero(kept)
    np.testing.assert_array_equal(r.origin.to_numpy()[:count],
                                  np.concatenate([stay, np.full(inserted, -1)]))
    np.testing.assert_array_equal(r.absorbed.to_numpy()[:count],
                                  np.concatenate([partner[stay], np.full(inserted, -1)]))


def test_keep_flagged_stops_at_the_capacity():
    r = Renumbering(100)
    r.kept.fill(1)
    with pytest.raises(RuntimeError, match="more than the capacity 100"):
        r.keep_flagged(100, r.absorbed, inserted=1)


def _min_image(d, box):
    d = np.array(d, dtype=float)
    if box.periodic_x:
        d[..., 0] -= box.width * np.round(d[..., 0] / box.width)
    return d


def _host_management(before, candidates, pairs, box, r_hole):
    """The NumPy algorithm of v0.29 from the same candidates: (particles after, origin,
    absorbed)."""
    data = {name: values.copy() for name, values in before.items()}
    n = len(data["x"])
    data["origin"], data["absorbed"] = np.arange(n), np.full(n, -1)
    key, cx, cv, cp, cphase = candidates
    order = np.argsort(key, kind="stable")
    ordered = cx[order]
    accepted = []
    for k, c in enumerate(ordered):
        gaps = [_min_image(ordered[a] - c, box) for a in accepted]
        if all(d @ d >= r_hole ** 2 for d in gaps):
            accepted.append(k)
    take = order[accepted]
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    used = np.zeros(n, dtype=bool)
    remove = []
    for i, j in pairs:
        if used[i] or used[j]:
            continue
        used[i] = used[j] = True
        mid = data["x"][i] + 0.5 * _min_image(data["x"][j] - data["x"][i], box)
        if box.periodic_x:
            mid[0] = box.x0 + (mid[0] - box.x0) % box.width
        data["x"][i] = mid
        data["v"][i] = 0.5 * (data["v"][i] + data["v"][j])
        data["p"][i] = 0.5 * (data["p"][i] + data["p"][j])
        data["absorbed"][i] = j
        remove.append(j)
    keep = np.ones(n, dtype=bool)
    keep[remove] = False
    data = {name: values[keep] for name, values in data.items()}
    added = {"x": cx[take], "v": cv[take], "p": cp[take], "phase": cphase[take],
             "kind": np.full(len(take), FLUID), "normal": np.zeros((len(take), 2)),
             "origin": np.full(len(take), -1), "absorbed": np.full(len(take), -1)}
    return {name: np.concatenate([data[name], added[name]]) for name in data}


def _disordered_cloud(periodic):
    """A lattice on [0, 1]^2 with two emptied discs and crowded triples (three
    particles 0.1 h apart: chains of pairs), one of each across the periodic seam when
    periodic, so that holes compete and pairs overlap; random v, p and two phases."""
    rng = np.random.default_rng(7)
    xs = np.arange(0.5 * DX, 1.0, DX)
    x = np.array(np.meshgrid(xs, xs)).reshape(2, -1).T
    for centre in ((0.3, 0.4), (0.0 if periodic else 0.7, 0.6)):
        d = _min_image(x - centre, Box(0, 0, 1, 1, periodic_x=periodic))
        x = x[np.linalg.norm(d, axis=1) > 2.5 * DX]
    x = x[rng.permutation(len(x))]
    triples = [c + np.array([[-0.1 * H, 0], [0, 0], [0.1 * H, 0]])
               for c in ((0.5, 0.21 + 0.5 * DX), (0.8, 0.85), (0.005, 0.1))]
    x = np.vstack([x] + triples)
    x[:, 0] %= 1.0
    phase = (x[:, 1] > 0.5).astype(np.int32)
    return x, {"v": rng.normal(size=x.shape), "p": rng.normal(size=len(x)),
               "phase": phase}


@pytest.mark.parametrize("periodic", [False, True])
def test_a_management_pass_is_the_host_algorithm_bit_for_bit(periodic):
    box = Box(0.0, 0.0, 1.0, 1.0, periodic_x=periodic)
    x, fields = _disordered_cloud(periodic)
    state = ParticleState(CAP)
    state.set_particles(x, **fields)
    before = state.to_numpy()
    neighbors = NeighborList(CAP, box, H)
    neighbors.build(state.x, state.n)
    manager = ParticleManager(CAP, neighbors, Numerics(), H, DX, n_phases=2)
    inserted, merged = manager.manage(state)
    holes, crowded = manager.candidates_found
    assert holes > inserted > 4 and crowded > merged >= 3  # competing candidates
    candidates = tuple(f.to_numpy()[:holes] for f in (manager.key, manager.cx, manager.cv,
                                                       manager.cp, manager.cphase))
    expected = _host_management(before, candidates, manager.pair.to_numpy()[:crowded],
                                box, manager.hole_r)
    assert state.n == len(expected["x"]) == len(x) + inserted - merged
    after = state.to_numpy()
    after["origin"] = manager.origin.to_numpy()[:state.n]
    after["absorbed"] = manager.absorbed.to_numpy()[:state.n]
    for name, values in expected.items():
        np.testing.assert_array_equal(after[name], values, err_msg=name)


def test_a_management_pass_that_overflows_the_capacity_says_so():
    xs = np.arange(0.5 * DX, 1.0, DX)
    x = np.array(np.meshgrid(xs, xs)).reshape(2, -1).T
    x = x[np.linalg.norm(x - 0.5, axis=1) > 2.5 * DX]
    capacity = len(x) + 1
    state = ParticleState(capacity)
    state.set_particles(x)
    neighbors = NeighborList(capacity, Box(0.0, 0.0, 1.0, 1.0), H)
    neighbors.build(state.x, state.n)
    manager = ParticleManager(capacity, neighbors, Numerics(), H, DX, n_phases=1)
    with pytest.raises(RuntimeError, match="opening up"):
        manager.manage(state)
    assert state.n == len(x)  # nothing changed
