"""Interface quantities (docs/method.md sections 6 and 7): smoothed colour, density and viscosity;
normal; curvature; the CSF surface-tension force.

With w_ij the least-squares weight (:func:`fpm_taichi.engine.lsq.weight`, w_ii = 1) and the sums
over the fluid particles j among the neighbours of i and i itself,

    c~_i   = sum_j w_ij c_j / sum_j w_ij,      c_j = phase index (0 or 1),
    rho_i  = sum_j w_ij rho_j / sum_j w_ij,    mu_i likewise.

Wall particles get the averages of their fluid neighbours, so that the least-squares
gradients near a wall see no false interface.  Away from the interface the averages
equal the phase values.

    n_i     = grad c~_i / |grad c~_i|           where |grad c~_i| > threshold / h,
    kappa_i = -div n (x_i),

the divergence from a least-squares fit over the neighbours that have a normal (at
least six; otherwise kappa_i = 0).  With c = 1 inside a circular drop of radius R,
grad c~ points inwards and kappa = +1/R.  Optionally kappa is then averaged over the
band with weights w_ij |grad c~_j|; particles at the rim of the band, which have no
normal of their own, always get that average (:func:`band_average`).  The CSF force per unit volume is

    F_s = sigma kappa grad c~ / [c],    [c] = 1.

With gravity and two densities the buoyancy is an interface force too (see
:mod:`fpm_taichi.flow.projection`): F = s grad c~ with s = sigma kappa^ - [rho] Phi^, Phi the
gravity potential g_r . (x - x_ref) at the nearest point of the interface (:func:`potential`),
then averaged across the band (:func:`band_average` weighted towards the normal).
"""

from typing import NamedTuple

import taichi as ti

from ..engine import runtime
from ..engine.domain import (NO_WALLS, displacement, image_allowed, images_near,
                             mirror_image, mirror_point, reflect, wall_distance)
from ..engine.lsq import (cholesky_solve, factor, moment, neighbour_or_self, shepard_weight,
                          slot_shepard_weight, taylor_row, unit, weight, zeros66)
from ..engine.neighbors import neighbour, slot
from ..engine.state import FLUID


class Phases(NamedTuple):
    """Each particle's phase, and the phases' densities and viscosities (tables indexed
    by phase), as one kernel argument."""

    phase: object
    density: object
    viscosity: object


class Properties(NamedTuple):
    """The smoothed fields :func:`smooth_phase_fields` writes."""

    colour: object
    rho: object
    mu: object


class Band(NamedTuple):
    """What the band averages weigh with (:func:`band_average`)."""

    has_normal: object
    near_band: object  # :func:`mark_band`
    grad_c: object
    normal: object
    members: object  # the particles with near_band 1, in increasing index (mark_band)
    size: object     # how many (a 0-d field)


@ti.func
def _phase_sums(nb: ti.template(), i, centre, first_image, ph: ti.template(), h, alpha,
                period_x, walls, images, kept: ti.template(), weights: ti.template()):
    """[sum w, sum w c, sum w rho, sum w mu, lowest phase, highest phase] with
    w = w(x_j - centre), over the fluid particles j among the neighbours of i and i
    itself (w = 1 when centre = x_i), as seen in images ``first_image`` to
    ``images - 1`` (:func:`fpm_taichi.engine.domain.mirror_image`; 0 is the particles
    themselves), those within h of centre (:func:`~fpm_taichi.engine.lsq.shepard_weight`);
    with ``kept`` (compile-time; centre x_i and image 0 only) the weights are the fit's
    in ``weights`` (:func:`~fpm_taichi.engine.lsq.slot_shepard_weight`)."""
    s = ti.Vector([0.0, 0.0, 0.0, 0.0, 1e9, -1e9])
    if first_image == 0 and nb.kind[i] == FLUID:
        s = ti.Vector([1.0, ti.cast(ph.phase[i], float), ph.density[ph.phase[i]],
                       ph.viscosity[ph.phase[i]], ti.cast(ph.phase[i], float),
                       ti.cast(ph.phase[i], float)])
    for m in range(first_image, images):
        if image_allowed(m, period_x):
            for k in range(nb.count[i] + ti.min(m, 1)):
                j, w, ok = slot_shepard_weight(nb, i, k, centre, m, walls, h, alpha,
                                               period_x, kept, weights)
                if ok:
                    p = ti.cast(ph.phase[j], float)
                    s[0] += w
                    s[1] += w * p
                    s[2] += w * ph.density[ph.phase[j]]
                    s[3] += w * ph.viscosity[ph.phase[j]]
                    s[4] = ti.min(s[4], p)
                    s[5] = ti.max(s[5], p)
    return s


