"""The energy budget of a run, from its frames: where the work of gravity goes.

For incompressible phases of densities rho_k and viscosities mu_k with surface tension
sigma in a box whose walls do not move, the energy equation is

    dK/dt + dE_s/dt = P_g - D,

    K   = sum_i rho_i V_i |v_i|^2 / 2                 (kinetic energy),
    E_s = sigma L                                     (surface energy, L the length
                                                       of the interface),
    P_g = sum_i rho_i V_i g . v_i                     (work rate of gravity and of a
                                                       body force along a periodic axis),
    D   = sum_i 2 mu_i V_i S_i : S_i,  S = (grad v + grad v^T) / 2
                                                      (viscous dissipation),

over the fluid particles, with V_i the Voronoi areas of the frame (the diagnostics'
last full measurement) and rho_i, mu_i the particle's own phase's.  Along an axis with
walls sum V v = 0 for incompressible flow, so there P_g takes rho_i - rho_ref, rho_ref
the density of the phase with the largest area: the same work in the continuum, but
the discrete sum V v is not zero (the rising bubble at dx = 1/80: about 3 % of the
bubble's flux), and times rho g over the whole domain it would count as work.  Along a
periodic axis the whole rho_i g works.  What the discretisation loses or gains is the
residual

    R = P_g - D - dK/dt - dE_s/dt,

positive where the scheme dissipates more than the viscosity does, negative where it
gains energy.  dK/dt and dE_s/dt are the second-order differences of the frames'
values in t (centred inside, one-sided at the first and last frame).  The step moves
the particles with v^n, so gravity's work over a step is that of the velocity at its
start; against the frames' P_g this lags by about (dt / 2) dP_g/dt, which R shows
while the flow starts (the rising bubble at dx = 1/24: its first 0.2 s).

grad v is the weighted linear least-squares fit over the neighbours within h (weight
exp(-alpha r^2 / h^2), the walls' particles included with their velocities, the
neighbours' images across a periodic seam; exact for a linear field), an estimate
independent of the solver's operators.  L is the length of the c~ = 1/2 contour of the
frame's smoothed colour (:mod:`fpm_taichi.studies.bubble_metrics`; no periodic images
there, so an interface that crosses a periodic seam is cut at it).  Moving walls do
work that this budget does not count: :func:`budget` refuses a scene with
``wall_velocity``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..engine.state import FLUID
from ..io.output import list_frames, read_frame
from .bubble_metrics import GRID_PER_DX, colour_on_grid, contour_lines, contour_measures

def neighbour_pairs(x: np.ndarray, h: float, period_x: float | None = None):
    """(i, j, d): every ordered pair of distinct particles within h, d = x_j - x_i, with
    x periodic over ``period_x`` (the nearest image) if given."""
    if period_x is None:
        pairs = cKDTree(x).query_pairs(h, output_type="ndarray")
        i = np.concatenate([pairs[:, 0], pairs[:, 1]])
        j = np.concatenate([pairs[:, 1], pairs[:, 0]])
        return i, j, x[j] - x[i]
    left, right = x[:, 0] < x[:, 0].min() + h, x[:, 0] > x[:, 0].max() - h
    images = np.concatenate([x[left] + [period_x, 0.0], x[right] - [period_x, 0.0]])
    owner = np.concatenate([np.nonzero(left)[0], np.nonzero(right)[0]])
    points = np.concatenate([x, images])
    found = cKDTree(points).query_ball_point(x, h)
    i = np.repeat(np.arange(len(x)), [len(f) for f in found])
    k = np.concatenate(found).astype(int)
    d = points[k] - x[i]
    j = np.where(k < len(x), k, owner[np.maximum(k - len(x), 0)])
    keep = j != i
    return i[keep], j[keep], d[keep]


def strain_rates(x: np.ndarray, v: np.ndarray, h: float, alpha: float,
                 rows: np.ndarray, period_x: float | None = None) -> np.ndarray:
    """S_i : S_i at the particles ``rows`` (indices into x), S the symmetric part of the
    weighted linear least-squares velocity gradient over the particles within h:
    G_i = argmin sum_j w_ij |v_j - v_i - G d_ij|^2, d_ij = x_j - x_i (the nearest
    image across a periodic x of ``period_x``).  Raises ValueError where a particle's
    neighbours do not span the plane."""
    i, j, d = neighbour_pairs(x, h, period_x)
    w = np.exp(-alpha * (d * d).sum(1) / (h * h))
    n = len(x)
    moments = np.zeros((n, 2, 2))
    np.add.at(moments, i, w[:, None, None] * d[:, :, None] * d[:, None, :])
    data = np.zeros((n, 2, 2))
    np.add.at(data, i, w[:, None, None] * d[:, :, None] * (v[j] - v[i])[:, None, :])
    m, b = moments[rows], data[rows]
    det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
    scale = (m[:, 0, 0] + m[:, 1, 1]) ** 2
    bad = ~(det > 1e-10 * scale)
    if bad.any():
        k = rows[np.argmax(bad)]
        raise ValueError(f"the neighbours within h of particle {k} at {tuple(x[k])} do "
                         "not span the plane: no velocity gradient there")
    # b = M G^T (G[c, a] = d v_c / d x_a), so G^T = M^-1 b
    grad_t = np.linalg.solve(m, b)
    s = 0.5 * (grad_t + grad_t.transpose(0, 2, 1))
    return (s * s).sum((1, 2))


def interface_length(x: np.ndarray, colour: np.ndarray, h: float, alpha: float,
                     dx: float, domain) -> float:
    """L: the length of the c~ = 1/2 contour over the domain (0 without an interface)."""
    band = (colour > 0.0) & (colour < 1.0)
    if not band.any():
        return 0.0
    gx, gy, values = colour_on_grid(x, colour, h, alpha, dx / GRID_PER_DX, domain)
    return contour_measures(contour_lines(gx, gy, values))[0]


def frame_energies(frame: dict) -> dict:
    """K, E_s, P_g and D of one frame (module doc)."""
    scene = frame["meta"]["scene"]
    phases = scene["phases"]
    rho = np.array([p["density"] for p in phases])
    mu = np.array([p["viscosity"] for p in phases])
    g = np.array(scene["gravity"], dtype=float)
    dx = float(scene["dx"])
    h = float(scene["h_factor"]) * dx
    alpha = float(scene["numerics"]["alpha"])
    x0, _, x1, _ = scene["domain"]
    period_x = x1 - x0 if scene["walls"]["left"] == "periodic" else None
    x, v = frame["x"], frame["v"]
    fluid = np.nonzero(frame["kind"] == FLUID)[0]
    phase = frame["phase"][fluid]
    volume = frame["volume"][fluid]
    kinetic = 0.5 * float((rho[phase] * volume * (v[fluid] ** 2).sum(1)).sum())
    areas = np.bincount(phase, weights=volume, minlength=len(rho))
    excess = rho[phase] - rho[np.argmax(areas)]
    gravity_power = g[1] * float((excess * volume * v[fluid, 1]).sum())
    along_x = rho[phase] if period_x is not None else excess
    gravity_power += g[0] * float((along_x * volume * v[fluid, 0]).sum())
    dissipation = 0.0
    if mu.max() > 0.0:
        dissipation = float((2.0 * mu[phase] * volume
                             * strain_rates(x, v, h, alpha, fluid, period_x)).sum())
    surface = 0.0
    if scene["sigma"] > 0.0 and "colour" in frame:
        surface = scene["sigma"] * interface_length(x[fluid], frame["colour"][fluid], h,
                                                    alpha, dx, scene["domain"])
    return {"step": frame["step"], "t": frame["t"], "kinetic": kinetic,
            "surface": surface, "gravity_power": gravity_power,
            "dissipation": dissipation}


def residuals(rows: list[dict]) -> list[dict]:
    """Add dK/dt, dE_s/dt (second-order differences in t; first order from two rows), R
    and R / max(|P_g|, D) to the rows of :func:`frame_energies`, in time order."""
    if len(rows) < 2:
        raise ValueError(f"an energy budget needs at least two frames; got {len(rows)}")
    t = np.array([r["t"] for r in rows])
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("the frames' times must increase")
    order = 2 if len(rows) > 2 else 1
    d_kinetic = np.gradient([r["kinetic"] for r in rows], t, edge_order=order)
    d_surface = np.gradient([r["surface"] for r in rows], t, edge_order=order)
    out = []
    for r, dk, ds in zip(rows, d_kinetic, d_surface):
        residual = r["gravity_power"] - r["dissipation"] - dk - ds
        scale = max(abs(r["gravity_power"]), r["dissipation"])
        out.append(dict(r, dK_dt=float(dk), dEs_dt=float(ds), residual=float(residual),
                        relative_residual=residual / scale if scale > 0.0 else math.nan))
    return out


def budget(run_dir, t_from: float = 0.0, t_to: float = math.inf,
           progress=None) -> list[dict]:
    """The budget (module doc) over the frames of ``run_dir`` with t_from <= t <= t_to
    (only those are read whole); ``progress(k, n)`` is called after each of the n."""
    paths = list_frames(run_dir)
    if not paths:
        raise ValueError(f"{run_dir} holds no frames (frames/frame_*.npz)")
    chosen = [path for path in paths if t_from <= _frame_time(path) <= t_to]
    rows = []
    for k, path in enumerate(chosen):
        frame = read_frame(path)
        if k == 0 and frame["meta"]["scene"].get("wall_velocity"):
            raise ValueError("the energy budget does not count the work of moving walls; "
                             f"the scene of {run_dir} has wall_velocity "
                             f"{frame['meta']['scene']['wall_velocity']}")
        rows.append(frame_energies(frame))
        if progress:
            progress(k + 1, len(chosen))
    return residuals(rows)


def _frame_time(path) -> float:
    """A frame's t, without reading its particles."""
    with np.load(path) as data:
        return float(data["t"])


def table(rows: list[dict]) -> str:
    """The budget as a Markdown table."""
    head = ("| step | t | K | E_s | P_g | D | dK/dt | dE_s/dt | R | R / max(P_g, D) |\n"
            "|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        lines.append(f"| {r['step']} | {r['t']:.4f} | {r['kinetic']:.5g} | "
                     f"{r['surface']:.5g} | {r['gravity_power']:.5g} | "
                     f"{r['dissipation']:.5g} | {r['dK_dt']:.4g} | {r['dEs_dt']:.4g} | "
                     f"{r['residual']:+.4g} | {r['relative_residual']:+.2%} |")
    return "\n".join(lines)
