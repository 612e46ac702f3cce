"""Curvature that varies along the interface (``fpm-taichi validate curvature``): a
static check of the normal and curvature of :mod:`fpm_taichi.flow.interface` on particle
clouds, no time step.

**Shapes** (centred in a closed box of side 4R, phase 1 inside):

* the circle r = R, kappa = 1/R;
* perturbed circles r(theta) = R (1 + eps cos(m theta)), m = 2, 4, 8, eps = 0.05, whose
  curvature (of a polar curve, positive where convex) is

      kappa = (r^2 + 2 r'^2 - r r'') / (r^2 + r'^2)^(3/2),
      r' = -R eps m sin(m theta),   r'' = -R eps m^2 cos(m theta),

  to first order in eps kappa R = 1 + eps (m^2 - 1) cos(m theta) (m = 8: 1 +- 3.15);
* mode 4 turned by a quarter of its period, r = R (1 + eps cos(4 (theta - pi/8))) =
  R (1 + eps sin(4 theta)): the same curve, met by the lattice's rows at other places
  (the lattice's staircase is the same under a turn by pi/2, not by pi/8);
* the ellipse (a cos t, b sin t), a = 1.25 R, b = 0.8 R (area pi R^2), whose curvature

      kappa = a b / (a^2 sin^2 t + b^2 cos^2 t)^(3/2)

  is mostly mode 2 in the polar angle (kappa R from 0.51 to 1.95).

**Clouds**: the lattice, phase 1 on the particles inside the shape (a staircase);
with ``Numerics(seeding="fitted")`` (``--set seeding=fitted``) rows along the level
sets of the exact distance to the curve (:func:`signed_distance`) in its place within
4 dx of the curve (:mod:`fpm_taichi.flow.seeding`).

**Where the exact curvature is taken.**  At the closest point of the exact curve (the
foot of the particle), found by a search over 2048 parameter values and Newton steps on
(c(t) - x) . c'(t) = 0.  The computed normal grad c~ / |grad c~| at a particle is the
normal of the level set of c~ through it, and these level sets are close to parallel
curves of the interface, whose normals pass through the foot: so the foot is the point
whose curvature the particle estimates (the CSF force acts along that normal).  The
same polar angle would be off by about d eps m (d the distance to the interface, up to
2 h): a phase error of 0.2 rad for m = 8 at R/dx = 12, comparable with the mode itself.
The level set at distance d has curvature kappa / (1 + kappa d), not kappa; the band's
weights are nearly symmetric in d, so that shows up only at second order.

**What is measured**, over the band particles (fluid, with a normal), each weighted by
|grad c~| as the CSF force sigma kappa grad c~ weights them:

* errors of kappa in units of 1/R: weighted mean (the bias; for the circle the relative
  error of the mean curvature), weighted L2, and the max over the *interface particles*,
  those within dx of the curve (the band's rim, where |grad c~| is tiny, carries a raw
  curvature with no meaning and no force);
* the transfer function of mode m: the weighted least-squares fit
  kappa(theta) = a0 + a_m cos(m theta) + b_m sin(m theta) over the band particles
  (theta the polar angle of the foot), and the same fit of the exact curvature at the
  same particles; ``mode_ratio`` = (a_m a_m(exact) + b_m b_m(exact)) / |exact|^2,
  the part in phase with the exact mode (a_m / a_m(exact) for the shapes that are not
  turned, whose b_m(exact) is zero), and ``mode_quadrature`` = (b_m a_m(exact) - a_m
  b_m(exact)) / |exact|^2 (a phase error);
* the angle between the computed normal and the exact inward normal at the foot
  (weighted RMS, and max over the interface particles), in degrees,

for the raw kappa (``kappa_raw`` = -div n) and the band-averaged kappa of every
smoothing in SMOOTHINGS: the Gaussian filter (``Numerics.curvature_filter``) after 1, 5
and 20 ``curvature_passes``, the flat filter after 3 x 20 and 3 x 30, and the flat
filter 3 x 20 and 3 x 30 with ``curvature_compensation``, the default among them.  The
target (issue 9): the default kappa's modes 2 to 4 (m = 2, 4 in both turns and the
ellipse) within 2 % at R/dx = 25, and converging (the error not growing) with
resolution.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from ..engine import runtime
from ..engine.state import FLUID
from ..flow.scene import Numerics, Phase, Scene
from ..flow.shapes import Function

EPSILON = 0.05            # perturbation amplitude of the perturbed circles
MODES = (2, 4, 8)
TURNED_MODES = (4,)       # also turned by a quarter period against the lattice
ELLIPSE_AXES = (1.25, 0.8)  # semi-axes in units of R
RADIUS = 0.25
BOX_RADII = 4.0
MIN_RESOLUTION = 6.0      # R/dx below this leaves no interior to the band
TARGET_RESOLUTION = 25
TARGET_MODES = (2, 3, 4)
TARGET_TOLERANCE = 0.02
# (Numerics.curvature_filter, curvature_passes, curvature_compensation) of each band
# average the study measures
DEFAULT_SMOOTHING = (Numerics().curvature_filter, Numerics().curvature_passes,
                     Numerics().curvature_compensation)
SMOOTHINGS = tuple(dict.fromkeys((
    ("gaussian", 1, False), ("gaussian", 5, False), ("gaussian", 20, False),
    ("flat", 20, False), ("flat", 30, False), ("flat", 20, True), ("flat", 30, True),
    DEFAULT_SMOOTHING)))
SEARCH_POINTS = 2048


# ------------------------------------------------------------------------ shapes
@dataclass(frozen=True)
class PerturbedCircle:
    """r(theta) = R (1 + eps cos(m (theta - turn))) about (cx, cy); eps = 0 is the
    circle.  ``turn`` (radians) turns the shape against the lattice's axes."""

    radius: float
    eps: float = 0.0
    m: int = 0
    cx: float = 0.0
    cy: float = 0.0
    turn: float = 0.0

    @property
    def name(self) -> str:
        if not self.eps:
            return "circle"
        angle = f"(theta - {math.degrees(self.turn):g} deg)" if self.turn else "theta"
        return f"r = R(1 + {self.eps:g} cos {self.m}{angle})"

    @property
    def mode(self) -> int | None:
        return self.m if self.eps else None

    def _r(self, t):
        """r, r', r'' at the polar angle t."""
        R, e, m = self.radius, self.eps, self.m
        phase = m * (t - self.turn)
        return (R * (1 + e * np.cos(phase)), -R * e * m * np.sin(phase),
                -R * e * m * m * np.cos(phase))

    def point(self, t):
        r, _, _ = self._r(t)
        return np.stack([self.cx + r * np.cos(t), self.cy + r * np.sin(t)], axis=-1)

    def derivatives(self, t):
        """c'(t) = r' e_r + r e_theta and c''(t) = (r'' - r) e_r + 2 r' e_theta."""
        r, r1, r2 = self._r(t)
        er = np.stack([np.cos(t), np.sin(t)], axis=-1)
        et = np.stack([-np.sin(t), np.cos(t)], axis=-1)
        return (r1[..., None] * er + r[..., None] * et,
                (r2 - r)[..., None] * er + 2 * r1[..., None] * et)

    def curvature(self, t):
        """(r^2 + 2 r'^2 - r r'') / (r^2 + r'^2)^(3/2) (module doc)."""
        r, r1, r2 = self._r(t)
        return (r * r + 2 * r1 * r1 - r * r2) / (r * r + r1 * r1) ** 1.5

    def contains(self, x, y):
        r, _, _ = self._r(np.arctan2(y - self.cy, x - self.cx))
        return np.hypot(x - self.cx, y - self.cy) <= r


