"""The extrapolated predictor (``solver.extrapolate``, the default): one pass per step.

The first pass of a step linearises about the state vectors extrapolated from the last
two steps and about Newmark's positions with the acceleration extrapolated likewise; once
that extrapolation has held (simulation.extrapolation_held) for HELD_STEPS steps in a row,
the pass ends the step. Elsewhere (the start, a kink of an input, a change of dt, a motion
driven hard or near the workspace's edge) the step runs ``iterations`` passes. The checks:
the predictor's formula in closed form; the test on made-up sequences; and, over whole
runs, the answer against the converged implicit step (eight or four passes about Newmark's
predictor, which the extrapolation does not enter), the three backends against each other,
and where the extra passes come in.

Measured against the converged step, 0.3 s at dt = 1e-4 s, fraction of each output's
peak-to-peak (the two passes of the Newmark predictor, the default before, in brackets):

    3-UPU    positions 3.2e-12 (3.8e-12), rx, ry 8.9e-10 (1.2e-9), rz 6.4e-8 (8.8e-8; its
             range is 3e-7 rad), strokes 4.9e-11 (5.5e-11), forces 2.6e-10 (2.9e-10),
             1.15 passes per step (1.005 over 10 s)
    hexapod  positions 7.6e-12 (7.1e-12), rx, ry 6.2e-11 (5.6e-11), rz 4.1e-9 (2.9e-9),
             strokes 1.5e-10 (1.0e-10), forces 5.6e-10 (2.6e-10), 1.13 passes per step

and the three backends differ from each other by up to 6e-12 (positions), 1.2e-9 (rx, ry),
5e-8 (rz), 6e-11 (strokes) and 3e-10 (forces) over 0.05 s. The tolerances are ten times
the largest of these, and for the backends ten times more again.
"""

from __future__ import annotations

import numpy as np
import pytest
from backend_cases import relative_differences

from isolator_tmm.batch import case_setup
from isolator_tmm.description import preset_model
from isolator_tmm.excitation import paper_base_motion
from isolator_tmm.kernel_data import EXTRAPOLATION_RATIO, HELD_STEPS, MAX_DOUBLINGS
from isolator_tmm.model import IsolatorModel
from isolator_tmm.newmark import (
    NewmarkCoefficients,
    extrapolated_predictor,
    newmark_history,
    newmark_update,
)
from isolator_tmm.simulation import (
    Simulation,
    default_backend,
    extrapolated_states,
    extrapolation_held,
)

TOLERANCE = {"platform_x": 5e-11, "platform_y": 5e-11, "platform_z": 5e-11,
             "platform_rx": 2e-8, "platform_ry": 2e-8, "platform_rz": 1e-6}
STROKES, FORCES = 1e-9, 5e-9
BACKENDS = 10.0   # the backends' tolerance, in units of the above


def _tolerance(name: str) -> float:
    if name in TOLERANCE:
        return TOLERANCE[name]
    return STROKES if name.endswith("_stroke") else FORCES


# ------------------------------------------------------------------------ the formulas
@pytest.mark.parametrize("beta, gamma", [(0.25, 0.5), (0.3025, 0.6)])
def test_predictor_lands_on_the_extrapolated_acceleration(beta: float, gamma: float) -> None:
    """Newmark's update of the predicted position has the acceleration 2 a - a_prev."""
    c = NewmarkCoefficients(1e-3, beta, gamma)
    u, v, a, a_prev = np.random.default_rng(7).normal(size=(4, 6))
    b, h = newmark_history(c, u, v, a)
    _, a_new = newmark_update(c, extrapolated_predictor(c, u, v, a, a_prev), b, h)
    # a0 = 1 / (beta dt^2) carries the round-off of u (about 1e-16) up to about 1e-9
    np.testing.assert_allclose(a_new, 2.0 * a - a_prev, rtol=0, atol=1e-8)


def _sequence(shape: tuple[int, ...] = (2, 3, 13)) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    z0 = rng.normal(size=shape)
    z0[1, 2] = np.nan                 # a point past a short branch's top
    return z0, rng.normal(size=shape)


