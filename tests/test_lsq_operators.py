"""Least-squares derivative operators: exactness, agreement with NumPy, order, guard.

One state, one bounded and one periodic neighbour list with their operators, and the
input/output fields are allocated once per module (kernel instantiations cost ~0.5 s
per new field combination) and refilled by every test.

Rounding tolerance used for "exact" results.  A derivative of order k is
sum_j c_ij (f_j - f_i) with |c_ij| ~ 1 / h^k over ~30 neighbours, and the c_ij come from
a 6 x 6 Cholesky solve of the scaled normal matrix, whose 1/cond estimate is ~1e-4 on
these clouds (h = 3 dx).  Rounding of f (relative eps) and of the coefficients therefore
gives errors of order  eps * max|f| / h^k  times a factor of tens to a few hundred
(measured worst cases on the clouds used here: ~200 for the Laplacian, ~25 for the
gradient).  The tolerance is EXACT_FACTOR = 1000 times that unit: with h = 0.1 that is
~2e-11 absolute for |f| <= 1 on Laplacians of size ~1, while any error in the method (a
wrong Taylor factor, a dropped neighbour, a missing periodic image) gives errors of
order one.
"""

import numpy as np
import pytest
import taichi as ti

from fpm_taichi.engine import clouds
from fpm_taichi.engine.domain import Box
from fpm_taichi.engine.lsq import IllConditionedStencil
from fpm_taichi.engine.neighbors import NeighborList, slot_positions
from fpm_taichi.engine.operators import DEFAULT_ALPHA, DerivativeOperators
from fpm_taichi.engine.state import WALL, ParticleState

CAP = 4096
EPS = np.finfo(np.float64).eps
EXACT_FACTOR = 1000.0
H_FINE = 0.05  # finest radius used on the bounded list (it is created with it)


class Setup:
    """A state, a neighbour list, its operators and the I/O fields, reused by tests."""

    def __init__(self, box, h):
        self.box = box
        self.state = ParticleState(CAP)
        self.nl = NeighborList(CAP, box, h, room=64)
        self.ops = DerivativeOperators(self.nl)
        self.f = ti.field(float, CAP)
        self.u = ti.Vector.field(2, float, CAP)
        self.grad = ti.Vector.field(2, float, CAP)
        self.lap = ti.field(float, CAP)
        self.div = ti.field(float, CAP)

    def load(self, cloud, h):
        self.nl.set_radius(h)
        self.state.set_particles(cloud.x, kind=cloud.kind, normal=cloud.normal)
        self.nl.build(self.state.x, cloud.n)
        self.ops.build(self.state.x)
        self.n = cloud.n
        self.x = cloud.x

    def apply(self, f_values, u_values=None):
        """Gradient and Laplacian of f (and divergence of u) as NumPy arrays."""
        self.f.from_numpy(pad(f_values))
        self.ops.gradient(self.f, self.grad)
        self.ops.laplacian(self.f, self.lap)
        out = [self.grad.to_numpy()[: self.n], self.lap.to_numpy()[: self.n]]
        if u_values is not None:
            self.u.from_numpy(pad(u_values))
            self.ops.divergence(self.u, self.div)
            out.append(self.div.to_numpy()[: self.n])
        return out


def pad(values):
    values = np.asarray(values, np.float64)
    out = np.zeros((CAP,) + values.shape[1:])
    out[: len(values)] = values
    return out


@pytest.fixture(scope="module")
def bounded():
    return Setup(Box(0.0, 0.0, 1.0, 1.0), H_FINE)


@pytest.fixture(scope="module")
def periodic():
    return Setup(Box(0.0, 0.0, 1.0, 1.0, periodic_x=True), 0.1)


# -- quadratic polynomials ------------------------------------------------------------
def quadratic(c, x, y):
    """c0 + c1 x + c2 y + c3 x^2 + c4 x y + c5 y^2, its gradient and Laplacian."""
    value = c[0] + c[1] * x + c[2] * y + c[3] * x * x + c[4] * x * y + c[5] * y * y
    grad = np.column_stack([c[1] + 2 * c[3] * x + c[4] * y, c[2] + c[4] * x + 2 * c[5] * y])
    return value, grad, np.full_like(x, 2 * c[3] + 2 * c[5])


MONOMIALS = {name: np.eye(6)[k] for k, name in enumerate(["1", "x", "y", "xx", "xy", "yy"])}
MONOMIALS["combination"] = np.random.default_rng(42).normal(size=6)