@dataclass(frozen=True)
class Ellipse:
    """(cx + a cos t, cy + b sin t)."""

    a: float
    b: float
    cx: float = 0.0
    cy: float = 0.0
    mode = 2

    @property
    def name(self) -> str:
        """Semi-axes in units of the radius of the circle of equal area, sqrt(a b)."""
        r = math.sqrt(self.a * self.b)
        return f"ellipse {self.a / r:.3g}R x {self.b / r:.3g}R"

    def point(self, t):
        return np.stack([self.cx + self.a * np.cos(t), self.cy + self.b * np.sin(t)],
                        axis=-1)

    def derivatives(self, t):
        return (np.stack([-self.a * np.sin(t), self.b * np.cos(t)], axis=-1),
                np.stack([-self.a * np.cos(t), -self.b * np.sin(t)], axis=-1))

    def curvature(self, t):
        """a b / (a^2 sin^2 t + b^2 cos^2 t)^(3/2)."""
        a, b = self.a, self.b
        return a * b / (a * a * np.sin(t) ** 2 + b * b * np.cos(t) ** 2) ** 1.5

    def contains(self, x, y):
        return ((x - self.cx) / self.a) ** 2 + ((y - self.cy) / self.b) ** 2 <= 1.0


def study_shapes(cx: float = 0.0, cy: float = 0.0, radius: float = RADIUS):
    """The circle, the perturbed circles of MODES, those of TURNED_MODES turned by a
    quarter of their period (cos m theta becomes sin m theta) and the ellipse, centred
    at (cx, cy)."""
    shapes = [PerturbedCircle(radius, cx=cx, cy=cy)]
    shapes += [PerturbedCircle(radius, EPSILON, m, cx, cy) for m in MODES]
    shapes += [PerturbedCircle(radius, EPSILON, m, cx, cy, math.pi / (2 * m))
               for m in TURNED_MODES]
    shapes.append(Ellipse(ELLIPSE_AXES[0] * radius, ELLIPSE_AXES[1] * radius, cx, cy))
    return shapes


