"""Time stepping of MS-DT-TMM: the thin stateful layer over the pure numerics.

:class:`Simulation` owns time, the Newmark variables of every element and the status;
each step calls the pure pass of :mod:`isolator_tmm.assembly` one or more times
(re-linearising about the latest solution) and then updates velocities and
accelerations. :func:`simulate` and :func:`static_equilibrium` are the one-call forms.

Three backends compute the same steps: "c" (:mod:`isolator_tmm.ckernel`, compiled ahead
of time at install, plain transfer), "numba" (:mod:`isolator_tmm.kernel`, compiled on first
use and cached, both transfers) and "numpy" (:mod:`isolator_tmm.assembly`, the reference
both are checked against). The default is the first of them that is built or imports and
takes the model and transfer.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .assembly import AssemblyData, Estimate, History, PassResult, assembly_data, run_pass
from .excitation import (
    ActuatorForces,
    BaseMotion,
    HarmonicBaseMotion,
    StaticBase,
    constant_forces,
    paper_base_motion,
)
from .kernel_data import EXTRAPOLATION_RATIO, HELD_STEPS, MAX_DOUBLINGS
from .layout import Layout, build_layout, output_names
from .model import IsolatorModel
from .newmark import (
    NewmarkCoefficients,
    extrapolated_predictor,
    newmark_history,
    newmark_predictor,
    newmark_update,
)
from .riccati import run_pass_riccati
from .rotation import (
    angular_velocity_matrix,
    angular_velocity_matrix_rate,
    cross,
    rotation_matrix,
)

Array = NDArray[np.float64]
#: Simulation.run's sink: (times (k,), outputs (k, outputs)) of each new block of samples
SampleSink = Callable[[Array, Array], None]


BACKENDS = ("c", "numba", "numpy")
#: how a pass solves the boundary problem of the branches: "plain" multiplies each
#: branch's transfer matrices (assembly.run_pass), "riccati" sweeps the Riccati relation
#: along them (riccati.run_pass_riccati; the compiled kernel has both), which stays
#: accurate for long chains where the product loses every digit, and whose answer moves
#: ~1e-9 of peak-to-peak, not ~1e-6, under a 1-ulp change of the input
TRANSFERS = ("plain", "riccati")
_PASSES = {"plain": run_pass, "riccati": run_pass_riccati}
#: steps per compiled call in Simulation.run: bounds the precomputed arrays and sets how
#: often the progress bar moves
RUN_CHUNK = 4096


class SimulationError(RuntimeError):
    """The solver could not continue (diverged, non-finite state, singular system)."""


def _load_kernel(name: str = "kernel") -> ModuleType | None:
    """The compiled kernel module ``name`` ("kernel": numba, "ckernel": C), or None where
    it does not import (numba missing, the C extension not built).

    Imported by name, not by an import statement: the FMU bundles this module with the
    modules it imports and allows only numpy and scipy there (fmu_build); it bundles the
    numba kernel as an optional module, which its slave imports only where numba imports.
    """
    try:
        return importlib.import_module(f".{name}", __package__)
    except ImportError:
        return None


def default_backend(transfer: str = "plain") -> str:
    """"c" where the C kernel is built (plain transfer only), else "numba" where numba
    imports, else "numpy"."""
    if transfer == "plain" and _load_kernel("ckernel") is not None:
        return "c"
    return "numba" if _load_kernel() is not None else "numpy"


def backend_for(data: AssemblyData, transfer: str = "plain") -> str:
    """The backend a Simulation of data takes by default: default_backend(transfer) where
    every hinge law is uncoupled (the compiled kernels take diagonal laws only), else
    "numpy"."""
    return default_backend(transfer) if data.all_diagonal else "numpy"


@dataclass
class SimulationResult:
    """Output samples of a run.

    Attributes
    ----------
    time : (n,) s
    outputs : dict name -> (n,) array, the MODEL.md outputs (m, rad, N)
    names : output names in CSV column order
    states : (n, branches, 6, 13) state vectors at every connection point of every
        branch (bottom, after each of the five elements), or None if not recorded
    """

    time: Array
    outputs: dict[str, Array]
    names: list[str]
    states: Array | None = None

    def as_array(self) -> Array:
        """(n, 1 + outputs) array: time, then the outputs in ``names`` order."""
        return np.column_stack([self.time] + [self.outputs[k] for k in self.names])


@dataclass
class ElementState:
    """Newmark variables u, v, a of every element: bodies (r_C, theta), hinges (d, phi)."""

    body: Array = field(default_factory=lambda: np.zeros((0, 3, 6)))
    hinge: Array = field(default_factory=lambda: np.zeros((0, 3, 6)))
    platform: Array = field(default_factory=lambda: np.zeros((3, 6)))


def model_actuator_forces(model: IsolatorModel, n_branches: int) -> Array:
    """The model's constant actuator forces (N), or zeros for a layout not built from
    the model that has another number of branches."""
    given = np.asarray(model.motor.actuator_force, dtype=float)
    return given if given.shape == (n_branches,) else np.zeros(n_branches)


def _check_solvable(data: AssemblyData, a1: float, static: bool) -> None:
    need = "stiffness" if static else "stiffness or damping"
    rate = 0.0 if static else a1
    eff = data.hinge_stiffness + rate * data.hinge_damping
    uncoupled = ~data.hinge_coupled
    bad = np.argwhere((eff <= 0.0) & uncoupled[:, None])
    if bad.size:
        h, axis = bad[0]
        what = ("x", "y", "z", "rx", "ry", "rz")[axis]
        raise SimulationError(
            f"hinge {h} direction {what}: zero {need}; a free direction needs a joint "
            f"element that the transfer matrix method here does not model")
    for h in np.flatnonzero(data.hinge_coupled):
        law = data.hinge_stiffness_matrix[h] + rate * data.hinge_damping_matrix[h]
        # a coupled law needs K + a1 C positive definite: every combined motion resisted
        smallest = float(np.linalg.eigvalsh(0.5 * (law + law.T)).min())
        if smallest <= 1e-14 * float(np.abs(law).max(initial=0.0)):
            raise SimulationError(
                f"hinge {h}: its 6 x 6 {need} matrix is singular (smallest eigenvalue "
                f"{smallest:.3g}); a free combination of directions needs a joint element "
                f"that the transfer matrix method here does not model")


def solve_static(data: AssemblyData, base_pose: Array, actuator_forces: Array,
                 tolerance: float = 1e-13, max_passes: int = 100,
                 transfer: str = "plain", platform_wrench: Array | None = None
                 ) -> PassResult:
    """Static equilibrium: the pass with a0 = a1 = 0 and no history, iterated.

    Iterates until the linearisation point stops moving (max change in angles in rad
    and deformations in m below ``tolerance``). transfer as for :class:`Simulation`.
    platform_wrench: (6,) optional external dead load on the platform, inertial axes:
    force (N) at its centre of mass, moment (N m).
    """
    if transfer not in TRANSFERS:
        raise ValueError(f"transfer = {transfer!r}: must be one of {', '.join(TRANSFERS)}")
    pass_fn = _PASSES[transfer]
    _check_solvable(data, 0.0, static=True)
    n = data.n_branches
    nb, nh = len(data.body_mass), len(data.hinge_frames)
    states = np.zeros((n, data.max_points, 13))
    states[..., 12] = 1.0
    est = Estimate(states, np.tile(base_pose[3:], (nb, 1)), np.zeros((nh, 3)),
                   np.zeros((nh, 3)), base_pose[3:].copy())
    zero6 = np.zeros((nb, 6))
    hist = History(zero6, zero6, np.zeros((nh, 6)), np.zeros(6), np.zeros(6))
    for _ in range(max_passes):
        res = pass_fn(data, est, hist, 0.0, 0.0, base_pose, actuator_forces,
                      platform_wrench=platform_wrench)
        new = _estimate_from(res)
        change = max(np.max(np.abs(new.body_theta - est.body_theta), initial=0.0),
                     np.max(np.abs(new.hinge_d - est.hinge_d)),
                     np.max(np.abs(new.hinge_phi - est.hinge_phi)),
                     np.max(np.abs(new.platform_theta - est.platform_theta)))
        est = new
        if not np.isfinite(change):
            break
        if change < tolerance:
            return res
    raise SimulationError("static equilibrium did not converge")


def _estimate_from(res: PassResult) -> Estimate:
    return Estimate(res.states, res.body_u[:, 3:].copy(), res.hinge_u[:, :3].copy(),
                    res.hinge_u[:, 3:].copy(), res.platform_u[3:].copy())


def extrapolated_states(z0: Array, z_prev: Array) -> Array:
    """The state vectors extrapolated linearly from the last two steps: 2 z0 - z_prev."""
    return 2.0 * z0 - z_prev


def extrapolation_held(z1: Array, z0: Array, z_prev: Array,
                       ratio: float = EXTRAPOLATION_RATIO) -> bool:
    """Whether the extrapolation a step's first pass linearised about held.

    z1, z0, z_prev (n, points, 13): the pass's state vectors and those of the last two
    steps. For each quantity (r, theta, m, q) over all points, the extrapolation's error
    z1 - 2 z0 + z_prev must be at most ``ratio`` (0.02) times the step's change z1 - z0
    (largest entries; NaN past a short branch takes no part). On a smooth motion the
    ratio is of order omega dt (below 0.02 on the paper's case); a kink of an input (the
    start, a jump of an input or of its slope, an FMU's communication point), a motion
    near the edge of the workspace or one driven hard near a resonance break it. A step
    ends after that one pass once the test has held for HELD_STEPS (256) steps in a row;
    one that switched between one pass and two at every other step would carry the single
    pass's error into the accelerations (a0 times it) as jumps, which the trapezoidal rule
    keeps ringing (measured: 1e-4 of a range off in a case that two passes put at 2e-9); so
    after each failure on one pass the steps in a row needed double (at most 20 times).
    """
    for g in range(4):
        cols = slice(3 * g, 3 * g + 3)
        err = np.nan_to_num(np.abs(z1[..., cols] - 2.0 * z0[..., cols] + z_prev[..., cols]))
        step = np.nan_to_num(np.abs(z1[..., cols] - z0[..., cols]))
        if not err.max(initial=0.0) <= ratio * step.max(initial=0.0):
            return False
    return True


def outputs_of(data: AssemblyData, res: PassResult, hinge_v: Array,
               actuator_forces: Array) -> dict[str, float]:
    """The MODEL.md outputs from a pass and the hinge deformation rates."""
    n = data.n_branches
    values = list(res.platform_u)
    motors = list(data.motor_hinges)
    values += [res.hinge_u[h, 2] for h in motors]
    for h in motors:
        act = data.hinge_actuator[h]
        f_act = float(actuator_forces[act]) if act >= 0 else 0.0
        if data.hinge_coupled[h]:
            # the axial row of a coupled law sees every deformation component
            values.append(data.hinge_stiffness_matrix[h, 2] @ res.hinge_u[h]
                          + data.hinge_damping_matrix[h, 2] @ hinge_v[h] + f_act)
        else:
            k, c = data.hinge_stiffness[h, 2], data.hinge_damping[h, 2]
            values.append(k * res.hinge_u[h, 2] + c * hinge_v[h, 2] + f_act)
    values += list(-res.bottom_loads[:, 3:].sum(axis=0))
    return dict(zip(output_names(n), (float(v) for v in values), strict=True))


class Simulation:
    """A DT-TMM simulation of a parallel isolator, stepped in time.

    Parameters
    ----------
    model : the model description (solver settings included).
    base : prescribed base motion; default the paper's eq. (22).
    actuator : t -> (branches,) actuator forces, N, tension positive; default the
        model's constant ``motor.actuator_force``.
    layout : the bodies and hinges; default the 3-UPU built from ``model``.
    backend : "c" (the kernel compiled at install; plain transfer), "numba" (compiled on
        first use) or "numpy" (the reference); default the first of c, numba that is
        available and takes the transfer where every hinge law is uncoupled (diagonal),
        else numpy.
    transfer : "plain" (default, the product of each branch's transfer matrices) or
        "riccati" (the Riccati sweep of :mod:`isolator_tmm.riccati`, for long chains and
        answers reproducible to ~1e-9; on either backend, both in the time steps and in
        the static start).
    """

    def __init__(self, model: IsolatorModel, base: BaseMotion | None = None,
                 actuator: ActuatorForces | None = None, layout: Layout | None = None,
                 backend: str | None = None, transfer: str = "plain") -> None:
        if transfer not in TRANSFERS:
            raise ValueError(f"transfer = {transfer!r}: must be one of {', '.join(TRANSFERS)}")
        self.transfer = transfer
        self.model = model
        self.layout = layout if layout is not None else build_layout(model)
        self.data = assembly_data(self.layout)
        self.base = base if base is not None else paper_base_motion()
        # forces known to be constant need no call per step on the compiled path
        self._constant_forces: Array | None = None
        if actuator is None:
            self._constant_forces = model_actuator_forces(model, self.data.n_branches)
            actuator = constant_forces(self._constant_forces)
        self.actuator = actuator
        if backend is None:
            backend = backend_for(self.data, transfer)
        self.backend = backend
        if self.backend not in BACKENDS:
            raise ValueError(f"backend = {backend!r}: must be one of {', '.join(BACKENDS)}")
        if self.backend != "numpy" and not self.data.all_diagonal:
            coupled = [self.layout.hinges[h].name for h in np.flatnonzero(self.data.hinge_coupled)]
            raise ValueError(
                f"backend {backend!r} takes uncoupled (diagonal) hinge laws only; hinge "
                f"{coupled[0]} has a coupled 6 x 6 law: use backend='numpy' (the default "
                f"for such a model)")
        self._kernel = None
        if self.backend == "numba":
            kernel = _load_kernel()
            if kernel is None:
                raise ValueError("backend 'numba' needs numba, which does not import here")
            self._kernel = kernel.Kernel(self.data, riccati=transfer == "riccati",
                                         extrapolated=model.solver.extrapolate)
        elif self.backend == "c":
            if transfer != "plain":
                raise ValueError(f"backend 'c' has the plain transfer only, not {transfer!r}: "
                                 f"use backend='numba' (the default for it)")
            ckernel = _load_kernel("ckernel")
            if ckernel is None:
                raise ValueError("backend 'c' needs the C kernel, which is not built here "
                                 "(pip install -e . builds it where a C compiler is found)")
            self._kernel = ckernel.Kernel(self.data, extrapolated=model.solver.extrapolate)
        s = model.solver
        self.coefficients = NewmarkCoefficients(s.dt, s.beta, s.gamma)
        self.iterations = s.iterations
        self.extrapolate = s.extrapolate
        # the numpy path's history for the extrapolated predictor: the state vectors and
        # accelerations (body, hinge, platform) of the step before, and its dt
        self._previous: tuple[Array, Array, Array, Array, float] | None = None
        self._passes = 0
        self._held = 0      # steps in a row the extrapolation held
        self._failures = 0  # of the extrapolation after a single pass (doubling the steps)
        self.names = output_names(self.data.n_branches)
        _check_solvable(self.data, self.coefficients.a1, static=False)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, t0: float = 0.0) -> None:
        """Static equilibrium at the base pose at t0, every body co-moving with the base."""
        self.time = t0
        self.step_count = 0
        self._previous = None
        self._failures = 0
        forces = self._forces(t0)
        if self._kernel is None:
            res = solve_static(self.data, self.base.pose(t0), forces,
                               transfer=self.transfer)
        else:
            _check_solvable(self.data, 0.0, static=True)
            status, res = self._kernel.static(np.asarray(self.base.pose(t0), dtype=float),
                                              forces)
            if status != self._kernel.OK:
                raise SimulationError("static equilibrium did not converge")
        self.last = res
        self.state = self._co_moving_state(res, t0)
        self.current_outputs = outputs_of(self.data, res, self.state.hinge[:, 1], forces)

    @property
    def passes(self) -> int:
        """Linearisation passes the time steps have run since this simulation was made
        (``passes / step_count`` is near 1 with the extrapolated predictor)."""
        return self._kernel.passes if self._kernel is not None else self._passes

    def _forces(self, t: float) -> Array:
        f = np.asarray(self.actuator(t), dtype=float)
        if f.shape != (self.data.n_branches,) or not np.all(np.isfinite(f)):
            raise SimulationError(
                f"actuator forces at t = {t:g} s: need {self.data.n_branches} finite "
                f"values, got {f!r}")
        return f

    def _co_moving_state(self, res: PassResult, t: float) -> ElementState:
        """Velocities of a rigid motion with the base; accelerations consistent with it."""
        pose, vel, acc = self.base.pose(t), self.base.velocity(t), self.base.acceleration(t)
        h_b = angular_velocity_matrix(pose[3:])
        omega = h_b @ vel[3:]
        alpha = h_b @ acc[3:] + angular_velocity_matrix_rate(pose[3:], vel[3:]) @ vel[3:]

        def point_acc(p: Array) -> Array:
            arm = p - pose[:3]
            return acc[:3] + cross(alpha, arm) + cross(omega, cross(omega, arm))

        def body_uva(u: Array, inertia_ref: Array) -> Array:
            theta = u[3:]
            h = angular_velocity_matrix(theta)
            theta_dot = np.linalg.solve(h, omega)
            att = rotation_matrix(theta)
            j = att @ inertia_ref @ att.T
            # free bodies feel no net force yet: their accelerations follow Newton-Euler
            alpha_body = -np.linalg.solve(j, cross(omega, j @ omega))
            theta_dd = np.linalg.solve(
                h, alpha_body - angular_velocity_matrix_rate(theta, theta_dot) @ theta_dot)
            v = np.concatenate([vel[:3] + cross(omega, u[:3] - pose[:3]), theta_dot])
            return np.stack([u, v, np.concatenate([np.zeros(3), theta_dd])])

        d = self.data
        body = np.array([body_uva(u, d.body_inertia[b]) for b, u in enumerate(res.body_u)]
                        ).reshape(-1, 3, 6)
        platform = body_uva(res.platform_u, d.platform_inertia)
        hinge = np.zeros((len(d.hinge_frames), 3, 6))
        hinge[:, 0] = res.hinge_u
        for j in range(d.n_branches):
            # only the base-side hinges see an acceleration difference at the start
            h0 = d.branch_hinges[j][0]
            frame = rotation_matrix(pose[3:]) @ d.hinge_frames[h0]
            a_rel = -point_acc(res.states[j, 0, :3])
            hinge[h0, 2, :3] = frame.T @ a_rel
            hinge[h0, 2, 3:] = -frame.T @ alpha
        return ElementState(body, hinge, platform)

    def energy(self) -> dict[str, float]:
        """Kinetic, elastic and gravitational energy of the current state, J.

        Elastic energy is 1/2 y^T K y over all hinges, y = (d, phi) (1/2 d^T K d +
        1/2 phi^T K' phi for uncoupled hinges); gravity's
        potential is -m g . r_C over the free bodies.
        """
        d = self.data
        kinetic = 0.0
        gravity = 0.0
        bodies = [(d.body_mass[b], d.body_inertia[b], self.state.body[b])
                  for b in range(len(d.body_mass))]
        bodies.append((d.platform_mass, d.platform_inertia, self.state.platform))
        for mass, inertia_ref, uva in bodies:
            u, v = uva[0], uva[1]
            att = rotation_matrix(u[3:])
            omega = angular_velocity_matrix(u[3:]) @ v[3:]
            kinetic += 0.5 * mass * v[:3] @ v[:3] + 0.5 * omega @ (
                att @ inertia_ref @ att.T) @ omega
            gravity -= mass * d.gravity @ u[:3]
        deformation = self.state.hinge[:, 0]
        if d.all_diagonal:
            elastic = 0.5 * float(np.sum(d.hinge_stiffness * deformation**2))
        else:
            elastic = 0.5 * float(np.einsum("hi,hij,hj->", deformation,
                                            d.hinge_stiffness_matrix, deformation))
        return {"kinetic": float(kinetic), "elastic": elastic, "gravity": float(gravity),
                "total": float(kinetic + elastic + gravity)}

    # --------------------------------------------------------------- stepping
    def step(self, dt: float | None = None) -> dict[str, float]:
        """Advance one time step; return the outputs at the new time."""
        c = self.coefficients if dt is None else NewmarkCoefficients(
            dt, self.coefficients.beta, self.coefficients.gamma)
        t_new = self.time + c.dt
        pose = self.base.pose(t_new)
        forces = self._forces(t_new)
        if self._kernel is not None:
            self._kernel_steps(c, np.array([t_new]), np.asarray(pose, dtype=float)[None],
                               forces[None], np.array([-1], dtype=np.int64),
                               np.zeros((0, len(self.names))),
                               None)
            return self.current_outputs
        return self._step_numpy(c, t_new, pose, forces)

    def _step_numpy(self, c: NewmarkCoefficients, t_new: float, pose: Array, forces: Array
                    ) -> dict[str, float]:
        """One step of the numpy backend to t_new, the base at ``pose``, given forces."""
        st = self.state
        body_b, body_h = newmark_history(c, st.body[:, 0], st.body[:, 1], st.body[:, 2])
        hinge_b, hinge_h = newmark_history(c, st.hinge[:, 0], st.hinge[:, 1], st.hinge[:, 2])
        plat_b, plat_h = newmark_history(c, *st.platform)
        hist = History(body_b, body_h, hinge_h, plat_b, plat_h)
        prev = self._previous
        extrapolated = self.extrapolate and prev is not None and prev[4] == c.dt
        if extrapolated:
            assert prev is not None
            body_p = extrapolated_predictor(c, *np.moveaxis(st.body, 1, 0), prev[1])
            hinge_p = extrapolated_predictor(c, *np.moveaxis(st.hinge, 1, 0), prev[2])
            plat_p = extrapolated_predictor(c, *st.platform, prev[3])
            states = extrapolated_states(self.last.states, prev[0])
        else:
            body_p = newmark_predictor(c, *np.moveaxis(st.body, 1, 0))
            hinge_p = newmark_predictor(c, *np.moveaxis(st.hinge, 1, 0))
            plat_p = newmark_predictor(c, *st.platform)
            states = self.last.states
        est = Estimate(states, body_p[:, 3:], hinge_p[:, :3], hinge_p[:, 3:], plat_p[3:])
        pass_fn = _PASSES[self.transfer]
        res = pass_fn(self.data, est, hist, c.a0, c.a1, pose, forces)
        held = extrapolated and extrapolation_held(res.states, self.last.states,
                                                   prev[0])   # type: ignore[index]
        needed = HELD_STEPS * 2.0 ** self._failures
        if not held and self._held > needed:
            self._failures = min(self._failures + 1, MAX_DOUBLINGS)
        self._held = self._held + 1 if held else 0
        passes = 1 if held and self._held > needed else self.iterations
        for _ in range(passes - 1):
            res = pass_fn(self.data, _estimate_from(res), hist, c.a0, c.a1, pose, forces)
        self._passes += passes
        if not (np.all(np.isfinite(res.hinge_u)) and np.all(np.isfinite(res.body_u))):
            raise SimulationError(f"non-finite state at t = {t_new:.6g} s: the solver "
                                  f"diverged (try a smaller dt or more iterations)")
        new = ElementState(np.empty_like(st.body), np.empty_like(st.hinge),
                           np.empty_like(st.platform))
        for name, b, h, u in (("body", body_b, body_h, res.body_u),
                              ("hinge", hinge_b, hinge_h, res.hinge_u),
                              ("platform", plat_b, plat_h, res.platform_u)):
            v, a = newmark_update(c, u, b, h)
            getattr(new, name)[...] = np.stack([u, v, a], axis=-2)
        self._previous = (self.last.states, st.body[:, 2].copy(), st.hinge[:, 2].copy(),
                          st.platform[2].copy(), c.dt)
        self.state = new
        self.last = res
        self.time = t_new
        self.step_count += 1
        self.current_outputs = outputs_of(self.data, res, new.hinge[:, 1], forces)
        if abs(self.current_outputs["platform_z"] - pose[2]) > 10.0 * (
                abs(self.data.platform_com0[2]) + 1.0):
            raise SimulationError(f"the platform left the workspace at t = {t_new:.6g} s")
        return self.current_outputs

    def step_times(self, count: int, dt: float | None = None) -> Array:
        """(count,) times that the next ``count`` steps of dt (default the model's) reach, s.

        Accumulated one step after the other (cumsum adds in order), so they are the same
        floating-point numbers as ``step(dt)`` reaches when called count times.
        """
        size = self.coefficients.dt if dt is None else float(dt)
        return np.cumsum(np.concatenate([[self.time], np.full(count, size)]))[1:]

    def advance(self, poses: ArrayLike, forces: ArrayLike, dt: float | None = None
                ) -> dict[str, float]:
        """Advance len(poses) steps of dt (default the model's) with the given inputs.

        The same as that many calls of ``step(dt)`` whose base motion and actuator give
        ``poses[i]`` (m, rad) and ``forces[i]`` (N) at ``step_times(len(poses), dt)[i]``, the
        end of step i; ``base`` and ``actuator`` are not called. For a caller that evaluates
        its inputs at many steps at once (the FMU): a compiled backend runs all steps in one
        call, where a step() costs about two to three steps inside one call. A
        shorter last step is one ``step(dt_last)`` after this.

        Parameters
        ----------
        poses : (k, 6) base poses, m and rad (Simulation.base's convention)
        forces : (k, branches) actuator forces, N, tension positive
        dt : step size, s; default the model's (its cached Newmark coefficients)

        Returns the outputs at the new time (``current_outputs``). Raises ValueError for
        arrays of other shapes, SimulationError for non-finite forces (before any step) and
        as step() does for a diverging step (the state of the last good step kept).
        """
        c = self.coefficients if dt is None else NewmarkCoefficients(
            dt, self.coefficients.beta, self.coefficients.gamma)
        poses = np.ascontiguousarray(poses, dtype=float)
        forces = np.ascontiguousarray(forces, dtype=float)
        count, n = len(poses), self.data.n_branches
        if poses.shape != (count, 6) or forces.shape != (count, n):
            raise ValueError(f"advance needs poses (k, 6) and forces (k, {n}); got "
                             f"{poses.shape} and {forces.shape}")
        times = self.step_times(count, c.dt)
        if not np.all(np.isfinite(forces)):
            bad = int(np.argwhere(~np.isfinite(forces))[0, 0])
            raise SimulationError(
                f"actuator forces at t = {times[bad]:g} s: need {n} finite values, got "
                f"{forces[bad]!r}")
        if count == 0:
            return self.current_outputs
        if self._kernel is not None:
            self._kernel_steps(c, times, poses, forces, np.full(count, -1, dtype=np.int64),
                               np.zeros((0, len(self.names))), None)
            return self.current_outputs
        for t_new, pose, force in zip(times, poses, forces, strict=True):
            self._step_numpy(c, float(t_new), pose, force)
        return self.current_outputs

    def run(self, t_end: float | None = None, output_interval: float | None = None,
            progress: bool = False, record_states: bool = False,
            sink: SampleSink | None = None) -> SimulationResult:
        """Step from the current time to t_end (s), sampling every output_interval (s).

        sink : called with each new block of samples, in order, as (times (k,), outputs
            (k, len(names))), the first block holding the start; on the C backend each
            block is handled while the next steps run (the kernel releases the GIL), so
            that a writer's formatting costs no time. The arrays are the result's own:
            read, do not keep or change them.
        """
        s = self.model.solver
        t_end = s.t_end if t_end is None else t_end
        interval = s.output_interval if output_interval is None else output_interval
        dt = self.coefficients.dt
        n_steps = int(round((t_end - self.time) / dt))
        stride = max(1, int(round(interval / dt)))
        if self._kernel is not None:
            return self._run_kernel(n_steps, stride, progress, record_states, sink)
        times = [self.time]
        rows = [list(self.current_outputs.values())]
        states = [self.last.states.copy()] if record_states else []
        bar = _progress_bar(n_steps, "simulate") if progress else None
        bar_done = 0
        try:
            for i in range(1, n_steps + 1):
                self.step()
                if i % stride == 0 or i == n_steps:
                    times.append(self.time)
                    rows.append(list(self.current_outputs.values()))
                    if record_states:
                        states.append(self.last.states.copy())
                if bar is not None and (i % 100 == 0 or i == n_steps):
                    bar.update(i - bar_done)
                    bar_done = i
        finally:
            if bar is not None:
                bar.close()
        table = np.array(rows)
        if sink is not None:
            sink(np.array(times), table)
        outputs = {k: table[:, i] for i, k in enumerate(self.names)}
        return SimulationResult(np.array(times), outputs, list(self.names),
                                np.array(states) if record_states else None)


    # ------------------------------------------------------- compiled backend
    def _run_kernel(self, n_steps: int, stride: int, progress: bool, record_states: bool,
                    sink: SampleSink | None = None) -> SimulationResult:
        """Simulation.run on the compiled kernel: chunks of RUN_CHUNK steps per call.

        On the C backend, with a sink or more than one chunk, each chunk's steps run in a
        helper thread while this one hands the chunk before's samples to the sink and makes
        the next chunk's base poses and forces (the kernel does not hold the GIL).
        """
        # the times the numpy path reaches by adding dt step after step (cumsum adds in
        # order, so they are the same floating-point numbers)
        times = np.cumsum(np.concatenate([[self.time], np.full(n_steps, self.coefficients.dt)]))
        index = np.arange(1, n_steps + 1)
        sampled = (index % stride == 0) | (index == n_steps)
        n_samples = int(sampled.sum())
        rows = np.full(n_steps, -1, dtype=np.int64)
        rows[sampled] = np.arange(n_samples)
        table = np.empty((1 + n_samples, len(self.names)))
        table[0] = list(self.current_outputs.values())
        sample_times = np.concatenate([[times[0]], times[1:][sampled]])
        sampled_before = np.concatenate([[0], np.cumsum(sampled)])
        states = None
        if record_states:
            states = np.empty((1 + n_samples,) + self.last.states.shape)
            states[0] = self.last.states
        bar = _progress_bar(n_steps, "simulate") if progress else None
        pool = None
        if self.backend == "c" and (sink is not None or n_steps > RUN_CHUNK):
            # imported here: concurrent.futures (and the logging it imports) would add to
            # the start-up of every process
            from concurrent.futures import ThreadPoolExecutor

            pool = ThreadPoolExecutor(1, thread_name_prefix="isolator-tmm-steps")
        done = 0        # table rows handed to the sink

        def hand_over(upto: int) -> None:
            nonlocal done
            if sink is not None and upto > done:
                sink(sample_times[done:upto], table[done:upto])
                done = upto

        def inputs(start: int) -> tuple:
            """_kernel_steps's arguments for the chunk from step ``start``."""
            t = times[start + 1:min(start + RUN_CHUNK, n_steps) + 1]
            return (self.coefficients, t, _base_poses(self.base, t), self._forces_at(t),
                    rows[start:start + len(t)], table[1:],
                    None if states is None else states[1:])

        try:
            starts = range(0, n_steps, RUN_CHUNK)
            chunk = inputs(0) if n_steps > 0 else None
            for start in starts:
                ready = 1 + int(sampled_before[start])   # table rows of the steps before
                later = start + RUN_CHUNK
                if pool is None:
                    hand_over(ready)
                    self._kernel_steps(*chunk)
                    chunk = inputs(later) if later < n_steps else None
                else:
                    # the samples before and the next chunk's inputs are made while the
                    # chunk steps; an error in them is raised once the chunk is done.
                    # They wait until the helper holds the GIL and is on its way into the
                    # kernel (which releases it): else this thread's Python would hold the
                    # GIL first and the kernel would start only after it
                    started = threading.Event()
                    future = pool.submit(_signal_then, started, self._kernel_steps, *chunk)
                    started.wait()
                    try:
                        hand_over(ready)
                        chunk = inputs(later) if later < n_steps else None
                    finally:
                        future.result()
                if bar is not None:
                    bar.update(min(later, n_steps) - start)
            hand_over(len(table))
        finally:
            if pool is not None:
                pool.shutdown()
            if bar is not None:
                bar.close()
        outputs = {k: table[:, i].copy() for i, k in enumerate(self.names)}
        return SimulationResult(sample_times, outputs, list(self.names), states)

    def _forces_at(self, times: Array) -> Array:
        """(len(times), branches) actuator forces, checked as _forces checks one time."""
        if self._constant_forces is not None:
            return np.broadcast_to(self._constant_forces, (len(times), self.data.n_branches))
        values = [np.asarray(self.actuator(t), dtype=float) for t in times]
        n = self.data.n_branches
        for t, f in zip(times, values, strict=True):
            if f.shape != (n,) or not np.all(np.isfinite(f)):
                self._forces(float(t))   # raises with the message of a single step
        return np.array(values).reshape(len(times), n)

    def _kernel_steps(self, c: NewmarkCoefficients, times: Array, poses: Array,
                      forces: Array, rows: Array, samples: Array,
                      sample_states: Array | None) -> None:
        """Run the compiled steps to times[-1]; update time, state, last and outputs.

        rows[i] >= 0 sends the outputs after step i to samples[rows[i]] (and the state
        vectors to sample_states). Raises SimulationError as Simulation.step does.
        """
        kernel = self._kernel
        kernel.load(self.last)
        st = self.state
        body = np.array(st.body, dtype=float, order="C")
        hinge = np.array(st.hinge, dtype=float, order="C")
        platform = np.array(st.platform, dtype=float, order="C")
        if sample_states is None:
            sample_states = np.zeros((0,) + self.last.states.shape)
        status, done = kernel.run(
            body, hinge, platform, float(c.dt), float(c.beta), float(c.gamma),
            int(self.iterations), np.ascontiguousarray(poses, dtype=float),
            np.ascontiguousarray(forces, dtype=float), np.ascontiguousarray(rows),
            samples, sample_states, 10.0 * (abs(self.data.platform_com0[2]) + 1.0))
        if done > 0:
            self.state = ElementState(body, hinge, platform)
            self.last = kernel.result()
            self.time = float(times[done - 1])
            self.step_count += done
            self.current_outputs = dict(zip(self.names, map(float, kernel.outputs()),
                                            strict=True))
        if status == kernel.NON_FINITE:
            t_fail = float(times[done])
            raise SimulationError(f"non-finite state at t = {t_fail:.6g} s: the solver "
                                  f"diverged (try a smaller dt or more iterations)")
        if status == kernel.LEFT_WORKSPACE:
            raise SimulationError(f"the platform left the workspace at t = {self.time:.6g} s")


def _signal_then(event: threading.Event, function: Callable[..., None], *args: object) -> None:
    """Set event, then call function(*args): for a helper thread whose start the caller
    waits for."""
    event.set()
    function(*args)


def _base_poses(base: BaseMotion, times: Array) -> Array:
    """(len(times), 6) base poses, as base.pose(t) gives them one time at a time.

    A motion with a vectorised ``poses(times)`` method is asked once; the harmonic and
    static motions of excitation.py are evaluated here with the same formula at once; any
    other motion is called per time.
    """
    many = getattr(base, "poses", None)
    if callable(many):
        return np.asarray(many(times), dtype=float).reshape(len(times), 6)
    if type(base) is HarmonicBaseMotion:
        return np.asarray(base.offset) + np.asarray(base.amplitude) * np.sin(
            base.omega * times[:, None] + np.asarray(base.phase))
    if type(base) is StaticBase:
        return np.broadcast_to(base.pose(0.0), (len(times), 6))
    return np.array([base.pose(t) for t in times], dtype=float).reshape(len(times), 6)


def _progress_bar(total: int, label: str):  # type: ignore[no-untyped-def]
    from .progress import ProgressBar

    return ProgressBar(total, label)


def simulate(model: IsolatorModel, base: BaseMotion | None = None,
             actuator: ActuatorForces | None = None, *, progress: bool = False,
             record_states: bool = False, layout: Layout | None = None,
             backend: str | None = None, sink: SampleSink | None = None) -> SimulationResult:
    """Run the model from static equilibrium to ``model.solver.t_end``.

    Base motion defaults to the paper's eq. (22); outputs are sampled every
    ``model.solver.output_interval``. backend as for :class:`Simulation`, sink as for
    :meth:`Simulation.run`.
    """
    sim = Simulation(model, base, actuator, layout, backend)
    return sim.run(progress=progress, record_states=record_states, sink=sink)


def static_equilibrium(model: IsolatorModel, base_pose: Array | None = None,
                       layout: Layout | None = None, platform_wrench: Array | None = None,
                       transfer: str = "plain") -> dict[str, float]:
    """Static equilibrium under gravity: the MODEL.md outputs (m, rad, N).

    platform_wrench : (6,) optional external dead load on the platform, inertial axes:
        force (N) at its centre of mass, then moment (N m).
    transfer : as for :class:`Simulation` (the numpy pass: :func:`solve_static`).
    """
    layout = layout if layout is not None else build_layout(model)
    data = assembly_data(layout)
    pose = np.zeros(6) if base_pose is None else np.asarray(base_pose, dtype=float)
    forces = model_actuator_forces(model, data.n_branches)
    res = solve_static(data, pose, forces, platform_wrench=platform_wrench,
                       transfer=transfer)
    return outputs_of(data, res, np.zeros((len(data.hinge_frames), 6)), forces)