@ti.kernel
def smooth_phase_fields(nb: ti.template(), n: ti.i32, ph: ti.template(),
                        out: ti.template(), h: float, alpha: float, period_x: float,
                        walls: ti.math.vec4, mirror: ti.template(), contact: ti.template(),
                        kept: ti.template(), weights: ti.template()):
    """Shepard averages c~, rho, mu (into the Properties ``out``) over the fluid
    particles around each particle (with ``kept``, compile-time, the neighbours' weights
    about the particle itself read from the fit's ``weights``, the same numbers as
    evaluated; :func:`~fpm_taichi.engine.lsq.slot_shepard_weight`).  Without ``mirror``,
    ``contact`` counts the particles within 3 h of a wall line that see both phases:
    where there is none, the mirror changes nothing here or in the normals, curvature
    and band averages.  With ``mirror``, there the sums take in the mirror images of
    the fluid particles across the wall as well (module doc)."""
    for i in range(n):
        s = _phase_sums(nb, i, nb.x[i], 0, ph, h, alpha, period_x, walls, 1, kept, weights)
        if ti.static(not mirror):
            # 3 h: a normal, and a band value, can reach a particle within h of a wall
            # from a particle that sees both phases up to 2 h further in
            if s[4] < s[5] and wall_distance(nb.x[i], walls, period_x) < 3.0 * h:
                ti.atomic_add(contact[None], 1)
        elif s[4] < s[5]:
            images = images_near(nb.x[i], walls, period_x, h)
            if images > 1:
                centre = mirror_point(nb.x[i], walls, period_x)
                if nb.kind[i] != FLUID:
                    s = _phase_sums(nb, i, centre, 0, ph, h, alpha, period_x, walls, 1,
                                    False, weights)
                seen = _phase_sums(nb, i, centre, 1, ph, h, alpha, period_x, walls,
                                   images, False, weights)
                for q in ti.static(range(4)):
                    s[q] += seen[q]
        if s[0] > 0.0:
            out.colour[i] = s[1] / s[0]
            out.rho[i] = s[2] / s[0]
            out.mu[i] = s[3] / s[0]
        else:  # a wall particle with no fluid near it
            out.colour[i] = 0.0
            out.rho[i] = ph.density[0]
            out.mu[i] = ph.viscosity[0]


@ti.func
def fluid_average(nb: ti.template(), i, values: ti.template(), h, alpha, period_x):
    """sum_j w_ij a_j / sum_j w_ij over the fluid particles j among the neighbours of i
    and i itself (zero when there is none); a scalar or vector field ``values``."""
    sw = 0.0
    s = values[i] * 0.0
    if nb.kind[i] == FLUID:
        sw = 1.0
        s = values[i]
    for k in range(nb.count[i]):
        j, w, ok = shepard_weight(nb, i, k, nb.x[i], 0, NO_WALLS, h, alpha, period_x,
                                  False)
        if ok:
            sw += w
            s += w * values[j]
    avg = s * 0.0
    if sw > 0.0:
        avg = s / sw
    return avg


@ti.func
def fluid_average_row(nb: ti.template(), i, h, alpha, period_x, active, off: ti.template(),
                      first):
    """The row of ``a_i - fluid_average(a)_i`` at a wall particle i as matrix entries:
    off[first + k] = -w_ij / sum_j w_ij over its fluid neighbours j (zero where there is
    none, or where ``active`` is false, leaving the unit row a_i); ``first`` is the
    row's first slot: start_i, or that of one of i's components in a coupled system."""
    sw = 0.0
    for k in range(nb.count[i]):
        w = 0.0
        if active:
            _, w, _ = shepard_weight(nb, i, k, nb.x[i], 0, NO_WALLS, h, alpha, period_x,
                                     False)
        off[first + k] = w
        sw += w
    for k in range(nb.count[i]):
        if sw > 0.0:
            off[first + k] = -off[first + k] / sw