def closest_points(shape, points, newton_steps: int = 20):
    """The parameter t of the closest point of ``shape`` to each of ``points`` (N, 2):
    the nearest of SEARCH_POINTS samples, then Newton steps on g(t) = (c - x) . c' = 0,
    g' = |c'|^2 + (c - x) . c''."""
    grid = np.linspace(0.0, 2 * math.pi, SEARCH_POINTS, endpoint=False)
    curve = shape.point(grid)
    t = np.empty(len(points))
    for start in range(0, len(points), 512):
        chunk = points[start:start + 512]
        d2 = ((chunk[:, None, :] - curve[None, :, :]) ** 2).sum(axis=-1)
        t[start:start + 512] = grid[np.argmin(d2, axis=1)]
    step_limit = 2 * math.pi / SEARCH_POINTS
    for _ in range(newton_steps):
        gap = shape.point(t) - points
        d1, d2 = shape.derivatives(t)
        g = (gap * d1).sum(axis=-1)
        dg = (d1 * d1).sum(axis=-1) + (gap * d2).sum(axis=-1)
        step = np.where(dg > 0, g / np.where(dg > 0, dg, 1.0), 0.0)
        t = t - np.clip(step, -step_limit, step_limit)
    return t


def foot_geometry(shape, points):
    """For each point: the foot's parameter t and polar angle theta, the signed distance
    d (positive outside) and the exact inward unit normal at the foot."""
    t = closest_points(shape, points)
    foot = shape.point(t)
    d1, _ = shape.derivatives(t)
    speed = np.linalg.norm(d1, axis=-1)
    outward = np.stack([d1[:, 1] / speed, -d1[:, 0] / speed], axis=-1)
    theta = np.arctan2(foot[:, 1] - shape.cy, foot[:, 0] - shape.cx)
    return t, theta, ((points - foot) * outward).sum(axis=-1), -outward


def signed_distance(shape, x, y):
    """The signed distance (positive outside) of the points (x, y) to ``shape``: the
    region's distance, along whose level sets the fitted seeding lays its rows."""
    points = np.column_stack([np.ravel(x), np.ravel(y)])
    return foot_geometry(shape, points)[2].reshape(np.shape(x))


# ------------------------------------------------------------------------ measures
def mode_fit(theta, values, m: int, weights=None):
    """(a0, a_m, b_m) of the weighted least-squares fit
    values ~ a0 + a_m cos(m theta) + b_m sin(m theta)."""
    w = np.ones_like(values) if weights is None else np.asarray(weights, float)
    basis = np.column_stack([np.ones_like(theta), np.cos(m * theta), np.sin(m * theta)])
    sw = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(basis * sw[:, None], values * sw, rcond=None)
    return tuple(float(c) for c in coef)


def kappa_errors(kappa, exact, weights, near, radius, theta=None, m=None) -> dict:
    """Errors of ``kappa`` against ``exact`` in units of 1/R (weighted mean and L2; max
    over ``near``) and, with ``m``, the mode-m transfer ratio (see the module doc)."""
    err = (kappa - exact) * radius
    out = {"mean_error": float(np.average(err, weights=weights)),
           "l2_error": float(np.sqrt(np.average(err ** 2, weights=weights))),
           "max_error": float(np.abs(err[near]).max())}
    if m is not None:
        _, a, b = mode_fit(theta, kappa, m, weights)
        _, a_exact, b_exact = mode_fit(theta, exact, m, weights)
        norm = a_exact ** 2 + b_exact ** 2
        out.update(mode_ratio=(a * a_exact + b * b_exact) / norm,
                   mode_quadrature=(b * a_exact - a * b_exact) / norm)
    return out


