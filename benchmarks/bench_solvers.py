"""Wall time of the paper's case on three solvers, side by side in one run.

    python benchmarks/bench_solvers.py [--t-end 1.0] [--dt 1e-4] [--repeat 1]

Runs the DT-TMM of this project, the scipy Newton-Euler reference (Radau) and Exudyn on
the default model with the paper's eq. (22) base motion, and prints each solver's wall
time and its ratio to the DT-TMM, plus the largest output difference between them.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from isolator_tmm.excitation import paper_base_motion
from isolator_tmm.layout import build_layout
from isolator_tmm.model import IsolatorModel
from isolator_tmm.simulation import simulate


def best_time(fn, repeat: int):  # type: ignore[no-untyped-def]
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-end", type=float, default=1.0)
    parser.add_argument("--dt", type=float, default=1e-4)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    model = IsolatorModel().with_solver(dt=args.dt, t_end=args.t_end)
    layout = build_layout(model)
    base = paper_base_motion()
    rows = []
    t_tmm, tmm = best_time(lambda: simulate(model), args.repeat)
    rows.append(("DT-TMM (this project)", t_tmm))
    outputs = {"DT-TMM": tmm.outputs}
    try:
        from isolator_tmm.validation.exudyn_model import simulate_exudyn

        t_exu, exu = best_time(lambda: simulate_exudyn(
            layout, base, t_end=args.t_end, dt=args.dt, output_interval=1e-3), args.repeat)
        rows.append(("Exudyn (generalized-alpha, rho=1)", t_exu))
        outputs["Exudyn"] = exu
    except ImportError:
        print("exudyn not installed: skipped")
    from isolator_tmm.validation.newton_euler import simulate_newton_euler

    t_ne, ne = best_time(lambda: simulate_newton_euler(layout, base, tmm.time), args.repeat)
    rows.append(("scipy Newton-Euler (Radau)", t_ne))
    outputs["Newton-Euler"] = ne
    print(f"paper case, t = 0..{args.t_end:g} s, dt = {args.dt:g} s "
          f"({int(round(args.t_end / args.dt))} steps)")
    print(f"{'solver':36s} {'wall s':>9s} {'s per sim s':>12s} {'x DT-TMM':>9s}")
    for name, wall in rows:
        print(f"{name:36s} {wall:9.3f} {wall / args.t_end:12.3f} {wall / t_tmm:9.2f}")
    mask = tmm.time >= 0.02 - 1e-12
    groups = {"positions, strokes, forces": [n for n in tmm.names
                                             if not n.startswith("platform_r")],
              "tilts": ["platform_rx", "platform_ry"]}
    for other in ("Exudyn", "Newton-Euler"):
        if other not in outputs:
            continue
        for label, names in groups.items():
            worst = max(
                (float(np.max(np.abs(tmm.outputs[n][mask] - outputs[other][n][mask]))
                       / np.ptp(outputs[other][n][mask])), n) for n in names)
            print(f"largest DT-TMM - {other} difference, {label}: {worst[0]:.2e} of "
                  f"peak-to-peak ({worst[1]}, t >= 20 ms)")


if __name__ == "__main__":
    main()
