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

Detection marks each particle's candidates in parallel; prefix sums of the counts
(integers) then give every candidate its place in a list in the fixed order above (key
i DIRECTIONS + m for the holes, i for the pairs), so no sort is needed and the lists do
not depend on the thread count: where more than ``cap`` of a kind are found in a step
(``max(256, capacity / 20)``), the first ``cap`` in that order are kept, and the rest
are found again the next step.  The choice of holes and pairs runs on one thread along
the lists.  All of it, and the renumbering of the particles
(:mod:`fpm_taichi.engine.renumbering`), run in kernels every
``Numerics.manage_every`` steps (default 1); the host reads counts only.  Wall
particles stay first, the survivors keep their order, the new particles come last.
"""

import math
from typing import NamedTuple

import numpy as np
import taichi as ti

from ..engine.domain import NO_WALLS, Box, displacement
from ..engine.field_pool import allocate
from ..engine.lsq import shepard_weight
from ..engine.neighbors import neighbour, prefix_sum, scan_blocks, serial_cells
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
    """The hole filling's candidate particles, in the order of a key (particle and
    direction): the key, and their position, velocity, pressure and phase."""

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


class Marks(NamedTuple):
    """What detection leaves per particle (one kernel argument): the directions of its
    candidate holes (bit m for direction m) and how many, the fluid neighbour it
    proposes to merge with (-1: none) and whether it proposes one, and the two lists'
    starts (the prefix sums of the counts) with the prefix sums' block sums."""

    hole_bits: object
    holes: object
    hole_start: object
    nearest: object
    proposes: object
    pair_start: object
    blocks: object


@ti.func
def _candidate_points(nb: ti.template(), normal: ti.template(), i, r, x0, y0, x1, y1,
                      periodic, margin, period):
    """Particle i's DIRECTIONS candidate points c = x_i + r e_m (rows of a matrix,
    wrapped into the period), and whether each may be a hole: inside the domain by
    ``margin`` and, around a wall particle, pointing into the fluid."""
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
    return centres, open_


@ti.func
def _hole_average(nb: ti.template(), i, c, v: ti.template(), p: ti.template(),
                  phase: ti.template(), h, alpha, period):
    """(sum w, <v>, <p>, the phase of most weight) of the Shepard average about the
    point c over the fluid particles among i's neighbours and i itself."""
    sw = 0.0
    sv = ti.Vector([0.0, 0.0])
    sp = 0.0
    votes = ti.Vector.zero(float, MAX_PHASES)
    for k in range(nb.count[i] + 1):
        j, w, fluid = shepard_weight(nb, i, k, c, 0, NO_WALLS, h, alpha, period, False)
        if fluid:
            sw += w
            sv += w * v[j]
            sp += w * p[j]
            votes[phase[j]] += w
    best = 0
    for q in range(1, MAX_PHASES):
        if votes[q] > votes[best]:
            best = q
    mean_v = sv * 0.0
    mean_p = 0.0
    if sw > 0.0:
        mean_v = sv / sw
        mean_p = sp / sw
    return sw, mean_v, mean_p, best


