"""Independent reference solver: Newton-Euler equations of the free rigid bodies.

This is the project's second formulation of the benchmark model (MODEL.md), written
without any of the transfer-matrix code so that the two can check each other. Every free
body carries its own absolute coordinates; the spring-damper hinges are force elements
between them; the resulting stiff ODE is integrated by scipy's Radau method.

State of each free body (12 numbers, SI units):

- ``u``   (m): displacement of the centre of mass from its reference position,
- ``psi`` (rad): rotation vector of its orientation, A = exp(psi),
- ``v``   (m/s): velocity of the centre of mass, inertial frame,
- ``w``   (rad/s): angular velocity, inertial frame.

The state vector is ``[u_0..u_{n-1}, psi_0.., v_0.., w_0..]`` flattened, i.e. shape
``(12 n,)`` and viewable as ``(4, n, 3)``.

Hinge law (MODEL.md, Hinges), for a hinge with reference frame R0 between an input body
I (base side) and an output body O: phi = log(R0^T A_I^T A_O R0), mid frame
F = A_I R0 exp(phi/2), d = F^T (r_Opt - r_Ipt); the local force and moment on O are
f = -(K d + C d_dot) - f_act e_z and tau = -(K' phi + C' phi_dot), applied at the hinge
midpoint in the mid frame, and the opposite on I.

Displacements are carried instead of absolute positions, and A - I instead of A, so that
the 1e7 N/m hinges see their micrometre stretches without the round-off of 0.1 m
coordinates (METHOD.md, Known pitfalls).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from ..excitation import BaseMotion
from ..layout import HingeSpec, Layout, RigidBodySpec, output_names

Array = NDArray[np.float64]
ActuatorFunction = Callable[[float], ArrayLike]

BASE = -1
"""Body index that stands for the prescribed base in hinge connectivity."""

# Below this angle (rad) the SO(3) coefficients use their Taylor series: the closed forms
# divide by theta and lose digits; the series' first omitted term is ~theta^6 < 1e-18.
_SERIES_ANGLE = 1e-3

# Characteristic magnitudes of u (m), psi (rad), v (m/s), w (rad/s) that turn rtol into
# the default absolute tolerances; they are the paper case's base amplitude and velocity.
_STATE_SCALES = (1e-2, 1e-2, 1e-1, 1e-1)


# --------------------------------------------------------------------------------------
# SO(3) helpers, batched over leading axes (shape (..., 3) vectors, (..., 3, 3) matrices)
# --------------------------------------------------------------------------------------


def _skew(v: Array) -> Array:
    """Cross-product matrices of vectors v (..., 3) -> (..., 3, 3)."""
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def _so3_coefficients(v: Array) -> tuple[Array, Array, Array, Array]:
    """Scalar coefficients of the rotation vectors v (..., 3).

    Returns
    -------
    sinc, a, b, c : arrays of shape v.shape[:-1]
        sin(t)/t, (1 - cos t)/t^2, (t - sin t)/t^3 and 1/t^2 - (1 + cos t)/(2 t sin t),
        t = |v| in rad, so that exp(v) = I + sinc [v] + a [v]^2,
        Jr(v) = I - a [v] + b [v]^2 and Jr(v)^-1 = I + [v]/2 + c [v]^2.
    """
    t = np.linalg.norm(v, axis=-1)
    small = t < _SERIES_ANGLE
    ts = np.where(small, 1.0, t)
    t2 = t * t
    sinc = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(ts) / ts)
    a = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0,
                 2.0 * np.sin(0.5 * ts) ** 2 / ts**2)
    b = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0,
                 (ts - np.sin(ts)) / ts**3)
    c = np.where(small, 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0,
                 (1.0 - 0.5 * ts / np.tan(0.5 * ts)) / ts**2)
    return sinc, a, b, c


def _expm1_so3(v: Array) -> Array:
    """exp(v) - I for rotation vectors v (..., 3), accurate for small angles."""
    sinc, a, _, _ = _so3_coefficients(v)
    s = _skew(v)
    return sinc[..., None, None] * s + a[..., None, None] * (s @ s)


def _log_so3_from_expm1(e: Array) -> Array:
    """Rotation vector of R = I + e, e (..., 3, 3); valid for angles below pi/2.

    Working from e = R - I instead of R keeps the small angles of the hinges exact.
    """
    w = 0.5 * np.stack(
        [e[..., 2, 1] - e[..., 1, 2], e[..., 0, 2] - e[..., 2, 0], e[..., 1, 0] - e[..., 0, 1]],
        -1,
    )
    sin_t = np.linalg.norm(w, axis=-1)
    cos_t = 1.0 + 0.5 * np.trace(e, axis1=-2, axis2=-1)
    t = np.arctan2(sin_t, cos_t)
    ratio = np.where(sin_t > 0.0, t / np.where(sin_t > 0.0, sin_t, 1.0), 1.0)
    return ratio[..., None] * w


def _cross(a: Array, b: Array) -> Array:
    return np.cross(a, b)


def _matvec(m: Array, v: Array) -> Array:
    return np.einsum("...ij,...j->...i", m, v)


def _tmatvec(m: Array, v: Array) -> Array:
    return np.einsum("...ji,...j->...i", m, v)


def euler_zyx_matrix(angles: ArrayLike) -> Array:
    """A = Rz(theta_z) Ry(theta_y) Rx(theta_x) of angles (theta_x, theta_y, theta_z), rad."""
    tx, ty, tz = np.asarray(angles, dtype=float)
    return Rotation.from_euler("ZYX", [tz, ty, tx]).as_matrix()


def euler_zyx_rates_to_omega(angles: ArrayLike, rates: ArrayLike) -> Array:
    """Inertial angular velocity (rad/s) of Rz Ry Rx from the angle rates (rad/s).

    The three rotation axes in inertial axes are e_z, Rz e_y and Rz Ry e_x.
    """
    _, ty, tz = np.asarray(angles, dtype=float)
    sy, cy, sz, cz = np.sin(ty), np.cos(ty), np.sin(tz), np.cos(tz)
    h = np.array([[cy * cz, -sz, 0.0], [cy * sz, cz, 0.0], [-sy, 0.0, 1.0]])
    return h @ np.asarray(rates, dtype=float)


def angles_zyx(a: Array) -> Array:
    """(theta_x, theta_y, theta_z) of A = Rz Ry Rx, rad; a of shape (..., 3, 3)."""
    zyx = Rotation.from_matrix(a.reshape(-1, 3, 3)).as_euler("ZYX")
    return zyx[:, ::-1].reshape(*a.shape[:-2], 3)


# --------------------------------------------------------------------------------------
# The model as arrays
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FreeBodySystem:
    """Free rigid bodies joined by spring-damper hinges, as arrays for vectorised loads.

    Attributes
    ----------
    mass : (n,) array, kg
    inertia : (n, 3, 3) array, kg m^2, about the CM in reference (inertial) axes.
    inertia_inv : (n, 3, 3) array, 1/(kg m^2)
    com : (n, 3) array, m, reference CM positions.
    gravity : (3,) array, m/s^2
    hinge_in, hinge_out : (h,) int arrays, body index of each hinge's input and output;
        ``BASE`` (-1) is the prescribed base.
    s_in, s_out : (h, 3) arrays, m, attachment points relative to the CM of the attached
        body in body axes (relative to the base frame origin for the base).
    frame : (h, 3, 3) array, hinge reference frames R0, columns x_l, y_l, z_l.
    stiffness, damping : (h, 6) arrays, N/m, N m/rad; N s/m, N m s/rad.
    actuator : (h,) int array, actuator index along z_l, or -1.
    n_actuators : int
    """

    mass: Array
    inertia: Array
    inertia_inv: Array
    com: Array
    gravity: Array
    hinge_in: NDArray[np.int_]
    hinge_out: NDArray[np.int_]
    s_in: Array
    s_out: Array
    frame: Array
    stiffness: Array
    damping: Array
    actuator: NDArray[np.int_]
    n_actuators: int

    @property
    def n_bodies(self) -> int:
        return int(self.mass.size)

    @property
    def n_hinges(self) -> int:
        return int(self.hinge_in.size)

    @property
    def n_states(self) -> int:
        return 12 * self.n_bodies

    @classmethod
    def from_parts(cls, bodies: Sequence[RigidBodySpec], hinges: Sequence[HingeSpec],
                   inputs: Sequence[int], outputs: Sequence[int], gravity: ArrayLike,
                   n_actuators: int = 0) -> FreeBodySystem:
        """Build from body and hinge specs and each hinge's input/output body index.

        Parameters
        ----------
        bodies : free rigid bodies; their frames are parallel to the inertial frame at
            the reference configuration.
        hinges : spring-damper hinges; at ``hinge.position`` both attachment points
            coincide in the reference configuration.
        inputs, outputs : body index per hinge (``BASE`` for the prescribed base).
        gravity : (3,) m/s^2
        n_actuators : number of actuator forces the hinges' ``actuator`` indices refer to.
        """
        com = np.array([b.com for b in bodies], dtype=float).reshape(-1, 3)
        inertia = np.array([b.inertia for b in bodies], dtype=float).reshape(-1, 3, 3)
        pos = np.array([h.position for h in hinges], dtype=float).reshape(-1, 3)
        hin = np.asarray(inputs, dtype=int)
        hout = np.asarray(outputs, dtype=int)
        if hin.shape != (len(hinges),) or hout.shape != (len(hinges),):
            raise ValueError("inputs and outputs need one body index per hinge")
        for name, idx in (("inputs", hin), ("outputs", hout)):
            if np.any((idx < BASE) | (idx >= len(bodies))):
                raise ValueError(f"{name}: body indices must lie in -1..{len(bodies) - 1}")
        if np.any(hout == BASE):
            raise ValueError("outputs: the base can only be a hinge's input")
        actuator = np.array([h.actuator for h in hinges], dtype=int)
        if np.any(actuator >= n_actuators):
            raise ValueError(f"hinge actuator index >= n_actuators = {n_actuators}")

        def offset(idx: NDArray[np.int_]) -> Array:
            return pos - np.where((idx == BASE)[:, None], 0.0, com[np.maximum(idx, 0)])

        return cls(
            mass=np.array([b.mass for b in bodies], dtype=float),
            inertia=inertia,
            inertia_inv=np.linalg.inv(inertia),
            com=com,
            gravity=np.asarray(gravity, dtype=float).reshape(3),
            hinge_in=hin,
            hinge_out=hout,
            s_in=offset(hin),
            s_out=offset(hout),
            frame=np.array([h.frame for h in hinges], dtype=float).reshape(-1, 3, 3),
            stiffness=np.array([h.stiffness for h in hinges], dtype=float).reshape(-1, 6),
            damping=np.array([h.damping for h in hinges], dtype=float).reshape(-1, 6),
            actuator=actuator,
            n_actuators=int(n_actuators),
        )


@dataclass(frozen=True)
class LayoutSystem:
    """A :class:`FreeBodySystem` built from a Layout, with the indices the outputs need.

    Attributes
    ----------
    system : the free bodies and hinges.
    platform : body index of the platform.
    motor_hinges : (branches,) hinge indices of the motor hinges, in branch order.
    lower_hinges : (branches,) hinge indices of the hinges on the base, in branch order.
    """

    system: FreeBodySystem
    platform: int
    motor_hinges: NDArray[np.int_]
    lower_hinges: NDArray[np.int_]

    @property
    def n_branches(self) -> int:
        return int(self.motor_hinges.size)


def system_from_layout(layout: Layout) -> LayoutSystem:
    """Bodies: branch i's lower half 2i, upper half 2i+1, the platform last.

    Hinges: branch i's lower, motor and upper hinge are 3i, 3i+1 and 3i+2.
    """
    bodies: list[RigidBodySpec] = []
    hinges: list[HingeSpec] = []
    inputs: list[int] = []
    outputs: list[int] = []
    n = len(layout.branches)
    platform = 2 * n
    for i, branch in enumerate(layout.branches):
        bodies += list(branch.bodies)
        hinges += list(branch.hinges)
        inputs += [BASE, 2 * i, 2 * i + 1]
        outputs += [2 * i, 2 * i + 1, platform]
    bodies.append(layout.platform)
    system = FreeBodySystem.from_parts(bodies, hinges, inputs, outputs, layout.gravity,
                                       n_actuators=n)
    return LayoutSystem(system, platform, 3 * np.arange(n) + 1, 3 * np.arange(n))


# --------------------------------------------------------------------------------------
# Base, hinge kinematics and loads (batched over a leading axis k of states)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BaseState:
    """Pose and velocity of the base frame: r (m), A - I, v (m/s), w (rad/s) inertial."""

    r: Array
    expm1: Array
    v: Array
    w: Array

    @classmethod
    def at(cls, base: BaseMotion, t: float, moving: bool = True) -> BaseState:
        """The base at time t (s); moving=False drops its velocity (static problems)."""
        pose = np.asarray(base.pose(t), dtype=float)
        expm1 = euler_zyx_matrix(pose[3:]) - np.eye(3)
        if not moving:
            return cls(pose[:3], expm1, np.zeros(3), np.zeros(3))
        rate = np.asarray(base.velocity(t), dtype=float)
        return cls(pose[:3], expm1, rate[:3], euler_zyx_rates_to_omega(pose[3:], rate[3:]))

    @classmethod
    def from_pose(cls, pose: ArrayLike) -> BaseState:
        """A base at rest at pose (x, y, z in m, theta_x, theta_y, theta_z in rad)."""
        p = np.asarray(pose, dtype=float).reshape(6)
        return cls(p[:3], euler_zyx_matrix(p[3:]) - np.eye(3), np.zeros(3), np.zeros(3))


@dataclass(frozen=True)
class HingeLoads:
    """Kinematics and loads of every hinge for a batch of k states (leading axis).

    Attributes
    ----------
    d, d_dot : (k, h, 3) local relative translation (m) and its rate (m/s).
    phi, phi_dot : (k, h, 3) relative rotation vector (rad) and its rate (rad/s).
    f, tau : (k, h, 3) local force (N) and moment (N m) on the output body.
    frame : (k, h, 3, 3) mid frames F.
    body_force, body_moment : (k, n + 1, 3) resultant hinge force (N) and moment about
        the CM (N m) on every free body, inertial axes; the last entry is the base, whose
        moment is taken about the base frame's origin.
    """

    d: Array
    d_dot: Array
    phi: Array
    phi_dot: Array
    f: Array
    tau: Array
    frame: Array
    body_force: Array
    body_moment: Array


def _split_state(y: Array, n: int) -> tuple[Array, Array, Array, Array]:
    """(k, 12 n) states -> u, psi, v, w each (k, n, 3)."""
    s = y.reshape(y.shape[0], 4, n, 3)
    return s[:, 0], s[:, 1], s[:, 2], s[:, 3]


def hinge_loads(sys: FreeBodySystem, base: BaseState, y: Array,
                actuator_forces: Array | None = None) -> HingeLoads:
    """Hinge kinematics and the loads they put on the bodies.

    Parameters
    ----------
    sys : the system.
    base : pose and velocity of the base.
    y : (k, 12 n) batch of states.
    actuator_forces : (n_actuators,) N, tension positive, or None for zero.

    Returns
    -------
    HingeLoads
    """
    k, n = y.shape[0], sys.n_bodies
    u, psi, v, w = _split_state(y, n)
    eye = np.eye(3)

    # The base is appended as body n so that index -1 picks it up.
    e_all = np.concatenate([_expm1_so3(psi), np.broadcast_to(base.expm1, (k, 1, 3, 3))], 1)
    u_all = np.concatenate([u, np.broadcast_to(base.r, (k, 1, 3))], 1)
    v_all = np.concatenate([v, np.broadcast_to(base.v, (k, 1, 3))], 1)
    w_all = np.concatenate([w, np.broadcast_to(base.w, (k, 1, 3))], 1)
    i_idx, o_idx = sys.hinge_in, sys.hinge_out
    e_i, e_o = e_all[:, i_idx], e_all[:, o_idx]
    a_i, a_o = eye + e_i, eye + e_o
    w_i, w_o = w_all[:, i_idx], w_all[:, o_idx]

    # Attachment points coincide at reference (c_ref + s equal for I and O), so the
    # stretch is a sum of small terms only.
    lever_i, lever_o = _matvec(a_i, sys.s_in), _matvec(a_o, sys.s_out)
    dr = u_all[:, o_idx] - u_all[:, i_idx] + _matvec(e_o, sys.s_out) - _matvec(e_i, sys.s_in)
    dv = (v_all[:, o_idx] + _cross(w_o, lever_o)) - (v_all[:, i_idx] + _cross(w_i, lever_i))

    r0 = sys.frame
    rel_world = np.swapaxes(e_i, -1, -2) + e_o + np.swapaxes(e_i, -1, -2) @ e_o
    phi = _log_so3_from_expm1(np.swapaxes(r0, -1, -2) @ rel_world @ r0)
    _, _, _, c_phi = _so3_coefficients(phi)
    w_rel = _tmatvec(r0, _tmatvec(a_o, w_o - w_i))
    phi_x_w = _cross(phi, w_rel)
    phi_dot = w_rel + 0.5 * phi_x_w + c_phi[..., None] * _cross(phi, phi_x_w)

    half = 0.5 * phi
    _, a_h, b_h, _ = _so3_coefficients(half)
    frame = a_i @ r0 @ (eye + _expm1_so3(half))
    hdot = 0.5 * phi_dot
    h_x_hdot = _cross(half, hdot)
    jr_hdot = hdot - a_h[..., None] * h_x_hdot + b_h[..., None] * _cross(half, h_x_hdot)
    w_frame = w_i + _matvec(frame, jr_hdot)

    d = _tmatvec(frame, dr)
    d_dot = _tmatvec(frame, dv - _cross(w_frame, dr))
    kt, kr = sys.stiffness[:, :3], sys.stiffness[:, 3:]
    ct, cr = sys.damping[:, :3], sys.damping[:, 3:]
    f = -(kt * d + ct * d_dot)
    if actuator_forces is not None and sys.n_actuators:
        fa = np.asarray(actuator_forces, dtype=float).reshape(sys.n_actuators)
        act = sys.actuator
        f[..., 2] -= np.where(act >= 0, fa[np.maximum(act, 0)], 0.0)
    tau = -(kr * phi + cr * phi_dot)

    force = _matvec(frame, f)
    moment = _matvec(frame, tau)
    # Both loads act at the midpoint r_M = r_Ipt + dr/2 = r_Opt - dr/2.
    moment_o = moment + _cross(lever_o - 0.5 * dr, force)
    moment_i = -moment - _cross(lever_i + 0.5 * dr, force)
    body_force = np.zeros((k, n + 1, 3))
    body_moment = np.zeros((k, n + 1, 3))
    np.add.at(body_force, (slice(None), o_idx), force)
    np.add.at(body_force, (slice(None), i_idx), -force)
    np.add.at(body_moment, (slice(None), o_idx), moment_o)
    np.add.at(body_moment, (slice(None), i_idx), moment_i)
    return HingeLoads(d, d_dot, phi, phi_dot, f, tau, frame, body_force, body_moment)


def state_derivative(sys: FreeBodySystem, base: BaseState, y: Array,
                     actuator_forces: Array | None = None) -> Array:
    """Time derivative of a batch of states y (k, 12 n); same shape, SI units per second."""
    n = sys.n_bodies
    _, psi, v, w = _split_state(y, n)
    loads = hinge_loads(sys, base, y, actuator_forces)
    acc = loads.body_force[:, :n] / sys.mass[:, None] + sys.gravity
    a = np.eye(3) + _expm1_so3(psi)
    # J = A J_ref A^T, applied and inverted through the body axes.
    jw = _matvec(a, _matvec(sys.inertia, _tmatvec(a, w)))
    rhs = loads.body_moment[:, :n] - _cross(w, jw)
    alpha = _matvec(a, _matvec(sys.inertia_inv, _tmatvec(a, rhs)))
    # omega = Jl(psi) psi_dot for A = exp(psi); Jl^-1(psi) = I - [psi]/2 + c [psi]^2.
    _, _, _, c_psi = _so3_coefficients(psi)
    psi_x_w = _cross(psi, w)
    psi_dot = w - 0.5 * psi_x_w + c_psi[..., None] * _cross(psi, psi_x_w)
    out = np.stack([v, psi_dot, acc, alpha], 1)
    return out.reshape(y.shape)


def pack_state(u: ArrayLike, psi: ArrayLike, v: ArrayLike, w: ArrayLike) -> Array:
    """State vector (12 n,) from per-body u (m), psi (rad), v (m/s), w (rad/s), each (n, 3)."""
    return np.stack([np.asarray(x, dtype=float) for x in (u, psi, v, w)]).reshape(-1)


def unpack_state(y: ArrayLike, n: int) -> tuple[Array, Array, Array, Array]:
    """Inverse of :func:`pack_state`: u, psi, v, w each (n, 3)."""
    u, psi, v, w = _split_state(np.asarray(y, dtype=float).reshape(1, -1), n)
    return u[0], psi[0], v[0], w[0]


def mechanical_energy(sys: FreeBodySystem, base: BaseState, y: ArrayLike) -> float:
    """Kinetic energy plus hinge spring energy (J); gravity's potential is not included.

    Spring energy per hinge: 1/2 d^T K d + 1/2 phi^T K' phi.
    """
    y2 = np.asarray(y, dtype=float).reshape(1, -1)
    _, psi, v, w = _split_state(y2, sys.n_bodies)
    a = np.eye(3) + _expm1_so3(psi[0])
    w_body = _tmatvec(a, w[0])
    kinetic = 0.5 * float(sys.mass @ np.sum(v[0] ** 2, axis=-1))
    kinetic += 0.5 * float(np.sum(w_body * _matvec(sys.inertia, w_body)))
    loads = hinge_loads(sys, base, y2)
    spring = 0.5 * float(np.sum(sys.stiffness[:, :3] * loads.d[0] ** 2))
    spring += 0.5 * float(np.sum(sys.stiffness[:, 3:] * loads.phi[0] ** 2))
    return kinetic + spring


# --------------------------------------------------------------------------------------
# Static equilibrium and initial state
# --------------------------------------------------------------------------------------


def _static_residual(sys: FreeBodySystem, base: BaseState, x: Array,
                     actuator_forces: Array | None) -> Array:
    """Force (N) and moment (N m) residuals, (k, 6 n), of positions x (k, 6 n) at rest."""
    k, n = x.shape[0], sys.n_bodies
    y = np.concatenate([x, np.zeros((k, 6 * n))], 1)
    loads = hinge_loads(sys, base, y, actuator_forces)
    force = loads.body_force[:, :n] + sys.mass[:, None] * sys.gravity
    return np.concatenate([force.reshape(k, -1), loads.body_moment[:, :n].reshape(k, -1)], 1)


def solve_equilibrium(sys: FreeBodySystem, base: BaseState,
                      actuator_forces: Array | None = None, tol: float = 1e-11,
                      max_iter: int = 30) -> Array:
    """Static equilibrium positions: Newton's method on the force and moment residuals.

    Parameters
    ----------
    sys : the system.
    base : the base pose (its velocity is ignored).
    actuator_forces : (n_actuators,) N, or None.
    tol : N and N m; iteration stops once the largest residual is below it. If it is
        not reached in max_iter iterations (round-off floor), the best iterate is kept
        when its residual is below 100 tol; otherwise RuntimeError.
    max_iter : Newton iterations at most.

    Returns
    -------
    (12 n,) state at rest: the equilibrium u, psi and zero velocities.
    """
    n = sys.n_bodies
    base = BaseState(base.r, base.expm1, np.zeros(3), np.zeros(3))
    # Start from the base's rigid displacement of the reference configuration.
    a_base = np.eye(3) + base.expm1
    u0 = base.r + _matvec(base.expm1, sys.com)
    psi0 = np.broadcast_to(Rotation.from_matrix(a_base).as_rotvec(), (n, 3))
    x = np.concatenate([u0.reshape(-1), psi0.reshape(-1)])
    step = 1e-8  # m and rad: the force law is nearly linear, so truncation is negligible
    best, x_best = np.inf, x
    for _ in range(max_iter):
        batch = np.vstack([x, x + step * np.eye(6 * n)])
        res = _static_residual(sys, base, batch, actuator_forces)
        size = float(np.max(np.abs(res[0])))
        if size < best:
            best, x_best = size, x
        if size < tol:
            break
        jac = (res[1:] - res[0]).T / step
        x = x - np.linalg.solve(jac, res[0])
    if best > 100.0 * tol:
        raise RuntimeError(f"static equilibrium did not converge: residual {best:.3g} N")
    x = x_best
    return np.concatenate([x, np.zeros(6 * n)])


def rigid_initial_state(sys: FreeBodySystem, base: BaseMotion, t0: float,
                        y_static: Array) -> Array:
    """Bodies at y_static's positions, all moving with the base as one rigid body at t0."""
    n = sys.n_bodies
    b = BaseState.at(base, t0)
    u, psi, _, _ = unpack_state(y_static, n)
    lever = sys.com + u - b.r
    v = b.v + _cross(np.broadcast_to(b.w, (n, 3)), lever)
    return pack_state(u, psi, v, np.broadcast_to(b.w, (n, 3)))


