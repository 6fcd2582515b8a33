"""Cost of one MS-DT-TMM step on each backend, of a whole 10 s simulate process, and Exudyn.

    python benchmarks/bench_step.py [--steps 5000] [--numpy-steps 200] [--repeat 3]
                                    [--t-end 10] [--exudyn-t-end 1] [--cold]
                                    [--transfer plain|riccati|both]

Prints, for the paper's case at dt = 1e-4 s, measured in one run (the machine is shared,
so only figures of one run compare): microseconds per step of the C kernel (compiled at
install, plain transfer only), the numba kernel and the numpy reference side by side
(``--transfer``: with the plain product, the Riccati sweep, or both, each on the 3-UPU and
on the hexapod preset), the floating-point operations of one compiled step (counted by
running the numba kernel's own Python source on counting numbers, see
:func:`count_flops`; the C kernel does the same arithmetic, 8 map columns per vector
instruction) and the resulting GFLOP/s of each compiled backend, the wall time of a whole
``isolator-tmm simulate --t-end 10 --out x.csv`` process (the default backend; ``python -m
isolator_tmm`` where the console script is not installed) split into start-up and
stepping, and, where Exudyn is installed, Exudyn's wall time for ``--exudyn-t-end``
simulated seconds of the same model against the DT-TMM's on the C and numba backends (in
process, caches warm). ``--cold`` also times a first-ever start with an empty numba cache.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from isolator_tmm import kernel
from isolator_tmm.description import preset_model
from isolator_tmm.model import IsolatorModel
from isolator_tmm.simulation import Simulation, default_backend

ROOT = Path(__file__).resolve().parents[1]
KERNEL_MODULE = {"c": "ckernel", "numba": "kernel", "numpy": "assembly"}


# ------------------------------------------------------------------ flop counting
class Flop(float):
    """A float whose +, -, *, / and ** are counted in Flop.count (one each; an FMA is 2)."""

    count: Counter[str] = Counter()

    def _op(self, other: Any, fn: Callable[[float, float], float]) -> Flop:
        Flop.count["arith"] += 1
        return Flop(fn(float(self), float(other)))

    def __add__(self, o: Any) -> Flop: return self._op(o, lambda a, b: a + b)
    def __radd__(self, o: Any) -> Flop: return self._op(o, lambda a, b: b + a)
    def __sub__(self, o: Any) -> Flop: return self._op(o, lambda a, b: a - b)
    def __rsub__(self, o: Any) -> Flop: return self._op(o, lambda a, b: b - a)
    def __mul__(self, o: Any) -> Flop: return self._op(o, lambda a, b: a * b)
    def __rmul__(self, o: Any) -> Flop: return self._op(o, lambda a, b: b * a)
    def __truediv__(self, o: Any) -> Flop: return self._op(o, lambda a, b: a / b)
    def __rtruediv__(self, o: Any) -> Flop: return self._op(o, lambda a, b: b / a)
    def __pow__(self, o: Any) -> Flop: return self._op(o, lambda a, b: a ** b)
    def __neg__(self) -> Flop: return Flop(-float(self))   # a sign flip, not counted
    def __abs__(self) -> Flop: return Flop(abs(float(self)))


class CountingMath:
    """The math module of the kernel, with sqrt and the transcendental calls counted."""

    def __getattr__(self, name: str) -> Any:
        fn = getattr(math, name)
        if name in ("sqrt", "sin", "cos", "atan2", "asin", "hypot"):
            def counted(*args: float) -> Flop:
                Flop.count["sqrt" if name == "sqrt" else "transcendental"] += 1
                return Flop(fn(*map(float, args)))
            return counted
        return fn


def _flops(a: Any) -> Any:
    """Arrays of Flop in place of float arrays (integer arrays unchanged)."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64:
        out = np.empty(a.shape, dtype=object)
        out.flat[:] = [Flop(v) for v in a.flat]
        return out
    return Flop(a) if isinstance(a, float) else a


