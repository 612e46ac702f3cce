"""Moving particles, keeping them inside, and particle management (docs/method.md
section 10).

* :func:`move_fluid`: x <- x + dt v for fluid particles (wall particles are fixed).
* :func:`keep_inside`: a fluid particle closer than ``dx / 4`` to a wall line (or past
  it) is put back at that distance and loses its outward velocity; in a periodic
  direction it is wrapped.
* :class:`ParticleManager`:

  - **holes**: around every particle i, six candidate points c = x_i + r (cos t, sin t),
    t = 0, 60, ..., 300 degrees, r = ``hole_radius`` h (wall particles: only the
    candidates pointing into the fluid).  A candidate inside the domain with no
    particle closer than r is a hole.  Candidates are accepted in a fixed order (by
    particle and direction), each only if no accepted one lies closer than r, and
    become fluid particles with the Shepard averages of their fluid neighbours'
    velocity and pressure and the phase with the largest weight around them.
  - **crowding**: a fluid particle and the nearest of its fluid neighbours of the same
    phase and a higher index, if closer than ``merge_radius`` h, are replaced by one
    particle at their midpoint with the averaged velocity and pressure (pairs taken in
    index order, each particle in at most one pair).

Detection runs in kernels every ``Numerics.manage_every`` steps (default 1); only when something is found do the particles
go through the host (once) to be added or removed.  Wall particles stay first.
"""

from typing import NamedTuple

import numpy as np
import taichi as ti

from ..engine.domain import NO_WALLS, Box, displacement
from ..engine.field_pool import allocate
from ..engine.lsq import shepard_weight
from ..engine.neighbors import neighbour
from ..engine.state import FLUID, ParticleState

DIRECTIONS = 6
MAX_PHASES = 8


@ti.kernel
def move_fluid(x: ti.template(), v: ti.template(), n_walls: ti.i32, n: ti.i32, dt: float):
    for i in range(n_walls, n):
        x[i] += dt * v[i]


@ti.kernel
def _keep_inside(x: ti.template(), v: ti.template(), n_walls: ti.i32, n: ti.i32,
                 x0: float, y0: float, x1: float, y1: float, periodic: ti.i32,
                 margin: float, moved: ti.template()):
    lo = ti.Vector([x0, y0])
    hi = ti.Vector([x1, y1])
    for i in range(n_walls, n):
        p = x[i]
        u = v[i]
        out = 0
        for a in ti.static(range(2)):
            wrap = 0
            if ti.static(a == 0):
                wrap = periodic
            if wrap:
                width = hi[a] - lo[a]
                p[a] = lo[a] + (p[a] - lo[a]) - width * ti.floor((p[a] - lo[a]) / width)
            else:
                if p[a] < lo[a] + margin:
                    p[a] = lo[a] + margin
                    u[a] = ti.max(u[a], 0.0)
                    out = 1
                if p[a] > hi[a] - margin:
                    p[a] = hi[a] - margin
                    u[a] = ti.min(u[a], 0.0)
                    out = 1
        x[i] = p
        v[i] = u
        if out:
            ti.atomic_add(moved[None], 1)


def keep_inside(x, v, n_walls: int, n: int, box: Box, dx: float, counter) -> int:
    """Put back the fluid particles that came within dx/4 of a wall; returns how many.

    ``counter`` is a 0-D i32 field the caller owns."""
    counter[None] = 0
    _keep_inside(x, v, n_walls, n, box.x0, box.y0, box.x1, box.y1, int(box.periodic_x),
                 0.25 * dx, counter)
    return int(counter[None])


class Candidates(NamedTuple):
    """The hole filling's candidate particles: how many were found, a key that orders
    them (particle and direction), and their position, velocity, pressure and phase."""

    found: object
    key: object
    x: object
    v: object
    p: object
    phase: object


