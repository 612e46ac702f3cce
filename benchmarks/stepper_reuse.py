"""What a Stepper costs when another of the same shapes was built before it in the process.

    python benchmarks/stepper_reuse.py [--threads K] [--optimize 0|1]

Four Steppers one after another in one process, with an empty kernel cache (a
temporary directory): a drop (density ratio 1000, sigma 1, particle management on),
the same drop again, the drop in a box 1.25 times wider (other cell tables, the same
capacity), and the drop a third time.  Each is built and takes 6 steps; the wall time
of that is printed, with the SNode trees the process holds, and whether the positions,
velocities and pressures after the 6 steps are bitwise those of the first.

The second takes the first's fields (:mod:`fpm_taichi.engine.field_pool`): its kernels
are compiled already, and what it compiles is the kernel that zeroed them.  The wider
box shares every field but the cell tables'.
"""

import argparse
import os
import tempfile
import time

import numpy as np


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--optimize", choices=("0", "1"), default="0",
                        help="FPM_TAICHI_OPTIMIZE for the run (default 0, as the tests)")
    args = parser.parse_args(argv)
    os.environ["FPM_TAICHI_OPTIMIZE"] = args.optimize
    from fpm_taichi.engine import runtime

    with tempfile.TemporaryDirectory() as cache:
        runtime.init("cpu", "f64", threads=args.threads, cache_dir=cache)
        from fpm_taichi.flow.projection import Stepper
        from fpm_taichi.flow.scene import Numerics, Phase, Scene
        from fpm_taichi.flow.shapes import Circle

        def drop(width):
            return Scene(name="drop", domain=(0, 0, width, 1), dx=1 / 24, t_end=1.0,
                         sigma=1.0, phases=(Phase("light", 1.0, 0.01),
                                            Phase("heavy", 1000.0, 0.1,
                                                  region=Circle(0.5 * width, 0.5, 0.25))),
                         velocity=lambda x, y: (0.1 * np.sin(np.pi * y),
                                                0.05 * np.cos(np.pi * x)),
                         numerics=Numerics(manage_every=2))

        first = None
        print("stepper            seconds  trees  bitwise as the first")
        for label, width in (("first", 1.0), ("second", 1.0), ("wider box", 1.25),
                             ("third", 1.0)):
            start = time.perf_counter()
            stepper = Stepper(drop(width))
            for _ in range(6):
                stepper.step()
            seconds = time.perf_counter() - start
            n = stepper.n
            result = [getattr(stepper.state, k).to_numpy()[:n] for k in ("x", "v", "p")]
            first = first or result
            same = "-" if width != 1.0 else \
                str(all(np.array_equal(a, b) for a, b in zip(first, result)))
            print(f"{label:16s} {seconds:9.2f} {runtime.field_trees():6d}  {same}")
            del stepper


if __name__ == "__main__":
    main()