def assert_rounding(got, want, scale, h, k, what):
    tol = EXACT_FACTOR * EPS * scale / h**k
    err = np.abs(got - want).max()
    units = err / tol * EXACT_FACTOR
    assert err <= tol, f"{what}: max error {err:.3g} > {tol:.3g} ({units:.0f} units)"


@pytest.mark.parametrize("m", [20, 30])
@pytest.mark.parametrize("name", list(MONOMIALS))
def test_quadratics_reproduced_bounded(bounded, m, name):
    cloud = clouds.jittered_box(bounded.box, m, jitter=0.3, seed=m)
    h = 3.0 * cloud.dx
    bounded.load(cloud, h)
    c = MONOMIALS[name]
    X, Y = cloud.x[:, 0], cloud.x[:, 1]
    f, grad_f, lap_f = quadratic(c, X, Y)
    # a vector field of two different quadratics, for the divergence
    c2 = np.roll(c, 2) + 0.5
    g2, grad_g2, _ = quadratic(c2, X, Y)
    u = np.column_stack([f, g2])
    div_u = grad_f[:, 0] + grad_g2[:, 1]
    grad, lap, div = bounded.apply(f, u)
    scale = max(np.abs(f).max(), np.abs(g2).max())
    assert_rounding(grad, grad_f, scale, h, 1, f"gradient of {name}")
    assert_rounding(lap, lap_f, scale, h, 2, f"Laplacian of {name}")
    assert_rounding(div, div_u, scale, h, 1, f"divergence for {name}")
    assert (cloud.kind == WALL).sum() > 0  # walls (one-sided stencils) are included


@pytest.mark.parametrize("name", ["1", "y", "yy", "combination"])
def test_quadratics_in_y_reproduced_periodic(periodic, name):
    """Quadratics in y (constant in x, hence periodic) on a periodic cloud with walls
    at the top and bottom.  Exactness holds whichever x image enters the rows, so the
    image itself is checked by the shift test and the lstsq comparison below."""
    cloud = clouds.jittered_box(periodic.box, 30, jitter=0.3, seed=3)
    h = 3.0 * cloud.dx
    periodic.load(cloud, h)
    c = MONOMIALS[name] * np.array([1, 0, 1, 0, 0, 1])  # drop the x terms
    X, Y = cloud.x[:, 0], cloud.x[:, 1]
    f, grad_f, lap_f = quadratic(c, X, Y)
    c2 = np.array([0.3, 0.0, -1.2, 0.0, 0.0, 0.7])
    g2, grad_g2, _ = quadratic(c2, X, Y)
    u = np.column_stack([f, g2])
    grad, lap, div = periodic.apply(f, u)
    scale = max(np.abs(f).max(), np.abs(g2).max(), 1.0)
    assert_rounding(grad, grad_f, scale, h, 1, f"periodic gradient of {name}")
    assert_rounding(lap, lap_f, scale, h, 2, f"periodic Laplacian of {name}")
    assert_rounding(div, grad_g2[:, 1], scale, h, 1, f"periodic divergence for {name}")


def test_periodic_operators_are_translation_invariant(periodic):
    """Shift the cloud by s in x (wrapped into [0, 1)) and the periodic field with it:
    every particle's derivatives must be unchanged to rounding, although the shift moves
    particles onto and off the seam."""
    cloud = clouds.jittered_box(periodic.box, 30, jitter=0.3, seed=4)
    # not a multiple of dx: wall particles are dx apart, and a pair at distance h
    # to within rounding could drop in or out of the stencil with the shift
    h = 3.1 * cloud.dx
    X, Y = cloud.x[:, 0], cloud.x[:, 1]

    def field(x, y):
        return np.sin(2 * np.pi * x) * (1.0 + y * y) + np.cos(4 * np.pi * x + 1.0) * y

    periodic.load(cloud, h)
    grad0, lap0 = periodic.apply(field(X, Y))
    shift = 0.37
    moved = clouds.Cloud(x=np.column_stack([np.mod(X + shift, 1.0), Y]), kind=cloud.kind,
                         normal=cloud.normal, side=cloud.side, dx=cloud.dx)
    periodic.load(moved, h)
    grad1, lap1 = periodic.apply(field(moved.x[:, 0] - shift, Y))
    xm = moved.x[:, 0]
    near_seam = (np.minimum(X, 1 - X) < h) | (np.minimum(xm, 1 - xm) < h)
    assert near_seam.sum() > 50
    scale = 2.0
    assert_rounding(grad1, grad0, scale, h, 1, "gradient after a periodic shift")
    assert_rounding(lap1, lap0, scale, h, 2, "Laplacian after a periodic shift")
    # and the result is an approximation of the true derivative at the seam as well
    # as elsewhere (second order: |error| ~ h^2 |f'''| ~ 0.01 * (2 pi)^3 is the scale)
    exact_dx = 2 * np.pi * np.cos(2 * np.pi * X) * (1 + Y * Y) \
        - 4 * np.pi * np.sin(4 * np.pi * X + 1.0) * Y
    fluid = cloud.kind != WALL
    err = np.abs(grad0[:, 0] - exact_dx)[fluid]
    seam = (np.minimum(X, 1 - X) < h)[fluid]
    assert err[seam].max() <= 2.0 * err[~seam].max()


