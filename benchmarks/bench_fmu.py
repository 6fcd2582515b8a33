"""Cost of the FMU against the library, both driven at 1 ms communication steps.

The paper's eq. 22 base motion, dt = 1e-4 s (ten internal steps per communication step),
on each solver backend side by side:

* library: ``Simulation.advance(poses, forces)`` once per communication step with the
  poses at the ends of its internal steps (one compiled call per step on numba), the
  outputs read after each (``current_outputs``), as a master of the library would;
* FMU: fmpy's FMI 2.0 wrapper (``FMU2Slave``) per communication step: ``setReal`` of the
  six base inputs, ``doStep``, ``getReal`` of every output; parameter ``backend`` "auto"
  (numba here) or "numpy". Only the stepping loop is timed, in both.

Each run is repeated, the runs alternate and the best is kept. The FMU's time is then
taken apart with timers on the slave's methods: fmpy and the FMI layer (ctypes, pythonfmu's
C++ building the argument lists and calling Python), the slave's Python (do_step less the
solver, get_real, set_real) and the solver (``Simulation.advance``/``step``). The floor
is a pythonfmu FMU with the same variables whose doStep does nothing: what fmpy and the
pythonfmu bridge cost per communication step whatever the slave does.

Usage::

    python benchmarks/bench_fmu.py [--steps 1000] [--numpy-steps 20] [--repeat 3]
                                   [--model 3upu|hexapod]
"""

from __future__ import annotations

import argparse
import gc
import shutil
import sys
import tempfile
import textwrap
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from isolator_tmm.description import preset_model  # noqa: E402
from isolator_tmm.excitation import paper_base_motion  # noqa: E402
from isolator_tmm.fmu_build import build_fmu  # noqa: E402
from isolator_tmm.simulation import Simulation, default_backend  # noqa: E402

STEP = 1e-3  # communication step, s
BASE = ("base_x", "base_y", "base_z", "base_rx", "base_ry", "base_rz")
FMU_BACKEND = {"numba": "auto", "numpy": "numpy"}


def poses_of(n_comm: int, dt: float) -> np.ndarray:
    """(n_comm, steps per communication step, 6) poses at the internal steps' ends."""
    per = int(round(STEP / dt))
    motion = paper_base_motion()
    times = np.arange(1, n_comm * per + 1) * dt
    return np.array([motion.pose(t) for t in times]).reshape(n_comm, per, 6)


# ------------------------------------------------------------------------- the library
def library(model: Any, backend: str, poses: np.ndarray) -> float:
    """Seconds of the loop: advance per communication step, outputs read after each."""
    sim = Simulation(model, paper_base_motion(), backend=backend)
    forces = np.zeros((poses.shape[1], model.branch_count))
    names = sim.names
    start = time.perf_counter()
    for chunk in poses:
        out = sim.advance(chunk, forces)
        [out[n] for n in names]  # noqa: B018  # what a master reads
        sim.state.platform[1:3].ravel().tolist()
    return time.perf_counter() - start