@ti.kernel
def resmooth_colour(nb: ti.template(), n: ti.i32, src: ti.template(), dst: ti.template(),
                    h: float, alpha: float, period_x: float, walls: ti.math.vec4,
                    mirror: ti.template()):
    """One more Shepard pass over the fluid particles: dst_i = sum_j w_ij src_j /
    sum_j w_ij; with ``mirror`` (compile-time), at band particles (0 < src_i < 1)
    within h of a wall, over the mirror images of the fluid particles as well (at a
    wall particle: around its mirror point)."""
    for i in range(n):
        value = fluid_average(nb, i, src, h, alpha, period_x)
        images = 1
        if ti.static(mirror):
            if 0.0 < value < 1.0:
                images = images_near(nb.x[i], walls, period_x, h)
            if images > 1:
                centre = mirror_point(nb.x[i], walls, period_x)
                sw = 0.0
                sc = 0.0
                for m in range(images):
                    if image_allowed(m, period_x):
                        for k in range(nb.count[i] + 1):
                            j, w, ok = shepard_weight(nb, i, k, centre, m, walls, h, alpha,
                                                      period_x, True)
                            if ok:
                                sw += w
                                sc += w * src[j]
                if sw > 0.0:
                    value = sc / sw
        dst[i] = value


@ti.func
def _candidate(nb: ti.template(), i, k, m, has_normal: ti.template(),
               need_normal: ti.template(), h, period_x, walls):
    """(j, d, ok) for slot k of image m around particle i: j the neighbour in slot k
    (i itself for k = count[i], which only images use), d = x_j' - x_i with x_j' its
    image m (:func:`fpm_taichi.engine.domain.mirror_image`), ok when j is a fluid
    particle (with a normal, if ``need_normal``) and 0 < |d| <= h."""
    j = neighbour_or_self(nb, i, k)
    d = displacement(nb.x[i], mirror_image(nb.x[j], nb.x[i], m, walls), period_x)
    ok = nb.kind[j] == FLUID and 0.0 < d.dot(d) <= h * h
    if ti.static(need_normal):
        ok = ok and has_normal[j] == 1
    return j, d, ok


@ti.func
def _add_image_rows(M, rows, nb: ti.template(), i, images, has_normal: ti.template(),
                    need_normal: ti.template(), h, alpha, period_x, walls):
    """(M, rows) with the least-squares rows w m_j m_j^T of the candidates of
    :func:`_candidate` in the mirror images 1 to ``images`` - 1 added, and their
    count."""
    for m in range(1, images):
        if image_allowed(m, period_x):
            for k in range(nb.count[i] + 1):
                _, d, ok = _candidate(nb, i, k, m, has_normal, need_normal, h, period_x,
                                      walls)
                if ok:
                    M += moment(d, h, alpha, 0)
                    rows += 1
    return M, rows


@ti.kernel
def normals(nb: ti.template(), n: ti.i32, colour: ti.template(), grad_c: ti.template(),
            threshold: float, h: float, alpha: float, period_x: float, rcond_min: float,
            walls: ti.math.vec4, mirror: ti.template(), normal: ti.template(),
            has_normal: ti.template()):
    """n = g / |g| where |g| > threshold (zero elsewhere), g = grad c~; with
    ``mirror`` (compile-time), at band particles within h of a wall, g is the
    least-squares gradient
    of c~ over the fluid neighbours and their mirror images instead (the gradient
    whose stencil takes in the wall particles is one-sided there, and its normals
    tilt towards the wall)."""
    for i in range(n):
        g = grad_c[i]
        if ti.static(mirror):
            images = 1
            if nb.kind[i] == FLUID and (g.norm() > threshold or 0.0 < colour[i] < 1.0):
                images = images_near(nb.x[i], walls, period_x, h)
            if images > 1:
                g = _mirrored_gradient(nb, i, images, has_normal, colour, h, alpha,
                                       period_x, rcond_min, walls)
        mag = g.norm()
        if mag > threshold:
            normal[i] = g / mag
            has_normal[i] = 1
        else:
            normal[i] = ti.Vector([0.0, 0.0])
            has_normal[i] = 0


