"""The stress matrix of numerical stability (``fpm-taichi stress``; docs/stability.md).

Five scenes, each in the unit box (Rayleigh-Taylor: 0.5 x 1) with a heavy phase of
density 1 and a light one of density 1 / ``density_ratio``:

* ``static-drop``: a heavy drop of radius 0.25 at rest in the middle, no gravity;
* ``merging-drops``: two heavy drops of radius 0.18, 0.04 apart, no gravity;
* ``rayleigh-taylor``: heavy over light, the interface y = 0.5 + 0.05 cos(2 pi x / 0.5),
  g = 1, free-slip sides;
* ``rising-bubble``: a light bubble of radius 0.2 at (0.5, 0.3) in the heavy liquid,
  g = 1;
* ``falling-column``: a heavy column [0, 0.3] x [0, 0.6] in the corner collapsing onto
  the floor and sloshing (a dam break), g = 1.

Walls are no-slip unless named.  The factors, with L = 0.25 and g = 1 as the scales
(gravity-free scenes use the same values):

    density_ratio    1, 10, 100, 1000        rho_heavy / rho_light
    surface_tension  none, moderate, strong  Bond rho_h g L^2 / sigma = inf, 10, 1
    viscosity        none, low, high         Re = rho_h sqrt(g L) L / mu_h = inf, 1000, 10
    viscosity_ratio  1, 100                  mu_heavy / mu_light
    dt_safety        1, 2, 0.5               times cfl, capillary_safety, gravity_safety
                                             and dt_max
    jitter           0, 0.2                  of the initial lattice, in spacings
    resolution       coarse, fine            dx = 1/24, 1/40

The 864 combinations of the factors are covered pairwise (:func:`pairwise_cases`): every
two levels of every two factors meet in at least one case of each scene, in 15 cases of a
greedy covering array (the same 15 for every scene).  Each case runs :data:`STEPS`
steps (``dt_max`` = 0.25 sqrt(h / g) times dt_safety, so that a scene without forces
still takes steps of a size that gravity would allow) and ends as one of

* ``completed``: every invariant held at every step (:func:`invariants`);
* ``violated``: it ran to the end, but an invariant broke (named in the table);
* ``stopped``: :class:`~fpm_taichi.flow.simulation.SimulationUnstable` stopped it,
  naming the step, time and place, before any NaN was written;
* ``crashed``: any other exception (the table keeps its last line).

The invariants, with their limits:

* kinetic energy at most the energy the forces could supply: E_k(0) + sigma L_0 (the
  whole initial interface's energy, L_0 its exact length) + sum_i m_i max_c g.(c - x_i)
  (every particle falling to the lowest corner c of the box), m_i = rho_i dx^2;
* each phase's area within 1 % of its initial one (the Voronoi areas of the full
  measurements, every :data:`MEASURE_EVERY` steps and after every step that inserted or
  merged particles);
* every fluid particle with at least :data:`MIN_NEIGHBOURS` neighbours (the six
  unknowns of the quadratic fit and some to spare) and at most
  :data:`MAX_NEIGHBOURS_FACTOR` times the lattice's count pi (h / dx)^2;
* every linear solve converged;
* each phase coherent: at most :data:`STRAY_LIMIT` of its initial particle count
  stray (:func:`stray_particles`: no particle of its own phase within a hole's
  diameter, 2 ``hole_radius`` h), at every full measurement.  A phase that breaks up
  into particles scattered through the other one can keep its area, so the area
  alone does not see it.
"""

from __future__ import annotations

import itertools
import math
import re
import time
import traceback
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..engine import runtime
from ..engine.state import FLUID
from ..flow.diagnostics import energy_budget
from ..flow.projection import FIELD_TREES, Stepper
from ..flow.scene import Numerics, Phase, Scene
from ..flow.shapes import Circle, Function, Rectangle, Union
from ..flow.simulation import SimulationUnstable, run_scene