@ti.kernel
def _detect(nb: ti.template(), v: ti.template(), p: ti.template(), phase: ti.template(),
            normal: ti.template(), n: ti.i32, r: float, h: float, alpha: float,
            x0: float, y0: float, x1: float, y1: float, periodic: ti.i32, margin: float,
            merge_r: float, marks: ti.template(), found: ti.types.ndarray()):
    """Each particle's candidates (``marks``; ``found``, a host array of two zeros, +=
    how many holes and pairs, written by the kernel: no launch to read it back):

    * holes: the points at distance r from it in DIRECTIONS directions that lie further
      than r from all its neighbours and have a fluid particle to average over (a
      neighbour is tested only if it lies within 2 r of the particle: no other can be
      within r of a candidate);
    * a pair: a fluid particle and the nearest of its fluid neighbours of the same
      phase and a higher index, if closer than ``merge_r``."""
    near2 = (2.0 * r * _NEAR_MARGIN) ** 2
    for i in range(n):
        period = 0.0
        if periodic:
            period = x1 - x0
        centres, open_ = _candidate_points(nb, normal, i, r, x0, y0, x1, y1, periodic,
                                           margin, period)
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
        bits = 0
        holes = 0
        for m in ti.static(range(DIRECTIONS)):
            if open_[m]:
                sw, _, _, _ = _hole_average(nb, i, ti.Vector([centres[m, 0], centres[m, 1]]),
                                            v, p, phase, h, alpha, period)
                if sw > 0.0:
                    bits |= 1 << m
                    holes += 1
        marks.hole_bits[i] = bits
        marks.holes[i] = holes
        if holes:
            ti.atomic_add(found[0], holes)
        best = -1
        if nb.kind[i] == FLUID:
            best_d2 = merge_r * merge_r
            for k in range(nb.count[i]):
                j = neighbour(nb, i, k)
                if j > i and nb.kind[j] == FLUID and phase[j] == phase[i]:
                    d = displacement(nb.x[i], nb.x[j], period)
                    if d.dot(d) < best_d2:
                        best_d2 = d.dot(d)
                        best = j
        marks.nearest[i] = best
        marks.proposes[i] = int(best >= 0)
        if best >= 0:
            ti.atomic_add(found[1], 1)


@ti.kernel
def _list_candidates(nb: ti.template(), v: ti.template(), p: ti.template(),
                     phase: ti.template(), normal: ti.template(), n: ti.i32, r: float,
                     h: float, alpha: float, x0: float, y0: float, x1: float, y1: float,
                     periodic: ti.i32, margin: float, marks: ti.template(),
                     serial: ti.template(), out: ti.template(), pair: ti.template(),
                     cap: ti.i32):
    """The candidates that :func:`_detect` marked, as two lists in the order of their
    keys, the first ``cap`` of each: holes (key i DIRECTIONS + m: particle i, direction
    m) with the Shepard averages of velocity and pressure there and the phase of most
    weight, and pairs (i, j) by i.  Each particle's place in a list is the prefix sum
    of the counts before it, so the lists do not depend on the thread count."""
    prefix_sum(marks.holes, marks.hole_start, marks.blocks, n, serial)
    prefix_sum(marks.proposes, marks.pair_start, marks.blocks, n, serial)
    for i in range(n):
        period = 0.0
        if periodic:
            period = x1 - x0
        if marks.hole_bits[i]:
            centres, _ = _candidate_points(nb, normal, i, r, x0, y0, x1, y1, periodic,
                                           margin, period)
            at = marks.hole_start[i]
            for m in ti.static(range(DIRECTIONS)):
                if marks.hole_bits[i] & (1 << m):
                    if at < cap:
                        c = ti.Vector([centres[m, 0], centres[m, 1]])
                        _, mean_v, mean_p, best = _hole_average(nb, i, c, v, p, phase, h,
                                                                alpha, period)
                        out.key[at] = i * DIRECTIONS + m
                        out.x[at] = c
                        out.v[at] = mean_v
                        out.p[at] = mean_p
                        out.phase[at] = best
                    at += 1
        if marks.proposes[i] and marks.pair_start[i] < cap:
            pair[marks.pair_start[i]] = ti.Vector([i, marks.nearest[i]])


@ti.func
def _wrapped_x(d: float, periodic: ti.i32, width: float) -> float:
    """The x component of a displacement by the minimum image in a periodic x
    (d - width round(d / width)), else d."""
    out = d
    if periodic:
        out = d - width * ti.round(d / width)
    return out


