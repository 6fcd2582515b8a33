"""Time variants of the C kernel side by side, alternating, in one process.

    python benchmarks/ab_ckernel.py A.so B.so ...

Each argument is a shared library built from a variant of isolator_tmm/ckernel.c, e.g.
``gcc -O3 -march=native -ffp-contract=fast -std=c11 -fPIC -shared $(python3-config
--includes) -I isolator_tmm isolator_tmm/ckernel.c -o A.so -lm``. Prints the best of 5
runs of 2000 steps (paper's case) per variant, for the 3-UPU and the hexapod: on a shared
machine only ratios within one run mean anything.
"""
import sys
import time

from isolator_tmm import ckernel
from isolator_tmm.description import preset_model
from isolator_tmm.simulation import Simulation

libs = {p: ckernel.load_library(p) for p in sys.argv[1:]}
for name in ("3upu", "hexapod"):
    m = preset_model(name)
    best = {p: 1e9 for p in libs}
    for rep in range(5):
        for p, lib in libs.items():
            ckernel._LIB = lib
            sim = Simulation(m, backend="c")
            t0 = time.perf_counter(); sim.run(t_end=0.2); best[p] = min(best[p], time.perf_counter() - t0)
    print(name, "  ".join(f"{p.split('/')[-1]}: {best[p]/2000*1e6:.2f} us" for p in libs))