LENGTH, GRAVITY = 0.25, 1.0
FACTORS = {
    "density_ratio": (1, 10, 100, 1000),
    "surface_tension": ("none", "moderate", "strong"),
    "viscosity": ("none", "low", "high"),
    "viscosity_ratio": (1, 100),
    "dt_safety": (1.0, 2.0, 0.5),
    "jitter": (0.0, 0.2),
    "resolution": ("coarse", "fine"),
}
BOND = {"none": math.inf, "moderate": 10.0, "strong": 1.0}
REYNOLDS = {"none": math.inf, "low": 1000.0, "high": 10.0}
SPACING = {"coarse": 1 / 24, "fine": 1 / 40}
STEPS = 1000
MEASURE_EVERY = 50
AREA_LIMIT = 0.01
STRAY_LIMIT = 0.01
MIN_NEIGHBOURS = 8
MAX_NEIGHBOURS_FACTOR = 2.0


@dataclass(frozen=True)
class StressCase:
    """One scene at one level of each factor (:data:`FACTORS`)."""

    scene: str
    density_ratio: float = 1
    surface_tension: str = "none"
    viscosity: str = "none"
    viscosity_ratio: float = 1
    dt_safety: float = 1.0
    jitter: float = 0.0
    resolution: str = "coarse"

    def __post_init__(self):
        if self.scene not in SCENES:
            raise ValueError(f"scene must be one of {', '.join(SCENES)}; got "
                             f"{self.scene!r}")
        for name, levels in FACTORS.items():
            if getattr(self, name) not in levels:
                raise ValueError(f"{name} must be one of {levels}; got "
                                 f"{getattr(self, name)!r}")

    @property
    def label(self) -> str:
        return (f"{self.scene} r{self.density_ratio:g} s:{self.surface_tension} "
                f"mu:{self.viscosity}/{self.viscosity_ratio:g} dt*{self.dt_safety:g} "
                f"j{self.jitter:g} {self.resolution}")

    @property
    def slug(self) -> str:
        """The label as a directory name (every character but letters, digits, '.'
        and '-' made '_')."""
        return re.sub(r"[^A-Za-z0-9.-]", "_", self.label)


def pairwise_cases(scene: str) -> list[StressCase]:
    """A covering array of strength 2 over :data:`FACTORS`, built greedily: start from
    every pair of levels of every two factors uncovered, and add the combination that
    covers the most uncovered pairs (the first in product order on a tie) until none
    is left.  Deterministic."""
    names = list(FACTORS)
    combos = list(itertools.product(*(range(len(FACTORS[n])) for n in names)))

    factor_pairs = list(itertools.combinations(range(len(names)), 2))

    def pairs(combo):
        return {(a, combo[a], b, combo[b]) for a, b in factor_pairs}

    uncovered = set().union(*(pairs(c) for c in combos))
    chosen = []
    while uncovered:
        best = max(combos, key=lambda c: len(pairs(c) & uncovered))
        uncovered -= pairs(best)
        chosen.append(best)
    return [StressCase(scene, **{n: FACTORS[n][i] for n, i in zip(names, c)})
            for c in chosen]


def matrix(scenes=None) -> list[StressCase]:
    """Every scene's pairwise cases."""
    return [case for s in (scenes or SCENES) for case in pairwise_cases(s)]


@dataclass(frozen=True)
class Layout:
    """A scene's geometry: box size, named walls, the region of the phase that is not
    the background (``inner``: "heavy" or "light"), the exact length of the initial
    interface, and whether gravity acts."""

    size: tuple
    walls: dict
    region: object
    inner: str
    interface_length: float
    gravity: bool


def _drop():
    return Layout((1.0, 1.0), {}, Circle(0.5, 0.5, LENGTH), "heavy",
                  2 * math.pi * LENGTH, False)


def _merging():
    r = 0.18
    drops = Union(Circle(0.5 - r - 0.02, 0.5, r), Circle(0.5 + r + 0.02, 0.5, r))
    return Layout((1.0, 1.0), {}, drops, "heavy", 2 * 2 * math.pi * r, False)


