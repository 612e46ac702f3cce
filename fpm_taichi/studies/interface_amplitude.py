"""The amplitude of a cosine interface and its growth rate (Rayleigh-Taylor validation).

**Amplitude.** For a heavy phase above the interface y = eta(x) in a box of width W
(eta a graph), the first Fourier mode of the interface position is

    a = (2 / W) int_0^W eta(x) cos(k x) dx = -(2 / W) int_heavy cos(k x) dA,

because the heavy region at abscissa x reaches down to eta(x) and int_0^W cos(k x) dx = 0
for the admissible modes (k W a multiple of pi).  The area integral is evaluated over the
particles, each of area V = (fluid area) / (number of fluid particles):

    a = -(2 V / W) sum_{heavy i} cos(k x_i).

It needs no reconstruction of the interface, is continuous in the particle positions,
and resolves amplitudes far below dx (the particles move by the displacement field, and
the sum follows them).

**Growth rate.**  Starting at rest, the amplitude is at first a mix of the growing mode
and of decaying ones (a0 cosh(n t) for inviscid fluids; with viscosity and surface
tension also damped oscillations), so the rate is measured after that transient: the
slope of ln a over the last e-fold of the linear regime, k |a| from LINEAR_LIMIT / e to
LINEAR_LIMIT (:func:`fit_growth_rate`).  For a0 cosh(n t) the log slope is
n tanh(n t): from a0 = 1e-3 wavelengths (k a0 = 6.3e-3) the window starts at 5.9 a0,
where it is 0.985 n; from a0 = 5e-4 wavelengths, at 11.7 a0 and 0.996 n.
:func:`oscillation` describes a run that must not grow.
"""

import math

import numpy as np

from ..engine.state import FLUID

LINEAR_LIMIT = 0.1  # k |a| below this counts as linear (validation.md)


def mode_amplitude(x, phase, kind, k: float, width: float, fluid_area: float,
                   heavy_phase: int = 1, x0: float = 0.0) -> float:
    """a = -(2 V / W) sum over the heavy fluid particles of cos(k (x_i - x0)); see the
    module doc.  ``x`` is (N, 2); ``phase`` and ``kind`` are per particle."""
    fluid = kind == FLUID
    volume = fluid_area / max(int(fluid.sum()), 1)
    heavy = fluid & (phase == heavy_phase)
    return float(-2.0 * volume / width * np.cos(k * (x[heavy, 0] - x0)).sum())


def sample_interface(stepper, k: float, heavy_phase: int = 1):
    """(a, spike, bubble) of a running scene: the mode amplitude over its box, the
    lowest heavy fluid particle's y and the highest other fluid particle's y.  Copies
    only the positions, phases and kinds from the device."""
    n, box = stepper.state.n, stepper.scene.box
    x = stepper.state.x.to_numpy()[:n]
    phase = stepper.state.phase.to_numpy()[:n]
    kind = stepper.state.kind.to_numpy()[:n]
    a = mode_amplitude(x, phase, kind, k, box.width, box.width * box.height,
                       heavy_phase, x0=box.x0)
    fluid = kind == FLUID
    heavy = fluid & (phase == heavy_phase)
    return a, float(x[heavy, 1].min()), float(x[fluid & ~heavy, 1].max())


def linear_window(t, a, k: float, limit: float = LINEAR_LIMIT):
    """The samples up to (not including) the first with k |a| >= limit."""
    t, a = np.asarray(t, float), np.asarray(a, float)
    beyond = np.nonzero(k * np.abs(a) >= limit)[0]
    end = beyond[0] if beyond.size else len(a)
    return t[:end], a[:end]


def fit_growth_rate(t, a, k: float, limit: float = LINEAR_LIMIT) -> dict:
    """The growth rate n: the least-squares slope of ln a over the last e-fold of the
    linear regime (module doc).  Returns n, the window (t_start, t_end, samples), the
    amplitude at its start in units of a_0, the amplitude A of the fitted A exp(n t),
    and the rms deviation of ln a from the line."""
    tw, aw = linear_window(t, a, k, limit)
    if len(aw) == 0:
        raise ValueError(f"the amplitude starts beyond the linear regime (k|a0| = "
                         f"{k * abs(a[0]):.3g} >= {limit:g}); no growth rate to fit")
    late = np.nonzero(k * np.abs(aw) >= limit / math.e)[0]
    if late.size < 4:
        raise ValueError(f"the amplitude did not grow through the last e-fold of the "
                         f"linear regime (k|a| from {limit / math.e:.3g} to {limit:g}; it "
                         f"went from {aw[0]:.3g} to {aw[-1]:.3g}); no growth rate to fit")
    first = late[0]
    if not np.all(aw[first:] > 0):
        raise ValueError("the amplitude changes sign in the fitting window")
    rate, log_amp = np.polyfit(tw[first:], np.log(aw[first:]), 1)
    deviation = np.log(aw[first:]) - (rate * tw[first:] + log_amp)
    return {"rate": float(rate), "amp_grow": float(math.exp(log_amp)),
            "fit_t_start": float(tw[first]), "fit_t_end": float(tw[-1]),
            "fit_samples": int(len(tw) - first),
            "start_ratio": float(aw[first] / aw[0]),
            "fit_deviation": float(np.sqrt(np.mean(deviation ** 2)))}


def oscillation(t, a) -> dict:
    """For a run that should not grow: the largest |a| / a_0, the final a / a_0, the
    number of sign changes of a, the time of the first, and the angular frequency
    omega = pi / t_e from the first extremum after it (t_e; None until a turns back).
    A damped mode started at rest, a0 exp(-gamma t) (cos omega t + (gamma / omega)
    sin omega t), has its first extremum after t = 0 exactly at pi / omega."""
    t, a = np.asarray(t, float), np.asarray(a, float)
    a0 = a[0]
    crossings = np.nonzero(np.sign(a[1:]) != np.sign(a[:-1]))[0]
    first_zero = omega = None
    if crossings.size:
        i = crossings[0]
        first_zero = float(t[i] - a[i] * (t[i + 1] - t[i]) / (a[i + 1] - a[i]))
        after = a[i + 1:] * np.sign(a[i + 1])           # positive after the crossing
        turning = np.nonzero(np.diff(after) < 0)[0]     # first sample where it falls
        if turning.size:
            omega = math.pi / float(t[i + 1 + turning[0]])
    return {"max_ratio": float(np.abs(a).max() / abs(a0)), "final_ratio": float(a[-1] / a0),
            "sign_changes": int(len(crossings)), "first_zero": first_zero, "omega": omega}
