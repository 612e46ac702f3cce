"""PySPH's equilibrium rod and fpm-taichi's static drop: one physical problem, one run.

    python benchmarks/pysph_rod.py [--schemes morris]
        [--dx 0.015625,0.02,0.025,0.03125,0.04] [--json FILE] [--table FILE]

The problem is PySPH's ``examples/surface_tension/equilibrium_rod.py``: a rod of radius
R = 0.25 at rest in the unit box, sigma = 1, rho = 1 inside and out, nu = 0.05, run to
t = 2.  At rest the pressure jump is Laplace's, p_in - p_out = sigma / R = 4, and any
velocity is spurious; Ca = mu max|u| / sigma measures it (mu = rho nu).

PySPH (not a dependency of the package) is installed by this script into its own
virtual environment (``--venv``; created on the first run by ``pip install
pysph==VERSION``, a few minutes of compiling).  Its example runs unchanged, dx = 0.02
(its nx = 50), fixed dt, OpenMP on every core, with its default scheme and any other
of ``--schemes``.  A run to t = 0.01 comes first and builds the generated code, so the
timed run finds it compiled, as a user's second run would.

fpm-taichi runs ``fpm-taichi run laplace --radius 0.25 --sigma 1 --density-ratio 1
--viscosity 0.05 --t-end 2 --dx D`` for each D of ``--dx``, each after a two-step run
at the same D has filled Taichi's offline cache (the same field shapes, so the timed run
loads its kernels instead of compiling them).  Its box is the same unit square with
no-slip walls where PySPH's is periodic; a rod at rest does not feel the difference in
its exact answer.

Both are timed the same way: the wall time of the whole process (start-up, set-up, run,
writing its last output), one process at a time.  The jump of each is its own measure:

* PySPH: its example's post-processing, the mean pressure of the particles with N < 1
  (away from the interface, in its colour-gradient sense) with r < R minus that of the
  others with N < 1; the table also gives it with our band rule (|r - R| > 2h, its h);
* fpm-taichi: the mean pressure with r < R - 2h minus that with r > R + 2h.

Last, for each PySPH scheme with error e, the table names our fastest run with
|error| <= e and with |error| <= e / 4, and the time ratio: speed at equal accuracy
measured, not guessed.  docs/benchmarks.md has the table this printed.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RADIUS, SIGMA, NU, T_END, PYSPH_DX = 0.25, 1.0, 0.05, 2.0, 0.02
EXACT_JUMP = SIGMA / RADIUS
EXAMPLE = "pysph.examples.surface_tension.equilibrium_rod"

# runs inside PySPH's environment: reads its last output file, prints one JSON line
PYSPH_READER = r"""
import json, sys
import numpy as np
from pysph.solver.utils import get_files, load
files = get_files(sys.argv[1])
data = load(files[-1])
pa = data["arrays"]["fluid"]
r = np.hypot(pa.x, pa.y)
R, h = float(sys.argv[2]), float(pa.h[0])
calm = pa.N < 1
own = pa.p[calm & (r < R)].mean() - pa.p[calm & (r >= R)].mean()
band = pa.p[r < R - 2 * h].mean() - pa.p[r > R + 2 * h].mean()
print(json.dumps({"t": float(data["solver_data"]["t"]),
                  "steps": int(data["solver_data"]["count"]),
                  "particles": int(len(pa.x)), "h": h,
                  "jump": float(own), "jump_band_rule": float(band),
                  "max_speed": float(np.hypot(pa.u, pa.v).max())}))
"""


def _timed_run(cmd, env=None):
    """(seconds, completed process) of one subprocess; raises with its output on failure."""
    start = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed ({done.returncode}):\n"
                           f"{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    return seconds, done


def ensure_pysph(venv: Path, version: str) -> Path:
    """The venv's python, with PySPH ``version`` installed (installing it if missing)."""
    python = venv / "bin" / "python"
    check = [str(python), "-c", "import pysph; print(pysph.__version__)"]
    if python.exists():
        found = subprocess.run(check, capture_output=True, text=True)
        if found.returncode == 0 and found.stdout.strip() == version:
            return python
    print(f"installing PySPH {version} into {venv} (compiles; minutes)", flush=True)
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--upgrade", "pip",
                    "setuptools", "wheel"], check=True)
    subprocess.run([str(python), "-m", "pip", "install", "-q", f"pysph=={version}"],
                   check=True)
    return python


def run_pysph(python: Path, scheme: str, work: Path, threads: int) -> dict:
    """PySPH's example with ``scheme`` to T_END: wall time and its jump, speed, steps."""
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    base = [str(python), "-m", EXAMPLE, "--openmp", "--scheme", scheme]
    _timed_run(base + ["--tf", "0.01", "-d", str(work / f"{scheme}_build")], env)
    out = work / scheme
    # one output file at the end (and the initial one): writing is not what we time
    seconds, _ = _timed_run(base + ["--tf", str(T_END), "--pfreq", "1000000",
                                    "-d", str(out)], env)
    _, read = _timed_run([str(python), "-c", PYSPH_READER, str(out), str(RADIUS)])
    row = json.loads(read.stdout.strip().splitlines()[-1])
    if abs(row["t"] - T_END) > 1e-6 * T_END:
        raise RuntimeError(f"PySPH {scheme} stopped at t = {row['t']}, not {T_END}")
    return {"code": "PySPH", "setting": f"{scheme}, dx {PYSPH_DX:g}", "seconds": seconds,
            **row, "relative_error": row["jump"] / EXACT_JUMP - 1,
            "relative_error_band_rule": row["jump_band_rule"] / EXACT_JUMP - 1,
            "capillary_number": NU * row["max_speed"] / SIGMA}