def normal_errors(normal, exact_normal, weights, near) -> dict:
    """Angle between the computed and exact normals, in degrees: weighted RMS, max over
    ``near``."""
    cross = normal[:, 0] * exact_normal[:, 1] - normal[:, 1] * exact_normal[:, 0]
    angle = np.degrees(np.arctan2(np.abs(cross), (normal * exact_normal).sum(axis=-1)))
    return {"rms_deg": float(np.sqrt(np.average(angle ** 2, weights=weights))),
            "max_deg": float(angle[near].max())}


# ------------------------------------------------------------------------ clouds
def smoothing_key(smoothing) -> str:
    """The key of a smoothing's errors in a row's "kappa": "gaussian_20", "flat_30",
    "flat_30_compensated"."""
    name, passes, compensated = smoothing
    return f"{name}_{passes}" + ("_compensated" if compensated else "")


DEFAULT_KEY = smoothing_key(DEFAULT_SMOOTHING)


def smoothing_label(smoothing) -> str:
    """ "20 passes", "flat 3 x 30", "flat 3 x 30 + comp."; "(default)" after the
    default."""
    name, passes, compensated = smoothing
    text = (f"{passes} pass{'es' if passes > 1 else ''}" if name == "gaussian"
            else f"{name} 3 x {passes}") + (" + comp." if compensated else "")
    return text + (" (default)" if tuple(smoothing) == DEFAULT_SMOOTHING else "")


def box_side(resolution: float, radius: float = RADIUS) -> float:
    """BOX_RADII R, rounded to a whole number of spacings dx = R / resolution."""
    dx = radius / resolution
    return round(BOX_RADII * resolution) * dx


def curvature_scene(shape, resolution: float, radius: float = RADIUS,
                    smoothing=DEFAULT_SMOOTHING, numerics: Numerics | None = None) -> Scene:
    """Phase 1 inside ``shape`` (centred in the box), equal densities and viscosities,
    sigma = 1, no gravity, no-slip walls; dx = R / resolution; ``numerics`` (default:
    the defaults) with the band average ``smoothing`` = (curvature_filter,
    curvature_passes, curvature_compensation)."""
    name, passes, compensated = smoothing
    side = box_side(resolution, radius)
    return Scene(name="curvature", domain=(0.0, 0.0, side, side),
                 phases=(Phase("outside", 1.0, 0.1),
                         Phase("inside", 1.0, 0.1, region=Function(
                             shape.contains, partial(signed_distance, shape)))),
                 sigma=1.0, dx=radius / resolution, t_end=1.0,
                 numerics=replace(numerics or Numerics(), curvature_filter=name,
                                  curvature_passes=passes,
                                  curvature_compensation=compensated))


def check_resolutions(resolutions):
    """Particles per radius, each at least MIN_RESOLUTION (ValueError otherwise)."""
    values = [float(r) for r in resolutions]
    bad = [r for r in values if not r >= MIN_RESOLUTION]
    if not values or bad:
        raise ValueError(f"--resolutions: particles per radius R/dx must be at least "
                         f"{MIN_RESOLUTION:g}; got {', '.join(f'{r:g}' for r in bad)}")
    return values