@ti.kernel
def _find_holes(nb: ti.template(), v: ti.template(), p: ti.template(),
                phase: ti.template(), normal: ti.template(), n: ti.i32, r: float,
                h: float, alpha: float, x0: float, y0: float, x1: float, y1: float,
                periodic: ti.i32, margin: float, out: ti.template(), cap: ti.i32):
    """The candidates (``out``) of the module doc: points at distance r from a particle
    in DIRECTIONS directions that lie further than r from all its neighbours, with
    the Shepard averages of velocity and pressure there and the phase of most weight."""
    for i in range(n):
        for m in range(DIRECTIONS):
            t = m * (2.0 * 3.141592653589793 / DIRECTIONS)
            e = ti.Vector([ti.cos(t), ti.sin(t)])
            ok = True
            if nb.kind[i] != FLUID and e.dot(normal[i]) > -0.5:
                ok = False
            c = nb.x[i] + r * e
            if not periodic and (c[0] < x0 + margin or c[0] > x1 - margin):
                ok = False
            if c[1] < y0 + margin or c[1] > y1 - margin:
                ok = False
            period = 0.0
            if periodic:
                period = x1 - x0
                c[0] = x0 + (c[0] - x0) - period * ti.floor((c[0] - x0) / period)
            if ok:
                for k in range(nb.count[i]):
                    d = displacement(c, nb.x[neighbour(nb, i, k)], period)
                    if d.dot(d) < r * r:
                        ok = False
            if ok:
                sw = 0.0
                sv = ti.Vector([0.0, 0.0])
                sp = 0.0
                votes = ti.Vector.zero(float, MAX_PHASES)
                for k in range(nb.count[i] + 1):
                    j, w, fluid = shepard_weight(nb, i, k, c, 0, NO_WALLS, h, alpha,
                                                 period, False)
                    if fluid:
                        sw += w
                        sv += w * v[j]
                        sp += w * p[j]
                        votes[phase[j]] += w
                if sw > 0.0:
                    slot = ti.atomic_add(out.found[None], 1)
                    if slot < cap:
                        best = 0
                        for q in range(1, MAX_PHASES):
                            if votes[q] > votes[best]:
                                best = q
                        out.key[slot] = i * DIRECTIONS + m
                        out.x[slot] = c
                        out.v[slot] = sv / sw
                        out.p[slot] = sp / sw
                        out.phase[slot] = best


@ti.kernel
def _find_crowded(x: ti.template(), kind: ti.template(), phase: ti.template(), n: ti.i32,
                  table: ti.template(), r: float, period: float, found: ti.template(),
                  pair: ti.template(), cap: ti.i32):
    for i in range(n):
        if kind[i] == FLUID:
            best = -1
            best_d2 = r * r
            for k in range(table.count[i]):
                j = neighbour(table, i, k)
                if j > i and kind[j] == FLUID and phase[j] == phase[i]:
                    d = displacement(x[i], x[j], period)
                    if d.dot(d) < best_d2:
                        best_d2 = d.dot(d)
                        best = j
            if best >= 0:
                slot = ti.atomic_add(found[None], 1)
                if slot < cap:
                    pair[slot] = ti.Vector([i, best])