def run_fpm(dx: float, work: Path, threads: int) -> dict:
    """``fpm-taichi run laplace`` on the rod at ``dx``: wall time and its summary."""
    out = work / f"fpm_dx{dx:g}"
    base = [sys.executable, "-m", "fpm_taichi.cli.main", "run", "laplace",
            "--radius", str(RADIUS), "--sigma", str(SIGMA), "--density-ratio", "1",
            "--viscosity", str(NU), "--t-end", str(T_END), "--dx", str(dx),
            "--out", str(out), "--overwrite", "--quiet", "--png", "none",
            "--frame-every", "1000000", "--threads", str(threads)]
    _timed_run(base + ["--steps", "2"])  # fills the offline cache for these shapes
    seconds, _ = _timed_run(base)
    summary = json.loads((out / "summary.json").read_text())
    return {"code": "fpm-taichi", "setting": f"dx {dx:g} (R/{RADIUS / dx:g})",
            "seconds": seconds, "t": summary["t"], "steps": summary["steps"],
            "particles": summary["particles"], "jump": summary["jump"],
            "relative_error": summary["relative_error"],
            "max_speed": summary["max_speed"],
            "capillary_number": summary["capillary_number"]}


def matches(result: dict) -> list:
    """For each PySPH row: our fastest run within its |error|, and within a quarter."""
    ours = sorted((r for r in result["rows"] if r["code"] == "fpm-taichi"),
                  key=lambda r: r["seconds"])
    found = []
    for peer in (r for r in result["rows"] if r["code"] == "PySPH"):
        target = abs(peer["relative_error"])
        goals = (("equal error", target), ("a quarter of its error", target / 4))
        for label, bound in goals:
            best = next((r for r in ours if abs(r["relative_error"]) <= bound), None)
            found.append({"pysph": peer["setting"], "goal": label, "bound": bound,
                          "ours": best["setting"] if best else None,
                          "speedup": peer["seconds"] / best["seconds"] if best else None})
    return found


def format_table(result: dict) -> str:
    lines = ["| code | setting | particles | steps | wall s | jump error | Ca |",
             "|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        error = f"{100 * r['relative_error']:+.2f} %"
        if "relative_error_band_rule" in r:
            error += f" ({100 * r['relative_error_band_rule']:+.2f} % band rule)"
        lines.append(f"| {r['code']} | {r['setting']} | {r['particles']} | {r['steps']} | "
                     f"{r['seconds']:.1f} | {error} | {r['capillary_number']:.1e} |")
    lines += ["", "| PySPH run | goal | our fastest run within it | PySPH time / ours |",
              "|---|---|---|---|"]
    for m in result["matches"]:
        ours = m["ours"] or f"none of these (|error| <= {100 * m['bound']:.2f} %)"
        ratio = f"{m['speedup']:.1f}x" if m["speedup"] else "-"
        lines.append(f"| {m['pysph']} | {m['goal']} | {ours} | {ratio} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--schemes", default="morris",
                        help="PySPH schemes, comma-separated (default morris, the "
                             "example's default; adami, tvf, shadloo, adami_stress too)")
    parser.add_argument("--dx", default="0.015625,0.02,0.025,0.03125,0.04",
                        help="fpm-taichi spacings, comma-separated (R / dx above 6: "
                             "the jump measure needs particles beyond 2h of the interface)")
    parser.add_argument("--pysph-version", default="1.0b2")
    parser.add_argument("--venv", type=Path,
                        default=Path.home() / ".cache" / "fpm-taichi" / "pysph-venv",
                        help="PySPH's virtual environment (made if missing)")
    parser.add_argument("--threads", type=int, default=os.cpu_count(),
                        help="threads of both codes (default: all cores)")
    parser.add_argument("--json", type=Path, help="write the rows and matches here")
    parser.add_argument("--table", type=Path, help="write the Markdown tables here")
    args = parser.parse_args(argv)
    schemes = [s for s in args.schemes.split(",") if s]
    spacings = [float(d) for d in args.dx.split(",") if d]
    if not schemes or any(d <= 0 for d in spacings):
        parser.error("--schemes needs a scheme and --dx positive spacings")

    from fpm_taichi.bench.kernel_bench import machine_info

    python = ensure_pysph(args.venv, args.pysph_version)
    result = {"machine": machine_info(), "pysph_version": args.pysph_version,
              "threads": args.threads, "rows": []}
    with tempfile.TemporaryDirectory(prefix="pysph_rod_") as tmp:
        work = Path(tmp)
        for scheme in schemes:
            print(f"PySPH {scheme} ...", flush=True)
            result["rows"].append(run_pysph(python, scheme, work, args.threads))
            print(f"  {result['rows'][-1]['seconds']:.1f} s", flush=True)
        for dx in spacings:
            print(f"fpm-taichi dx {dx:g} ...", flush=True)
            result["rows"].append(run_fpm(dx, work, args.threads))
            print(f"  {result['rows'][-1]['seconds']:.1f} s", flush=True)
    result["matches"] = matches(result)
    m = result["machine"]
    text = (f"{m['cpu_model']}, {m['usable_cores']} cores, {args.threads} threads each; "
            f"PySPH {args.pysph_version}, Taichi {m['taichi']}\n\n" + format_table(result))
    print(text)
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    if args.table:
        args.table.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
