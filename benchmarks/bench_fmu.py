"""Cost of the FMU against the library run directly, on the paper's eq. 22 case.

Both runs use the same internal step (the model default, dt = 1e-4 s) and the same simulated
time; the FMU is driven by ``fmpy.simulate_fmu`` at 1 ms communication steps with the base
motion as an input table, the library by ``Simulation.run`` sampling every 1 ms. Each is
repeated and the best time kept (the least disturbed by the rest of the machine). The FMU
pays for FMI calls, the input table and the Python-C round trips of every communication
step; the target is at most 10 % over the direct run on the same solver backend.

The FMU always runs the numpy backend (a host needs only numpy and scipy). Where the
library also has its compiled numba backend, that one is timed too and shown for reference:
it is what a direct run uses by default, and what the FMU cannot offer.

Usage::

    python benchmarks/bench_fmu.py [--t-end 0.2] [--repeat 3] [--fmu Isolator3UPU.fmu]
"""

from __future__ import annotations

import argparse
import inspect
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from isolator_tmm.excitation import paper_base_motion  # noqa: E402
from isolator_tmm.fmu_build import build_fmu  # noqa: E402
from isolator_tmm.model import IsolatorModel  # noqa: E402
from isolator_tmm.simulation import Simulation  # noqa: E402

STEP = 1e-3  # communication step and output interval, s
BASE = ("base_x", "base_y", "base_z", "base_rx", "base_ry", "base_rz")


def best_of(repeat: int, run: Callable[[], object]) -> float:
    """Smallest wall-clock time of ``repeat`` calls of run, s."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def backends() -> list[str]:
    """Solver backends of this isolator_tmm, the FMU's (numpy) first."""
    if "backend" not in inspect.signature(Simulation).parameters:
        return ["numpy"]
    from isolator_tmm import simulation

    return ["numpy"] + (["numba"] if simulation.default_backend() == "numba" else [])


def direct(t_end: float, backend: str) -> Callable[[], object]:
    model = IsolatorModel().with_solver(t_end=t_end, output_interval=STEP)
    options = {"backend": backend} if "backend" in inspect.signature(Simulation).parameters \
        else {}
    return lambda: Simulation(model, paper_base_motion(), **options).run()


def through_fmu(fmu: Path, t_end: float) -> Callable[[], object]:
    import fmpy

    motion = paper_base_motion()
    times = np.arange(0.0, t_end + STEP / 2, STEP)
    table = np.zeros(len(times), dtype=[("time", float)] + [(n, float) for n in BASE])
    table["time"] = times
    poses = np.array([motion.pose(t) for t in times])
    for i, name in enumerate(BASE):
        table[name] = poses[:, i]
    return lambda: fmpy.simulate_fmu(str(fmu), stop_time=t_end, output_interval=STEP,
                                     input=table)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--t-end", type=float, default=0.2, help="simulated time, s")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each, best kept")
    parser.add_argument("--fmu", type=Path, help="an existing FMU (default: build one)")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        fmu = args.fmu if args.fmu is not None else build_fmu(Path(tmp))
        dt = IsolatorModel().solver.dt
        steps = int(round(args.t_end / dt))
        comm = int(round(args.t_end / STEP))
        print(f"paper eq. 22 case, {args.t_end:g} s simulated, dt = {dt:g} s "
              f"({steps} internal steps), {comm} communication steps of {STEP:g} s, "
              f"best of {args.repeat}")
        # alternate the runs so that a slow phase of the machine hits all of them alike
        runs = {f"library, {b} backend": direct(args.t_end, b) for b in backends()}
        runs["FMU through fmpy (numpy)"] = through_fmu(fmu, args.t_end)
        best = dict.fromkeys(runs, float("inf"))
        # warm-up: the FMU's first instantiation imports its package, numba compiles
        for b in backends():
            direct(10 * STEP, b)()
        through_fmu(fmu, 10 * STEP)()
        for _ in range(args.repeat):
            for name, run in runs.items():
                best[name] = min(best[name], best_of(1, run))
    t_direct, t_fmu = best["library, numpy backend"], best["FMU through fmpy (numpy)"]
    for name, seconds in best.items():
        print(f"{name:27s}: {seconds:8.3f} s  ({1e3 * seconds / steps:.3f} ms per step)")
    ratio = t_fmu / t_direct
    print(f"FMU overhead, same backend : {100 * (ratio - 1):+7.2f} %  (ratio {ratio:.3f}; "
          f"{1e6 * (t_fmu - t_direct) / comm:.0f} us per communication step)")
    if "library, numba backend" in best:
        print(f"FMU against numba library  : {t_fmu / best['library, numba backend']:.1f} "
              f"times the time")
    print(f"target <= +10 %            : {'met' if ratio <= 1.10 else 'NOT met'}")
    return 0 if ratio <= 1.10 else 1

if __name__ == "__main__":
    raise SystemExit(main())
