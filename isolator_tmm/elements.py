"""Element transfer matrices of MS-DT-TMM (paper section 2.3).

State vector at a connection point (13,): z = [r (3), theta (3), m (3), q (3), 1] with r
the absolute position (m), theta the paper's angles (rad), m and q the moment (N m,
about that point) and force (N) that the upstream element exerts on the downstream one,
all in the inertial frame. Each element maps its input state to its output state,
z_O = U z_I, with U (13, 13) built anew for every pass of every step.

Every element is linearised about an estimate of the new state (the ``*_est`` values):
kinematic terms A(theta) l exactly to first order (the Psi matrices of eq. 9), slowly
varying coefficients (mass matrix orientation, lever arms of forces, hinge frame) frozen
at the estimate. U reproduces the non-linear element equations exactly when the
estimate equals the solution, so re-linearising within a step converges to the
solution of the full non-linear Newmark equations.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .rotation import (
    angles_from_matrix,
    angular_velocity_matrix,
    angular_velocity_matrix_rate,
    exp_so3,
    right_jacobian_so3,
    rotation_matrix,
    skew,
)

Array = NDArray[np.float64]

R, TH, M, Q, ONE = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), 12


def state_vector(r: Array, theta: Array, m: Array, q: Array) -> Array:
    """Assemble z = [r, theta, m, q, 1] (13,)."""
    return np.concatenate([r, theta, m, q, [1.0]])


# --------------------------------------------------------------------------- hinge


class HingeLinearisation(NamedTuple):
    """What a spring-damper hinge's transfer matrix is built from, for one pass."""

    frame: Array          # F, hinge mid frame (3, 3)
    s_t: Array            # (K + a1 C)^-1, translation (3,), m/N
    s_r: Array            # (K' + a1 C')^-1, rotation (3,), rad/(N m)
    offset_t: Array       # C h_d + actuator force e_z (3,), N
    offset_r: Array       # C' h_phi (3,), N m
    stretch: Array        # F d at the estimate (3,), m
    theta_in: Array       # input angles at the estimate (3,)
    phi: Array            # relative rotation vector at the estimate (3,)
    theta_out: Array      # output angles at the estimate (3,)
    w_phi: Array          # d theta_O / d phi (3, 3)
    w_theta: Array        # d theta_O / d theta_I (3, 3)


def hinge_linearisation(frame0: Array, stiffness: Array, damping: Array, a1: float,
                        history_h: Array, theta_in: Array, phi: Array, d: Array,
                        actuator_force: float = 0.0) -> HingeLinearisation:
    """Linearise a spatial spring-damper hinge (paper eq. 2-6 and 12-13, METHOD.md).

    Parameters
    ----------
    frame0 : (3, 3) hinge frame R0 in the input body's reference axes.
    stiffness, damping : (6,) k (N/m, N m/rad) and c (N s/m, N m s/rad) in the local
        frame, translation then rotation.
    a1 : Newmark velocity coefficient gamma/(beta dt), 1/s (0 for statics).
    history_h : (6,) Newmark velocity history h of (d, phi): d_dot = a1 d + h.
    theta_in, phi, d : (3,) estimates of the input angles, relative rotation vector
        (rad) and local relative translation (m).
    actuator_force : N along z_l, tension positive.
    """
    k_t, k_r = stiffness[:3] + a1 * damping[:3], stiffness[3:] + a1 * damping[3:]
    a_in = rotation_matrix(theta_in)
    frame = a_in @ frame0 @ exp_so3(0.5 * phi)
    a_out = a_in @ frame0 @ exp_so3(phi) @ frame0.T
    theta_out = angles_from_matrix(a_out)
    h_out_inv = np.linalg.inv(angular_velocity_matrix(theta_out))
    w_phi = h_out_inv @ a_out @ frame0 @ right_jacobian_so3(phi)
    w_theta = h_out_inv @ angular_velocity_matrix(theta_in)
    offset_t = damping[:3] * history_h[:3]
    offset_t[2] += actuator_force
    return HingeLinearisation(frame, 1.0 / k_t, 1.0 / k_r, offset_t,
                              damping[3:] * history_h[3:], frame @ d, theta_in, phi,
                              theta_out, w_phi, w_theta)


