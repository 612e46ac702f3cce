"""Solve a Poisson problem on a jittered point cloud and show solution, error, order.

    python demos/poisson_demo.py [--points 64] [--arch cpu] [--out out/poisson]

Solves lap u = f on the unit square with Neumann walls at the top and bottom and
Dirichlet walls left and right (the ``mixed`` manufactured problem of
``fpm-taichi verify poisson``), at three resolutions up to ``--points`` per side, and
writes ``OUT/poisson.png``: the solution on the finest cloud, its pointwise error, and
the error against spacing with the fitted order.  Takes well under a minute on a laptop.
"""

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import fpm_taichi  # noqa: E402
from fpm_taichi.engine.clouds import jittered_box  # noqa: E402
from fpm_taichi.studies.verify import PROBLEMS, UNIT_SQUARE, ManufacturedSolver, \
    run_poisson_verification  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=64,
                        help="points per side on the finest cloud (default 64)")
    parser.add_argument("--arch", default="cpu", choices=fpm_taichi.engine.runtime.ARCHES)
    parser.add_argument("--out", type=Path, default=Path("out/poisson"))
    args = parser.parse_args(argv)
    if args.points < 16 or args.points % 4:
        parser.error("--points must be a multiple of 4 and at least 16")
    fpm_taichi.init(arch=args.arch)

    base = args.points // 4
    result = run_poisson_verification(levels=3, base=base, problems=["mixed"],
                                      progress=lambda line: print(line, flush=True))
    rows = result["problems"]["mixed"]

    # the finest cloud again (same seed, same points), to draw the solution
    cloud = jittered_box(UNIT_SQUARE, args.points)
    runner = ManufacturedSolver(cloud.n, 3.0 * cloud.dx)
    psi, u, info, _ = runner.solve(PROBLEMS["mixed"], cloud, h_factor=3.0)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    for ax, values, title, cmap in ((axes[0], psi, "FPM solution", "viridis"),
                                    (axes[1], psi - u, "error (FPM - exact)", "coolwarm")):
        art = ax.scatter(cloud.x[:, 0], cloud.x[:, 1], c=values, s=4, cmap=cmap)
        ax.set_aspect("equal")
        ax.set_title(title)
        fig.colorbar(art, ax=ax)
    dx = np.array(rows["dx"])
    ax = axes[2]
    ax.loglog(dx, rows["l2_error"], "o-", label=f"L2 error (order {rows['order_l2']:.2f})")
    ax.loglog(dx, rows["max_error"], "s-", label=f"max error (order {rows['order_max']:.2f})")
    ax.loglog(dx, rows["l2_error"][0] * (dx / dx[0]) ** 2, "k--", label="slope 2")
    ax.set_xlabel("particle spacing dx")
    ax.legend()
    ax.set_title("convergence")
    fig.suptitle(f"lap u = f, Neumann top/bottom, Dirichlet left/right; "
                 f"{cloud.n} particles, {info.iterations} BiCGSTAB iterations")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "poisson.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    print(f"fitted L2 order {rows['order_l2']:.2f}; wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
