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

Detection, the choice of holes and pairs (on one thread, in the fixed orders above) and
the renumbering of the particles (:mod:`fpm_taichi.engine.renumbering`) run in kernels
every ``Numerics.manage_every`` steps (default 1); the host reads counts only.  Wall
particles stay first, the survivors keep their order, the new particles come last.
"""

import math
from typing import NamedTuple

import taichi as ti

from ..engine.domain import NO_WALLS, Box, displacement
from ..engine.field_pool import allocate
from ..engine.lsq import shepard_weight
from ..engine.neighbors import neighbour
from ..engine.renumbering import Renumbering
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


# the candidates' directions (cos t, sin t), t = 2 pi m / DIRECTIONS, as the kernel's
# constants
_DIRECTIONS = tuple((math.cos(m * (2.0 * math.pi / DIRECTIONS)),
                     math.sin(m * (2.0 * math.pi / DIRECTIONS))) for m in range(DIRECTIONS))
# a neighbour further than 2 r from particle i is further than r from each of its
# candidates (|c - x_i| = r); the factor's margin is far above the rounding of the two
# distances
_NEAR_MARGIN = 1.0 + 1e-6


@ti.kernel
def _find_holes(nb: ti.template(), v: ti.template(), p: ti.template(),
                phase: ti.template(), normal: ti.template(), n: ti.i32, r: float,
                h: float, alpha: float, x0: float, y0: float, x1: float, y1: float,
                periodic: ti.i32, margin: float, out: ti.template(), cap: ti.i32):
    """The candidates (``out``) of the module doc: points at distance r from a particle
    in DIRECTIONS directions that lie further than r from all its neighbours, with
    the Shepard averages of velocity and pressure there and the phase of most weight.
    A neighbour is tested against the candidates only if it lies within 2 r of the
    particle (no other can be within r of one)."""
    near2 = (2.0 * r * _NEAR_MARGIN) ** 2
    for i in range(n):
        period = 0.0
        if periodic:
            period = x1 - x0
        centres = ti.Matrix.zero(float, DIRECTIONS, 2)
        open_ = ti.Vector.zero(ti.i32, DIRECTIONS)
        for m in ti.static(range(DIRECTIONS)):
            e = ti.Vector([_DIRECTIONS[m][0], _DIRECTIONS[m][1]])
            ok = True
            if nb.kind[i] != FLUID and e.dot(normal[i]) > -0.5:
                ok = False
            c = nb.x[i] + r * e
            if not periodic and (c[0] < x0 + margin or c[0] > x1 - margin):
                ok = False
            if c[1] < y0 + margin or c[1] > y1 - margin:
                ok = False
            if periodic:
                c[0] = x0 + (c[0] - x0) - period * ti.floor((c[0] - x0) / period)
            centres[m, 0] = c[0]
            centres[m, 1] = c[1]
            open_[m] = int(ok)
        if open_.any():
            for k in range(nb.count[i]):
                xj = nb.x[neighbour(nb, i, k)]
                dij = displacement(nb.x[i], xj, period)
                if dij.dot(dij) < near2:
                    for m in ti.static(range(DIRECTIONS)):
                        d = displacement(ti.Vector([centres[m, 0], centres[m, 1]]), xj,
                                         period)
                        if d.dot(d) < r * r:
                            open_[m] = 0
        for m in ti.static(range(DIRECTIONS)):
            if open_[m]:
                c = ti.Vector([centres[m, 0], centres[m, 1]])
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


@ti.func
def _wrapped_x(d: float, periodic: ti.i32, width: float) -> float:
    """The x component of a displacement by the minimum image in a periodic x
    (d - width round(d / width)), else d."""
    out = d
    if periodic:
        out = d - width * ti.round(d / width)
    return out


@ti.func
def _key_at(keys: ti.template(), a, component: ti.template()):
    """keys[a], or its ``component`` where that is >= 0 (a vector field)."""
    key = 0
    if ti.static(component < 0):
        key = keys[a]
    else:
        key = keys[a][component]
    return key


@ti.func
def _sort_by_key(keys: ti.template(), component: ti.template(), count,
                 order: ti.template()):
    """order[0 .. count-1] = 0 .. count-1 in increasing key (:func:`_key_at`), equal
    keys in index order: an insertion sort, on the calling thread."""
    for a in range(count):
        key = _key_at(keys, a, component)
        b = a - 1
        while b >= 0 and _key_at(keys, order[b], component) > key:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = a


@ti.kernel
def _accept_holes(c: ti.template(), count: ti.i32, r2: float, periodic: ti.i32,
                  width: float, order: ti.template(), take: ti.template(),
                  accepted: ti.template()):
    """take[0 .. m-1] = the candidates accepted, m = accepted[None]: in the order of
    their keys (sorted into ``order``; the keys are distinct), each only if no
    candidate accepted before lies closer than sqrt(r2).  On one thread."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        _sort_by_key(c.key, -1, count, order)
        m = 0
        for k in range(count):
            ck = c.x[order[k]]
            ok = 1
            for a in range(m):
                d = c.x[take[a]] - ck
                d[0] = _wrapped_x(d[0], periodic, width)
                if d[0] * d[0] + d[1] * d[1] < r2:
                    ok = 0
                    break
            if ok:
                take[m] = order[k]
                m += 1
        accepted[None] = m