# -- agreement with numpy.linalg.lstsq ------------------------------------------------
def lstsq_derivatives(x, i, neighbours, psi, h, alpha, period):
    d = x[neighbours] - x[i]
    if period > 0:
        d[:, 0] -= period * np.round(d[:, 0] / period)
    xi, eta = d[:, 0] / h, d[:, 1] / h
    rows = np.column_stack([np.ones_like(xi), xi, eta, 0.5 * xi**2, xi * eta, 0.5 * eta**2])
    w = np.exp(-alpha * (d[:, 0] ** 2 + d[:, 1] ** 2) / h**2)
    sw = np.sqrt(w)
    a = np.linalg.lstsq(sw[:, None] * rows, sw * psi[neighbours], rcond=None)[0]
    return np.array([a[1] / h, a[2] / h]), (a[3] + a[5]) / h**2


@pytest.mark.parametrize("which", ["bounded", "periodic"])
def test_matches_numpy_lstsq(request, which):
    setup = request.getfixturevalue(which)
    cloud = clouds.jittered_box(setup.box, 25, jitter=0.35, seed=9)
    h = 2.8 * cloud.dx
    setup.load(cloud, h)
    psi = np.random.default_rng(10).uniform(-1.0, 1.0, cloud.n)  # not smooth at all
    grad, lap = setup.apply(psi)
    x = setup.state.x.to_numpy()[: cloud.n]
    lists = setup.nl.to_lists()
    X = cloud.x
    picks = {int(np.argmin(np.hypot(X[:, 0] - 0.5, X[:, 1] - 0.5))),  # centre
             int(np.argmin(np.hypot(X[:, 0] - 0.0, X[:, 1] - 0.0))),  # corner / seam wall
             int(np.argmin(np.hypot(X[:, 0] - 1.0, X[:, 1] - 0.47))),  # side wall / seam
             int(np.argmin(np.hypot(X[:, 0] - 0.02, X[:, 1] - 0.6))),  # near x = 0
             int(np.argmin(np.hypot(X[:, 0] - 0.3, X[:, 1] - 0.99)))}  # near top wall
    picks |= set(np.random.default_rng(11).choice(cloud.n, 5, replace=False).tolist())
    for i in sorted(picks):
        g_ref, l_ref = lstsq_derivatives(x, i, lists[i], psi, h, DEFAULT_ALPHA,
                                         setup.box.period)
        # psi is O(1) and rough, so the derivatives are O(1/h), O(1/h^2): compare
        # relative to those scales
        np.testing.assert_allclose(grad[i], g_ref, rtol=0, atol=1e-10 / h,
                                   err_msg=f"gradient at particle {i}")
        np.testing.assert_allclose(lap[i], l_ref, rtol=0, atol=1e-10 / h**2,
                                   err_msg=f"Laplacian at particle {i}")
        assert np.abs(g_ref).max() > 1e-2 / h  # the comparison is not between zeros


# -- order of accuracy ----------------------------------------------------------------
def test_convergence_order(bounded):
    def f(x, y):
        return np.sin(2 * x + 1) * np.cos(3 * y - 0.5) + np.exp(0.5 * x * y)

    def grad_f(x, y):
        e = np.exp(0.5 * x * y)
        return np.column_stack([2 * np.cos(2 * x + 1) * np.cos(3 * y - 0.5) + 0.5 * y * e,
                                -3 * np.sin(2 * x + 1) * np.sin(3 * y - 0.5) + 0.5 * x * e])

    def lap_f(x, y):
        return -13 * np.sin(2 * x + 1) * np.cos(3 * y - 0.5) \
            + 0.25 * (x * x + y * y) * np.exp(0.5 * x * y)

    hs, grad_err, lap_err = [], [], []
    for m in (15, 30, 60):  # 60: 3600 interior + 240 wall particles <= CAP
        cloud = clouds.jittered_box(bounded.box, m, jitter=0.3, seed=100 + m)
        h = 3.0 * cloud.dx
        bounded.load(cloud, h)
        X, Y = cloud.x[:, 0], cloud.x[:, 1]
        grad, lap = bounded.apply(f(X, Y))
        inner = (np.abs(X - 0.5) <= 0.25) & (np.abs(Y - 0.5) <= 0.25)  # same region
        hs.append(h)
        grad_err.append(np.abs(grad - grad_f(X, Y))[inner].max())
        lap_err.append(np.abs(lap - lap_f(X, Y))[inner].max())
    grad_order = np.polyfit(np.log(hs), np.log(grad_err), 1)[0]
    lap_order = np.polyfit(np.log(hs), np.log(lap_err), 1)[0]
    assert grad_order > 1.7, (grad_order, grad_err)
    assert lap_order > 0.8, (lap_order, lap_err)
    assert grad_err[-1] < 1e-2 and lap_err[-1] < 0.5  # and the errors are small


