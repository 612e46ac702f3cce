"""Interface quantities (method.md section 4): smoothed colour, density and viscosity;
normal; curvature; the CSF surface-tension force.

With w_ij the least-squares weight (:func:`fpm_taichi.lsq.weight`, w_ii = 1) and the sums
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
:mod:`fpm_taichi.projection`): F = s grad c~ with s = sigma kappa^ - [rho] Phi^, Phi the
gravity potential g . x at the nearest point of the interface (:func:`potential`),
then averaged across the band (:func:`band_average` weighted towards the normal).
"""

import taichi as ti

from .domain import displacement
from .lsq import MIN_ROWS, cholesky, cholesky_solve, pivot_ratio, taylor_row, unit, \
    weight, zeros66
from .state import FLUID


@ti.kernel
def smooth_phase_fields(x: ti.template(), n: ti.i32, index: ti.template(),
                        count: ti.template(), kind: ti.template(), phase: ti.template(),
                        density: ti.template(), viscosity: ti.template(),
                        colour: ti.template(), rho: ti.template(), mu: ti.template(),
                        h: float, alpha: float, period_x: float):
    """Shepard averages c~, rho, mu over the fluid particles around each particle."""
    for i in range(n):
        sw = 0.0
        sc = 0.0
        sr = 0.0
        sm = 0.0
        if kind[i] == FLUID:
            sw = 1.0
            sc = ti.cast(phase[i], float)
            sr = density[phase[i]]
            sm = viscosity[phase[i]]
        for k in range(count[i]):
            j = index[i, k]
            if kind[j] == FLUID:
                w = weight(displacement(x[i], x[j], period_x), h, alpha)
                sw += w
                sc += w * ti.cast(phase[j], float)
                sr += w * density[phase[j]]
                sm += w * viscosity[phase[j]]
        if sw > 0.0:
            colour[i] = sc / sw
            rho[i] = sr / sw
            mu[i] = sm / sw
        else:  # a wall particle with no fluid near it
            colour[i] = 0.0
            rho[i] = density[0]
            mu[i] = viscosity[0]


@ti.func
def fluid_average(x: ti.template(), i, index: ti.template(), count: ti.template(),
                  kind: ti.template(), values: ti.template(), h, alpha, period_x):
    """sum_j w_ij a_j / sum_j w_ij over the fluid particles j among the neighbours of i
    and i itself (zero when there is none); a scalar or vector field ``values``."""
    sw = 0.0
    s = values[i] * 0.0
    if kind[i] == FLUID:
        sw = 1.0
        s = values[i]
    for k in range(count[i]):
        j = index[i, k]
        if kind[j] == FLUID:
            w = weight(displacement(x[i], x[j], period_x), h, alpha)
            sw += w
            s += w * values[j]
    avg = s * 0.0
    if sw > 0.0:
        avg = s / sw
    return avg


@ti.func
def fluid_average_row(x: ti.template(), i, index: ti.template(), count: ti.template(),
                      kind: ti.template(), h, alpha, period_x, active, off: ti.template()):
    """The row of ``a_i - fluid_average(a)_i`` at a wall particle i as matrix entries:
    off[i, k] = -w_ij / sum_j w_ij over its fluid neighbours j (zero where there is none,
    or where ``active`` is false, leaving the unit row a_i)."""
    sw = 0.0
    for k in range(count[i]):
        j = index[i, k]
        w = 0.0
        if active and kind[j] == FLUID:
            w = weight(displacement(x[i], x[j], period_x), h, alpha)
        off[i, k] = w
        sw += w
    for k in range(count[i]):
        if sw > 0.0:
            off[i, k] = -off[i, k] / sw


@ti.kernel
def resmooth_colour(x: ti.template(), n: ti.i32, index: ti.template(),
                    count: ti.template(), kind: ti.template(), src: ti.template(),
                    dst: ti.template(), h: float, alpha: float, period_x: float):
    """One more Shepard pass over the fluid particles: dst_i = sum_j w_ij src_j / sum_j w_ij."""
    for i in range(n):
        dst[i] = fluid_average(x, i, index, count, kind, src, h, alpha, period_x)