def test_extrapolation_holds_on_a_line_and_not_at_a_kink() -> None:
    z0, step = _sequence()
    z_prev = z0 - step
    np.testing.assert_allclose(extrapolated_states(z0, z_prev), z0 + step, rtol=1e-15,
                               atol=1e-15)
    assert extrapolation_held(z0 + step, z0, z_prev)
    # a curvature of one per cent of the step, as a smooth motion gives at this dt, and
    # of a few per cent
    assert extrapolation_held(z0 + 1.01 * step, z0, z_prev)
    assert not extrapolation_held(z0 + 1.05 * step, z0, z_prev)
    # the step halves: the second difference is as large as the change
    assert not extrapolation_held(z0 + 0.5 * step, z0, z_prev)
    # one quantity's kink is enough: the loads q (entries 9-11) of one point reverse
    z1 = z0 + step
    z1[0, 1, 9:12] = z0[0, 1, 9:12] - step[0, 1, 9:12]
    assert not extrapolation_held(z1, z0, z_prev)
    # at rest nothing changes, and nothing is off
    assert extrapolation_held(z0, z0, z0)


def test_the_constants_are_the_kernels() -> None:
    """ckernel.c defines the test's constants again; they must agree."""
    from pathlib import Path

    import isolator_tmm

    source = (Path(isolator_tmm.__file__).parent / "ckernel.c").read_text()
    for name, value in (("EXTRAPOLATION_RATIO", EXTRAPOLATION_RATIO),
                        ("HELD_STEPS", HELD_STEPS), ("MAX_DOUBLINGS", MAX_DOUBLINGS)):
        assert f"#define {name} {value}\n" in source, name


# ---------------------------------------------------------------------- whole runs
def _run(model: IsolatorModel, backend: str | None = None, actuator=None  # type: ignore[no-untyped-def]
         ) -> tuple[Simulation, object]:
    sim = Simulation(model, paper_base_motion(), actuator=actuator, backend=backend)
    return sim, sim.run()


@pytest.mark.parametrize("preset", ["3upu", "hexapod"])
def test_the_answer_is_the_converged_step(preset: str) -> None:
    model = preset_model(preset).with_solver(t_end=0.3, output_interval=1e-4)
    sim, res = _run(model)
    _, converged = _run(model.with_solver(extrapolate=False, iterations=4))
    # two passes until the test has held HELD_STEPS steps in a row, then one
    assert sim.passes < 1.2 * sim.step_count
    for name, rel in relative_differences(res, converged).items():   # type: ignore[arg-type]
        assert rel < _tolerance(name), (name, rel)


def _jump(t: float) -> np.ndarray:
    """Actuator forces, N, that jump at 60 ms, after the start's two-pass steps."""
    return np.full(3, 5.0 if t > 0.06 else 0.0)


def test_the_backends_run_the_same_passes() -> None:
    """The same passes on every backend, through the start, single passes, the failure
    after the jump and its doubled steps in a row."""
    model = IsolatorModel().with_solver(t_end=0.1, output_interval=1e-4)
    backends = ["numpy"] + [b for b in ("numba", "c") if b in (default_backend(), "numba")]
    runs = {}
    for backend in backends:
        try:
            runs[backend] = _run(model, backend, actuator=_jump)
        except ValueError as exc:         # numba or the C extension missing here
            pytest.skip(str(exc))
    sim_ref, ref = runs["numpy"]
    # the start runs two passes, the rest mostly one
    assert sim_ref.step_count < sim_ref.passes < 2 * sim_ref.step_count
    for backend, (sim, res) in runs.items():
        assert sim.passes == sim_ref.passes, backend
        for name, rel in relative_differences(res, ref).items():   # type: ignore[arg-type]
            assert rel < BACKENDS * _tolerance(name), (backend, name, rel)