# --------------------------------------------------------------------------------------
# Time integration
# --------------------------------------------------------------------------------------


def default_atol(sys: FreeBodySystem, rtol: float) -> Array:
    """Absolute tolerances (12 n,): rtol times the characteristic state magnitudes."""
    scales = np.repeat(np.asarray(_STATE_SCALES), 3 * sys.n_bodies)
    return rtol * scales


def integrate(sys: FreeBodySystem, base: BaseMotion, t_eval: ArrayLike, y0: ArrayLike,
              actuator: ActuatorFunction | None = None, rtol: float = 1e-10,
              atol: float | ArrayLike | None = None) -> Array:
    """Integrate the Newton-Euler equations with Radau from t_eval[0].

    Parameters
    ----------
    sys : the system.
    base : prescribed base motion.
    t_eval : (m,) increasing output times, s; integration starts at t_eval[0].
    y0 : (12 n,) state at t_eval[0].
    actuator : t -> (n_actuators,) forces in N, or None for none.
    rtol : relative tolerance of Radau.
    atol : absolute tolerance(s); None gives :func:`default_atol`.

    Returns
    -------
    (m, 12 n) states at t_eval.
    """
    t = np.asarray(t_eval, dtype=float)
    if t.ndim != 1 or t.size < 1 or np.any(np.diff(t) <= 0):
        raise ValueError("t_eval: need a 1-D array of strictly increasing times")
    y0 = np.asarray(y0, dtype=float).reshape(-1)
    if y0.size != sys.n_states or not np.all(np.isfinite(y0)):
        raise ValueError(f"y0: need {sys.n_states} finite values")
    if t.size == 1:
        return y0[None, :]
    tol = default_atol(sys, rtol) if atol is None else atol

    def fun(time: float, y: Array) -> Array:
        b = BaseState.at(base, time)
        fa = None if actuator is None else actuator(time)
        fa = None if fa is None else np.asarray(fa, dtype=float)
        # Radau's finite-difference Jacobian hands over all columns at once: (n, k).
        batch = y.T if y.ndim == 2 else y[None, :]
        dy = state_derivative(sys, b, batch, fa)
        return dy.T if y.ndim == 2 else dy[0]

    sol = solve_ivp(fun, (t[0], t[-1]), y0, method="Radau", t_eval=t, rtol=rtol,
                    atol=tol, vectorized=True)
    if sol.status != 0:
        raise RuntimeError(f"Newton-Euler integration failed: {sol.message}")
    return sol.y.T


