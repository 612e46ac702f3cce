"""Rayleigh-Taylor growth against the exact linear theory (``fpm-taichi validate
rt-growth``).

One case (:func:`run_growth_case`) is the preset of :mod:`fpm_taichi.studies.scenes.rayleigh_taylor`
with a small amplitude (1e-3 wavelengths), surface tension sigma = f sigma_c
(sigma_c = [rho] g / k^2) and spacing wavelength / N.  The interface amplitude
(:func:`fpm_taichi.studies.interface_amplitude.mode_amplitude`) is measured after every step.

* A case that theory says grows runs until k |a| exceeds the linear limit 0.1 (or to
  its end time); its growth rate is fitted by
  :func:`~fpm_taichi.studies.interface_amplitude.fit_growth_rate` and compared with
  :func:`fpm_taichi.studies.theory.rt_growth_rate`.
* A case that must not grow runs to its end time; it passes when |a| never exceeds
  1.05 a_0 (bounded) and, for the oscillation check, changes sign.  The time of its
  first zero and the frequency from its first extremum
  (:func:`~fpm_taichi.studies.interface_amplitude.oscillation`) are reported beside those of
  the exact viscous normal mode n = -gamma + i omega
  (:func:`fpm_taichi.studies.theory.rt_damped_mode`) started at rest, whose first zero is at
  (pi - atan(omega / gamma)) / omega.

The sides are periodic by default: linear theory is for an unbounded interface, and
with free-slip side walls the curvature of an interface that meets a wall carries a
wall error that acts like extra surface tension (docs/validation.md).

The validation (:func:`validate`) runs sigma = 0 and 0.5 sigma_c (growth rates) and
1.5 sigma_c (bounded and oscillating) at every resolution, and brackets the critical
surface tension with 0.9 sigma_c (must grow: a reaches 1.5 a_0) and 1.1 sigma_c (must
not) at the finest.  Each row records what was measured, the theory, and whether its check
passed; the checks of the finer resolution are the targets of the validation.
"""

import math
import time
from pathlib import Path

import numpy as np

from ..engine import runtime
from ..flow.scene import Numerics
from .interface_amplitude import (LINEAR_LIMIT, fit_growth_rate, oscillation,
                                  sample_interface)
from .scenes.rayleigh_taylor import (critical_sigma, damped_mode, linear_growth_rate,
                                     rayleigh_taylor_scene)

AMPLITUDE = 1e-3          # initial amplitude, wavelengths
RATE_TOLERANCE = 0.05     # growth rates within 5 % of theory (the target)
BOUNDED = 1.05            # a stable case never exceeds this times a_0
GROWN = 1.5               # the 0.9 sigma_c case must reach this times a_0
STOP_AFTER = 1.2          # growing runs stop at k |a| = STOP_AFTER * LINEAR_LIMIT

# sigma / sigma_c, what is checked, end time in s (growing cases stop earlier)
GROWTH_CASES = ((0.0, "rate", 1.0), (0.5, "rate", 1.5), (1.5, "oscillates", 0.8))
BRACKET_CASES = ((0.9, "grows", 1.0), (1.1, "bounded", 1.0))


def case_scene(sigma_fraction: float, divisions: int, *, wavelength: float = 0.2,
               sides: str = "periodic", t_end: float = 1.0,
               numerics: Numerics | None = None, h_factor: float = 3.0):
    """The scene of one case: sigma = ``sigma_fraction`` sigma_c, amplitude AMPLITUDE
    wavelengths, spacing wavelength / ``divisions``."""
    def make(sigma):
        return rayleigh_taylor_scene(wavelength=wavelength, sigma=sigma,
                                     amplitude=AMPLITUDE, sides=sides,
                                     dx=wavelength / divisions, t_end=t_end,
                                     numerics=numerics, h_factor=h_factor)

    return make(sigma_fraction * critical_sigma(make(0.0), wavelength))


def run_growth_case(sigma_fraction: float, divisions: int, check: str, t_end: float, *,
                    wavelength: float = 0.2, sides: str = "periodic",
                    numerics: Numerics | None = None, out_dir=None,
                    progress: bool = True, h_factor: float = 3.0,
                    max_steps: int | None = None) -> dict:
    """One small-amplitude run (see the module doc); ``check`` is ``rate``,
    ``oscillates``, ``grows`` or ``bounded``; ``max_steps`` stops it early.  Returns
    its row."""
    from ..flow.projection import Stepper
    from ..flow.simulation import run_scene

    k = 2 * math.pi / wavelength
    scene = case_scene(sigma_fraction, divisions, wavelength=wavelength, sides=sides,
                       t_end=t_end, numerics=numerics, h_factor=h_factor)
    stepper = Stepper(scene)
    times, amplitudes = [], []

    def measure(st, row=None):
        times.append(st.t)
        amplitudes.append(sample_interface(st, k)[0])
        return check == "rate" and k * abs(amplitudes[-1]) >= STOP_AFTER * LINEAR_LIMIT

    measure(stepper)
    start = time.perf_counter()
    result = run_scene(scene, out_dir, frame_every=10 ** 9, progress=progress,
                       max_steps=max_steps,
                       stepper=stepper, on_step=measure)
    t, a = np.array(times), np.array(amplitudes)
    theory = linear_growth_rate(scene, wavelength)
    row = {"sigma_fraction": sigma_fraction, "sigma": scene.sigma, "divisions": divisions,
           "dx": scene.dx, "sides": sides, "check": check, "particles": stepper.n,
           "steps": result.steps, "t": stepper.t, "seconds": time.perf_counter() - start,
           "a0": float(a[0]), "theory_rate": theory, **oscillation(t, a)}
    if sigma_fraction > 1:
        mode = damped_mode(scene, wavelength)
        gamma, omega = -mode.real, mode.imag
        row.update(theory_omega=omega, theory_damping=gamma,
                   theory_first_zero=(math.pi - math.atan2(omega, gamma)) / omega)
    if check == "rate":
        try:
            fit = fit_growth_rate(t, a, k)
        except ValueError as exc:  # recorded as a failed check
            row.update(rate=None, relative_error=None, fit_error=str(exc), passed=False)
        else:
            row.update(fit)
            row["relative_error"] = fit["rate"] / theory - 1
            row["passed"] = abs(row["relative_error"]) <= RATE_TOLERANCE
    elif check == "grows":
        row["passed"] = row["max_ratio"] >= GROWN
    else:
        row["passed"] = row["max_ratio"] <= BOUNDED and (check == "bounded"
                                                          or row["sign_changes"] >= 1)
    if out_dir is not None:
        path = Path(out_dir)
        path.mkdir(parents=True, exist_ok=True)
        np.savetxt(path / "amplitude.csv", np.column_stack([t, a]), delimiter=",",
                   header="t,amplitude", comments="")
    row["series"] = {"t": t.tolist(), "a": a.tolist()}
    return row


