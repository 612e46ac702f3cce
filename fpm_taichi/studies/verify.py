"""Manufactured-solution verification of the FPM elliptic solver.

Each problem takes a smooth exact solution u on the unit square, computes
f = A u + B . grad u + C lap u and the boundary data from it, solves on jittered point
clouds (``clouds.jittered_box``) whose points per side double from level to level, and
measures the error against u at every particle.  The fitted order is the slope p of the
least-squares line  log e = log c + p log dx  over all levels.

Problems (Dirichlet values g = u; Neumann data phi = grad u . n with the particle's
outward normal, diagonal at corners):

* ``dirichlet``: lap u = f, Dirichlet on every wall.
* ``mixed``:     lap u = f, Neumann on the top and bottom walls, Dirichlet on the left
  and right walls (corners Dirichlet).
* ``variable``:  A u + B . grad u + C lap u = f with A = 1 + x^2,
  B = (0.3 sin y, -0.2 cos x), C = -(0.5 + 0.25 sin(x y)) (the shape of the implicit
  viscous step); Dirichlet on the left and bottom walls, Neumann on the right and top.
* ``neumann``:   lap u = f, Neumann on every wall (corners included): u is defined up to a
  constant, so errors are measured after removing the mean from both solutions.
"""

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..engine.clouds import BOTTOM, LEFT, RIGHT, TOP, Cloud, jittered_box
from ..engine.domain import Box
from ..engine.elliptic import DIRICHLET, INTERIOR, NEUMANN, EllipticSolver
from ..engine.field_pool import owned_by
from ..engine.neighbors import NeighborList
from ..engine.state import WALL, ParticleState, numpy_dtype

UNIT_SQUARE = Box(0.0, 0.0, 1.0, 1.0)


def exact(x, y):
    """u = sin(2x + 1/2) cosh(y) + x y^2, and its gradient and Laplacian."""
    s, c = np.sin(2 * x + 0.5), np.cos(2 * x + 0.5)
    u = s * np.cosh(y) + x * y * y
    ux = 2 * c * np.cosh(y) + y * y
    uy = s * np.sinh(y) + 2 * x * y
    lap = -3 * s * np.cosh(y) + 2 * x
    return u, ux, uy, lap


def _poisson_coefficients(x, y):
    zero = np.zeros_like(x)
    return zero, np.zeros((len(x), 2)), np.ones_like(x)


def _variable_coefficients(x, y):
    return 1 + x * x, np.column_stack([0.3 * np.sin(y), -0.2 * np.cos(x)]), \
        -(0.5 + 0.25 * np.sin(x * y))


def _neumann_mask(cloud: Cloud, neumann_sides: int, dirichlet_sides: int):
    """Wall particles on a Neumann side and on no Dirichlet side."""
    wall = cloud.kind == WALL
    return wall & ((cloud.side & neumann_sides) > 0) & ((cloud.side & dirichlet_sides) == 0)


@dataclass(frozen=True)
class Problem:
    name: str
    description: str
    coefficients: Callable
    neumann_sides: int
    dirichlet_sides: int

    def boundary(self, cloud: Cloud):
        """Boundary type per particle (interior, Dirichlet or Neumann)."""
        bc = np.where(cloud.kind == WALL, DIRICHLET, INTERIOR)
        bc[_neumann_mask(cloud, self.neumann_sides, self.dirichlet_sides)] = NEUMANN
        return bc.astype(np.int32)


ALL_SIDES = LEFT | RIGHT | BOTTOM | TOP
PROBLEMS = {
    p.name: p for p in (
        Problem("dirichlet", "lap u = f, Dirichlet walls", _poisson_coefficients, 0,
                ALL_SIDES),
        Problem("mixed", "lap u = f, Neumann top/bottom, Dirichlet left/right",
                _poisson_coefficients, TOP | BOTTOM, LEFT | RIGHT),
        Problem("variable", "A u + B.grad u + C lap u = f, Dirichlet left/bottom, "
                "Neumann right/top", _variable_coefficients, RIGHT | TOP, LEFT | BOTTOM),
        Problem("neumann", "lap u = f, Neumann on every wall (null space removed)",
                _poisson_coefficients, ALL_SIDES, 0),
    )
}


def fitted_order(dx, err) -> float:
    """Slope p of the least-squares fit log err = log c + p log dx."""
    return float(np.polyfit(np.log(dx), np.log(err), 1)[0])


def pad_to(values, capacity):
    """values followed by zeros up to ``capacity`` rows (the fields' length)."""
    out = np.zeros((capacity,) + values.shape[1:], dtype=values.dtype)
    out[: len(values)] = values
    return out


def load_problem(solver: EllipticSolver, problem: Problem, cloud: Cloud, capacity: int):
    """Fill the solver's coefficient and boundary fields; return the exact solution."""
    x, y = cloud.x[:, 0], cloud.x[:, 1]
    u, ux, uy, lap = exact(x, y)
    A, B, C = problem.coefficients(x, y)
    bc = problem.boundary(cloud)
    f = A * u + B[:, 0] * ux + B[:, 1] * uy + C * lap
    flux = ux * cloud.normal[:, 0] + uy * cloud.normal[:, 1]
    bval = np.where(bc == NEUMANN, flux, u)
    for field, values in ((solver.A, A), (solver.B, B), (solver.C, C), (solver.f, f),
                          (solver.bval, bval)):
        field.from_numpy(pad_to(values.astype(numpy_dtype(field.dtype)), capacity))
    solver.bc.from_numpy(pad_to(bc, capacity))
    solver.psi.fill(0.0)
    return u