@ti.func
def _mirrored_gradient(nb: ti.template(), i, images, has_normal: ti.template(),
                       colour: ti.template(), h, alpha, period_x, rcond_min, walls):
    """The least-squares gradient of c~ at particle i over its fluid neighbours and
    their mirror images 1 to ``images`` - 1 (zero when the fit is singular); every
    fluid neighbour counts, with a normal or not."""
    M = zeros66()
    rows = 0
    for k in range(nb.count[i]):
        _, d, ok = _candidate(nb, i, k, 0, has_normal, False, h, period_x, walls)
        if ok:
            M += moment(d, h, alpha, 0)
            rows += 1
    M, rows = _add_image_rows(M, rows, nb, i, images, has_normal, False, h, alpha,
                              period_x, walls)
    g = ti.Vector([0.0, 0.0])
    L, _, ok = factor(M, rows, rcond_min)
    if ok:
        sx = cholesky_solve(L, unit(1))
        sy = cholesky_solve(L, unit(2))
        for m in range(images):
            if image_allowed(m, period_x):
                for k in range(nb.count[i] + ti.min(m, 1)):
                    j, d, ok_j = _candidate(nb, i, k, m, has_normal, False, h, period_x,
                                            walls)
                    if ok_j:
                        mr = taylor_row(d, h)
                        dc = weight(d, h, alpha) * (colour[j] - colour[i])
                        g += dc * ti.Vector([mr.dot(sx), mr.dot(sy)]) / h
    return g


@ti.kernel
def curvature(nb: ti.template(), n: ti.i32, normal: ti.template(),
              has_normal: ti.template(), kappa: ti.template(), h: float, alpha: float,
              period_x: float, rcond_min: float, walls: ti.math.vec4,
              mirror: ti.template()):
    """kappa = -div n at the fluid particles, by a least-squares fit over the fluid
    neighbours that have a normal (wall particles, whose c~ is an average of their
    fluid neighbours', would flatten the normals near a wall); with ``mirror``
    (compile-time), within h of a wall, over their mirror images too, each with its
    normal reflected."""
    for i in range(n):
        value = 0.0
        if has_normal[i] and nb.kind[i] == FLUID:
            images = 1
            if ti.static(mirror):
                images = images_near(nb.x[i], walls, period_x, h)
            M = zeros66()
            rows = 0
            for k in range(nb.count[i]):
                j = neighbour(nb, i, k)
                if has_normal[j] and nb.kind[j] == FLUID:
                    M += moment(displacement(nb.x[i], nb.x[j], period_x), h, alpha, 0)
                    rows += 1
            if ti.static(mirror):
                if images > 1:
                    M, rows = _add_image_rows(M, rows, nb, i, images, has_normal, True, h,
                                              alpha, period_x, walls)
            L, _, ok = factor(M, rows, rcond_min)
            if ok:
                sx = cholesky_solve(L, unit(1))
                sy = cholesky_solve(L, unit(2))
                div = 0.0
                for k in range(nb.count[i]):
                    j = neighbour(nb, i, k)
                    if has_normal[j] and nb.kind[j] == FLUID:
                        d = displacement(nb.x[i], nb.x[j], period_x)
                        m = taylor_row(d, h)
                        w = weight(d, h, alpha)
                        dn = normal[j] - normal[i]
                        div += w * (m.dot(sx) * dn[0] + m.dot(sy) * dn[1])
                if ti.static(mirror):
                    for m in range(1, images):
                        if image_allowed(m, period_x):
                            for k in range(nb.count[i] + 1):
                                j, d, ok_j = _candidate(nb, i, k, m, has_normal, True, h,
                                                        period_x, walls)
                                if ok_j:
                                    mr = taylor_row(d, h)
                                    w = weight(d, h, alpha)
                                    dn = reflect(normal[j], m) - normal[i]
                                    div += w * (mr.dot(sx) * dn[0] + mr.dot(sy) * dn[1])
                value = -div / h
        kappa[i] = value


@ti.func
def _band_weight(d, h, alpha, grad_c_j, normal_i, along_normal):
    """W_ij of :func:`band_average` for the displacement d = x_j - x_i: w_ij |grad c~_j|,
    with ``along_normal`` 1 times (n_i . e_ij)^4, with 2 times |grad c~_j| (n_i . e_ij)^4
    (see :func:`band_weights`)."""
    g = grad_c_j.norm()
    w = weight(d, h, alpha) * g
    if along_normal == 1:
        w *= (normal_i.dot(d) / d.norm()) ** 4
    elif along_normal == 2:
        w *= g * (normal_i.dot(d) / d.norm()) ** 4
    return w