def validate(resolutions=(32, 64), out_dir=None, *, sides="periodic",
             numerics: Numerics | None = None, progress=True):
    """Every growth case at every resolution, and the bracket at the finest (with
    ``numerics``, default Numerics()); rows.
    Between runs the Taichi runtime restarts when its room for fields runs out
    (:func:`fpm_taichi.engine.runtime.make_room`): objects built before are invalid then."""
    from ..flow.projection import FIELD_TREES

    plan = [(f, check, t_end, n) for n in resolutions for f, check, t_end in GROWTH_CASES]
    plan += [(f, check, t_end, max(resolutions)) for f, check, t_end in BRACKET_CASES]
    rows = []
    for j, (fraction, check, t_end, n) in enumerate(plan, start=1):
        tag = f"s{fraction:g}_n{n}"
        if progress:
            print(f"[rt-growth {j}/{len(plan)}] sigma = {fraction:g} sigma_c, "
                  f"dx = wavelength/{n}", flush=True)
        case_dir = Path(out_dir) / tag if out_dir is not None else None
        runtime.make_room(FIELD_TREES)  # the runs before hold no fields any more
        rows.append(run_growth_case(fraction, n, check, t_end, sides=sides,
                                    numerics=numerics, out_dir=case_dir,
                                    progress=progress))
    return rows


def targets_met(rows) -> bool:
    """The validation's targets: every check at the finest resolution passed."""
    finest = max(r["divisions"] for r in rows)
    return all(r["passed"] for r in rows if r["divisions"] == finest)


def table(rows) -> str:
    """A Markdown table of the rows."""
    lines = ["| sigma/sigma_c | dx | particles | steps | theory n (1/s) | measured | "
             "error | max a/a0 | sign changes | check |", "|" + "---|" * 10]
    for r in rows:
        if r["check"] == "rate" and r["rate"] is None:
            measured, error = r["fit_error"], ""
        elif r["check"] == "rate":
            measured = f"{r['rate']:.3f}"
            error = f"{100 * r['relative_error']:+.1f} %"
        else:
            measured = (f"first zero {r['first_zero']:.3f} s" if r["first_zero"]
                        else "no zero") + (f", omega {r['omega']:.2f}" if r["omega"] else "")
            if "theory_omega" in r:
                measured += (f" (mode: {r['theory_first_zero']:.3f} s, omega "
                             f"{r['theory_omega']:.2f})")
            error = ""
        theory = f"{r['theory_rate']:.3f}" if r["theory_rate"] > 0 else "stable"
        verdict = {"rate": "within 5 %", "oscillates": "bounded, oscillates",
                   "grows": "grows (a > 1.5 a0)", "bounded": "bounded"}[r["check"]]
        lines.append(
            f"| {r['sigma_fraction']:g} | wavelength/{r['divisions']} | {r['particles']} | "
            f"{r['steps']} | {theory} | {measured} | {error} | "
            f"{r['max_ratio']:.3g} | {r['sign_changes']} | "
            f"{'pass' if r['passed'] else 'FAIL'}: {verdict} |")
    return "\n".join(lines)


def figure(rows, path):
    """a / a0 against time for every case, with exp(n t) of theory for growing ones."""
    from ..io.plotting import pyplot, save

    plt = pyplot()

    fig, (grow, stable) = plt.subplots(1, 2, figsize=(10, 4))
    for r in rows:
        t, a = np.array(r["series"]["t"]), np.array(r["series"]["a"]) / r["a0"]
        label = f"{r['sigma_fraction']:g} sigma_c, wavelength/{r['divisions']}"
        if r["check"] in ("rate", "grows"):
            line, = grow.semilogy(t, a, label=label)
            if r["check"] == "rate" and r["rate"] is not None:
                grow.semilogy(t, r["amp_grow"] / r["a0"] * np.exp(r["theory_rate"] * t),
                              ":", color=line.get_color(), lw=1)
        else:
            stable.plot(t, a, label=label)
    grow.set_title("growing: measured (solid), A exp(n_theory t) (dotted)", fontsize=9)
    stable.set_title("sigma > sigma_c: must stay bounded", fontsize=9)
    for ax in (grow, stable):
        ax.set_xlabel("t (s)")
        ax.set_ylabel("a / a0")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return save(fig, path)