class ManufacturedSolver:
    """State, neighbour list and elliptic solver sized once, reused for many clouds."""

    def __init__(self, capacity: int, finest_h: float, pde_weight: float = 1.0):
        self.capacity = capacity
        # the fields of a solver that is gone, where one of the same shapes was built
        # (fpm_taichi.engine.field_pool): a second sweep compiles nothing again
        with owned_by(self):
            self.state = ParticleState(capacity)
            self.neighbors = NeighborList(capacity, UNIT_SQUARE, finest_h)
            self.solver = EllipticSolver(self.neighbors, pde_weight=pde_weight,
                                         neumann_weight=pde_weight)

    def solve(self, problem: Problem, cloud: Cloud, h_factor: float, method="bicgstab",
              rtol=1e-12):
        """Solve ``problem`` on ``cloud``; return (psi, exact u, SolveInfo, seconds).

        For a pure Neumann problem both psi and u are returned with zero mean.
        """
        self.state.set_particles(cloud.x, kind=cloud.kind, normal=cloud.normal)
        self.neighbors.set_radius(h_factor * cloud.dx)
        self.neighbors.build(self.state.x, cloud.n)
        u = load_problem(self.solver, problem, cloud, self.capacity)
        start = time.perf_counter()
        self.solver.assemble(self.state.x, self.state.normal)
        info = self.solver.solve(method=method, rtol=rtol)
        seconds = time.perf_counter() - start
        psi = self.solver.psi.to_numpy()[: cloud.n].astype(np.float64)
        if self.solver.constant_null_space:
            u = u - u.mean()
        return psi, u, info, seconds


def run_poisson_verification(levels: int = 4, base: int = 16, h_factor: float = 3.0,
                             jitter: float = 0.3, seed: int = 0, pde_weight: float = 1.0,
                             method: str = "bicgstab", rtol: float = 1e-12,
                             problems=None, progress=None) -> dict:
    """Run the manufactured problems at ``levels`` resolutions; return the results.

    Level k has ``base * 2**k`` lattice points per side.  ``progress`` (a callable taking
    a string) is told of every finished solve.
    """
    names = list(PROBLEMS) if problems is None else list(problems)
    for name in names:
        if name not in PROBLEMS:
            raise ValueError(f"unknown problem {name!r}; choose from {', '.join(PROBLEMS)}")
    if not isinstance(levels, int) or levels < 2:
        raise ValueError(f"levels must be an integer >= 2 (an order needs two); got {levels!r}")
    if not isinstance(base, int) or base < 4:
        raise ValueError(f"base must be an integer >= 4 points per side; got {base!r}")
    if not 2.0 <= h_factor <= 5.0:
        raise ValueError(f"h_factor (h / dx) must be in [2, 5]; got {h_factor!r}")
    sides = [base * 2**k for k in range(levels)]
    clouds = [jittered_box(UNIT_SQUARE, m, jitter=jitter, seed=seed) for m in sides]
    runner = ManufacturedSolver(clouds[-1].n, h_factor * clouds[-1].dx, pde_weight)
    out = {"levels": levels, "base": base, "h_factor": h_factor, "jitter": jitter,
           "seed": seed, "pde_weight": pde_weight, "alpha": runner.solver.alpha,
           "method": method, "rtol": rtol, "problems": {}}
    for name in names:
        problem = PROBLEMS[name]
        rows = {"description": problem.description, "points_per_side": [], "n": [],
                "dx": [], "l2_error": [], "max_error": [], "iterations": [],
                "residual": [], "converged": [], "solve_seconds": []}
        for m, cloud in zip(sides, clouds):
            psi, u, info, seconds = runner.solve(problem, cloud, h_factor, method, rtol)
            err = psi - u
            for key, value in (("points_per_side", m), ("n", cloud.n), ("dx", cloud.dx),
                               ("l2_error", math.sqrt(float(np.mean(err**2)))),
                               ("max_error", float(np.abs(err).max())),
                               ("iterations", info.iterations),
                               ("residual", info.residual),
                               ("converged", info.converged),
                               ("solve_seconds", seconds)):
                rows[key].append(value)
            if progress:
                progress(f"{name:9s} m={m:4d} n={cloud.n:7d} L2={rows['l2_error'][-1]:.3e} "
                         f"max={rows['max_error'][-1]:.3e} it={info.iterations} "
                         f"({info.reason}, {seconds:.2f} s)")
        rows["order_l2"] = fitted_order(rows["dx"], rows["l2_error"])
        rows["order_max"] = fitted_order(rows["dx"], rows["max_error"])
        out["problems"][name] = rows
    return out


def format_summary(result: dict) -> str:
    """A short table: problem, finest L2 error, fitted orders, iterations."""
    lines = [f"{'problem':10s} {'n (finest)':>10s} {'L2 error':>10s} {'order L2':>9s} "
             f"{'order max':>9s}  iterations"]
    for name, rows in result["problems"].items():
        lines.append(f"{name:10s} {rows['n'][-1]:10d} {rows['l2_error'][-1]:10.3e} "
                     f"{rows['order_l2']:9.2f} {rows['order_max']:9.2f}  "
                     f"{' '.join(str(i) for i in rows['iterations'])}")
    return "\n".join(lines)