def hinge_transfer_matrix(lin: HingeLinearisation) -> Array:
    """U of a spring-damper hinge, z_O = U z_I (paper eq. 5-6, 12-13).

    Force passes through, q_O = q_I. Translation: K d + C d_dot + f_a e_z = -F^T q with
    d_dot = a1 d + h_d, so d = -(K + a1 C)^-1 (F^T q + C h_d + f_a e_z) and
    r_O = r_I + F d. Rotation likewise with the moment at the hinge midpoint,
    m_mid = m_I - (F d / 2) x q. The moment picks up the couple of the force across the
    hinge's stretch: m_O = m_I - (F d) x q. An elastic hinge is one with C = 0.
    """
    f = lin.frame
    g_t = -(f * lin.s_t) @ f.T                      # dr/dq
    proj_r = -(lin.s_r[:, None] * f.T)              # dphi/dm_mid
    u = np.eye(13)
    u[R, Q] = g_t
    u[R, ONE] = -f @ (lin.s_t * lin.offset_t)
    u[TH, TH] = lin.w_theta
    u[TH, M] = lin.w_phi @ proj_r
    u[TH, Q] = lin.w_phi @ proj_r @ (-0.5 * skew(lin.stretch))
    phi_const = -lin.s_r * lin.offset_r
    u[TH, ONE] = (lin.theta_out - lin.w_theta @ lin.theta_in
                  + lin.w_phi @ (phi_const - lin.phi))
    u[M, Q] = -skew(lin.stretch)
    return u


def hinge_deformation(lin: HingeLinearisation, z_in: Array) -> tuple[Array, Array]:
    """Local relative translation d (m) and rotation phi (rad) for an input state."""
    q = z_in[Q]
    d = -lin.s_t * (lin.frame.T @ q + lin.offset_t)
    m_mid = z_in[M] - 0.5 * np.cross(lin.stretch, q)
    phi = -lin.s_r * (lin.frame.T @ m_mid + lin.offset_r)
    return d, phi


# --------------------------------------------------------------------- rigid bodies


class BodyLinearisation(NamedTuple):
    """A rigid body's Newton-Euler terms at the estimate, for one pass."""

    mass: float
    a0: float
    attitude: Array       # A(theta*)
    h: Array              # H(theta*)
    inertia: Array        # A J_ref A^T (3, 3)
    theta: Array          # theta*
    inertial_rhs: Array   # J (H b_theta + H_dot theta_dot) + omega x J omega (3,)
    linear_rhs: Array     # m g - m b_C (3,)


def body_linearisation(mass: float, inertia_ref: Array, gravity: Array, a0: float,
                       a1: float, history_b: Array, history_h: Array, theta: Array
                       ) -> BodyLinearisation:
    """Linearise Newton-Euler of a rigid body about the angle estimate theta (rad).

    history_b, history_h : (6,) Newmark histories of (r_C, theta): a = a0 u + b,
    v = a1 u + h. Gyroscopic and dH/dt terms use theta_dot = a1 theta + h_theta.
    """
    att = rotation_matrix(theta)
    h = angular_velocity_matrix(theta)
    theta_dot = a1 * theta + history_h[3:]
    omega = h @ theta_dot
    inertia = att @ inertia_ref @ att.T
    h_dot = angular_velocity_matrix_rate(theta, theta_dot)
    inertial_rhs = inertia @ (h @ history_b[3:] + h_dot @ theta_dot) + np.cross(
        omega, inertia @ omega)
    return BodyLinearisation(mass, a0, att, h, inertia, theta, inertial_rhs,
                             mass * (gravity - history_b[:3]))


def lever(lin: BodyLinearisation, l_body: Array) -> tuple[Array, Array]:
    """(Psi, c) with A(theta) l ~ Psi theta + c, exact to first order at theta*."""
    r = lin.attitude @ l_body
    psi = -skew(r) @ lin.h
    return psi, r - psi @ lin.theta