def _rayleigh_taylor():
    k, a = 2 * math.pi / 0.5, 0.05
    s = np.linspace(0.0, 0.5, 2001)
    y = 0.5 + a * np.cos(k * s)
    return Layout((0.5, 1.0), {"left": "free-slip", "right": "free-slip"},
                  Function(lambda x, y: y >= 0.5 + a * np.cos(k * x)), "heavy",
                  float(np.hypot(np.diff(s), np.diff(y)).sum()), True)


def _bubble():
    return Layout((1.0, 1.0), {}, Circle(0.5, 0.3, 0.2), "light", 2 * math.pi * 0.2, True)


def _column():
    # the interface: the column's top and its free side (the rest lies on walls)
    return Layout((1.0, 1.0), {}, Rectangle(0.0, 0.0, 0.3, 0.6), "heavy", 0.3 + 0.6, True)


SCENES = {"static-drop": _drop, "merging-drops": _merging,
          "rayleigh-taylor": _rayleigh_taylor, "rising-bubble": _bubble,
          "falling-column": _column}


# the reduced matrix of the default suite: the harshest corner of each kind of force
REDUCED = (
    StressCase("static-drop", density_ratio=1000, surface_tension="strong", jitter=0.2),
    StressCase("falling-column", density_ratio=1000, viscosity="low", viscosity_ratio=100,
               dt_safety=2.0),
)



def build(case: StressCase, numerics: Numerics | None = None) -> tuple[Scene, float]:
    """The case's scene and the exact length of its initial interface; ``numerics``
    (default: the defaults) with the case's dt safety factors applied."""
    dx = SPACING[case.resolution]
    layout = SCENES[case.scene]()
    reynolds = REYNOLDS[case.viscosity]
    mu_heavy = 0.0 if math.isinf(reynolds) else (
        math.sqrt(GRAVITY * LENGTH) * LENGTH / reynolds)  # rho_heavy = 1
    bond = BOND[case.surface_tension]
    sigma = 0.0 if math.isinf(bond) else GRAVITY * LENGTH ** 2 / bond
    heavy = Phase("heavy", 1.0, mu_heavy)
    light = Phase("light", 1.0 / case.density_ratio, mu_heavy / case.viscosity_ratio)
    if layout.inner == "heavy":
        phases = (light, replace(heavy, region=layout.region))
    else:
        phases = (heavy, replace(light, region=layout.region))
    h_factor = 3.0
    base = numerics or Numerics()
    numerics = replace(base, cfl=base.cfl * case.dt_safety,
                       capillary_safety=base.capillary_safety * case.dt_safety,
                       gravity_safety=base.gravity_safety * case.dt_safety,
                       dt_max=case.dt_safety * base.gravity_safety
                       * math.sqrt(h_factor * dx / GRAVITY))
    scene = Scene(name=case.scene, domain=(0.0, 0.0, *layout.size), dx=dx,
                  h_factor=h_factor, walls=layout.walls, sigma=sigma,
                  gravity=(0.0, -GRAVITY) if layout.gravity else (0.0, 0.0),
                  phases=phases, jitter=case.jitter, t_end=1e9, numerics=numerics)
    return scene, layout.interface_length


def energy_bound(scene: Scene, particles: dict, interface_length: float) -> float:
    """:func:`~fpm_taichi.flow.diagnostics.energy_budget` of the fluid particles, with
    m_i = rho_i dx^2 and the exact interface length."""
    fluid = particles["kind"] == FLUID
    mass = scene.densities[particles["phase"][fluid]] * scene.dx ** 2
    return energy_budget(scene, particles["x"][fluid], particles["v"][fluid], mass,
                         interface_length)


