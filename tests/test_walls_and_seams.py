"""Exact answers at the edges of the domain: a free-slip wall keeps a flow along it
(a no-slip wall does not), a moving wall drives Couette flow, and a periodic seam is
invisible (a scene shifted along its period gives the shifted result)."""

import numpy as np
import pytest

from fpm_taichi.flow.projection import Stepper
from fpm_taichi.flow.scene import Numerics, Phase, Scene
from fpm_taichi.flow.shapes import Circle


CAP = 2048
DX = 1 / 24
PERIODIC = {"left": "periodic", "right": "periodic"}
# h / dx with no lattice pair at distance exactly h (the pairs' squared distances are
# whole multiples of dx^2, and 3.1^2 = 9.61 is not):
# at h = 3 dx the pairs (3 dx, 0) sit on the stencil's edge, where the truncated weight
# is exp(-alpha) = 0.002, not 0, and whether |d|^2 <= h^2 holds is decided by rounding,
# which differs between a pair and its shifted copy (1e-4 of the velocity after one
# step, measured); that is the weight's cut-off, not the seam
TIE_FREE_H = 3.1


def advance(scene, steps):
    """(the stepper after ``steps`` steps, the particles' positions at t = 0)."""
    st = Stepper(scene, capacity=CAP)
    x0 = st.state.x.to_numpy()[:st.n]
    for _ in range(steps):
        st.step()
    return st, x0


def _channel(wall, speed=1.0):
    """One fluid (rho 1, mu 0.1), periodic in x, ``wall`` at top and bottom, moving
    at (speed, 0) everywhere at t = 0."""
    return Scene(name="wall", domain=(0.0, 0.0, 1.0, 0.5), dx=DX, t_end=1.0,
                 walls={**PERIODIC, "bottom": wall, "top": wall},
                 phases=(Phase("liquid", 1.0, 0.1),), velocity=(speed, 0.0),
                 numerics=Numerics(dt_max=0.01, manage_every=0))


@pytest.mark.parametrize("wall", ["free-slip",
                                  pytest.param("no-slip", marks=pytest.mark.slow)])
def test_a_free_slip_wall_keeps_a_uniform_flow_along_it_and_a_no_slip_wall_brakes_it(wall):
    """Uniform flow along the walls, 10 steps of 0.01 (nu t / dx^2 = 5.8: the viscous
    layer reaches several rows).  Free slip: the uniform flow is the exact solution
    (zero shear at the wall, zero normal velocity), kept to the solver tolerance.
    No slip, the control (slow; the Couette test below shows a wall at rest braking
    the flow too): the rows next to the walls slow down by far more."""
    st, _ = advance(_channel(wall), 10)
    s = st.state.to_numpy()
    fluid = s["kind"] == 0
    u, v, y = s["v"][fluid, 0], s["v"][fluid, 1], s["x"][fluid, 1]
    near_wall = np.minimum(y, 0.5 - y) < DX
    if wall == "free-slip":
        assert np.abs(u - 1.0).max() < 1e-6 and np.abs(v).max() < 1e-6
    else:
        assert u[near_wall].max() < 0.7
        assert np.abs(u[~near_wall] - 1.0).max() > 0.01


@pytest.mark.parametrize("form", ["fpm", pytest.param("flux", marks=pytest.mark.slow)])
def test_a_moving_lid_drives_the_exact_couette_profile(form):
    """Periodic in x, the bottom wall at rest, the top one moving at U = 1 along
    itself; one fluid, nu = 1, from rest to t = 1.5 in 50 steps (the implicit viscous
    step damps the slowest mode by 0.77 per step; its steady state does not depend on
    dt).  Steady Couette flow u = U y / H is linear, which the least-squares
    derivatives reproduce exactly: u within 1e-5 of it, v and the pressure's variation
    nil, and the wall shear mu du/dy = mu U / H."""
    scene = Scene(name="couette", domain=(0.0, 0.0, 1.0, 1.0), dx=1 / 16, t_end=1.5,
                  walls=PERIODIC, wall_velocity={"top": (1.0, 0.0)},
                  phases=(Phase("liquid", 1.0, 1.0),),
                  numerics=Numerics(dt_max=0.03, viscous_form=form))
    st = Stepper(scene, capacity=CAP)
    while st.t < scene.t_end * (1 - 1e-12):
        st.step(remaining=scene.t_end - st.t)
    s = st.state.to_numpy()
    fluid = s["kind"] == 0
    y, u = s["x"][fluid, 1], s["v"][fluid, 0]
    assert np.abs(u - y).max() < 1e-5
    assert np.abs(s["v"][fluid, 1]).max() < 1e-8
    assert np.ptp(s["p"][fluid]) < 1e-7
    assert np.polyfit(y, u, 1)[0] == pytest.approx(1.0, rel=1e-5)
    walls = ~fluid
    top = walls & (s["x"][:, 1] > 0.99)
    assert np.all(s["v"][top] == [1.0, 0.0]) and np.all(s["v"][walls & ~top] == 0.0)


