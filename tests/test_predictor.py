"""The extrapolated predictor (``solver.extrapolate``, the default): one pass per step.

The first pass of a step linearises about the state vectors extrapolated from the last
two steps and about Newmark's positions with the acceleration extrapolated likewise; where
that held and the passes converge fast (simulation.single_pass), the pass ends the step,
and elsewhere (the start, a kink of an input, a change of dt, a violent motion, and every
17th step, which measures the convergence again) the step runs ``iterations`` passes. The
checks: the predictor's formula in closed form; the tests on made-up sequences; and, over
whole runs, the answer against the converged implicit step (eight or four passes about
Newmark's predictor, which the extrapolation does not enter), the three backends against
each other, and where the extra passes come in.

Measured against the converged step, 0.2 s at dt = 1e-4 s, fraction of each output's
peak-to-peak (the two passes of the Newmark predictor, the default before, in brackets):

    3-UPU    positions 2.9e-12 (3.8e-12), rx, ry 1.1e-9 (1.2e-9), rz 8.6e-8 (8.8e-8; its
             range is 3e-7 rad), strokes 3.8e-11 (5.5e-11), forces 2.4e-10 (2.9e-10),
             1.11 passes per step (1.07 over 1 s)
    hexapod  positions 7.9e-12 (7.1e-12), rx, ry 6.5e-11 (5.6e-11), rz 1.7e-8 (2.4e-9),
             strokes 1.1e-10 (1.0e-10), forces 3.4e-10 (2.6e-10), 1.10 passes per step

and the three backends differ from each other by up to 4e-11 (positions), 1.3e-9 (rx, ry),
1.1e-7 (rz), 6e-11 (strokes) and 6e-10 (forces) over 0.02 s. The tolerances are ten times
the largest of these, and for the backends ten times more again (positions over 0.02 s
span less).
"""

from __future__ import annotations

import numpy as np
import pytest
from backend_cases import relative_differences

