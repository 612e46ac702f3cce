"""The energy budget of a run's frames (fpm_taichi.studies.energy_budget) against exact
answers: the strain rate of linear fields, the energies of known states, the residual
of an exact budget; its input errors; the budget of a real run in
tests/test_rising_bubble.py."""

import json
import math

import numpy as np
import pytest

from fpm_taichi.engine.state import FLUID, WALL
from fpm_taichi.studies.energy_budget import (budget, frame_energies, neighbour_pairs,
                                              residuals, strain_rates)

DX = 0.05
H = 3 * DX


def _cloud(n=20, jitter=0.3, seed=1):
    """A jittered lattice of n x n points of spacing DX in [0, n DX)^2."""
    rng = np.random.default_rng(seed)
    g = (np.arange(n) + 0.5) * DX
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    return x + rng.uniform(-jitter, jitter, x.shape) * DX


@pytest.mark.parametrize("gradient, expected", [
    ([[0.0, 2.0], [0.0, 0.0]], 2.0),        # shear u = 2 y: S_xy = S_yx = 1
    ([[0.0, -3.0], [3.0, 0.0]], 0.0),       # rigid rotation: no strain
    ([[1.5, 0.0], [0.0, -1.5]], 4.5),       # pure strain
])
def test_strain_rate_of_a_linear_field_is_exact(gradient, expected):
    x = _cloud()
    v = x @ np.array(gradient).T + [0.3, -0.2]
    rates = strain_rates(x, v, H, 6.25, np.arange(len(x)))
    assert np.allclose(rates, expected, atol=1e-10)


def test_periodic_pairs_take_the_nearest_image():
    """On a periodic lattice every point has the same neighbours, the seam's included,
    at the same offsets."""
    n = 20
    g = (np.arange(n) + 0.5) * DX
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    i, j, d = neighbour_pairs(x, H, period_x=n * DX)
    counts = np.bincount(i, minlength=len(x))
    middle = np.abs(x[:, 1] - 0.5) < 0.2          # away from the (open) top and bottom
    assert np.all(counts[middle] == counts[middle][0])
    assert np.all(np.hypot(*d.T) <= H + 1e-12)
    seam = i[(x[i, 0] < DX) & (x[j, 0] > 1 - DX)]
    assert seam.size > 0
    assert np.allclose(np.abs(d[(x[i, 0] < DX) & (x[j, 0] > 1 - DX), 0]), DX)
    # a field periodic in x that is linear across the seam: u = 2 y has the strain of
    # the shear everywhere
    v = np.stack([2 * x[:, 1], np.zeros(len(x))], 1)
    assert np.allclose(strain_rates(x, v, H, 6.25, np.arange(len(x)), n * DX), 2.0)


def test_strain_rate_names_a_particle_without_neighbours():
    x = np.array([[0.0, 0.0], [0.01, 0.0], [0.02, 0.0], [1.0, 1.0]])
    with pytest.raises(ValueError, match="do not span the plane"):
        strain_rates(x, np.zeros_like(x), H, 6.25, np.arange(4))


def _frame(x, v, phase, colour, walls="free-slip", sigma=1.0, mu=(0.0, 0.0),
           gravity=(0.0, -1.0)):
    n = len(x)
    scene = {"phases": [{"density": 1000.0, "viscosity": mu[0]},
                        {"density": 100.0, "viscosity": mu[1]}],
             "gravity": list(gravity), "dx": DX, "h_factor": 3.0, "sigma": sigma,
             "domain": [0.0, 0.0, 1.0, 1.0], "numerics": {"alpha": 6.25},
             "walls": {"left": walls, "right": walls, "bottom": "no-slip",
                       "top": "no-slip"}}
    return {"x": x, "v": v, "phase": phase, "kind": np.full(n, FLUID), "t": 0.0,
            "step": 0, "volume": np.full(n, DX * DX), "colour": colour,
            "meta": {"scene": scene}}


def _disc(radius=0.3, centre=(0.5, 0.5)):
    """The lattice of [0, 1]^2 with a disc of phase 1 and its smoothed colour, the
    profile (1 + erf(d sqrt(alpha) / h)) / 2 of the signed distance d."""
    from scipy.special import erf

    x = _cloud(n=20, jitter=0.0)
    d = radius - np.hypot(x[:, 0] - centre[0], x[:, 1] - centre[1])
    return x, (d > 0).astype(np.int32), 0.5 * (1 + erf(d * math.sqrt(6.25) / H))


