"""Two-layer channel flow against the exact piecewise-quadratic profile, and the
start-up of a single-fluid channel against its series (``fpm-taichi validate
channel``).

Scenes: :mod:`fpm_taichi.studies.scenes.channel` with H = 1, the upper fluid rho_2 = 1,
mu_2 = VISCOSITY = 0.1, the lower fluid (y < H/2) mu_1 = r mu_2 and rho_1 = 10 rho_2,
driven by f = 1 along the periodic x axis, 12 spacings wide, dt = DT (implicit
viscosity: no viscous limit on dt; the advection limit applies where it is smaller).

*Steady runs* (:func:`run_steady_case`) start from rest and stop when the flow is
steady: every CHECK_EVERY of time the relative change of u per unit time,
||u(t) - u(t - CHECK_EVERY)|| / (CHECK_EVERY ||u(t)||), is below STEADY_RATE (what is
left of the transient is then about STEADY_RATE / lambda, lambda >= 1/s the slowest
decay rate; the window is long because the particles of the sheared lattice keep
changing their neighbours, which makes u fluctuate by about 1e-4 relative), or at
T_MAX.  The error is measured at the particles,

    e = ||u_i - u(y_i)|| / ||u(y_i)||   (sums over the fluid particles),

for the particles' velocity u_i.  The body force is on the right-hand side of the
viscous solve (:mod:`fpm_taichi.flow.projection`), so the steady state is the solution of
the discrete steady equations, whatever dt: the error is the spatial one, that of the
viscosity (and density) jump smoothed over the band.

*Start-up* (:func:`run_startup_case`): one fluid (rho 1, mu 0.1) from rest, the
error at a few times against :func:`fpm_taichi.studies.theory.poiseuille_startup_velocity`,
at two time steps (the error is the time discretisation's, first order).

The target (:func:`targets_met`): e <= TARGET for every viscosity ratio at the finest
resolution.
"""

import math
import time
from dataclasses import replace

import numpy as np

from ..flow.scene import Numerics
from .scenes.channel import exact_velocity, poiseuille_scene, two_layer_channel_scene

VISCOSITY_RATIOS = (10.0, 100.0)
DENSITY_RATIO = 10.0
VISCOSITY = 0.1           # mu_2, Pa s (H^2 / nu_2 = 10 s)
DT = 0.01                 # s: 1e-3 H^2 / nu_2
CHECK_EVERY = 1.0         # s between steadiness checks
STEADY_RATE = 2e-3        # 1/s: relative change of u per unit time at steady state
T_MAX = 15.0              # s: a run stops here if not steady
TARGET = 0.01             # relative L2 error of u at the finest resolution
STARTUP_TIMES = (0.25, 0.5, 1.0, 2.0, 5.0)   # s (H^2 / nu = 10 s)
STARTUP_DIVISIONS = 32


def relative_error(u, exact) -> float:
    """||u - exact|| / ||exact|| over the samples."""
    return float(np.linalg.norm(u - exact) / np.linalg.norm(exact))


def _with_dt(numerics, dt):
    """``numerics`` (default Numerics()) with dt_max = dt."""
    return replace(numerics or Numerics(), dt_max=dt)


def _fluid_profile(stepper):
    """(y, u, max abs v) of the fluid particles."""
    s = stepper.state.to_numpy()
    fluid = s["kind"] == 0
    return s["x"][fluid, 1], s["v"][fluid, 0], np.abs(s["v"][fluid, 1]).max()