@ti.kernel
def mark_band(nb: ti.template(), n: ti.i32, band: ti.template()):
    """near_band_i = 1 at the fluid particles that have a normal or a fluid neighbour
    with one (the particles :func:`band_average` gives a value), 0 elsewhere; and the
    list of those particles in increasing index (one thread: a few nanoseconds a
    particle), the ones :func:`band_average`'s passes visit."""
    has_normal = ti.static(band.has_normal)
    for i in range(n):
        near = 0
        if nb.kind[i] == FLUID:
            near = has_normal[i]
            for k in range(nb.count[i]):
                if _is_band(nb, has_normal, neighbour(nb, i, k)):
                    near = 1
        band.near_band[i] = near
    ti.loop_config(serialize=True)
    for _ in range(1):
        size = 0
        for i in range(n):
            if band.near_band[i]:
                band.members[size] = i
                size += 1
        band.size[None] = size


@ti.kernel
def start_band_average(n: ti.i32, band: ti.template(), raw: ti.template(),
                       work: ti.template(), other: ti.template()):
    """work = raw at the band's particles, 0 elsewhere, and other = 0: the two fields
    :func:`band_average` alternates between, whose entries off the band its passes
    leave as they are."""
    for i in range(n):
        work[i] = raw[i] if band.near_band[i] else 0.0
        other[i] = 0.0


class BandWeights(NamedTuple):
    """The weights of one band average, set by :func:`band_weights` and read by every
    pass of :func:`band_average` (the positions, |grad c~| and the normals do not change
    between passes)."""

    slots: object  # W_ij of i's band neighbours, from slot(nb, i, 0) on (a SlotTable)
    index: object  # j of those, in the neighbour order (a SlotTable of ints)
    count: object  # how many band neighbours i has
    own: object    # W_ii = |grad c~_i| (0 without a normal)
    total: object  # sum_j W_ij over i, its neighbours and their mirror images


@ti.func
def _is_band(nb: ti.template(), has_normal: ti.template(), j):
    return has_normal[j] and nb.kind[j] == FLUID


@ti.func
def _add_images(nb: ti.template(), i, has_normal: ti.template(), grad_c: ti.template(),
                normal_i, along_normal, values: ti.template(), with_values: ti.template(),
                h, alpha, period_x, walls, near, sw, sk):
    """(sw, sk) with W and (if ``with_values``, compile-time) W a added for each mirror
    image near i of its band neighbours and of i, in order; none unless ``near`` (an
    image is only near where a neighbour has a normal)."""
    images = 1
    if near:
        images = images_near(nb.x[i], walls, period_x, h)
    for m in range(1, images):
        if image_allowed(m, period_x):
            for k in range(nb.count[i] + 1):
                j, d, ok = _candidate(nb, i, k, m, has_normal, True, h, period_x, walls)
                if ok:
                    w = _band_weight(d, h, alpha, grad_c[j], normal_i, along_normal)
                    sw += w
                    if ti.static(with_values):
                        sk += w * values[j]
    return sw, sk


@ti.kernel
def band_weights(nb: ti.template(), n: ti.i32, band: ti.template(),
                 weights: ti.template(), along_normal: ti.i32, h: float, alpha: float,
                 period_x: float, walls: ti.math.vec4, mirror: ti.template()):
    """The weights W_ij of :func:`band_average` at the particles near the band:
    W_ij = w_ij |grad c~_j| over the fluid neighbours j that have a normal (listed
    with their j, in the neighbour order, in the first slots of i: a pass reads only
    those), W_ii = |grad c~_i| if i has one, and their sum, which with ``mirror``
    (compile-time) takes in the mirror images within h of a wall too.

    ``along_normal`` (the potential's average; ``Numerics.potential_weight``) is 0 for
    the plain weight; at a particle with a normal, 1 gives
    W_ij = w_ij |grad c~_j| (n_i . e_ij)^4 (e_ij the unit vector from i to j) and 2
    gives W_ij = w_ij |grad c~_j|^2 (n_i . e_ij)^4, W_ii = |grad c~_i|^2.  The power of
    the cosine makes it an average across the band more than along it (per pass, 5
    times the variance across as along, against 1 for the plain weight).  The square
    of |grad c~| weighs each value by the inverse of its error variance: the
    potential's foot distance d = (h / sqrt(alpha)) erfinv(2 c~ - 1) (:func:`potential`)
    turns an error dc of c~ into dd = dc / |dc~/dd|, and |dc~/dd| = |grad c~| on the
    model profile, so in the band's tails, where c~ is within a few 1e-3 of 0 or 1, d
    answers to the cloud's arrangement many times over (docs/validation.md, "The
    potential's tails").

    The sums run in the order the passes add, so that a pass gives what one loop over
    the weights and the values together would, bit for bit."""
    has_normal, grad_c, normal = ti.static(band.has_normal, band.grad_c, band.normal)
    for i in range(n):
        own = 0.0
        sw = 0.0
        listed = 0
        if nb.kind[i] == FLUID and band.near_band[i]:
            if has_normal[i]:
                own = grad_c[i].norm()
                if along_normal == 2:
                    own *= grad_c[i].norm()
                sw = own
            first = slot(nb, i, 0)
            for k in range(nb.count[i]):
                j = neighbour(nb, i, k)
                if _is_band(nb, has_normal, j):
                    d = displacement(nb.x[i], nb.x[j], period_x)
                    w = _band_weight(d, h, alpha, grad_c[j], normal[i],
                                     along_normal * has_normal[i])
                    sw += w
                    weights.slots[first + listed] = w
                    weights.index[first + listed] = j
                    listed += 1
            if ti.static(mirror):
                sw, _ = _add_images(nb, i, has_normal, grad_c, normal[i],
                                    along_normal * has_normal[i], weights.own, False, h,
                                    alpha, period_x, walls, sw > 0.0, sw, 0.0)
        weights.count[i] = listed
        weights.own[i] = own
        weights.total[i] = sw