from isolator_tmm.batch import case_setup
from isolator_tmm.description import preset_model
from isolator_tmm.excitation import paper_base_motion
from isolator_tmm.kernel_data import CONTRACTION_LIMIT, EXTRAPOLATION_RATIO, PROBE_STEPS
from isolator_tmm.model import IsolatorModel
from isolator_tmm.newmark import (
    NewmarkCoefficients,
    extrapolated_predictor,
    newmark_history,
    newmark_update,
)
from isolator_tmm.simulation import (
    Simulation,
    contraction,
    default_backend,
    extrapolated_states,
    pass_corrections,
    single_pass,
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


def _per_quantity(a: np.ndarray) -> np.ndarray:
    return np.nanmax(np.abs(a[..., :12]).reshape(-1, 4, 3), axis=(0, 2))


def test_pass_corrections_per_quantity() -> None:
    z0, step = _sequence()
    z_prev = z0 - step
    np.testing.assert_allclose(extrapolated_states(z0, z_prev), z0 + step, rtol=1e-15,
                               atol=1e-15)
    z1 = z0 + 1.05 * step
    masked = step.copy()
    masked[np.isnan(z0)] = np.nan    # what lies past a short branch takes no part
    err, change = pass_corrections(z1, z0, z_prev)
    np.testing.assert_allclose(err, _per_quantity(0.05 * masked), rtol=1e-12)
    np.testing.assert_allclose(change, _per_quantity(1.05 * masked), rtol=1e-12)
    # about the last step's states the correction is the whole change
    lagged, _ = pass_corrections(z1, z0, None)
    np.testing.assert_allclose(lagged, change, rtol=1e-15)


def test_contraction_is_the_second_change_over_the_first() -> None:
    z1, step = _sequence()
    err = _per_quantity(step)
    z2 = z1.copy()
    z2[0, 0, 6] += 1e-3 * err[2]           # one moment entry: m's ratio 1e-3
    assert contraction(z2, z1, err) == pytest.approx(1e-3, rel=1e-9)
    assert contraction(z1, z1, err) == 0.0
    assert contraction(z2, z1, np.zeros(4)) == np.inf


def test_single_pass_needs_all_three_tests() -> None:
    z0, step = _sequence()
    err, change = pass_corrections(z0 + 1.05 * step, z0, z0 - step)
    good = 0.1 * CONTRACTION_LIMIT
    assert single_pass(err, change, good, 0)
    assert single_pass(err, change, good, PROBE_STEPS - 1)
    assert not single_pass(err, change, good, PROBE_STEPS)            # measure again
    assert not single_pass(err, change, 10.0 * CONTRACTION_LIMIT, 0)  # slow passes
    assert not single_pass(err, change, np.inf, 0)                    # never measured
    # one quantity's kink is enough: the loads q of one point reverse
    z1 = z0 + step
    z1[0, 1, 9:12] = z0[0, 1, 9:12] - step[0, 1, 9:12]
    err, change = pass_corrections(z1, z0, z0 - step)
    assert err[3] > EXTRAPOLATION_RATIO * change[3]
    assert not single_pass(err, change, good, 0)
    # at rest nothing changes, and nothing is off
    err, change = pass_corrections(z0, z0, z0)
    assert single_pass(err, change, good, 0)


def test_the_ratio_is_the_kernels() -> None:
    """ckernel.c defines the tests' constants again; they must agree."""
    from pathlib import Path

    import isolator_tmm

    source = (Path(isolator_tmm.__file__).parent / "ckernel.c").read_text()
    for name, value in (("EXTRAPOLATION_RATIO", EXTRAPOLATION_RATIO),
                        ("CONTRACTION_LIMIT", CONTRACTION_LIMIT), ("PROBE_STEPS", PROBE_STEPS)):
        assert f"#define {name} {value}\n" in source, name


# ---------------------------------------------------------------------- whole runs
def _run(model: IsolatorModel, backend: str | None = None, actuator=None  # type: ignore[no-untyped-def]
         ) -> tuple[Simulation, object]:
    sim = Simulation(model, paper_base_motion(), actuator=actuator, backend=backend)
    return sim, sim.run()


@pytest.mark.parametrize("preset", ["3upu", "hexapod"])
def test_the_answer_is_the_converged_step(preset: str) -> None:
    model = preset_model(preset).with_solver(t_end=0.2, output_interval=1e-4)
    sim, res = _run(model)
    _, converged = _run(model.with_solver(extrapolate=False, iterations=4))
    assert sim.passes < 1.2 * sim.step_count     # one pass nearly everywhere
    for name, rel in relative_differences(res, converged).items():   # type: ignore[arg-type]
        assert rel < _tolerance(name), (name, rel)


def test_the_backends_run_the_same_passes() -> None:
    model = IsolatorModel().with_solver(t_end=0.02, output_interval=1e-4)
    backends = ["numpy"] + [b for b in ("numba", "c") if b in (default_backend(), "numba")]
    runs = {}
    for backend in backends:
        try:
            runs[backend] = _run(model, backend)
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
    """An actuator force that jumps at 10 ms: the steps after it fail the test and run
    ``iterations`` passes, and the answer stays the converged step's."""
    model = IsolatorModel().with_solver(t_end=0.02, output_interval=1e-4)

    def jump(t: float) -> np.ndarray:
        return np.full(3, 5.0 if t > 0.01 else 0.0)

    smooth, _ = _run(model)
    sim, res = _run(model, actuator=jump)
    _, converged = _run(model.with_solver(extrapolate=False, iterations=4), actuator=jump)
    assert sim.passes > smooth.passes
    for name, rel in relative_differences(res, converged).items():   # type: ignore[arg-type]
        assert rel < _tolerance(name), (name, rel)


def test_a_new_dt_starts_from_the_newmark_predictor() -> None:
    """The extrapolation assumes steps of one dt: a step of another runs ``iterations``
    passes."""
    sim = Simulation(IsolatorModel(), paper_base_motion())
    for _ in range(300):
        sim.step()
    before = sim.passes
    sim.step(dt=2e-4)
    assert sim.passes == before + sim.iterations


def test_a_violent_motion_is_no_further_off_than_with_two_passes() -> None:
    """A case of the batch benchmark near the edge of the workspace (soft, lightly damped
    motor near resonance; the platform sinks by half its height), where the passes converge
    slowly (contraction up to 1) and single passes about the extrapolation went unstable
    before the contraction test: the run ends, and it is as close to the converged step
    (eight passes) as the two passes of the Newmark predictor are (measured: positions
    1.5e-4 against 3.3e-4, rotations 6.7e-3 against 7.4e-3, forces 9.4e-5 against 2.6e-4)."""
    case = {"motor.k_axial": 14814.2, "motor.c_axial": 4.3095,
            "lower_hinge.k_rotation[0]": 7.9743, "excitation.amplitude": 0.0079554,
            "excitation.frequency": 19.1049}
    runs = {}
    for label, solver in (("converged", {"extrapolate": False, "iterations": 8}),
                          ("newmark", {"extrapolate": False}), ("extrapolated", {})):
        model, base = case_setup(case, IsolatorModel().with_solver(output_interval=1e-4,
                                                                   **solver))
        sim = Simulation(model, base)
        runs[label] = sim.run()
        if label == "extrapolated":
            assert sim.passes > 1.2 * sim.step_count
    groups = {"positions": ("platform_x", "platform_y", "platform_z"),
              "rotations": ("platform_rx", "platform_ry", "platform_rz"),
              "strokes": tuple(f"branch{i}_stroke" for i in (1, 2, 3)),
              "forces": tuple(f"branch{i}_force" for i in (1, 2, 3))}
    off = {label: relative_differences(runs[label], runs["converged"])  # type: ignore[arg-type]
           for label in ("newmark", "extrapolated")}
    for group, names in groups.items():
        worst = {label: max(d[n] for n in names) for label, d in off.items()}
        assert worst["extrapolated"] < 1.5 * worst["newmark"], (group, worst)
