"""What skipping stages saves: the same scene stepped by the composed stepper and by
the general path (every stage, coefficients zero where a feature is off).

Each case runs ``warmup`` steps (compilation) and then ``steps`` timed steps; the time
per step and per stage are reported for both paths, and their ratio.  Both paths run
in the same process, one after the other, so the ratio is meaningful on a noisy machine.
"""

import time

import numpy as np

from ..flow.projection import Stepper
from ..flow.scene import Numerics, Phase, Scene
from ..flow.shapes import Circle


def _cases(dx):
    def swirl(x, y):
        return -np.sin(np.pi * x) * np.cos(np.pi * y), np.cos(np.pi * x) * np.sin(np.pi * y)

    base = dict(domain=(0, 0, 1, 1), dx=dx, t_end=100.0, velocity=swirl,
                numerics=Numerics(manage_every=0))
    drop = Circle(0.5, 0.5, 0.25)
    return {
        "one inviscid fluid": Scene(name="one", phases=(Phase("water", 1.0, 0.0),), **base),
        "two fluids, no surface tension": Scene(
            name="two", phases=(Phase("a", 1.0, 0.1), Phase("b", 2.0, 0.2, region=drop)),
            **base),
        "drop, equal density and viscosity": Scene(
            name="drop", sigma=1.0,
            phases=(Phase("a", 1.0, 0.1), Phase("b", 1.0, 0.1, region=drop)), **base),
    }


def _time(scene, all_stages, steps, warmup, capacity):
    st = Stepper(scene, capacity=capacity, all_stages=all_stages)
    for _ in range(warmup):
        st.step()
    st.stage_seconds = {k: 0.0 for k in st.stage_seconds}
    start = time.perf_counter()
    for _ in range(steps):
        st.step()
    total = time.perf_counter() - start
    return {"seconds_per_step": total / steps,
            "stages": {k: v / steps for k, v in st.stage_seconds.items()}}


def stage_benchmark(dx: float = 1 / 48, steps: int = 20, warmup: int = 3) -> dict:
    capacity = int(2 * (1 / dx + 1) ** 2 + 1000)
    out = {"dx": dx, "steps": steps, "cases": {}}
    for name, scene in _cases(dx).items():
        composed = _time(scene, False, steps, warmup, capacity)
        general = _time(scene, True, steps, warmup, capacity)
        out["cases"][name] = {"composed": composed, "general": general,
                              "speedup": general["seconds_per_step"]
                              / composed["seconds_per_step"]}
    return out


def format_stage_table(result: dict) -> str:
    lines = ["| scene | stages skipped | general ms/step | composed ms/step | speed-up |",
             "|---|---|---|---|---|"]
    for name, case in result["cases"].items():
        skipped = sorted(set(case["general"]["stages"]) - set(case["composed"]["stages"]))
        lines.append(f"| {name} | {', '.join(skipped) or '(terms only)'} | "
                     f"{1e3 * case['general']['seconds_per_step']:.1f} | "
                     f"{1e3 * case['composed']['seconds_per_step']:.1f} | "
                     f"{case['speedup']:.2f}x |")
    return "\n".join(lines)