def test_energies_of_a_rotating_disc_and_a_translation():
    x, phase, colour = _disc()
    omega = 2.0
    r = x - 0.5
    v = omega * np.stack([-r[:, 1], r[:, 0]], 1)
    e = frame_energies(_frame(x, v, phase, colour, mu=(0.5, 0.5)))
    rho = np.where(phase == 1, 100.0, 1000.0)
    assert e["kinetic"] == pytest.approx(0.5 * (rho * DX * DX * omega ** 2
                                                * (r ** 2).sum(1)).sum(), rel=1e-12)
    assert e["dissipation"] == pytest.approx(0.0, abs=1e-9)   # a rigid rotation
    # sigma L, the c~ = 1/2 contour: 1.0 % short of the circle at R = 6 dx (measured)
    assert e["surface"] == pytest.approx(2 * math.pi * 0.3, rel=0.02)
    # everything moving up at w: only the density difference works against gravity
    # (sum V v = 0 in a box: module doc), (rho_1 - rho_0) A w g_y
    w = 0.1
    e = frame_energies(_frame(x, np.tile([0.0, w], (len(x), 1)), phase, colour))
    area = DX * DX * phase.sum()
    assert e["gravity_power"] == pytest.approx((100.0 - 1000.0) * area * w * -1.0,
                                               rel=1e-12)
    # along a periodic x the whole weight works: a body force g_x on every particle
    e = frame_energies(_frame(x, np.tile([w, 0.0], (len(x), 1)), phase, colour,
                              walls="periodic", gravity=(0.5, 0.0)))
    rho_area = (np.where(phase == 1, 100.0, 1000.0) * DX * DX).sum()
    assert e["gravity_power"] == pytest.approx(0.5 * w * rho_area, rel=1e-12)


def test_residual_of_an_exact_budget_is_zero():
    """K = t^2 / 2 + 1, E_s = 3 t^2 + t, P_g = 7 t + 1 + D with D = 2: dK/dt + dE_s/dt
    = P_g - D at every t, and the second-order differences are exact for quadratics, on
    uneven frames too."""
    rows = [{"step": k, "t": t, "kinetic": t * t / 2 + 1, "surface": 3 * t * t + t,
             "gravity_power": 7 * t + 1 + 2.0, "dissipation": 2.0}
            for k, t in enumerate([0.0, 0.1, 0.25, 0.3, 0.5])]
    out = residuals(rows)
    assert max(abs(r["residual"]) for r in out) < 1e-12
    rows[2]["dissipation"] = 3.0                       # one frame dissipates 1 more
    assert residuals(rows)[2]["residual"] == pytest.approx(-1.0, abs=1e-12)


def test_residual_input_errors():
    row = {"step": 0, "t": 0.0, "kinetic": 0.0, "surface": 0.0, "gravity_power": 0.0,
           "dissipation": 0.0}
    with pytest.raises(ValueError, match="at least two frames"):
        residuals([row])
    with pytest.raises(ValueError, match="must increase"):
        residuals([row, dict(row)])


def test_budget_refuses_moving_walls_and_an_empty_run(tmp_path):
    with pytest.raises(ValueError, match="holds no frames"):
        budget(tmp_path)
    x, phase, colour = _disc()
    frame = _frame(x, np.zeros_like(x), phase, colour)
    frame["meta"]["scene"]["wall_velocity"] = {"top": [1.0, 0.0]}
    (tmp_path / "frames").mkdir()
    np.savez(tmp_path / "frames" / "frame_000000.npz", t=0.0, step=0,
             meta=np.array(json.dumps(frame["meta"])),
             **{k: frame[k] for k in ("x", "v", "phase", "kind", "volume", "colour")},
             p=np.zeros(len(x)))
    with pytest.raises(ValueError, match="moving walls"):
        budget(tmp_path)


def test_walls_are_neighbours_but_not_summed():
    """Wall particles carry their velocities into the fits and nothing into the sums."""
    x, phase, colour = _disc()
    v = np.zeros_like(x)
    frame = _frame(x, v, phase, colour, mu=(1.0, 1.0))
    frame["kind"] = np.where(x[:, 1] < DX, WALL, FLUID)
    frame["v"] = np.where((x[:, 1] < DX)[:, None], [5.0, 0.0], 0.0)
    e = frame_energies(frame)
    assert e["kinetic"] == 0.0 and e["gravity_power"] == 0.0
    assert e["dissipation"] > 0.0                  # the row above the wall is sheared
