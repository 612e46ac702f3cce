"""Renumberings built on the device (:mod:`fpm_taichi.engine.renumbering`) and the
particle management that uses them (:mod:`fpm_taichi.flow.management`), against NumPy
oracles: compaction keeps the flagged particles in order, detection lists the
candidates that NumPy finds over the same neighbour lists, in key order (a cap keeping
the first), and one management pass gives bit for bit what the host algorithm it
replaced gives from the same candidates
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


def _host_detection(state, neighbors, manager, box):
    """The candidates of the module doc by NumPy over the same neighbour lists: holes
    as (key, x, v, p, phase) in key order, pairs (i, j) in order of i."""
    s = state.to_numpy()
    x, v, p, phase = s["x"], s["v"], s["p"], s["phase"]
    count = neighbors.count.to_numpy()[:state.n]
    start = neighbors.start.to_numpy()[:state.n]
    index = neighbors.index.to_numpy()
    r, h, alpha, margin = manager.hole_r, manager.h, manager.alpha, manager.margin
    holes, pairs = [], []
    for i in range(state.n):
        near = index[start[i]:start[i] + count[i]]
        for m in range(6):
            t = m * (2.0 * np.pi / 6)
            c = x[i] + r * np.array([np.cos(t), np.sin(t)])
            if not box.periodic_x and not margin <= c[0] <= 1.0 - margin:
                continue
            if not margin <= c[1] <= 1.0 - margin:
                continue
            if box.periodic_x:
                c[0] = c[0] - np.floor(c[0])
            gaps = _min_image(x[near] - c, box)
            if len(near) and (gaps ** 2).sum(axis=1).min() < r * r:
                continue
            around = np.concatenate([near, [i]])
            d = _min_image(c - x[around], box)
            w = np.exp(-alpha * (d ** 2).sum(axis=1) / h ** 2)
            votes = np.bincount(phase[around], weights=w, minlength=2)
            holes.append((6 * i + m, c, w @ v[around] / w.sum(), w @ p[around] / w.sum(),
                          int(np.argmax(votes))))
        same = near[(near > i) & (phase[near] == phase[i])]
        if len(same):
            d2 = (_min_image(x[same] - x[i], box) ** 2).sum(axis=1)
            if d2.min() < manager.merge_r ** 2:
                pairs.append((i, same[np.argmin(d2)]))
    return holes, np.array(pairs).reshape(-1, 2)


@pytest.mark.parametrize("periodic", [False, True])
def test_detection_lists_the_host_candidates_in_key_order_and_a_cap_keeps_the_first(
        periodic):
    box = Box(0.0, 0.0, 1.0, 1.0, periodic_x=periodic)
    x, fields = _disordered_cloud(periodic)
    state = ParticleState(CAP)
    state.set_particles(x, **fields)
    neighbors = NeighborList(CAP, box, H)
    neighbors.build(state.x, state.n)
    manager = ParticleManager(CAP, neighbors, Numerics(), H, DX, n_phases=2)
    holes, pairs = _host_detection(state, neighbors, manager, box)
    assert manager.detect(state) == (len(holes), len(pairs))
    assert len(holes) > 20 and len(pairs) >= 3

    def listed(count):
        return ([f.to_numpy()[:count[0]] for f in (manager.key, manager.cx, manager.cv,
                                                    manager.cp, manager.cphase)],
                manager.pair.to_numpy()[:count[1]])

    (key, cx, cv, cp, cphase), pair = listed((len(holes), len(pairs)))
    np.testing.assert_array_equal(key, [hole[0] for hole in holes])
    np.testing.assert_allclose(cx, [hole[1] for hole in holes], rtol=0, atol=1e-15)
    np.testing.assert_allclose(cv, [hole[2] for hole in holes], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(cp, [hole[3] for hole in holes], rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(cphase, [hole[4] for hole in holes])
    np.testing.assert_array_equal(pair, pairs)
    # more candidates than the lists hold: the first in key order, bit for bit
    manager.cap = 2
    assert manager.detect(state) == (2, 2)
    (key2, cx2, cv2, cp2, cphase2), pair2 = listed((2, 2))
    for short, full in ((key2, key), (cx2, cx), (cv2, cv), (cp2, cp), (cphase2, cphase),
                        (pair2, pair)):
        np.testing.assert_array_equal(short, full[:2])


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