def stray_particles(x: np.ndarray, phase: np.ndarray, n_phases: int,
                    reach: float) -> np.ndarray:
    """Per phase k, the number of its particles whose nearest other particle of phase
    k is farther than ``reach`` (all of them where the phase has one particle): cut
    off from their phase.  Particle management keeps the gaps within a phase below a
    hole's diameter (it fills a disc of radius ``hole_radius`` h that has no particle),
    so with ``reach`` that diameter a stray particle is one that the other phase has
    carried away, not one of a stretched region.  ``x`` (n, 2) and ``phase`` (n,) are
    the fluid particles'; distances are plain (the matrix's boxes have no periodic
    side)."""
    counts = np.zeros(n_phases, dtype=np.int64)
    for k in range(n_phases):
        own = x[phase == k]
        if len(own) < 2:
            counts[k] = len(own)
            continue
        nearest, _ = cKDTree(own).query(own, k=2)
        counts[k] = int(np.count_nonzero(nearest[:, 1] > reach))
    return counts


def phase_counts(particles: dict, n_phases: int) -> np.ndarray:
    """Each phase's number of fluid particles in ``particles`` (``State.to_numpy()``)."""
    return np.bincount(particles["phase"][particles["kind"] == FLUID],
                       minlength=n_phases)


def stray_fraction(stepper: Stepper, initial_counts: np.ndarray) -> float:
    """The largest of the phases' :func:`stray_particles` counts over the phase's
    initial particle count (``initial_counts``), at the stepper's current positions."""
    scene, state = stepper.scene, stepper.state.to_numpy()
    fluid = state["kind"] == FLUID
    reach = 2 * scene.numerics.hole_radius * scene.h
    counts = stray_particles(state["x"][fluid], state["phase"][fluid],
                             len(scene.phases), reach)
    return float(max(c / max(n0, 1) for c, n0 in zip(counts, initial_counts)))


def invariants(scene: Scene, rows: list, initial: dict, bound: float,
               strays: list | None = None) -> dict:
    """Each invariant's worst value over the run and its ratio to its limit (above 1:
    broken); ``strays`` the :func:`stray_fraction` of each full measurement."""
    energy = max(r["kinetic_energy"] for r in rows)
    areas = {}
    for ph in scene.phases:
        a0 = initial[f"area_{ph.name}"]
        measured = [r[f"area_{ph.name}"] for r in rows
                    if math.isfinite(r[f"area_{ph.name}"])]
        areas[ph.name] = max((abs(a / a0 - 1) for a in measured), default=0.0)
    lattice = math.pi * scene.h_factor ** 2
    low = min(r["min_neighbours"] for r in rows)
    high = max(r["max_neighbours"] for r in rows)
    unconverged = sum(1 for r in rows for k, v in r.items()
                      if k.endswith("_converged") and not v)
    worst_area = max(areas.values())
    worst_stray = max(strays or (0.0,))
    return {
        "kinetic_energy": energy, "energy_bound": bound,
        "energy": energy / bound if bound > 0 else (0.0 if energy == 0 else math.inf),
        "area_change": worst_area, "area": worst_area / AREA_LIMIT,
        "min_neighbours": low, "max_neighbours": high,
        "neighbours": max(MIN_NEIGHBOURS / max(low, 1e-300),
                          high / (MAX_NEIGHBOURS_FACTOR * lattice)),
        "unconverged_solves": unconverged, "solves": float(unconverged),
        "stray_fraction": worst_stray, "strays": worst_stray / STRAY_LIMIT,
    }


# each invariant's ratio to its limit breaks the invariant above this
LIMITS = {"energy": 1.0, "area": 1.0, "neighbours": 1.0, "solves": 0.0, "strays": 1.0}
RATIOS = tuple(LIMITS)


