"""The compiled kernel (backend "numba") against the numpy reference (backend "numpy").

How close the two can be is set by round-off alone: `benchmarks/bench_roundoff.py` changes
the base amplitude by one unit in the last place and measures what moves (paper case,
0.05 s at dt = 1e-4 s, after 20 ms, fraction of peak-to-peak). Both paths carry each
branch as a map of deviations from the estimate, so the trapezoidal rule's undamped memory
has little to amplify; for the numpy path:

    platform x, y, z     7e-12                strokes           3e-11
    platform rx, ry      ~1e-9                branch and base forces   3e-10
    platform rz          1.6e-8 (ptp 3e-7 rad: 5e-15 rad)

The kernel differs from numpy by about as much (measured: positions <= 5e-12, strokes
<= 4.4e-11, forces <= 3.9e-10, rx 7.6e-10, ry 1.2e-9, rz 2.4e-8), so the tolerances below
are about ten times these: the compiled path gives the reference's answer to 1e-9 of every
output's range but the two angles that barely move. On one body on one hinge both agree to
1e-10 (measured <= 6e-11) and the tolerance is 1e-9. A single pass agrees to 4e-9 of each
quantity's largest value where numpy against itself moves by 2.8e-9.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from backend_cases import (
    NanAfter,
    mixed_layout,
    one_hinge,
    paper_model,
    relative_differences,
)
from conftest import next_pass_arguments

from isolator_tmm import simulation
from isolator_tmm.assembly import run_pass
from isolator_tmm.simulation import Simulation, SimulationError, solve_static

kernel = pytest.importorskip("isolator_tmm.kernel")

T_END = 0.05
# about ten times the round-off floor (module docstring), of peak-to-peak
PAPER_TOLERANCE = {
    "platform_x": 1e-10, "platform_y": 1e-10, "platform_z": 1e-10,
    "platform_rx": 1e-8, "platform_ry": 1e-8, "platform_rz": 2e-7,
    **{f"branch{i}_stroke": 1e-9 for i in (1, 2, 3)},
    **{f"branch{i}_force": 2e-9 for i in (1, 2, 3)},
    "base_force_x": 2e-9, "base_force_y": 2e-9, "base_force_z": 2e-9,
}


@pytest.fixture(scope="module")
def paper_runs() -> tuple[simulation.SimulationResult, simulation.SimulationResult]:
    return (Simulation(paper_model(), backend="numba").run(t_end=T_END),
            Simulation(paper_model(), backend="numpy").run(t_end=T_END))


def test_default_backend_is_numba_where_the_c_kernel_is_not(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # the C kernel (backend "c", test_ckernel.py) has the plain transfer only
    assert simulation.default_backend("riccati") == "numba"
    assert Simulation(paper_model(), transfer="riccati").backend == "numba"
    real = simulation._load_kernel
    monkeypatch.setattr(simulation, "_load_kernel",
                        lambda name="kernel": None if name == "ckernel" else real(name))
    assert simulation.default_backend() == "numba"
    assert Simulation(paper_model()).backend == "numba"


def test_unknown_backend_is_refused() -> None:
    with pytest.raises(ValueError, match="backend"):
        Simulation(paper_model(), backend="fortran")


@pytest.mark.parametrize("case", ["paper", "mixed"])
def test_one_pass_matches_assembly_run_pass(case: str) -> None:
    if case == "paper":
        sim = Simulation(paper_model(), backend="numpy")
    else:
        model, layout = mixed_layout()
        sim = Simulation(model, layout=layout, backend="numpy")
    for _ in range(30):
        sim.step()
    args = next_pass_arguments(sim)
    ref, got = run_pass(*args), kernel.run_pass(*args)
    np.testing.assert_array_equal(np.isnan(got.states), np.isnan(ref.states))
    for name in ("body_u", "hinge_u", "platform_u", "bottom_loads", "states"):
        a, b = getattr(got, name), getattr(ref, name)
        assert np.nanmax(np.abs(a - b)) < 2e-8 * np.nanmax(np.abs(b)), name


def test_mixed_layout_run_matches_numpy() -> None:
    model, layout = mixed_layout()
    a = Simulation(model, layout=layout, backend="numba").run(t_end=0.02)
    b = Simulation(model, layout=layout, backend="numpy").run(t_end=0.02)
    # measured at most 2.6e-9 (platform_rz); the other outputs well below 1e-9
    for name, diff in relative_differences(a, b).items():
        assert diff < (3e-8 if name == "platform_rz" else 1e-8), (name, diff)


def test_static_equilibrium_matches_numpy() -> None:
    sim = Simulation(paper_model(), backend="numba")
    ref = solve_static(sim.data, sim.base.pose(0.0), np.zeros(3))
    for name in ("body_u", "hinge_u", "platform_u", "bottom_loads"):
        a, b = getattr(sim.last, name), getattr(ref, name)
        assert np.max(np.abs(a - b)) < 1e-10 * np.max(np.abs(b)), name


def test_paper_case_matches_numpy(paper_runs) -> None:  # type: ignore[no-untyped-def]
    numba_run, numpy_run = paper_runs
    diffs = relative_differences(numba_run, numpy_run)
    assert set(diffs) == set(PAPER_TOLERANCE)
    for name, diff in diffs.items():
        assert diff < PAPER_TOLERANCE[name], (name, diff)


def test_one_hinge_matches_numpy_to_1e_9() -> None:
    diffs = relative_differences(one_hinge("numba").run(t_end=T_END),
                                 one_hinge("numpy").run(t_end=T_END))
    for name, diff in diffs.items():
        assert diff < 1e-9, (name, diff)


def test_step_and_run_take_the_same_path() -> None:
    stepped, ran = (Simulation(paper_model(), backend="numba"),
                   Simulation(paper_model(), backend="numba"))
    for _ in range(25):
        out = stepped.step()
    res = ran.run(t_end=25 * 1e-4, output_interval=1e-4)
    assert stepped.time == ran.time and stepped.step_count == ran.step_count == 25
    assert out == ran.current_outputs
    assert [res.outputs[n][-1] for n in res.names] == list(out.values())
    for name in ("body", "hinge", "platform"):
        np.testing.assert_array_equal(getattr(stepped.state, name), getattr(ran.state, name))
    np.testing.assert_array_equal(stepped.last.states, ran.last.states)


def test_run_records_the_same_samples_and_states_as_numpy() -> None:
    a = Simulation(paper_model(), backend="numba").run(t_end=3e-3, output_interval=1e-3,
                                                      record_states=True)
    b = Simulation(paper_model(), backend="numpy").run(t_end=3e-3, output_interval=1e-3,
                                                        record_states=True)
    np.testing.assert_array_equal(a.time, b.time)
    assert a.states is not None and b.states is not None
    assert a.states.shape == b.states.shape
    np.testing.assert_array_equal(np.isnan(a.states), np.isnan(b.states))
    # of each block's largest value; measured 1.4e-14, 3.8e-12, 8.5e-10, 4.9e-10
    for rows, tolerance in ((slice(0, 3), 1e-12), (slice(3, 6), 1e-10), (slice(6, 9), 1e-8),
                            (slice(9, 12), 1e-8)):
        diff = np.nanmax(np.abs(a.states[..., rows] - b.states[..., rows]))
        assert diff < tolerance * np.nanmax(np.abs(b.states[..., rows])), rows


def test_time_varying_forces_match_numpy() -> None:
    def forces(t: float) -> np.ndarray:
        return np.array([5.0 * math.sin(40.0 * t), -3.0, 2.0 * t])

    # the tolerances hold for runs of T_END: a shorter run has a smaller peak-to-peak
    a = Simulation(paper_model(), actuator=forces, backend="numba").run(t_end=T_END)
    b = Simulation(paper_model(), actuator=forces, backend="numpy").run(t_end=T_END)
    for name, diff in relative_differences(a, b).items():
        assert diff < PAPER_TOLERANCE[name], (name, diff)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_non_finite_state_stops_at_the_last_good_step(backend: str) -> None:
    sim = Simulation(paper_model(), NanAfter(1.05e-3), backend=backend)
    with pytest.raises(SimulationError, match="non-finite state at t = 0.0011"):
        sim.run(t_end=0.01)
    assert sim.step_count == 10 and abs(sim.time - 1e-3) < 1e-12
    assert np.all(np.isfinite(sim.state.body)) and np.all(np.isfinite(sim.last.states[
        ~np.isnan(sim.last.states)]))


def test_second_process_loads_the_compiled_code_from_the_cache() -> None:
    script = (
        "from isolator_tmm.model import IsolatorModel\n"
        "from isolator_tmm.simulation import Simulation\n"
        "from isolator_tmm import kernel\n"
        "Simulation(IsolatorModel(), backend='numba').run(t_end=1e-3)\n"
        "s = kernel._run_steps.stats\n"
        "print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])}
    for _ in range(2):   # the first may compile and write the cache, the second must load
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                              env=env, timeout=600, check=True)
    hits, misses = map(int, done.stdout.split())
    assert hits == 1 and misses == 0