def _drop(shift):
    """A drop (density ratio 2, sigma 1) in a periodic box with no-slip top and
    bottom, moving with a periodic velocity field; everything is shifted by
    ``shift`` along x (a whole number of spacings, so that the lattice maps onto
    itself).  The solves run to a relative residual of 1e-12, so that two runs whose
    sums take the particles in another order differ by rounding, not by where each
    stopped its iterations (at the default 1e-8 the velocities differed by 4.4e-7 of
    the largest on this VM, by 1.2e-8 on an earlier one)."""
    def velocity(x, y):
        return (0.1 * np.sin(2 * np.pi * (x - shift)) * np.sin(np.pi * y),
                0.05 * np.cos(2 * np.pi * (x - shift)))

    return Scene(name="seam", domain=(0.0, 0.0, 1.0, 1.0), dx=DX, t_end=1.0,
                 walls=PERIODIC, sigma=1.0, velocity=velocity, h_factor=TIE_FREE_H,
                 phases=(Phase("a", 1.0, 0.1),
                         Phase("b", 2.0, 0.2, region=Circle(0.3 + shift, 0.5, 0.2))),
                 numerics=Numerics(manage_every=0, rtol=1e-12))


@pytest.mark.slow  # in CI's smoke run: 24 s of the default suite's time
@pytest.mark.smoke
def test_a_drop_across_the_periodic_seam_moves_like_the_same_drop_inside():
    """The drop at x = 0.3 and the same scene shifted by 15 dx (the drop then lies
    across the seam at x = 0.925): after 6 steps every particle's position (shifted
    back, modulo the period), velocity and pressure agree to rounding, amplified by
    the Krylov solves: the sums run over the particles in another order, so not
    bitwise (measured with the solves at 1e-12: positions 8.6e-14, velocity 4.8e-11
    and pressure 7.4e-12 of the largest).  A seam that a stencil or the pressure rows
    did not see through would differ by far more (the ties at r = h, above, give 1e-4
    after one step)."""
    shift = 15 * DX
    a, x0a = advance(_drop(0.0), 6)
    sa, t_a, n_a = a.state.to_numpy(), a.t, a.n
    del a  # the second stepper, of the same shapes, takes its fields (field_pool)
    b, x0b = advance(_drop(shift), 6)
    assert t_a == b.t and n_a == b.n
    sb = b.state.to_numpy()
    # pair the particles by their lattice sites at t = 0
    key = lambda x: [tuple(k) for k in np.round(x / DX * 2).astype(int)]  # noqa: E731
    site = {k: i for i, k in enumerate(key(np.column_stack([(x0b[:, 0] - shift) % 1.0,
                                                             x0b[:, 1]])))}
    order = np.array([site[k] for k in key(x0a)])
    assert np.array_equal(sa["phase"], sb["phase"][order])
    dx_moved = sb["x"][order] - sa["x"] - [shift, 0.0]
    dx_moved[:, 0] -= np.round(dx_moved[:, 0])
    speed = np.abs(sa["v"]).max()
    assert np.abs(dx_moved).max() < 1e-12
    assert np.abs(sb["v"][order] - sa["v"]).max() < 1e-9 * speed
    pa, pb = sa["p"] - sa["p"].mean(), sb["p"][order] - sb["p"].mean()
    assert np.abs(pb - pa).max() < 1e-9 * np.abs(pa).max()
    # the control: without the seam's pairing the fields differ at O(1)
    assert np.abs(sb["v"] - sa["v"]).max() > 0.1 * speed