def body_transfer_matrix(lin: BodyLinearisation, l_ic: Array, l_io: Array) -> Array:
    """U of a rigid body with one input and one output (paper eq. 7-11).

    l_ic, l_io : (3,) input point to centre of mass and to output point, body axes, m.
    Kinematics r_O = r_I + A l_IO, theta_O = theta_I; Newton-Euler at the centre of
    mass, m a_C = q_I - q_O + m g and J alpha + omega x J omega = moments about C, with
    a_C and alpha affine in theta through Newmark.
    """
    psi_o, c_o = lever(lin, l_io)
    psi_c, c_c = lever(lin, l_ic)
    m, a0 = lin.mass, lin.a0
    u = np.eye(13)
    u[R, TH] = psi_o
    u[R, ONE] = c_o
    u[Q, R] = -m * a0 * np.eye(3)
    u[Q, TH] = -m * a0 * psi_c
    q_const = lin.linear_rhs - m * a0 * c_c
    u[Q, ONE] = q_const
    arm_co = skew(lin.attitude @ (l_io - l_ic))
    arm_io = skew(lin.attitude @ l_io)
    u[M, R] = m * a0 * arm_co
    u[M, TH] = m * a0 * arm_co @ psi_c - a0 * lin.inertia @ lin.h
    u[M, Q] = -arm_io
    u[M, ONE] = -arm_co @ q_const - lin.inertial_rhs
    return u


def body_newmark_variables(lin: BodyLinearisation, l_ic: Array, z_in: Array) -> Array:
    """(r_C, theta) of a body (6,), from its input state, as the transfer matrix has it."""
    psi_c, c_c = lever(lin, l_ic)
    theta = z_in[TH]
    return np.concatenate([z_in[R] + psi_c @ theta + c_c, theta])


# --------------------------------------------------------- multi-input rigid body


def platform_equations(lin: BodyLinearisation, l_inputs: Array, l_ic: Array
                       ) -> tuple[Array, Array]:
    """Rows of the many-input rigid body (paper eq. 14-15): P z_tops = p.

    l_inputs : (n, 3) input points relative to input 1, body axes, m (row 0 is zero).
    l_ic : (3,) input 1 to centre of mass, body axes, m.
    Returns P (6n, 13n) acting on the stacked input state vectors and p (6n,): first
    the 6 Newton-Euler rows, then for each input k >= 2 three angle-compatibility and
    three position-compatibility rows, r_k = r_1 + A l_1k (linearised).
    """
    n = l_inputs.shape[0]
    m, a0 = lin.mass, lin.a0
    rows = np.zeros((6 * n, 13 * n))
    rhs = np.zeros(6 * n)
    psi_c, c_c = lever(lin, l_ic)
    rows[0:3, R] = m * a0 * np.eye(3)
    rows[0:3, TH] = m * a0 * psi_c
    rhs[0:3] = lin.linear_rhs - m * a0 * c_c
    rows[3:6, TH] = a0 * lin.inertia @ lin.h
    rhs[3:6] = -lin.inertial_rhs
    for k in range(n):
        col = 13 * k
        rows[0:3, col + 9:col + 12] -= np.eye(3)
        rows[3:6, col + 6:col + 9] -= np.eye(3)
        rows[3:6, col + 9:col + 12] -= skew(lin.attitude @ (l_inputs[k] - l_ic))
        if k == 0:
            continue
        i = 6 * k
        rows[i:i + 3, col + 3:col + 6] = np.eye(3)
        rows[i:i + 3, TH] -= np.eye(3)
        psi_k, c_k = lever(lin, l_inputs[k])
        rows[i + 3:i + 6, col:col + 3] = np.eye(3)
        rows[i + 3:i + 6, R] -= np.eye(3)
        rows[i + 3:i + 6, TH] -= psi_k
        rhs[i + 3:i + 6] = c_k
    return rows, rhs