@ti.kernel
def _select_pairs(pair: ti.template(), count: ti.i32, n: ti.i32, order: ti.template(),
                  kept: ti.template(), partner: ti.template(), merged: ti.template()):
    """Of the crowded pairs (i, j), in the order of i (each i proposes at most one),
    those whose particles are in no pair taken before: partner[i] = j and kept[j] = 0
    (every other particle: kept 1, partner -1); merged[None] = how many.  The sort and
    the choice on one thread."""
    for k in range(n):
        kept[k] = 1
        partner[k] = -1
    ti.loop_config(serialize=True)
    for _ in range(1):
        _sort_by_key(pair, 0, count, order)
        m = 0
        for k in range(count):
            i, j = pair[order[k]][0], pair[order[k]][1]
            if kept[i] and partner[i] < 0 and kept[j] and partner[j] < 0:
                partner[i] = j
                kept[j] = 0
                m += 1
        merged[None] = m


@ti.kernel
def _merge(x: ti.template(), v: ti.template(), p: ti.template(), partner: ti.template(),
           n: ti.i32, periodic: ti.i32, x0: float, width: float):
    """Each particle i with a partner j moves to their midpoint (minimum image, wrapped
    into the period as x0 + ((x - x0) mod width)) with their mean velocity and
    pressure; no j is anyone's i, so the pairs are independent."""
    for i in range(n):
        j = partner[i]
        if j >= 0:
            d = x[j] - x[i]
            d[0] = _wrapped_x(d[0], periodic, width)
            mid = x[i] + 0.5 * d
            if periodic:
                # the midpoint lies within half a period of [x0, x0 + width): one shift
                # wraps it, exactly as the floored remainder would
                offset = mid[0] - x0
                if offset < 0.0:
                    offset += width
                elif offset >= width:
                    offset -= width
                mid[0] = x0 + offset
            x[i] = mid
            v[i] = 0.5 * (v[i] + v[j])
            p[i] = 0.5 * (p[i] + p[j])


@ti.kernel
def _insert(c: ti.template(), take: ti.template(), first: ti.i32, count: ti.i32,
            f: ti.template()):
    """The accepted candidates become fluid particles first, first + 1, ..."""
    for a in range(count):
        k = first + a
        t = take[a]
        f.x[k], f.v[k], f.p[k], f.phase[k] = c.x[t], c.v[t], c.p[t], c.phase[t]
        f.kind[k] = FLUID
        f.normal[k] = ti.Vector([0.0, 0.0])


class ParticleManager:
    """Hole filling and merging for a :class:`ParticleState` (see module doc), the
    particles renumbered through ``renumbering`` (a :class:`Renumbering` for the
    capacity; None: its own)."""

    def __init__(self, capacity: int, neighbors, numerics, h: float, dx: float,
                 n_phases: int, renumbering: Renumbering | None = None):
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
        self._order = allocate(ti.i32, cap)  # the candidates or pairs, sorted
        self._take = allocate(ti.i32, cap)  # the candidates accepted
        self._partner = allocate(ti.i32, capacity)  # the particle merged into each
        self.renumbering = renumbering or Renumbering(capacity)
        self.candidates_found = (0, 0)  # the last pass's candidate holes, crowded pairs

    @property
    def origin(self):
        """After a change: each particle's index before it (-1: inserted), a field of
        ``renumbering``."""
        return self.renumbering.origin

    @property
    def absorbed(self):
        """After a change: the index before it of the partner merged into each particle
        (-1: none), a field of ``renumbering``."""
        return self.renumbering.absorbed

    def manage(self, state: ParticleState):
        """Fill holes and merge crowded pairs; returns (inserted, merged).  After a
        change, :attr:`origin` and :attr:`absorbed` describe it.  Detection, choice
        and renumbering run on the device: the host reads counts only."""
        nl, box, margin = self.neighbors, self.neighbors.box, self.margin
        periodic = int(box.periodic_x)
        self.found[None] = 0
        _find_holes(nl.neighborhood(state.x, state.kind), state.v, state.p, state.phase,
                    state.normal, state.n, self.hole_r, self.h, self.alpha, box.x0, box.y0,
                    box.x1, box.y1, periodic, margin, self.candidates, self.cap)
        holes = min(int(self.found[None]), self.cap)
        self.found[None] = 0
        _find_crowded(state.x, state.kind, state.phase, state.n, nl.table(), self.merge_r,
                      box.period, self.found, self.pair, self.cap)
        crowded = min(int(self.found[None]), self.cap)
        self.candidates_found = (holes, crowded)
        if not holes and not crowded:
            return 0, 0
        n, width = state.n, box.width
        _accept_holes(self.candidates, holes, self.hole_r ** 2, periodic, width,
                      self._order, self._take, self.found)
        inserted = int(self.found[None])
        _select_pairs(self.pair, crowded, n, self._order, self.renumbering.kept,
                      self._partner, self.found)
        merged = int(self.found[None])
        n_new = self.renumbering.keep_flagged(n, self._partner, inserted)
        _merge(state.x, state.v, state.p, self._partner, n, periodic, box.x0, width)
        state.renumber(self.origin, n_new)
        _insert(self.candidates, self._take, n_new - inserted, inserted, state.fields)
        return inserted, merged