# --------------------------------------------------------------------------------------
# Outputs of a Layout (MODEL.md names)
# --------------------------------------------------------------------------------------


def layout_outputs(ls: LayoutSystem, base: BaseState, y: Array,
                   actuator_forces: Array | None = None) -> dict[str, Array]:
    """MODEL.md outputs of a batch of states y (k, 12 n), each a (k,) array."""
    sys = ls.system
    loads = hinge_loads(sys, base, y, actuator_forces)
    u, psi, _, _ = _split_state(y, sys.n_bodies)
    p = ls.platform
    position = sys.com[p] + u[:, p]
    angles = angles_zyx(np.eye(3) + _expm1_so3(psi[:, p]))
    out: dict[str, Array] = {}
    for j, c in enumerate("xyz"):
        out[f"platform_{c}"] = position[:, j]
    for j, c in enumerate(("rx", "ry", "rz")):
        out[f"platform_{c}"] = angles[:, j]
    for i, h in enumerate(ls.motor_hinges):
        out[f"branch{i + 1}_stroke"] = loads.d[:, h, 2]
        out[f"branch{i + 1}_force"] = -loads.f[:, h, 2]
    # The force the lower hinges exert on the base is minus F f of each.
    lower = ls.lower_hinges
    base_force = -np.einsum("khij,khj->ki", loads.frame[:, lower], loads.f[:, lower])
    for j, c in enumerate("xyz"):
        out[f"base_force_{c}"] = base_force[:, j]
    return {name: out[name] for name in output_names(ls.n_branches)}