@ti.func
def _band_value(nb: ti.template(), i, band: ti.template(), values: ti.template(),
                weights: ti.template(), smooth, along_normal, h, alpha, period_x, walls,
                mirror: ti.template()):
    """a^_i of one pass of :func:`band_average`."""
    has_normal, grad_c, normal = ti.static(band.has_normal, band.grad_c, band.normal)
    value = 0.0
    if nb.kind[i] == FLUID and band.near_band[i]:
        if has_normal[i] and not smooth:
            value = values[i]
        else:
            sk = 0.0
            if has_normal[i]:
                sk = weights.own[i] * values[i]
            first = slot(nb, i, 0)
            for q in range(weights.count[i]):
                sk += weights.slots[first + q] * values[weights.index[first + q]]
            if ti.static(mirror):
                _, sk = _add_images(nb, i, has_normal, grad_c, normal[i],
                                    along_normal * has_normal[i], values, True, h,
                                    alpha, period_x, walls, weights.total[i] > 0.0,
                                    0.0, sk)
            if weights.total[i] > 0.0:
                value = sk / weights.total[i]
    return value


# passes of a band average per kernel launch (band_average), an even number: the passes
# of a launch are unrolled at compile time, and the compilation grows faster than their
# count (the 2-core VM, mirror walls: 1 pass 0.17 s, 6 passes 1.1 s, 12 passes 3.9 s,
# 30 passes 19.9 s), while a launch of 6 passes runs as fast per pass as one of 30
# (benchmarks/band_pass_launches.py; docs/benchmarks.md, "The band average's passes in
# launches of six")
PASSES_PER_LAUNCH = 6
# a band of fewer members than this runs each pass on one thread on the CPU: on the
# 2-core VM, launches of 6 passes, ms per pass in parallel / on one thread: 916
# members 0.115 / 0.037, 1,860 0.11 / 0.03-0.06, 3,724 0.19-0.20 / 0.10, 7,428
# 0.19-0.28 / 0.20-0.21, 11,148 0.27-0.41 / 0.28-0.32, 14,836 0.34-0.45 / 0.29-0.48
# (benchmarks/band_pass_launches.py --serial-sizes; docs/benchmarks.md, "The band
# passes and the solves' starts on one thread")
SERIAL_BAND_BELOW_CPU = 8_000


def serial_band(band) -> bool:
    """Whether the passes over ``band`` (a Band that :func:`mark_band` has listed) run
    on one thread: on the CPU below :data:`SERIAL_BAND_BELOW_CPU` members, never on a
    GPU (where its size is not read back)."""
    return runtime.on_cpu() and band.size[None] < SERIAL_BAND_BELOW_CPU


