"""Time the same steps with two versions of the package, one after the other, in one run.

    python benchmarks/step_before_after.py --before REV [--sizes 12,24,48] [--steps 10]
        [--rounds K]

``REV`` is any git revision of this repository; it is exported with ``git archive``
into a temporary folder, and the working tree (or ``--after DIR``) is the "after"
(revisions before v0.10, whose modules were not yet in subpackages, work too).  Each
version steps the static drop of ``fpm-taichi bench step --scene laplace`` (radius
0.25, sigma 1, density ratio 10, mu 0.1; size = particles per radius) in a child
process of its own, with its own Taichi kernel cache, using only the API both share
(``laplace_scene``, ``Stepper``, ``step``); the table gives ms/step for both and their
ratio.  With ``--rounds K`` each size is measured K times, the two versions taking
turns to go first (before, after; after, before; ...), and the table gives the medians
of the times and of the K ratios, and the range of the ratios: on a machine whose speed
drifts within minutes, one pair of runs can be off by more than the change it
measures.  Not part of the package: the step benchmark itself is ``fpm-taichi bench
step``.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = """
import inspect, json, os, sys, time
import fpm_taichi as ft
ft.init("cpu", "f64")
# the layout by the tree's folders, not by a failed import: an editable install of the
# other version would answer for a module this tree lacks
if os.path.isdir(os.path.join(os.path.dirname(ft.__file__), "flow")):
    from fpm_taichi.flow.projection import Stepper
    from fpm_taichi.studies.scenes.laplace import laplace_scene
else:  # the flat layout before v0.10 (issue 10's baseline, 8ce3a21)
    from fpm_taichi.projection import Stepper
    from fpm_taichi.scenes.laplace import laplace_scene
size, steps, warmup = (int(a) for a in sys.argv[1:4])
st = Stepper(laplace_scene(radius=0.25, sigma=1.0, density_ratio=10.0, viscosity=0.1,
                           dx=0.25 / size))
for _ in range(warmup):
    st.step()
iterations = []
start = time.perf_counter()
for _ in range(steps):
    iterations.append(st.step().solves["pressure"].iterations)
seconds = time.perf_counter() - start
print(json.dumps({"package": inspect.getfile(Stepper), "particles": st.n,
                  "ms_per_step": 1e3 * seconds / steps,
                  "pressure_iterations": sum(iterations) / steps}))
"""


def measure(tree: Path, cache: Path, size: int, steps: int, warmup: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), FPM_TAICHI_CACHE=str(cache))
    # run in the tree: "python -c" puts the working directory first on sys.path
    out = subprocess.run([sys.executable, "-c", CHILD, str(size), str(steps), str(warmup)],
                         env=env, capture_output=True, text=True, check=True, cwd=tree)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--before", required=True, help="git revision to compare with")
    parser.add_argument("--after", type=Path, default=ROOT,
                        help="folder holding the fpm_taichi package to compare (default: "
                             "this working tree)")
    parser.add_argument("--sizes", default="12,24,48")
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=1,
                        help="measurements per size and version, alternating (default 1)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error(f"--rounds must be at least 1; got {args.rounds}")
    sizes = [int(s) for s in args.sizes.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        before = Path(tmp) / "before"
        before.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.before,
                                  "fpm_taichi"], capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(before)], input=archive, check=True)
        trees = (("before", before), ("after", args.after))
        for size in sizes:
            runs = {"before": [], "after": []}
            for k in range(args.rounds):
                for name, tree in trees if k % 2 == 0 else trees[::-1]:
                    start = time.perf_counter()
                    run = measure(tree, Path(tmp) / f"cache_{name}", size, args.steps,
                                  args.warmup)
                    runs[name].append(run)
                    print(f"size {size} {name} ({run['package']}): "
                          f"{run['ms_per_step']:.1f} ms/step "
                          f"({time.perf_counter() - start:.0f} s with compilation)",
                          file=sys.stderr)
            rows.append(_row(size, runs))
    ratios = " (median; range)" if args.rounds > 1 else ""
    print(f"| size | particles | before ms/step ({args.before}) | after ms/step | "
          f"speed-up{ratios} | pressure iterations before / after |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        b, a = r["before"], r["after"]
        spread = (f" ({min(r['speedups']):.2f}x to {max(r['speedups']):.2f}x)"
                  if args.rounds > 1 else "")
        print(f"| {r['size']} | {a['particles']:,} | {b['ms_per_step']:.1f} | "
              f"{a['ms_per_step']:.1f} | {r['speedup']:.2f}x{spread} | "
              f"{b['pressure_iterations']:.0f} / {a['pressure_iterations']:.0f} |")
    if args.json:
        args.json.write_text(json.dumps({"before": args.before, "rows": rows}, indent=2))


def _row(size: int, runs: dict) -> dict:
    """A table row from the rounds of one size: each version's median ms/step (and its
    first run's other numbers), the ratios of the rounds and their median."""
    row = {"size": size, "speedups": [b["ms_per_step"] / a["ms_per_step"]
                                      for b, a in zip(runs["before"], runs["after"])]}
    for name, results in runs.items():
        row[name] = dict(results[0], ms_per_step=statistics.median(
            r["ms_per_step"] for r in results), rounds=[r["ms_per_step"] for r in results])
    row["speedup"] = statistics.median(row["speedups"])
    return row


if __name__ == "__main__":
    main()