def measure_shape(shape, resolution: float, radius: float = RADIUS,
                  smoothings=SMOOTHINGS, numerics: Numerics | None = None) -> dict:
    """Interface fields of ``shape`` at R/dx = ``resolution`` for every smoothing of
    ``smoothings`` (one Stepper each, at t = 0; it must hold DEFAULT_SMOOTHING) and
    their errors; a row of the study.  Between the clouds the Taichi runtime restarts when
    its room for fields runs out (:func:`fpm_taichi.engine.runtime.make_room`): objects built
    before are invalid then."""
    from ..flow.projection import FIELD_TREES, Stepper

    smoothings = [tuple(sm) for sm in smoothings]
    if DEFAULT_SMOOTHING not in smoothings:
        raise ValueError(f"smoothings must hold the default {DEFAULT_SMOOTHING}; got "
                         f"{smoothings}")
    start = time.perf_counter()
    fields = {}
    scenes = {sm: curvature_scene(shape, resolution, radius, sm, numerics)
              for sm in smoothings}
    particles = scenes[DEFAULT_SMOOTHING].initial_particles()
    for smoothing in smoothings:
        runtime.make_room(FIELD_TREES)  # the clouds before hold no fields any more
        stepper = Stepper(scenes[smoothing], particles)
        fields[smoothing] = stepper.interface_fields()
    kind = stepper.state.kind.to_numpy()[:stepper.n]
    x = stepper.state.x.to_numpy()[:stepper.n]
    base = fields[DEFAULT_SMOOTHING]
    band = (base["has_normal"] == 1) & (kind == FLUID)
    t, theta, dist, exact_normal = foot_geometry(shape, x[band])
    exact = shape.curvature(t)
    weights = np.linalg.norm(base["grad_c"][band], axis=-1)
    dx = radius / resolution
    near = np.abs(dist) <= dx

    def errors(kappa):
        return kappa_errors(kappa[band], exact, weights, near, radius, theta, shape.mode)

    kappa = {"raw": errors(base["kappa_raw"])}
    kappa.update({smoothing_key(sm): errors(fields[sm]["kappa"]) for sm in smoothings})
    strip = np.abs(dist) <= dx / 2
    order = np.argsort(theta[strip])
    profile = {"theta": theta[strip][order],
               "exact": exact[strip][order] * radius,
               "raw": base["kappa_raw"][band][strip][order] * radius,
               "default": base["kappa"][band][strip][order] * radius}
    return {"shape": shape.name, "mode": shape.mode, "resolution": resolution,
            "dx": dx, "h": stepper.h, "particles": stepper.n,
            "band_particles": int(band.sum()), "interface_particles": int(near.sum()),
            "default_smoothing": DEFAULT_KEY,
            "normal": normal_errors(base["normal"][band], exact_normal, weights, near),
            "kappa": kappa, "seconds": time.perf_counter() - start,
            "profile": {k: np.round(v, 5).tolist() for k, v in profile.items()}}


def study(resolutions, radius: float = RADIUS, progress: bool = True,
          numerics: Numerics | None = None):
    """Every shape of :func:`study_shapes` at every resolution, with ``numerics`` (see
    :func:`curvature_scene`); the rows."""
    rows = []
    for resolution in check_resolutions(resolutions):
        centre = box_side(resolution, radius) / 2
        for shape in study_shapes(centre, centre, radius):
            if progress:
                print(f"[curvature] {shape.name}, R/dx = {resolution:g}", flush=True)
            rows.append(measure_shape(shape, resolution, radius, numerics=numerics))
    return rows


# ------------------------------------------------------------------------ targets
def _target_rows(rows):
    return [r for r in rows if r["mode"] in TARGET_MODES]


def targets_met(rows) -> bool | None:
    """The target: at R/dx = TARGET_RESOLUTION the default kappa's mode ratio of every
    shape with a mode in TARGET_MODES is within TARGET_TOLERANCE of 1, and its error
    |ratio - 1| does not grow with resolution.  None when TARGET_RESOLUTION was not
    run."""
    selected = _target_rows(rows)
    if not any(r["resolution"] == TARGET_RESOLUTION for r in selected):
        return None
    key = DEFAULT_KEY
    met = True
    for name in {r["shape"] for r in selected}:
        series = sorted((r for r in selected if r["shape"] == name),
                        key=lambda r: r["resolution"])
        errors = [abs(r["kappa"][key]["mode_ratio"] - 1) for r in series]
        at_target = [e for r, e in zip(series, errors)
                     if r["resolution"] == TARGET_RESOLUTION]
        met &= at_target[0] <= TARGET_TOLERANCE
        met &= all(b <= a for a, b in zip(errors, errors[1:]))
    return bool(met)


# ------------------------------------------------------------------------ output
def table(rows) -> str:
    """A Markdown table: normal error, kappa errors (raw and default) and the mode
    ratio for the raw kappa and every smoothing."""
    columns = " | ".join(f"mode ratio {smoothing_label(sm)}" for sm in SMOOTHINGS)
    head = (f"| shape | R/dx | band particles | normal error RMS / max | "
            f"kappa error L2 raw / default (x R) | max raw / default (x R) | "
            f"mean kappa error raw / default (x R) | mode ratio raw | {columns} |")
    lines = [head, "|" + "---|" * (8 + len(SMOOTHINGS))]
    default = DEFAULT_KEY
    for r in rows:
        k, nrm = r["kappa"], r["normal"]
        keys = ["raw"] + [smoothing_key(sm) for sm in SMOOTHINGS]
        ratios = [k.get(key, {}).get("mode_ratio") for key in keys]  # blank if not run
        cells = " | ".join("" if v is None else f"{v:.3f}" for v in ratios)
        lines.append(
            f"| {r['shape']} | {r['resolution']:g} | {r['band_particles']} | "
            f"{nrm['rms_deg']:.2f} / {nrm['max_deg']:.2f} deg | "
            f"{k['raw']['l2_error']:.3f} / {k[default]['l2_error']:.3f} | "
            f"{k['raw']['max_error']:.2f} / {k[default]['max_error']:.2f} | "
            f"{k['raw']['mean_error']:+.4f} / {k[default]['mean_error']:+.4f} | {cells} |")
    return "\n".join(lines)


