"""How the cost of a DT-TMM step grows with the number of components.

    python benchmarks/bench_scaling.py [--sizes 10 30 100 300 1000] [--steps 200]

A vertical serial chain of N rigid bodies (steel cylinders) joined by N + 1 spring-damper
hinges carries a platform; the base moves harmonically. For each N it prints the wall
time per step of the compiled kernel, the time per step and component, the condition
number of the (equilibrated) boundary system, and the static deflection of the chain
against its closed form, the weight above each hinge over the hinge's axial stiffness.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from isolator_tmm.assembly import Estimate, History, assembly_data, run_pass
from isolator_tmm.excitation import HarmonicBaseMotion
from isolator_tmm.layout import Branch, HingeSpec, Layout, RigidBodySpec, cylinder
from isolator_tmm.model import IsolatorModel
from isolator_tmm.simulation import Simulation, SimulationError, solve_static

K = np.array([1e7, 1e7, 1e6, 1e5, 1e5, 1e5])     # hinge stiffness, N/m and N m/rad
C = np.array([100.0, 100.0, 100.0, 1.0, 1.0, 1.0])


def chain_layout(n: int, segment: float = 0.01) -> Layout:
    """N cylinders of 0.01 m stacked on the base, a 1 kg plate on top."""
    frame = np.eye(3)
    hinges = [HingeSpec(f"h{k}", np.array([0.0, 0.0, k * segment]), frame, K, C)
              for k in range(n + 1)]
    bodies = [cylinder(f"b{k}", 0.02, segment, 7830.0, frame,
                       np.array([0.0, 0.0, (k + 0.5) * segment])) for k in range(n)]
    top = n * segment
    plate = RigidBodySpec("plate", 1.0, np.diag([1e-3, 1e-3, 2e-3]),
                          np.array([0.0, 0.0, top + 0.01]))
    base = RigidBodySpec("base", 1.0, np.eye(3), np.zeros(3))
    branch = Branch("branch1", np.zeros(3), np.array([0.0, 0.0, top]), tuple(hinges),
                    tuple(bodies), motor_index=0)
    return Layout(base, plate, (branch,), np.array([0.0, 0.0, -9.81]))


def static_check(layout: Layout) -> tuple[float, float]:
    """(relative error of the top deflection, condition number of the boundary system)."""
    data = assembly_data(layout)
    res = solve_static(data, np.zeros(6), np.zeros(1))
    weight_above = layout.platform.mass * 9.81 + 9.81 * np.cumsum(
        [b.mass for b in layout.branches[0].bodies][::-1])[::-1]
    loads = np.concatenate([weight_above, [layout.platform.mass * 9.81]])
    exact = -float(np.sum(loads / K[2]))
    top_z = res.platform_u[2] - layout.platform.com[2]
    est = Estimate(res.states, res.body_u[:, 3:], res.hinge_u[:, :3], res.hinge_u[:, 3:],
                   res.platform_u[3:])
    nb, nh = len(data.body_mass), len(data.hinge_frames)
    hist = History(np.zeros((nb, 6)), np.zeros((nb, 6)), np.zeros((nh, 6)), np.zeros(6),
                   np.zeros(6))
    dt = 1e-4
    cond = run_pass(data, est, hist, 4.0 / dt**2, 2.0 / dt, np.zeros(6), np.zeros(1),
                    with_condition=True).condition
    return abs(top_z - exact) / abs(exact), cond


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 30, 100, 300, 1000])
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()
    model = IsolatorModel().with_solver(dt=1e-4)
    base = HarmonicBaseMotion((0.0, 0.0, 1e-3, 0.0, 0.0, 0.0), 2 * math.pi * 10.0)
    print(f"{'N bodies':>8s} {'us/step':>10s} {'ns/step/body':>13s} {'cond(D)':>10s} "
          f"{'static err':>11s}")
    rows = []
    for n in args.sizes:
        layout = chain_layout(n)
        err, cond = static_check(layout)
        sim = Simulation(model, base, layout=layout)
        try:
            sim.run(t_end=10 * model.solver.dt)          # loads the kernel, warms caches
            start = time.perf_counter()
            sim.run(t_end=sim.time + args.steps * model.solver.dt)
        except SimulationError as exc:
            # the plain transfer of a long stiff chain loses all digits: see the README
            print(f"{n:8d} {'failed':>10s} {'':13s} {cond:10.2e} {err:11.2e}  ({exc})")
            continue
        per_step = (time.perf_counter() - start) / args.steps
        rows.append((n, per_step))
        print(f"{n:8d} {per_step * 1e6:10.1f} {per_step / n * 1e9:13.1f} {cond:10.2e} "
              f"{err:11.2e}")
    if len(rows) < 2:
        return
    ns = np.array([r[0] for r in rows], dtype=float)
    ts = np.array([r[1] for r in rows])
    slope = np.polyfit(np.log(ns), np.log(ts), 1)[0]
    print(f"cost ~ N^{slope:.2f} over N = {int(ns[0])}..{int(ns[-1])} "
          "(1 = linear in the number of components)")


if __name__ == "__main__":
    main()