def count_flops(sim: Simulation, steps: int = 1) -> Counter[str]:
    """Operations per step of ``steps`` compiled steps from sim's state, by running the
    Python source (and, as "passes", the linearisation passes those ran).

    Every njit function of the kernel is swapped for its Python function and every float
    array for one of Flop, so the count is that of the code in kernel.py, branch for branch
    as taken at this state. sim is not changed.
    """
    dispatchers = {n: f for n, f in vars(kernel).items() if hasattr(f, "py_func")}
    model = type(sim._kernel.model)(*map(_flops, sim._kernel.model))
    ws = type(sim._kernel.ws)(*map(_flops, sim._kernel.ws))
    st = sim.state
    c = sim.coefficients
    times = sim.time + c.dt * np.arange(1, steps + 1)
    poses = np.array([sim.base.pose(t) for t in times])
    forces = np.array([sim.actuator(t) for t in times])
    saved_math = kernel.math
    try:
        for name, f in dispatchers.items():
            setattr(kernel, name, f.py_func)
        kernel.math = CountingMath()  # type: ignore[assignment]
        Flop.count = Counter()
        kernel._run_steps(model, ws, _flops(st.body), _flops(st.hinge), _flops(st.platform),
                          Flop(c.dt), Flop(c.beta), Flop(c.gamma), sim.iterations,
                          _flops(poses), _flops(forces), np.full(steps, -1, dtype=np.int64),
                          _flops(np.zeros((0, len(sim.names)))),
                          _flops(np.zeros((0,) + sim.last.states.shape)), Flop(1e9))
    finally:
        for name, f in dispatchers.items():
            setattr(kernel, name, f)
        kernel.math = saved_math
    Flop.count["passes"] = int(float(ws.history[2]) - float(sim._kernel.ws.history[2]))
    return Counter({k: v // steps if k != "passes" else v for k, v in Flop.count.items()})


# ------------------------------------------------------------------------ timing
def us_per_step(backend: str, steps: int, repeat: int, transfer: str = "plain",
                preset: str = "3upu") -> tuple[float, float]:
    """(microseconds, passes) per step: best of ``repeat`` runs of ``steps`` steps of a
    preset model at dt = 1e-4 s (default the paper's case), and the passes those ran."""
    model = preset_model(preset).with_solver(dt=1e-4)
    sim = Simulation(model, backend=backend, transfer=transfer)
    sim.run(t_end=sim.time + 10 * 1e-4)      # compile (or load) outside the timing
    best = math.inf
    passes, done = sim.passes, sim.step_count
    for _ in range(repeat):
        start = time.perf_counter()
        sim.run(t_end=sim.time + steps * 1e-4)
        best = min(best, time.perf_counter() - start)
    return best / steps * 1e6, (sim.passes - passes) / (sim.step_count - done)


def command(t_end: float, out: Path) -> list[str]:
    """The simulate command line: the console script of this Python's environment (as the
    README runs it), else one on PATH, else ``python -m isolator_tmm``."""
    beside = Path(sys.executable).with_name("isolator-tmm")
    script = str(beside) if beside.exists() else shutil.which("isolator-tmm")
    head = [script] if script else [sys.executable, "-m", "isolator_tmm"]
    return [*head, "simulate", "--t-end", f"{t_end:g}", "--out", str(out)]


def exudyn_ratio(t_end: float, repeat: int, backends: tuple[str, ...]
                 ) -> tuple[float, dict[str, float]] | None:
    """(Exudyn s, {backend: DT-TMM s}) of wall time for t_end simulated s of the paper's
    case, best of ``repeat``, or None without Exudyn. Each includes building the model and
    the static start; compiled code is loaded outside the timing."""
    try:
        from isolator_tmm.validation.exudyn_model import simulate_exudyn
    except ImportError:
        return None
    from isolator_tmm.excitation import paper_base_motion
    from isolator_tmm.layout import build_layout
    from isolator_tmm.simulation import simulate

    model = IsolatorModel().with_solver(dt=1e-4, t_end=t_end)
    for backend in backends:
        simulate(model.with_solver(t_end=1e-3), backend=backend)
    t_exu = math.inf
    t_tmm = dict.fromkeys(backends, math.inf)
    for _ in range(repeat):
        start = time.perf_counter()
        simulate_exudyn(build_layout(model), paper_base_motion(), t_end=t_end, dt=1e-4,
                        output_interval=1e-3)
        t_exu = min(t_exu, time.perf_counter() - start)
        for backend in backends:
            start = time.perf_counter()
            simulate(model, backend=backend)
            t_tmm[backend] = min(t_tmm[backend], time.perf_counter() - start)
    return t_exu, t_tmm


def wall(argv: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True, env=env, cwd=ROOT)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000,
                        help="compiled steps per timing")
    parser.add_argument("--numpy-steps", type=int, default=200, help="numpy steps per timing")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--t-end", type=float, default=10.0, help="simulated s of the process")
    parser.add_argument("--exudyn-t-end", type=float, default=1.0,
                        help="simulated s for the Exudyn comparison (0: skip)")
    parser.add_argument("--cold", action="store_true",
                        help="also time a start with an empty numba cache")
    parser.add_argument("--transfer", choices=("plain", "riccati", "both"), default="both",
                        help="boundary solve of the timed passes (default both)")
    args = parser.parse_args()

    transfers = ("plain", "riccati") if args.transfer == "both" else (args.transfer,)
    compiled = ("c", "numba") if default_backend() == "c" else ("numba",)
    print("dt = 1e-4 s, the default predictor (extrapolated); us per step, best of "
          f"{args.repeat} (all figures of this run; the C kernel has the plain transfer only)")
    print(f"{'model':8s} {'transfer':9s} {'c':>8s} {'numba':>8s} {'numpy':>9s} "
          f"{'numba/c':>8s} {'numpy/c':>8s}  passes/step")
    per_step: dict[tuple[str, str, str], float] = {}
    for preset in ("3upu", "hexapod"):
        for transfer in transfers:
            row = {b: us_per_step(b, args.steps, args.repeat, transfer, preset)
                   for b in compiled if b != "c" or transfer == "plain"}
            row["numpy"] = us_per_step("numpy", args.numpy_steps, args.repeat, transfer,
                                       preset)
            per_step.update({(preset, transfer, b): t for b, (t, _) in row.items()})
            t_c = row["c"][0] if "c" in row else math.nan
            t_nb, t_np = row["numba"][0], row["numpy"][0]
            passes = ", ".join(f"{b} {p:.3f}" for b, (_, p) in row.items())
            print(f"{preset:8s} {transfer:9s} {t_c:8.2f} {t_nb:8.2f} "
                  f"{t_np:9.1f} {t_nb / t_c:8.2f} {t_np / t_c:8.1f}  {passes}")
    for transfer in transfers:
        sim = Simulation(IsolatorModel().with_solver(dt=1e-4), backend="numba",
                         transfer=transfer)
        sim.run(t_end=0.2)          # in motion, past the start's steps of two passes
        ops = count_flops(sim, steps=10)
        flops = ops["arith"] + ops["sqrt"]
        rates = ", ".join(f"{b} {flops / (per_step[('3upu', transfer, b)] * 1e-6) / 1e9:.2f}"
                          for b in compiled if ("3upu", transfer, b) in per_step)
        print(f"3upu {transfer}: floating-point operations per compiled step: {flops} "
              f"(+ - * / and sqrt; plus {ops['transcendental']} sin/cos/atan2/asin/hypot "
              f"calls; {ops['passes']} passes in 10 steps); GFLOP/s: {rates}")
    print(f"(the process below runs the CLI's defaults: the plain transfer on backend "
          f"{default_backend()!r})")

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "x.csv"
        argv = command(args.t_end, out)
        wall(argv, env)                           # warm the cache
        warm = min(wall(argv, env) for _ in range(args.repeat))
        start_up = min(wall(command(1e-4, out), env) for _ in range(args.repeat))
        kernel_module = KERNEL_MODULE[default_backend()]
        imports = min(wall([sys.executable, "-c", "import isolator_tmm.cli, "
                            f"isolator_tmm.simulation, isolator_tmm.{kernel_module}"], env)
                      for _ in range(args.repeat))
        (Path(tmp) / "floor_mod.py").write_text(_NUMBA_FLOOR)
        floor = [sys.executable, "-c", "import floor_mod; floor_mod.f(1.0)"]
        wall(floor, {**env, "PYTHONPATH": tmp})   # compile into the cache
        numba_floor = min(wall(floor, {**env, "PYTHONPATH": tmp}) for _ in range(args.repeat))
        shown = ' '.join(Path(a).name if i == 0 else a for i, a in enumerate(argv[:-1]))
        print(f"'{shown} x.csv': {warm:.2f} s wall, warm cache "
              f"({args.t_end / 1e-4:.0f} steps; {args.t_end / warm:.1f} simulated s per s)")
        print(f"  start-up (same command, one step): {start_up:.2f} s, of which imports "
              f"{imports:.2f} s; stepping {warm - start_up:.2f} s")
        print(f"  floor of any process that calls one cached numba function (the numba "
              f"backend's start-up; the C backend does not pay it): {numba_floor:.2f} s")
        if args.cold:
            with tempfile.TemporaryDirectory() as cache:
                cold = wall(command(1e-4, out), {**env, "NUMBA_CACHE_DIR": cache})
            print(f"  start-up with an empty numba cache (compiles): {cold:.1f} s")
    if args.exudyn_t_end > 0:
        times = exudyn_ratio(args.exudyn_t_end, args.repeat, compiled)
        if times is None:
            print("exudyn not installed: no comparison")
        else:
            t_exu, t_tmm = times
            shown = ", ".join(f"{b} {t:.3f} s ({t_exu / t:.1f}x)" for b, t in t_tmm.items())
            print(f"{args.exudyn_t_end:g} simulated s: Exudyn {t_exu:.2f} s; DT-TMM in "
                  f"process: {shown}")


# a module with one cached njit function: a process importing it and calling f is what
# numba costs before any work (numba's import, its target set-up on the first call, which
# imports scipy.linalg for BLAS, and one cache load)
_NUMBA_FLOOR = """from numba import njit


@njit(cache=True)
def f(x):
    return x + 1.0
"""


if __name__ == "__main__":
    main()