@ti.kernel
def normals(grad_c: ti.template(), n: ti.i32, threshold: float, normal: ti.template(),
            has_normal: ti.template()):
    """n = grad c~ / |grad c~| where |grad c~| > threshold (zero elsewhere)."""
    for i in range(n):
        g = grad_c[i]
        mag = g.norm()
        if mag > threshold:
            normal[i] = g / mag
            has_normal[i] = 1
        else:
            normal[i] = ti.Vector([0.0, 0.0])
            has_normal[i] = 0


@ti.kernel
def curvature(x: ti.template(), n: ti.i32, index: ti.template(), count: ti.template(),
              kind: ti.template(), normal: ti.template(), has_normal: ti.template(),
              kappa: ti.template(), h: float, alpha: float, period_x: float,
              rcond_min: float):
    """kappa = -div n at the fluid particles, by a least-squares fit over the fluid
    neighbours that have a normal (wall particles, whose c~ is an average of their
    fluid neighbours', would flatten the normals near a wall)."""
    for i in range(n):
        value = 0.0
        if has_normal[i] and kind[i] == FLUID:
            M = zeros66()
            rows = 0
            for k in range(count[i]):
                j = index[i, k]
                if has_normal[j] and kind[j] == FLUID:
                    d = displacement(x[i], x[j], period_x)
                    m = taylor_row(d, h)
                    M += weight(d, h, alpha) * m.outer_product(m)
                    rows += 1
            if rows >= MIN_ROWS:
                L = cholesky(M)
                if pivot_ratio(L) >= rcond_min:
                    sx = cholesky_solve(L, unit(1))
                    sy = cholesky_solve(L, unit(2))
                    div = 0.0
                    for k in range(count[i]):
                        j = index[i, k]
                        if has_normal[j] and kind[j] == FLUID:
                            d = displacement(x[i], x[j], period_x)
                            m = taylor_row(d, h)
                            w = weight(d, h, alpha)
                            dn = normal[j] - normal[i]
                            div += w * (m.dot(sx) * dn[0] + m.dot(sy) * dn[1])
                    value = -div / h
        kappa[i] = value


@ti.kernel
def band_average(x: ti.template(), n: ti.i32, index: ti.template(),
                 count: ti.template(), kind: ti.template(), has_normal: ti.template(),
                 grad_c: ti.template(), normal: ti.template(), values: ti.template(),
                 out: ti.template(), smooth: ti.i32, along_normal: ti.i32, h: float,
                 alpha: float, period_x: float):
    """a^_i = sum_j W_ij a_j / sum_j W_ij over the fluid neighbours j (and i) that have
    a normal, W_ij = w_ij |grad c~_j|, and with ``along_normal``
    W_ij = w_ij |grad c~_j| (n_i . e_ij)^4 (e_ij the unit vector from i to j): an
    average across the band more than along it (per pass, 5 times the variance across
    as along, against 1 for the plain weight).  ``values`` is the band field a
    (curvature, potential).  Wall particles take no part: their zero would pull the
    band's values towards zero near every wall, more with every pass.

    With ``smooth`` this replaces a everywhere; without, only at fluid particles that
    have no normal of their own (the rim of the band), so that every particle whose
    stencil sees the interface has a value.  Wall particles get zero.
    """
    for i in range(n):
        value = 0.0
        if kind[i] == FLUID:
            if has_normal[i] and not smooth:
                value = values[i]
            else:
                sw = 0.0
                sk = 0.0
                if has_normal[i]:
                    sw = grad_c[i].norm()
                    sk = sw * values[i]
                for k in range(count[i]):
                    j = index[i, k]
                    if has_normal[j] and kind[j] == FLUID:
                        d = displacement(x[i], x[j], period_x)
                        w = weight(d, h, alpha) * grad_c[j].norm()
                        if along_normal and has_normal[i]:
                            w *= (normal[i].dot(d) / d.norm()) ** 4
                        sw += w
                        sk += w * values[j]
                if sw > 0.0:
                    value = sk / sw
        out[i] = value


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
def add_interface_source(n: ti.i32, coef: ti.template(),
                         stencil_of_colour: ti.template(), rhs: ti.template()):
    """rhs_i += s_i [(I - beta) c~]_i: the balanced-force source (see
    :mod:`fpm_taichi.projection`)."""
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