# ----------------------------------------------------------------------------- the FMU
class Timers:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def wrap(self, label: str, function: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.seconds[label] += time.perf_counter() - start
        return timed


def _instance(unzipdir: str) -> tuple[Any, Any]:
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    md = fmpy.read_model_description(unzipdir)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    fmu.instantiate()
    return fmu, md


def _slave_object(class_name: str) -> Any:
    gc.collect()
    found = [o for o in gc.get_objects() if type(o).__name__ == class_name]
    return found[-1]


def fmu_loop(unzipdir: str, backend: str | None, poses: np.ndarray,
             timed: bool = False) -> tuple[float, dict[str, float]]:
    """Seconds of the stepping loop through fmpy (and its parts if timed)."""
    fmu, md = _instance(unzipdir)
    refs = {v.name: v.valueReference for v in md.modelVariables}
    base_refs = [refs[n] for n in BASE]
    out_refs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    if backend is not None:
        fmu.setString([refs["backend"]], [backend])
    fmu.exitInitializationMode()
    timers = Timers()
    if timed:
        slave = _slave_object("Isolator3UPU")  # the slave class of every model's FMU
        package = sys.modules[type(slave).__module__]._TMM
        sim_class = sys.modules[f"{package.__name__}.simulation"].Simulation
        for name in ("do_step", "get_real", "set_real"):
            setattr(slave, name, timers.wrap(name, getattr(slave, name)))
        saved = {n: sim_class.__dict__[n] for n in ("advance", "step")}
        for n, f in saved.items():
            setattr(sim_class, n, timers.wrap("solver", f))
    ends = poses[:, -1, :].tolist()
    t = 0.0
    try:
        start = time.perf_counter()
        for pose in ends:
            fmu.setReal(base_refs, pose)
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
            fmu.getReal(out_refs)
            t += STEP
        total = time.perf_counter() - start
    finally:
        if timed:
            for n, f in saved.items():
                setattr(sim_class, n, f)
        fmu.terminate()
        fmu.freeInstance()
    s = timers.seconds
    parts = {"solver": s["solver"], "slave": s["do_step"] - s["solver"] + s["get_real"]
             + s["set_real"],
             "fmi": total - s["do_step"] - s["get_real"] - s["set_real"]} if timed else {}
    return total, parts


# --------------------------------------------------------------------- the empty floor
EMPTY_SLAVE = textwrap.dedent('''
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real


    class EmptyStep(Fmi2Slave):
        """The isolator FMU's inputs and outputs, a doStep that does nothing."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.values = [0.0] * (N_IN + N_OUT)
            self.outputs = [0.0] * N_OUT
            for i in range(N_IN):
                self.register_variable(Real(f"u{i}", causality=Fmi2Causality.input,
                                            getter=lambda i=i: self.values[i],
                                            setter=lambda v, i=i: self.values.__setitem__(i, v)))
            for i in range(N_OUT):
                self.register_variable(Real(f"y{i}", causality=Fmi2Causality.output,
                                            getter=lambda i=i: self.values[N_IN + i]))

        def set_real(self, vrs, values):
            store = self.values
            for vr, v in zip(vrs, values):
                store[vr] = v

        def get_real(self, vrs):
            return self.outputs

        def do_step(self, current_time, step_size):
            return True
''')


def empty_floor(n_in: int, n_out: int, n_comm: int, tmp: Path) -> dict[str, float]:
    """Seconds per communication step of the empty FMU: setReal + doStep + getReal, and
    doStep alone."""
    from pythonfmu import FmuBuilder

    script = tmp / "emptystep.py"
    script.write_text(f"N_IN, N_OUT = {n_in}, {n_out}\n" + EMPTY_SLAVE)
    fmu_file = FmuBuilder.build_FMU(script, dest=tmp / "empty")
    import fmpy

    unzipdir = fmpy.extract(str(fmu_file))
    fmu, md = _instance(unzipdir)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    ins, outs = list(range(n_in)), list(range(n_in, n_in + n_out))
    values = [0.0] * n_in
    best = {"step": np.inf, "doStep": np.inf}
    for _ in range(3):
        t = 0.0
        start = time.perf_counter()
        for _ in range(n_comm):
            fmu.setReal(ins[:6], values[:6])
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
            fmu.getReal(outs)
            t += STEP
        best["step"] = min(best["step"], (time.perf_counter() - start) / n_comm)
        start = time.perf_counter()
        for _ in range(n_comm):
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
            t += STEP
        best["doStep"] = min(best["doStep"], (time.perf_counter() - start) / n_comm)
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(unzipdir, ignore_errors=True)
    return best


# ------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1000,
                        help="communication steps on numba (default 1000 = 1 s)")
    parser.add_argument("--numpy-steps", type=int, default=20,
                        help="communication steps on numpy (about 50 ms each)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each, best kept")
    parser.add_argument("--model", choices=("3upu", "hexapod"), default="3upu")
    args = parser.parse_args(argv)

    import fmpy

    model = preset_model(args.model)
    dt = model.solver.dt
    backends = ["numba", "numpy"] if default_backend() == "numba" else ["numpy"]
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        fmu_file = build_fmu(tmp, model=model)
        unzipdir = fmpy.extract(str(fmu_file), unzipdir=str(tmp / "unzipped"))
        print(f"{fmu_file.name}: paper eq. 22 motion, communication step {STEP * 1e3:g} ms, "
              f"dt = {dt:g} s ({int(round(STEP / dt))} internal steps each), best of "
              f"{args.repeat}")
        rows = []
        for backend in backends:
            n = args.steps if backend == "numba" else args.numpy_steps
            poses = poses_of(n, dt)
            # warm-up: numba loads (or compiles) both kernels, the FMU imports its package
            library(model, backend, poses[:2])
            fmu_loop(unzipdir, FMU_BACKEND[backend], poses[:2])
            lib = fmu = np.inf
            for _ in range(args.repeat):
                lib = min(lib, library(model, backend, poses))
                fmu = min(fmu, fmu_loop(unzipdir, FMU_BACKEND[backend], poses)[0])
            parts = min((fmu_loop(unzipdir, FMU_BACKEND[backend], poses, timed=True)
                         for _ in range(args.repeat)), key=lambda r: r[0])[1]
            rows.append((backend, n, lib / n, fmu / n, parts))
        floor = empty_floor(6 + model.branch_count, len(
            [v for v in fmpy.read_model_description(unzipdir).modelVariables
             if v.causality == "output"]), 2000, tmp)
    us = 1e6
    print(f"{'backend':8s} {'steps':>6s} {'library':>10s} {'FMU':>10s} {'ratio':>7s}"
          f"   per communication step (us): fmpy+FMI, slave Python, solver")
    for backend, n, lib, fmu, parts in rows:
        print(f"{backend:8s} {n:6d} {lib * us:8.1f}us {fmu * us:8.1f}us {fmu / lib:7.3f}"
              f"   {parts['fmi'] / n * us:8.1f} {parts['slave'] / n * us:8.1f} "
              f"{parts['solver'] / n * us:10.1f}")
    print(f"empty doStep FMU (same variables): setReal(6) + doStep + getReal(all) "
          f"{floor['step'] * us:.1f} us, doStep alone {floor['doStep'] * us:.1f} us")
    for backend, _, lib, fmu, _ in rows:
        print(f"{backend}: FMU overhead {100 * (fmu / lib - 1):+.1f} %, floor "
              f"{100 * floor['step'] / lib:.1f} % of the library's step; target <= 10 %: "
              f"{'met' if fmu / lib <= 1.10 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