def test_a_jump_of_an_input_brings_the_passes_back() -> None:
    """An actuator force that jumps at 60 ms, after the start's two-pass steps: the test
    fails, the next HELD_STEPS steps and more run ``iterations`` passes, and the answer
    stays the converged step's."""
    model = IsolatorModel().with_solver(t_end=0.1, output_interval=1e-4)
    smooth, _ = _run(model)
    sim, res = _run(model, actuator=_jump)
    _, converged = _run(model.with_solver(extrapolate=False, iterations=4), actuator=_jump)
    assert sim.passes >= smooth.passes + HELD_STEPS
    for name, rel in relative_differences(res, converged).items():   # type: ignore[arg-type]
        assert rel < _tolerance(name), (name, rel)


def test_a_new_dt_starts_from_the_newmark_predictor() -> None:
    """The extrapolation assumes steps of one dt: a step of another runs ``iterations``
    passes."""
    sim = Simulation(IsolatorModel(), paper_base_motion())
    sim.run(t_end=0.1)
    before = sim.passes
    sim.step()
    assert sim.passes == before + 1                  # settled: one pass
    sim.step(dt=2e-4)
    assert sim.passes == before + 1 + sim.iterations


def _case_runs(case: dict[str, float]) -> tuple[dict[str, object], float]:
    """A batch case on the converged step (eight passes), the Newmark predictor's two
    passes and the default; and the default's passes per step."""
    runs: dict[str, object] = {}
    per_step = 0.0
    for label, solver in (("converged", {"extrapolate": False, "iterations": 8}),
                          ("newmark", {"extrapolate": False}), ("extrapolated", {})):
        model, base = case_setup(case, IsolatorModel().with_solver(output_interval=1e-4,
                                                                   **solver))
        sim = Simulation(model, base)
        runs[label] = sim.run()
        per_step = sim.passes / sim.step_count
    return runs, per_step


GROUPS = {"positions": ("platform_x", "platform_y", "platform_z"),
          "rotations": ("platform_rx", "platform_ry", "platform_rz"),
          "strokes": tuple(f"branch{i}_stroke" for i in (1, 2, 3)),
          "forces": tuple(f"branch{i}_force" for i in (1, 2, 3))}


def test_a_hard_driven_case_keeps_two_passes() -> None:
    """A case of the batch benchmark driven near its resonance (base force 780 N
    peak-to-peak), where the test fails every few steps: its steps keep two passes, and
    the answer is as close to the converged step as the Newmark predictor's (measured
    2.2e-9 of a range against 1.7e-8, rz aside; switching between one pass and two step
    by step, without the steps in a row, had left 1.2e-4)."""
    case = {"motor.k_axial": 18460.511, "motor.c_axial": 75.065165,
            "lower_hinge.k_rotation[0]": 6.2023734, "excitation.amplitude": 0.013325268,
            "excitation.frequency": 19.170762}
    runs, per_step = _case_runs(case)
    assert per_step > 1.9
    for label in ("newmark", "extrapolated"):
        off = relative_differences(runs[label], runs["converged"])  # type: ignore[arg-type]
        worst = max(v for n, v in off.items() if n != "platform_rz")
        assert worst < 5e-8, (label, worst)


def test_a_violent_motion_is_no_further_off_than_with_two_passes() -> None:
    """A case of the batch benchmark near the edge of the workspace (soft, lightly damped
    motor near resonance; the platform sinks by half its height), where the passes converge
    slowly and single passes about the extrapolation went unstable when the test's ratio
    was 0.1: the run ends, and it is about as close to the converged step as the two
    passes of the Newmark predictor (measured: positions 1.2e-4 against 3.3e-4, rotations
    7.1e-3 against 7.5e-3, forces 1.2e-4 against 2.6e-4)."""
    case = {"motor.k_axial": 14814.2, "motor.c_axial": 4.3095,
            "lower_hinge.k_rotation[0]": 7.9743, "excitation.amplitude": 0.0079554,
            "excitation.frequency": 19.1049}
    runs, per_step = _case_runs(case)
    assert per_step > 1.5
    off = {label: relative_differences(runs[label], runs["converged"])  # type: ignore[arg-type]
           for label in ("newmark", "extrapolated")}
    for group, names in GROUPS.items():
        worst = {label: max(d[n] for n in names) for label, d in off.items()}
        assert worst["extrapolated"] < 1.5 * worst["newmark"], (group, worst)