def run_case(case: StressCase, steps: int = STEPS,
             numerics: Numerics | None = None, out_dir=None) -> dict:
    """Run one case (with ``numerics``, see :func:`build`); the row of the table
    (outcome, steps, seconds, invariants).  With ``out_dir`` the run writes its frames
    there (every :data:`MEASURE_EVERY` steps, the steps it measures anyway, and where
    it stops), for ``fpm-taichi render``; the row is the same."""
    runtime.make_room(FIELD_TREES)
    start = time.perf_counter()
    row = {**asdict(case), "label": case.label}
    steps_done = [0]

    try:
        scene, length = build(case, numerics)
        stepper = Stepper(scene)
        # the areas and strays are checked at every step that changed the particles too
        # (as every such step measured until v0.28)
        stepper.measure_after_management = True
        start_state = stepper.state.to_numpy()
        bound = energy_bound(scene, start_state, length)
        counts, strays = phase_counts(start_state, len(scene.phases)), []
        measured = f"area_{scene.phases[0].name}"  # finite in a full measurement's row

        def count(stepper, step_row):
            steps_done[0] = stepper.step_index
            if math.isfinite(step_row.get(measured, math.nan)):
                strays.append(stray_fraction(stepper, counts))
            return False

        result = run_scene(scene, out_dir, frame_every=MEASURE_EVERY, max_steps=steps,
                           progress=False, stepper=stepper, on_step=count,
                           measure_every=MEASURE_EVERY)
        checks = invariants(scene, result.rows, stepper.initial, bound, strays)
        broken = [k for k in RATIOS if checks[k] > LIMITS[k]]
        row.update(outcome="violated" if broken else "completed", broken=broken,
                   steps=result.steps, t=stepper.t, particles=stepper.n, **checks,
                   message=", ".join(broken))
    except SimulationUnstable as exc:
        row.update(outcome="stopped", steps=steps_done[0], broken=[],
                   message=str(exc).splitlines()[0])
    except Exception as exc:  # a crash is a finding: keep it and go on
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        row.update(outcome="crashed", steps=steps_done[0], broken=[], message=last)
    row["seconds"] = time.perf_counter() - start
    return row


def run_matrix(cases, steps: int = STEPS, progress: bool = True,
               on_row=None, numerics: Numerics | None = None,
               frames=None) -> list[dict]:
    """Run every case in turn, with ``numerics`` (see :func:`build`; one line each as it
    ends; ``on_row(rows)`` after each, so that a long matrix keeps what it has); the
    rows.  With ``frames`` (a directory) each case writes its frames into
    ``frames / case.slug``."""
    rows = []
    for k, case in enumerate(cases, start=1):
        out_dir = None if frames is None else Path(frames) / case.slug
        row = run_case(case, steps, numerics, out_dir)
        rows.append(row)
        if on_row is not None:
            on_row(rows)
        if progress:
            print(f"[stress {k}/{len(cases)}] {case.label}: {row['outcome']} after "
                  f"{row['steps']} steps, {row['seconds']:.0f} s"
                  + (f" ({row['message']})" if row["message"] else ""), flush=True)
    return rows


def worst_invariant(row: dict) -> str:
    """The invariant closest to (or furthest past) its limit, as 'name ratio'."""
    if row["outcome"] in ("stopped", "crashed"):
        return "-"
    name = max((k for k in RATIOS if k != "solves"), key=lambda k: row[k])
    text = f"{name} {row[name]:.2f}"
    if row["unconverged_solves"]:
        text += f"; {row['unconverged_solves']} unconverged solves"
    return text


def table(rows: list[dict]) -> str:
    """Every case: its factors, outcome, steps, wall time and worst invariant (its value
    over its limit), then the count of each outcome."""
    lines = ["| scene | ratio | sigma | viscosity | mu ratio | dt x | jitter | dx "
             "| outcome | steps | s | worst invariant (of its limit) | note |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['density_ratio']:g} | {r['surface_tension']} | "
            f"{r['viscosity']} | {r['viscosity_ratio']:g} | {r['dt_safety']:g} | "
            f"{r['jitter']:g} | {r['resolution']} | {r['outcome']} | {r['steps']} | "
            f"{r['seconds']:.0f} | {worst_invariant(r)} | {r['message']} |")
    counts = {o: sum(r["outcome"] == o for r in rows)
              for o in ("completed", "violated", "stopped", "crashed")}
    lines += ["", ", ".join(f"{n} {o}" for o, n in counts.items()) + f" of {len(rows)}"]
    return "\n".join(lines)
