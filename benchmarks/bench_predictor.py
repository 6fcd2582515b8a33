"""What the extrapolated predictor's single passes cost in accuracy, over a parameter sweep.

    python benchmarks/bench_predictor.py [--cases 1000] [--t-end 1]

The batch benchmark's random cases (bench_batch.sample_cases: motor stiffness and damping,
hinge bending, excitation amplitude and frequency) run three times: with the default
(``solver.extrapolate = true``), with two passes about Newmark's predictor (the default
before) and with eight of those (the converged implicit step). For each case it takes the
largest difference of any output from the converged run after 20 ms, as a fraction of
that output's peak-to-peak, platform_rz apart (its range is a fraction of a microradian on
most cases, so it measures round-off), and prints the distribution over the cases of both
solvers' distances, their wall times, and the cases where the default is farthest.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from bench_batch import sample_cases

from isolator_tmm.batch import run_batch
from isolator_tmm.model import IsolatorModel

SETTLE_S = 0.02
SOLVERS = {"default": {}, "newmark 2": {"extrapolate": False},
           "converged": {"extrapolate": False, "iterations": 8}}


def distances(outputs: np.ndarray, reference: np.ndarray, names: list[str],
              keep: np.ndarray) -> float:
    """Largest |outputs - reference| after SETTLE_S as a fraction of the reference's
    peak-to-peak, over the outputs but platform_rz."""
    ptp = np.ptp(reference[keep], axis=0)
    rel = np.abs(outputs[keep] - reference[keep]) / np.where(ptp > 0, ptp, 1.0)
    columns = [i for i, n in enumerate(names) if n != "platform_rz"]
    return float(rel[:, columns].max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--t-end", type=float, default=1.0)
    args = parser.parse_args()
    model = IsolatorModel().with_solver(t_end=args.t_end)
    cases = sample_cases(args.cases)
    results, walls = {}, {}
    for label, solver in SOLVERS.items():
        start = time.perf_counter()
        results[label] = run_batch(cases, model.with_solver(**solver), progress=False)
        walls[label] = time.perf_counter() - start
    ref = results["converged"]
    keep = ref.time >= SETTLE_S
    names = list(ref.names)
    ok = [i for i in range(len(cases))
          if all(r.errors[i] is None for r in results.values())]
    print(f"{len(cases)} cases x {args.t_end:g} s (dt = {model.solver.dt:g} s); "
          f"{len(cases) - len(ok)} failed on some solver and are left out; largest "
          "difference from the converged step (8 passes) after 20 ms, fraction of "
          "peak-to-peak, platform_rz apart")
    print(f"{'solver':10s} {'median':>9s} {'p90':>9s} {'p99':>9s} {'max':>9s}"
          f" {'> 1e-8':>7s} {'> 1e-6':>7s}  wall s")
    dist = {}
    for label in ("default", "newmark 2"):
        d = np.array([distances(results[label].outputs[i], ref.outputs[i], names, keep)
                      for i in ok])
        dist[label] = d
        print(f"{label:10s} {np.median(d):9.1e} {np.percentile(d, 90):9.1e} "
              f"{np.percentile(d, 99):9.1e} {d.max():9.1e} {int(np.sum(d > 1e-8)):7d} "
              f"{int(np.sum(d > 1e-6)):7d}  {walls[label]:6.1f}")
    print(f"(converged: {walls['converged']:.1f} s)")
    worse = dist["default"] / np.maximum(dist["newmark 2"], 1e-16)
    print(f"default farther than newmark 2 by more than 10x on {int(np.sum(worse > 10))} "
          f"cases, closer by more than 10x on {int(np.sum(worse < 0.1))}; the five "
          "where the default is farthest:")
    for k in np.argsort(-dist["default"])[:5]:
        i = ok[k]
        print(f"  case {i:4d}: default {dist['default'][k]:.1e}, newmark 2 "
              f"{dist['newmark 2'][k]:.1e}  {cases[i]}")


if __name__ == "__main__":
    main()