def run_steady_case(viscosity_ratio: float, divisions: int, *,
                    density_ratio: float = DENSITY_RATIO, viscosity: float = VISCOSITY,
                    dt: float = DT, numerics: Numerics | None = None,
                    progress: bool = True) -> dict:
    """One two-layer channel from rest to steady state (module doc); its row.
    ``numerics``: the method's choices (default Numerics()); dt_max is set to dt."""
    from ..flow.projection import Stepper
    from ..flow.simulation import run_scene

    scene = two_layer_channel_scene(viscosity_ratio, density_ratio, divisions,
                                    viscosity=viscosity, t_end=T_MAX,
                                    numerics=_with_dt(numerics, dt))
    stepper = Stepper(scene)
    check = {"t": 0.0, "u": np.zeros(stepper.n - stepper.n_walls), "rate": math.inf}

    def steady(st, row=None):
        if st.t < check["t"] + CHECK_EVERY:
            return False
        _, u, _ = _fluid_profile(st)
        if len(u) == len(check["u"]):  # no particle inserted or merged since
            check["rate"] = float(np.linalg.norm(u - check["u"])
                                  / ((st.t - check["t"]) * np.linalg.norm(u)))
        check.update(t=st.t, u=u)
        return check["rate"] < STEADY_RATE

    start = time.perf_counter()
    result = run_scene(scene, None, frame_every=10 ** 9, progress=progress,
                       stepper=stepper, on_step=steady)
    y, u, max_v = _fluid_profile(stepper)
    exact = exact_velocity(scene, y)
    rows = np.round(y / scene.dx - 0.5).astype(int)
    by_row = [(float(y[rows == j].mean()), float(u[rows == j].mean()),
               float(exact_velocity(scene, y[rows == j].mean())))
              for j in range(divisions) if np.any(rows == j)]
    return {"case": "two-layer", "viscosity_ratio": viscosity_ratio,
            "density_ratio": density_ratio, "divisions": divisions, "dx": scene.dx,
            "particles": stepper.n, "steps": result.steps, "t": stepper.t,
            "dt": result.rows[-1]["dt"], "steady": check["rate"] < STEADY_RATE,
            "steady_rate": check["rate"], "seconds": time.perf_counter() - start,
            "error": relative_error(u, exact),
            "max_abs_v": float(max_v),
            "profile": dict(zip(("y", "u", "exact"),
                                map(list, zip(*by_row))))}


def run_startup_case(dt: float, divisions: int = STARTUP_DIVISIONS,
                     times=STARTUP_TIMES, numerics: Numerics | None = None) -> dict:
    """One fluid from rest: the error at each of ``times`` (module doc); its row."""
    from ..flow.projection import Stepper

    scene = poiseuille_scene(divisions, t_end=max(times),
                             numerics=_with_dt(numerics, dt))
    stepper = Stepper(scene)
    start = time.perf_counter()
    errors = []
    for t in times:
        while stepper.t < t * (1 - 1e-12):
            stepper.step(remaining=t - stepper.t)
        y, u, _ = _fluid_profile(stepper)
        errors.append(relative_error(u, exact_velocity(scene, y, stepper.t)))
    return {"case": "start-up", "divisions": divisions, "dx": scene.dx, "dt": dt,
            "particles": stepper.n, "steps": stepper.step_index,
            "seconds": time.perf_counter() - start, "times": list(times),
            "errors": errors}


def validate(resolutions=(16, 32, 64), *, numerics: Numerics | None = None,
             progress=True) -> list:
    """Every viscosity ratio at every resolution, then the start-up at DT and DT/2,
    with ``numerics`` (default Numerics(); dt_max is each run's dt)."""
    plan = [(r, n) for r in VISCOSITY_RATIOS for n in resolutions]
    rows = []
    for j, (ratio, n) in enumerate(plan, start=1):
        if progress:
            print(f"[channel {j}/{len(plan)}] viscosity ratio {ratio:g}, {n} across",
                  flush=True)
        rows.append(run_steady_case(ratio, n, numerics=numerics, progress=progress))
    for dt in (DT, DT / 2):
        if progress:
            print(f"[channel] start-up from rest, dt = {dt:g}", flush=True)
        rows.append(run_startup_case(dt, numerics=numerics))
    return rows


def _steady_rows(rows):
    return [r for r in rows if r["case"] == "two-layer"]


