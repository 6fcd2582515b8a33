"""Time variants of the C kernel side by side, alternating, in one process.

    python benchmarks/ab_ckernel.py A.so B.so ...

Each argument is a shared library built from a variant of isolator_tmm/ckernel.c with
setup.py's flags, e.g. ``gcc -O3 -march=native -ffp-contract=fast -fno-math-errno
-std=c11 -fPIC -shared $(python3-config --includes) -I isolator_tmm
isolator_tmm/ckernel.c -o A.so -lm``. Prints the best of 5
runs of 2000 steps (paper's case) per variant, for the 3-UPU and the hexapod: on a shared
machine only ratios within one run mean anything.
"""

from __future__ import annotations

import sys
import time

from isolator_tmm import ckernel
from isolator_tmm.description import preset_model
from isolator_tmm.simulation import Simulation

STEPS = 2000


def main(paths: list[str]) -> None:
    libs = {p: ckernel.load_library(p) for p in paths}
    for name in ("3upu", "hexapod"):
        model = preset_model(name)
        best = dict.fromkeys(libs, float("inf"))
        for round_ in range(6):   # round 0 warms caches and the CPU clock up: not counted
            for path, lib in libs.items():
                ckernel._LIB = lib
                sim = Simulation(model, backend="c")
                t0 = time.perf_counter()
                sim.run(t_end=STEPS * model.solver.dt)
                if round_:
                    best[path] = min(best[path], time.perf_counter() - t0)
        print(name, "  ".join(f"{p.split('/')[-1]}: {best[p] / STEPS * 1e6:.2f} us/step"
                              for p in libs))


if __name__ == "__main__":
    main(sys.argv[1:])