def band_average(nb, band, a, b, weights, smooth: int, along_normal: int, h: float,
                 alpha: float, period_x: float, walls, mirror, passes: int,
                 serial: bool = False):
    """``passes`` passes a^_i = sum_j W_ij a_j / sum_j W_ij over the fluid neighbours j
    (and i) that have a normal, with the weights of :func:`band_weights`, from ``a``
    into ``b``, the next from ``b`` into ``a``, and so on; the result is in ``b`` after
    an odd number of passes, in ``a`` after an even one.  The band field (curvature,
    potential) starts in ``a``.  In parallel the passes run :data:`PASSES_PER_LAUNCH`
    to a launch (an even number, so that every launch starts from ``a``) and the rest
    in one more: the kernel is compiled for those two counts only; on one thread all of
    them run in one launch (:func:`band_passes_serial`).

    Wall particles take no part: their zero would pull the band's values towards zero
    near every wall, more with every pass.  With ``mirror`` (compile-time), within h of
    a wall, the mirror images of those neighbours (and of i) take part too, with their
    values: the band continued across the wall (their weights are recomputed here;
    ``along_normal`` must be the weights').

    With ``smooth`` a pass replaces a everywhere; without, only at fluid particles that
    have no normal of their own (the rim of the band), so that every particle whose
    stencil sees the interface has a value.  A pass visits the band's particles only
    (``band.members``, :func:`mark_band`): the entries of the wall particles and of the
    fluid particles away from the band stay as :func:`start_band_average` set them,
    zero.  ``band`` is the Band of fields the weights read.  With ``serial`` the passes
    run on one thread (:func:`serial_band` says when), the same values.
    """
    if serial:
        band_passes_serial(nb, band, a, b, weights, smooth, along_normal, h, alpha,
                           period_x, walls, mirror, passes)
        return
    full, rest = divmod(passes, PASSES_PER_LAUNCH)
    for count in [PASSES_PER_LAUNCH] * full + ([rest] if rest else []):
        band_pass_launch(nb, band, a, b, weights, smooth, along_normal, h, alpha,
                         period_x, walls, mirror, count)


@ti.kernel
def band_pass_launch(nb: ti.template(), band: ti.template(), a: ti.template(),
                     b: ti.template(), weights: ti.template(), smooth: ti.i32,
                     along_normal: ti.i32, h: float, alpha: float, period_x: float,
                     walls: ti.math.vec4, mirror: ti.template(), passes: ti.template()):
    """``passes`` passes of :func:`band_average` in one launch, each a parallel loop,
    unrolled at compile time: a into b, then b into a, ..."""
    for p in ti.static(range(passes)):
        src, dst = ti.static((a, b) if p % 2 == 0 else (b, a))
        for t in range(band.size[None]):
            i = band.members[t]
            dst[i] = _band_value(nb, i, band, src, weights, smooth, along_normal, h,
                                 alpha, period_x, walls, mirror)


@ti.kernel
def band_passes_serial(nb: ti.template(), band: ti.template(), a: ti.template(),
                       b: ti.template(), weights: ti.template(), smooth: ti.i32,
                       along_normal: ti.i32, h: float, alpha: float, period_x: float,
                       walls: ti.math.vec4, mirror: ti.template(), passes: ti.i32):
    """``passes`` passes of :func:`band_average` on one thread in one launch, a into b,
    then b into a, ...: a loop over the passes, not unrolled, so that it compiles two
    pass bodies (one each way) whatever their count.  The same values as
    :func:`band_pass_launch`'s, bit for bit: a pass writes each dst_i from src alone."""
    ti.loop_config(serialize=True)
    for p in range(passes):
        for t in range(band.size[None]):
            i = band.members[t]
            if p % 2 == 0:
                b[i] = _band_value(nb, i, band, a, weights, smooth, along_normal, h,
                                   alpha, period_x, walls, mirror)
            else:
                a[i] = _band_value(nb, i, band, b, weights, smooth, along_normal, h,
                                   alpha, period_x, walls, mirror)


@ti.func
def erfinv(x):
    """The inverse error function for |x| < 1 (M. Giles, "Approximating the erfinv
    function", GPU Computing Gems, 2011; relative error below 4e-7)."""
    w = -ti.log((1.0 - x) * (1.0 + x))
    p = 0.0
    if w < 5.0:
        w = w - 2.5
        p = 2.81022636e-08
        p = 3.43273939e-07 + p * w
        p = -3.5233877e-06 + p * w
        p = -4.39150654e-06 + p * w
        p = 0.00021858087 + p * w
        p = -0.00125372503 + p * w
        p = -0.00417768164 + p * w
        p = 0.246640727 + p * w
        p = 1.50140941 + p * w
    else:
        w = ti.sqrt(w) - 3.0
        p = -0.000200214257
        p = 0.000100950558 + p * w
        p = 0.00134934322 + p * w
        p = -0.00367342844 + p * w
        p = 0.00573950773 + p * w
        p = -0.0076224613 + p * w
        p = 0.00943887047 + p * w
        p = 1.00167406 + p * w
        p = 2.83297682 + p * w
    return p * x