# -- conditioning guard ---------------------------------------------------------------
def _cloud(x):
    n = len(x)
    return clouds.Cloud(x=x, kind=np.zeros(n, np.int32), normal=np.zeros((n, 2)),
                        side=np.zeros(n, np.int64), dx=0.0)


def test_collinear_neighbours_raise_naming_particle(bounded):
    """A good jittered block in y < 0.55 and, far from it, particles on one line."""
    good = clouds.jittered_box(Box(0.0, 0.0, 1.0, 0.5), 20, seed=1).x
    line = np.column_stack([np.linspace(0.1, 0.9, 41), np.full(41, 0.8)])
    x = np.concatenate([good, line])
    h = 3.0 * 0.05
    with pytest.raises(IllConditionedStencil, match=rf"particle {len(good)} at") as err:
        bounded.load(_cloud(x), h)
    assert "1/cond" in str(err.value) or "collinear" in str(err.value)
    # the good block alone builds, and the guard recorded sane estimates for it
    bounded.load(_cloud(good), h)
    rc = bounded.ops.guard.rcond.to_numpy()[: len(good)]
    assert rc.min() >= bounded.ops.rcond_min


def test_too_few_neighbours_raise_naming_particle(bounded):
    good = clouds.jittered_box(Box(0.0, 0.0, 1.0, 0.5), 20, seed=2).x
    lonely = np.array([[0.5, 0.9], [0.52, 0.9], [0.5, 0.93], [0.47, 0.88]])
    x = np.concatenate([good, lonely])
    with pytest.raises(IllConditionedStencil,
                       match=rf"particle {len(good)} at .*only 3 least-squares rows"):
        bounded.load(_cloud(x), 0.15)


def test_bad_alpha(bounded):
    with pytest.raises(ValueError, match="alpha"):
        DerivativeOperators(bounded.nl, alpha=0.0)


@pytest.mark.parametrize("fit", ["full", "difference"])
def test_hessian_stencils_reproduce_second_derivatives(bounded, fit):
    """``hessian=True``: the stencils of d2/dx2, d2/dxdy, d2/dy2 are exact on every
    quadratic (walls included) and their xx + yy is the Laplacian stencil."""
    cloud = clouds.jittered_box(bounded.box, 20, jitter=0.3, seed=7)
    bounded.load(cloud, 3.0 * cloud.dx)
    ops = DerivativeOperators(bounded.nl, fit=fit, hessian=True)
    ops.build(bounded.state.x)
    n, table, coef = ops.stencil_args()
    count = table.count.to_numpy()[:n]
    slots = slot_positions(table.start.to_numpy()[:n], count)
    rows = np.repeat(np.arange(n), count)
    second, coef = ops.hessian_table().to_numpy()[slots], coef.to_numpy()[slots]
    c = MONOMIALS["combination"]
    f, _, _ = quadratic(c, cloud.x[:, 0], cloud.x[:, 1])
    diff = f[table.index.to_numpy()[slots]] - f[rows]
    got = np.zeros((n, 3))
    np.add.at(got, rows, diff[:, None] * second)
    want = np.array([2 * c[3], c[4], 2 * c[5]])
    h = 3.0 * cloud.dx
    assert_rounding(got, np.broadcast_to(want, got.shape), np.abs(f).max(), h, 2,
                    f"second derivatives ({fit} fit)")
    lap = second[:, 0] + second[:, 2]
    assert np.abs(lap - coef[:, 2]).max() <= EXACT_FACTOR * EPS / h ** 2
    with pytest.raises(RuntimeError, match="hessian"):
        bounded.ops.hessian_table()