class ParticleManager:
    """Hole filling and merging for a :class:`ParticleState` (see module doc)."""

    def __init__(self, capacity: int, neighbors, numerics, h: float, dx: float,
                 n_phases: int):
        if n_phases > MAX_PHASES:
            raise ValueError(f"at most {MAX_PHASES} phases are supported; got {n_phases}")
        self.neighbors = neighbors
        self.h = h
        self.alpha = numerics.alpha
        self.hole_r = numerics.hole_radius * h
        self.merge_r = numerics.merge_radius * h
        self.margin = 0.25 * dx
        self.cap = max(256, capacity // 20)  # candidates per step (the rest: next step)
        cap = self.cap
        self.found = allocate(ti.i32, ())
        self.key = allocate(ti.i32, cap)
        self.cx = allocate(ti.types.vector(2, float), cap)
        self.cv = allocate(ti.types.vector(2, float), cap)
        self.cp = allocate(float, cap)
        self.cphase = allocate(ti.i32, cap)
        self.pair = allocate(ti.types.vector(2, ti.i32), cap)
        self.candidates = Candidates(self.found, self.key, self.cx, self.cv, self.cp,
                                     self.cphase)
        # after a change (manage): each particle's index before it, and the index of
        # the partner merged into it
        self.origin = self.absorbed = None

    def manage(self, state: ParticleState):
        """Fill holes and merge crowded pairs; returns (inserted, merged).  After a
        change, ``origin`` gives each particle's index before it (-1: inserted) and
        ``absorbed`` the index before it of the partner merged into it (-1: none)."""
        nl, box, margin = self.neighbors, self.neighbors.box, self.margin
        self.found[None] = 0
        _find_holes(nl.neighborhood(state.x, state.kind), state.v, state.p, state.phase,
                    state.normal, state.n, self.hole_r, self.h, self.alpha, box.x0, box.y0,
                    box.x1, box.y1, int(box.periodic_x), margin, self.candidates, self.cap)
        holes = min(int(self.found[None]), self.cap)
        self.found[None] = 0
        _find_crowded(state.x, state.kind, state.phase, state.n, nl.table(), self.merge_r,
                      box.period, self.found, self.pair, self.cap)
        crowded = min(int(self.found[None]), self.cap)
        if not holes and not crowded:
            return 0, 0
        data = state.to_numpy()
        data["origin"] = np.arange(state.n)  # merging keeps the survivors' order
        data["absorbed"] = np.full(state.n, -1)
        new = self._accept_holes(holes, box) if holes else None
        merged = self._merge(data, crowded, box) if crowded else 0
        inserted = 0 if new is None else len(new["x"])
        if inserted:
            for name in ("x", "v", "p", "phase"):
                data[name] = np.concatenate([data[name], new[name]])
            data["kind"] = np.concatenate([data["kind"], np.full(inserted, FLUID, np.int32)])
            data["normal"] = np.concatenate([data["normal"], np.zeros((inserted, 2))])
            for name in ("origin", "absorbed"):
                data[name] = np.concatenate([data[name], np.full(inserted, -1)])
        if len(data["x"]) > state.capacity:
            raise RuntimeError(f"particle management needs {len(data['x'])} particles, "
                               f"more than the capacity {state.capacity}: the cloud is "
                               f"opening up (raise capacity or check the flow)")
        state.set_particles(data["x"], kind=data["kind"], normal=data["normal"],
                            v=data["v"], p=data["p"], phase=data["phase"])
        self.origin, self.absorbed = data["origin"], data["absorbed"]
        return inserted, merged

    def _accept_holes(self, count: int, box: Box):
        order = np.argsort(self.key.to_numpy()[:count], kind="stable")
        cx = self.cx.to_numpy()[:count][order]
        accepted = []
        r2 = self.hole_r ** 2
        for k, c in enumerate(cx):
            ok = True
            for a in accepted:
                d = _min_image(cx[a] - c, box)
                if d @ d < r2:
                    ok = False
                    break
            if ok:
                accepted.append(k)
        take = order[accepted]
        return {"x": cx[accepted], "v": self.cv.to_numpy()[:count][take],
                "p": self.cp.to_numpy()[:count][take],
                "phase": self.cphase.to_numpy()[:count][take]}

    def _merge(self, data: dict, count: int, box: Box) -> int:
        pairs = self.pair.to_numpy()[:count]
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
        used = np.zeros(len(data["x"]), dtype=bool)
        remove = []
        for i, j in pairs:
            if used[i] or used[j]:
                continue
            used[i] = used[j] = True
            d = _min_image(data["x"][j] - data["x"][i], box)
            mid = data["x"][i] + 0.5 * d
            if box.periodic_x:
                mid[0] = box.x0 + (mid[0] - box.x0) % box.width
            data["x"][i] = mid
            data["v"][i] = 0.5 * (data["v"][i] + data["v"][j])
            data["p"][i] = 0.5 * (data["p"][i] + data["p"][j])
            data["absorbed"][i] = j
            remove.append(j)
        keep = np.ones(len(data["x"]), dtype=bool)
        keep[remove] = False
        for name in data:
            data[name] = data[name][keep]
        return len(remove)


def _min_image(d: np.ndarray, box: Box) -> np.ndarray:
    d = np.array(d, dtype=float)
    if box.periodic_x:
        d[..., 0] -= box.width * np.round(d[..., 0] / box.width)
    return d