@ti.kernel
def potential(x: ti.template(), n: ti.i32, has_normal: ti.template(),
              colour: ti.template(), normal: ti.template(), gx: float, gy: float,
              x_ref: float, y_ref: float, h: float, alpha: float, out: ti.template()):
    """Phi at the interface point nearest each band particle (zero off the band):

        Phi_i = g . (x_i - d_i n_i - x_ref),   d_i = (h / sqrt(alpha)) erfinv(2 c~_i - 1),

    d_i the signed distance to the level c~ = 1/2 if c~ has the profile of a flat
    interface smoothed by the weight exp(-alpha r^2 / h^2), c~ = (1 + erf(d sqrt(alpha)
    / h)) / 2 (c~ clipped to [1e-3, 1 - 1e-3]).  Phi_i is then nearly constant along the
    normal across the band, as the balanced force needs, and is not averaged along the
    interface; the band average that follows removes what is left.
    """
    for i in range(n):
        value = 0.0
        if has_normal[i]:
            c = ti.min(ti.max(colour[i], 1e-3), 1.0 - 1e-3)
            d = h / ti.sqrt(alpha) * erfinv(2.0 * c - 1.0)
            foot = x[i] - d * normal[i]
            value = gx * (foot[0] - x_ref) + gy * (foot[1] - y_ref)
        out[i] = value


@ti.kernel
def interface_coefficient(n: ti.i32, sigma: float, kappa: ti.template(), drho: float,
                          phi: ti.template(), out: ti.template()):
    """s = sigma kappa^ - [rho] Phi^: the strength of the interface force s grad c~."""
    for i in range(n):
        out[i] = sigma * kappa[i] - drho * phi[i]


@ti.kernel
def density_weighted_colour(n: ti.i32, colour: ti.template(), rho_0: float, drho: float,
                            out: ti.template()):
    """H(c~) = (rho_0 c~ + [rho] c~^2 / 2) / rho_bar, rho_bar = rho_0 + [rho] / 2: the
    colour whose gradient H' grad c~ = (rho(c~) / rho_bar) grad c~ carries the interface
    force with Brackbill's density scaling (``Numerics.force_weight = "density"``);
    H(0) = 0 and H(1) = 1, so the force's jump across the band is unchanged."""
    rho_bar = rho_0 + 0.5 * drho
    for i in range(n):
        c = colour[i]
        out[i] = c * (rho_0 + 0.5 * drho * c) / rho_bar


@ti.kernel
def add_strength_gradient(n: ti.i32, n_walls: ti.i32, dt: float, rho: ti.template(),
                          by_rho: ti.i32, grad_s: ti.template(), grad_h: ti.template(),
                          div: ti.template()):
    """div_i += dt grad s_i . G_i / rho_i (``by_rho``) or dt grad s_i . G_i at the fluid
    rows (``Numerics.strength_gradient``): the part of the divergence of the interface
    acceleration, div(s G / rho) = s div(G / rho) + grad s . G / rho, that the frozen-s
    source s_i [(I - beta) H]_i leaves out, added to div v* so that the pressure's
    source holds it (G = grad H for the FPM form; G_k(H), which holds 1 / rho, for
    the flux form)."""
    for i in range(n_walls, n):
        value = dt * grad_s[i].dot(grad_h[i])
        if by_rho:
            value /= rho[i]
        div[i] += value


@ti.kernel
def add_interface_source(n: ti.i32, coef: ti.template(),
                         stencil_of_colour: ti.template(), rhs: ti.template()):
    """rhs_i += s_i [(I - beta) c~]_i: the balanced-force source (see
    :mod:`fpm_taichi.flow.projection`)."""
    for i in range(n):
        rhs[i] += coef[i] * stencil_of_colour[i]


@ti.kernel
def interface_force(n: ti.i32, kind: ti.template(), coef: ti.template(),
                    grad_c: ti.template(), force: ti.template()):
    """F = s grad c~ at fluid particles (zero on walls); s = sigma kappa for CSF."""
    for i in range(n):
        f = ti.Vector([0.0, 0.0])
        if kind[i] == FLUID:
            f = coef[i] * grad_c[i]
        force[i] = f