def targets_met(rows) -> bool:
    """e <= TARGET for every viscosity ratio at the finest resolution (and steady)."""
    steady = _steady_rows(rows)
    finest = max(r["divisions"] for r in steady)
    return all(r["error"] <= TARGET and r["steady"] for r in steady
               if r["divisions"] == finest)


def observed_orders(rows) -> dict:
    """(viscosity ratio, divisions) -> log2 of the error ratio to the next coarser
    resolution, where that resolution is half."""
    out = {}
    steady = _steady_rows(rows)
    for r in steady:
        for c in steady:
            if c["viscosity_ratio"] == r["viscosity_ratio"] \
                    and 2 * c["divisions"] == r["divisions"]:
                out[r["viscosity_ratio"], r["divisions"]] = \
                    math.log2(c["error"] / r["error"])
    return out


def table(rows) -> str:
    """Markdown tables: the steady errors and orders, then the start-up errors."""
    orders = observed_orders(rows)
    lines = ["| mu_1/mu_2 | rho_1/rho_2 | across | particles | steps | t (s) | dt | "
             "error of u | order | max abs v | target |", "|" + "---|" * 11]
    for r in _steady_rows(rows):
        o = orders.get((r["viscosity_ratio"], r["divisions"]))
        order = f"{o:.2f}" if o is not None else ""
        verdict = "pass" if r["error"] <= TARGET and r["steady"] else "FAIL"
        lines.append(
            f"| {r['viscosity_ratio']:g} | {r['density_ratio']:g} | {r['divisions']} | "
            f"{r['particles']} | {r['steps']} | {r['t']:.2f}"
            f"{'' if r['steady'] else ' (not steady)'} | {r['dt']:.3g} | "
            f"{100 * r['error']:.2f} % | {order} | {r['max_abs_v']:.1e} | "
            f"{verdict} (<= 1 %) |")
    startup = [r for r in rows if r["case"] == "start-up"]
    if startup:
        times = startup[0]["times"]
        lines += ["", "| start-up, across | dt | steps | "
                  + " | ".join(f"t = {t:g} s" for t in times) + " |",
                  "|" + "---|" * (3 + len(times))]
        for r in startup:
            lines.append(f"| {r['divisions']} | {r['dt']:g} | {r['steps']} | "
                         + " | ".join(f"{100 * e:.2f} %" for e in r["errors"]) + " |")
    return "\n".join(lines)


def figure(rows, path):
    """Left: the steady profiles at the finest resolution against the exact ones;
    right: error against particles across (log-log)."""
    from ..io.plotting import pyplot, save

    plt = pyplot()
    steady = _steady_rows(rows)
    finest = max(r["divisions"] for r in steady)
    fig, (prof, conv) = plt.subplots(1, 2, figsize=(10, 4))
    for r in steady:
        if r["divisions"] != finest:
            continue
        p = r["profile"]
        line, = prof.plot(p["u"], p["y"], ".", ms=3,
                          label=f"mu ratio {r['viscosity_ratio']:g}, u")
        prof.plot(p["exact"], p["y"], "-", lw=1, color=line.get_color(), label="exact")
    prof.axhline(0.5, color="grey", lw=0.5, ls=":")
    prof.set_xlabel("u")
    prof.set_ylabel("y / H")
    prof.set_title(f"steady profiles, {finest} across", fontsize=9)
    for ratio in VISCOSITY_RATIOS:
        sel = sorted((r for r in steady if r["viscosity_ratio"] == ratio),
                     key=lambda r: r["divisions"])
        n = [r["divisions"] for r in sel]
        conv.loglog(n, [r["error"] for r in sel], "o-", label=f"mu ratio {ratio:g}")
    conv.axhline(TARGET, color="grey", lw=0.8, ls=":", label="target 1 %")
    conv.set_xlabel("particles across the channel")
    conv.set_ylabel("relative L2 error")
    conv.set_title("convergence", fontsize=9)
    for ax in (prof, conv):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return save(fig, path)
