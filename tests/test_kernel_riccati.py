"""The compiled Riccati pass (kernel, transfer "riccati") against the numpy Riccati pass.

Both solve the same linearised equations by the same sweep (isolator_tmm.riccati), so they
differ by rounding only, and the Riccati form does not amplify it: on the 3-UPU paper case
(0.05 s, dt = 1e-4 s) they agree to <= 2.1e-10 of peak-to-peak in the branch and base
forces and <= 1e-11 in the platform positions (measured). The exceptions are outputs whose
peak-to-peak is tiny against the absolute numbers they are differences of: branch 1's
stroke moves 0.24 um, and rounding of the 0.1 m positions it comes from is ~1e-15 m, i.e.
1.4e-8 of its peak-to-peak (the numpy Riccati path moves by 2.9e-8 of it under a 1-ulp
change of the base amplitude); the platform angles ry, rz move 35 and 13 urad (measured
4e-10 and 7.5e-10). The tolerances below are those figures rounded up, well under the
plain paths' differences (tests/test_kernel.py).

The 1-ulp test is a numerical one, free of physics: changing the base amplitude by one unit
in the last place must change a well-posed solve's answer by round-off only. Measured on
the paper case after 20 ms (max over outputs / peak-to-peak, benchmarks/bench_roundoff.py):

    solver            forces    positions   worst (platform_rz)
    numpy plain       2.8e-10   6.9e-12     1.6e-8
    numpy Riccati     3.6e-10   1.3e-11     2.9e-8
    compiled plain    4.5e-10   1.5e-11     8.0e-8
    compiled Riccati  3.1e-10   6.0e-12     1.3e-8

Every variant carries each branch about the estimate (the plain ones as a map of deviations
from the estimate's states, the Riccati ones by construction). Before the numpy plain pass
did so it multiplied absolute states and moved by 6.7e-7 in the forces; the Riccati form is
the one that also holds for long chains. The tests assert these figures with a margin of
~10.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import next_pass_arguments
from test_riccati import MASS, G, K, uniform_chain

from isolator_tmm.description import preset_model
from isolator_tmm.excitation import HarmonicBaseMotion, StaticBase, paper_base_motion
from isolator_tmm.model import IsolatorModel
from isolator_tmm.riccati import run_pass_riccati
from isolator_tmm.simulation import Simulation, SimulationError, solve_static

kernel = pytest.importorskip("isolator_tmm.kernel")

T_END = 0.05
AMPLITUDE = 0.01                       # m, paper_base_motion's default
ONE_ULP = AMPLITUDE * (1.0 + 2.0 ** -52)


def paper_model() -> IsolatorModel:
    return IsolatorModel().with_solver(dt=1e-4)


def differences(a: np.ndarray, b: np.ndarray, names: tuple[str, ...] | list[str],
                skip: int = 0) -> dict[str, float]:
    """max |a - b| / peak-to-peak of b per output (rows from ``skip``; time column out)."""
    out = {}
    for i, name in enumerate(names):
        if name == "time":
            continue
        ptp = float(np.ptp(b[skip:, i]))
        diff = float(np.max(np.abs(a[skip:, i] - b[skip:, i])))
        out[name] = diff / ptp if ptp > 0 else diff
    return out


def run(model: IsolatorModel, backend: str, transfer: str, amplitude: float = AMPLITUDE,
        t_end: float = T_END) -> tuple[np.ndarray, list[str]]:
    sim = Simulation(model, paper_base_motion(amplitude=amplitude), backend=backend,
                     transfer=transfer)
    assert sim.backend == backend and sim.transfer == transfer
    res = sim.run(t_end=t_end, output_interval=1e-4)
    return res.as_array(), list(res.names)


def tolerance(name: str) -> float:
    """Compiled against numpy Riccati, of peak-to-peak (module docstring)."""
    if name == "branch1_stroke":
        return 1e-7
    if name in ("platform_ry", "platform_rz"):
        return 5e-9
    return 1e-9


@pytest.fixture(scope="module")
def paper_riccati() -> tuple[np.ndarray, list[str]]:
    return run(paper_model(), "numba", "riccati")


def test_riccati_transfer_runs_compiled() -> None:
    sim = Simulation(paper_model(), transfer="riccati")
    assert sim.backend == "numba" and sim._kernel is not None and sim._kernel.riccati
    assert Simulation(paper_model()).transfer == "plain"


def test_one_pass_matches_run_pass_riccati() -> None:
    sim = Simulation(paper_model(), backend="numpy", transfer="riccati")
    for _ in range(30):
        sim.step()
    args = next_pass_arguments(sim)
    ref, got = run_pass_riccati(*args), kernel.run_pass(*args, riccati=True)
    np.testing.assert_array_equal(np.isnan(got.states), np.isnan(ref.states))
    # measured 6e-15 .. 6e-11 of each quantity's largest value
    for name in ("body_u", "hinge_u", "platform_u", "bottom_loads", "states"):
        a, b = getattr(got, name), getattr(ref, name)
        assert np.nanmax(np.abs(a - b)) < 1e-9 * np.nanmax(np.abs(b)), name
    np.testing.assert_array_equal(got.states[:, 0, :6], ref.states[:, 0, :6])


def test_static_start_matches_numpy_riccati() -> None:
    sim = Simulation(paper_model(), transfer="riccati")
    ref = solve_static(sim.data, sim.base.pose(0.0), np.zeros(3), transfer="riccati")
    for name in ("body_u", "hinge_u", "platform_u", "bottom_loads"):
        a, b = getattr(sim.last, name), getattr(ref, name)
        assert np.max(np.abs(a - b)) < 1e-11 * np.max(np.abs(b)), name


def test_paper_case_matches_numpy_riccati(paper_riccati) -> None:  # type: ignore[no-untyped-def]
    a, names = paper_riccati
    b, _ = run(paper_model(), "numpy", "riccati")
    for name, diff in differences(a, b, names).items():
        assert diff < tolerance(name), (name, diff)


def test_hexapod_matches_numpy_riccati() -> None:
    model = preset_model("hexapod").with_solver(dt=1e-4)
    a, names = run(model, "numba", "riccati", t_end=0.02)
    b, _ = run(model, "numpy", "riccati", t_end=0.02)
    # measured <= 4.1e-10 in forces, 5.9e-11 in positions, 2.9e-9 (branch1_stroke)
    for name, diff in differences(a, b, names).items():
        assert diff < (2e-8 if name.endswith("_stroke") else 2e-9), (name, diff)


@pytest.mark.parametrize("n_bodies", [60, 300])
def test_long_chain_runs_compiled_where_the_plain_kernel_fails(n_bodies: int) -> None:
    layout = uniform_chain(n_bodies)
    model = IsolatorModel().with_solver(dt=1e-4)
    base = HarmonicBaseMotion((0.0, 0.0, 1e-3, 0.0, 0.0, 0.0), 2 * math.pi * 50.0)
    with pytest.raises(SimulationError):
        Simulation(model, base, layout=layout, backend="numba").run(t_end=20e-4)
    sims = {b: Simulation(model, base, layout=layout, backend=b, transfer="riccati")
            for b in ("numba", "numpy")}
    res = {b: sim.run(t_end=20e-4, output_interval=1e-4) for b, sim in sims.items()}
    # measured <= 3e-11 of peak-to-peak
    for name in res["numpy"].names:
        a, b = res["numba"].outputs[name], res["numpy"].outputs[name]
        assert np.max(np.abs(a - b)) <= 1e-9 * np.ptp(b), name
    # Newton's law for the whole chain after the last compiled step
    sim = sims["numba"]
    total = (n_bodies + 1) * MASS
    inertial = (sim.data.body_mass @ sim.state.body[:, 2, 2]
                + MASS * sim.state.platform[2, 2])
    assert inertial == pytest.approx(-sim.current_outputs["base_force_z"] - total * G,
                                     abs=1e-8 * total * G)


def test_static_long_chain_matches_closed_form() -> None:
    """The compiled static start on 200 bodies: the top sinks by sum (weight above) / k."""
    n_bodies = 200
    layout = uniform_chain(n_bodies)
    sim = Simulation(IsolatorModel().with_solver(dt=1e-4), StaticBase(), layout=layout,
                     transfer="riccati")
    n = n_bodies + 1
    exact = -sum((n - k) * MASS * G / K[2] for k in range(n))
    assert sim.last.platform_u[2] - layout.platform.com[2] == pytest.approx(exact, rel=1e-10)
    assert sim.last.bottom_loads[0, 5] == pytest.approx(n * MASS * G, rel=1e-12)


def test_one_ulp_of_input_moves_compiled_riccati_by_round_off_only(
        paper_riccati) -> None:  # type: ignore[no-untyped-def]
    """A physics-free numerical test: 1 ulp more base amplitude, the same answer to ~1e-9.

    After 20 ms (the start transient out), every force and platform position of the
    compiled Riccati run moves by <= 3e-9 of its peak-to-peak (measured 3.1e-10, 5.9e-12).
    """
    a, names = paper_riccati
    b, _ = run(paper_model(), "numba", "riccati", amplitude=ONE_ULP)
    assert not np.array_equal(a, b)         # the perturbation reached the answer
    diffs = differences(b, a, names, skip=200)
    for name, diff in diffs.items():
        if name.endswith("_force") or name in ("platform_x", "platform_y", "platform_z"):
            assert diff < 3e-9, (name, diff)
        else:
            assert diff < tolerance(name), (name, diff)


def test_one_ulp_of_input_moves_numpy_plain_by_round_off_only() -> None:
    """The numpy plain pass, multiplied as deviations from the estimate, is as quiet: its
    forces and positions move by <= 3e-9 of p-p (measured 2.8e-10, 6.9e-12)."""
    a, names = run(paper_model(), "numpy", "plain", t_end=0.03)
    b, _ = run(paper_model(), "numpy", "plain", amplitude=ONE_ULP, t_end=0.03)
    assert not np.array_equal(a, b)
    diffs = differences(b, a, names, skip=200)
    for name, diff in diffs.items():
        if name.endswith("_force") or name in ("platform_x", "platform_y", "platform_z"):
            assert diff < 3e-9, (name, diff)