@ti.kernel
def _accept_holes(c: ti.template(), count: ti.i32, r2: float, periodic: ti.i32,
                  width: float, take: ti.template(), accepted: ti.template()):
    """take[0 .. m-1] = the candidates accepted, m = accepted[None]: in the order of the
    list (that of their keys), each only if no candidate accepted before lies closer
    than sqrt(r2).  On one thread, O(count m) work."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        m = 0
        for k in range(count):
            ck = c.x[k]
            ok = 1
            for a in range(m):
                d = c.x[take[a]] - ck
                d[0] = _wrapped_x(d[0], periodic, width)
                if d[0] * d[0] + d[1] * d[1] < r2:
                    ok = 0
                    break
            if ok:
                take[m] = k
                m += 1
        accepted[None] = m


@ti.kernel
def _select_pairs(pair: ti.template(), count: ti.i32, n: ti.i32, kept: ti.template(),
                  partner: ti.template(), merged: ti.template()):
    """Of the crowded pairs (i, j), in the order of the list (that of i; each i
    proposes at most one), those whose particles are in no pair taken before:
    partner[i] = j and kept[j] = 0 (every other particle: kept 1, partner -1);
    merged[None] = how many.  The choice on one thread."""
    for k in range(n):
        kept[k] = 1
        partner[k] = -1
    ti.loop_config(serialize=True)
    for _ in range(1):
        m = 0
        for k in range(count):
            i, j = pair[k][0], pair[k][1]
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
        self._detected = np.zeros(2, dtype=np.int32)  # the holes and pairs detected
        self.key = allocate(ti.i32, cap)
        self.cx = allocate(ti.types.vector(2, float), cap)
        self.cv = allocate(ti.types.vector(2, float), cap)
        self.cp = allocate(float, cap)
        self.cphase = allocate(ti.i32, cap)
        self.pair = allocate(ti.types.vector(2, ti.i32), cap)
        self.candidates = Candidates(self.key, self.cx, self.cv, self.cp, self.cphase)
        per_particle, starts = capacity, capacity + 1
        self._marks = Marks(hole_bits=allocate(ti.i32, per_particle),
                            holes=allocate(ti.i32, per_particle),
                            hole_start=allocate(ti.i32, starts),
                            nearest=allocate(ti.i32, per_particle),
                            proposes=allocate(ti.i32, per_particle),
                            pair_start=allocate(ti.i32, starts),
                            blocks=allocate(ti.i32, scan_blocks(capacity)))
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

    def detect(self, state: ParticleState) -> tuple[int, int]:
        """List the candidate holes (:attr:`key`, :attr:`cx`, :attr:`cv`, :attr:`cp`,
        :attr:`cphase`) and crowded pairs (:attr:`pair`) of ``state``, each in key
        order, at most :attr:`cap` of each; returns how many of each are listed."""
        nl, box = self.neighbors, self.neighbors.box
        self._detected[:] = 0
        args = (nl.neighborhood(state.x, state.kind), state.v, state.p, state.phase,
                state.normal, state.n, self.hole_r, self.h, self.alpha, box.x0, box.y0,
                box.x1, box.y1, int(box.periodic_x), self.margin)
        _detect(*args, self.merge_r, self._marks, self._detected)
        holes, crowded = (min(int(k), self.cap) for k in self._detected)
        if holes or crowded:
            _list_candidates(*args, self._marks, serial_cells(state.n), self.candidates,
                             self.pair, self.cap)
        self.candidates_found = (holes, crowded)
        return holes, crowded

    def manage(self, state: ParticleState):
        """Fill holes and merge crowded pairs; returns (inserted, merged).  After a
        change, :attr:`origin` and :attr:`absorbed` describe it.  Detection, choice
        and renumbering run on the device: the host reads counts only."""
        holes, crowded = self.detect(state)
        if not holes and not crowded:
            return 0, 0
        box = self.neighbors.box
        periodic, n, width = int(box.periodic_x), state.n, box.width
        _accept_holes(self.candidates, holes, self.hole_r ** 2, periodic, width,
                      self._take, self.found)
        inserted = int(self.found[None])
        _select_pairs(self.pair, crowded, n, self.renumbering.kept, self._partner,
                      self.found)
        merged = int(self.found[None])
        n_new = self.renumbering.keep_flagged(n, self._partner, inserted)
        _merge(state.x, state.v, state.p, self._partner, n, periodic, box.x0, width)
        state.renumber(self.origin, n_new)
        _insert(self.candidates, self._take, n_new - inserted, inserted, state.fields)
        return inserted, merged