def figure(rows, path):
    """Left: mode ratio against R/dx (raw, every smoothing).  Right: kappa R
    along the interface at TARGET_RESOLUTION (or the finest) for each perturbed circle
    and the ellipse: exact, raw and default, on the particles within dx/2 of the
    curve."""
    from ..io.plotting import pyplot, save

    plt = pyplot()
    moded = [r for r in rows if r["mode"] is not None]
    names = list(dict.fromkeys(r["shape"] for r in moded))
    resolutions = sorted({r["resolution"] for r in rows})
    shown = TARGET_RESOLUTION if TARGET_RESOLUTION in resolutions else resolutions[-1]
    fig, axes = plt.subplots(1, 1 + len(names), figsize=(4.2 * (1 + len(names)), 4.8))
    ratio_ax, profile_axes = axes[0], axes[1:]
    colours = plt.cm.tab10.colors
    line_styles = ("-.", "--", (0, (1, 1)), (0, (5, 1, 1, 1)), (0, (3, 1, 1, 1, 1, 1)))
    styles = {"raw": ":"} | {smoothing_key(sm): "-" if tuple(sm) == DEFAULT_SMOOTHING
                             else line_styles[k % len(line_styles)]
                             for k, sm in enumerate(SMOOTHINGS)}
    for c, name in enumerate(names):
        series = sorted((r for r in moded if r["shape"] == name),
                        key=lambda r: r["resolution"])
        for key, style in styles.items():
            if not all(key in r["kappa"] for r in series):
                continue
            ratio_ax.semilogx([r["resolution"] for r in series],
                              [r["kappa"][key]["mode_ratio"] for r in series],
                              linestyle=style, marker="o", ms=3, color=colours[c],
                              label=name if key == DEFAULT_KEY else None)
    ratio_ax.axhspan(1 - TARGET_TOLERANCE, 1 + TARGET_TOLERANCE, color="grey", alpha=0.2)
    ratio_ax.set_xticks(resolutions, [f"{v:g}" for v in resolutions])
    ratio_ax.minorticks_off()
    ratio_ax.set_xlabel("R/dx")
    ratio_ax.set_ylabel("computed / exact amplitude of mode m")
    ratio_ax.set_title("colour: shape; line: smoothing", fontsize=8)
    shapes = ratio_ax.legend(fontsize=6, loc="upper center", ncol=2,
                             bbox_to_anchor=(0.5, -0.16))
    ratio_ax.add_artist(shapes)
    labels = {"raw": "raw"} | {smoothing_key(sm): smoothing_label(sm) for sm in SMOOTHINGS}
    ratio_ax.legend([plt.Line2D([], [], color="k", linestyle=style, lw=1)
                     for style in styles.values()], [labels[key] for key in styles],
                    fontsize=6, loc="upper center", ncol=3, bbox_to_anchor=(0.5, -0.34))
    ratio_ax.grid(True, alpha=0.3)
    for ax, name in zip(profile_axes, names):
        row = next(r for r in moded if r["shape"] == name and r["resolution"] == shown)
        prof = row["profile"]
        ax.plot(prof["theta"], prof["raw"], ".", ms=2, color="0.6", label="raw")
        ax.plot(prof["theta"], prof["default"], ".", ms=3, color="C0",
                label=smoothing_label(DEFAULT_SMOOTHING))
        ax.plot(prof["theta"], prof["exact"], "-", color="k", lw=1, label="exact")
        low, high = min(prof["exact"]), max(prof["exact"])
        pad = 0.5 * (high - low)
        ax.set_ylim(low - pad, high + pad)
        ax.set_title(f"{name}, R/dx = {shown:g}", fontsize=9)
        ax.set_xlabel("polar angle of the foot (rad)")
        ax.set_ylabel("kappa R")
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
    return save(fig, path, dpi=110)