def _actuator_vector(ls: LayoutSystem, values: ArrayLike | None) -> Array | None:
    if values is None:
        return None
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.size != ls.n_branches:
        raise ValueError(f"actuator forces: need {ls.n_branches} values, got {v.size}")
    return v


def static_equilibrium(layout: Layout, base_pose: ArrayLike = np.zeros(6),
                       actuator_forces: ArrayLike | None = None) -> dict[str, float]:
    """MODEL.md outputs at static equilibrium under gravity (damper terms zero).

    Parameters
    ----------
    layout : the isolator.
    base_pose : (6,) base pose, x, y, z in m and theta_x, theta_y, theta_z in rad.
    actuator_forces : (branches,) N, tension positive, or None for zero.

    Returns
    -------
    dict of output name -> value: m, rad, N.
    """
    ls = system_from_layout(layout)
    fa = _actuator_vector(ls, actuator_forces)
    base = BaseState.from_pose(base_pose)
    y = solve_equilibrium(ls.system, base, fa)
    out = layout_outputs(ls, base, y[None, :], fa)
    return {name: float(value[0]) for name, value in out.items()}


def simulate_newton_euler(layout: Layout, base: BaseMotion, t_eval: ArrayLike,
                          actuator: ActuatorFunction | None = None, rtol: float = 1e-10,
                          atol: float | ArrayLike | None = None) -> dict[str, Array]:
    """Time response of the isolator by the Newton-Euler reference formulation.

    Starts from static equilibrium under gravity with the base at its pose at t_eval[0],
    every body moving with the base's initial velocity as one rigid body.

    Parameters
    ----------
    layout : the isolator.
    base : prescribed base motion.
    t_eval : (m,) strictly increasing output times, s.
    actuator : t (s) -> (branches,) actuator forces in N, tension positive; None = zero.
    rtol : Radau's relative tolerance.
    atol : Radau's absolute tolerance(s) on the state (u m, psi rad, v m/s, w rad/s);
        None gives rtol times (1e-2, 1e-2, 1e-1, 1e-1).

    Returns
    -------
    dict of "time" (s) and the MODEL.md outputs (m, rad, N), each an (m,) array.
    """
    ls = system_from_layout(layout)
    sys = ls.system
    t = np.asarray(t_eval, dtype=float)
    t0 = float(t[0])

    def forces_at(time: float) -> Array | None:
        return None if actuator is None else _actuator_vector(ls, actuator(time))

    y_static = solve_equilibrium(sys, BaseState.at(base, t0, moving=False), forces_at(t0))
    y0 = rigid_initial_state(sys, base, t0, y_static)
    ys = integrate(sys, base, t, y0, forces_at, rtol, atol)
    result: dict[str, Array] = {"time": t.copy()}
    columns: dict[str, list[float]] = {name: [] for name in output_names(ls.n_branches)}
    for time, y in zip(t, ys):
        row = layout_outputs(ls, BaseState.at(base, float(time)), y[None, :],
                             forces_at(float(time)))
        for name, value in row.items():
            columns[name].append(float(value[0]))
    result.update({name: np.asarray(values) for name, values in columns.items()})
    return result
