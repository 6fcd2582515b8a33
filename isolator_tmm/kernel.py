"""The MS-DT-TMM step compiled with numba: the mathematics of elements.py and assembly.py.

The pure-numpy path (:mod:`isolator_tmm.elements`, :mod:`isolator_tmm.assembly`) builds
every element's 13 x 13 transfer matrix and multiplies them; it stays the reference this
module is checked against (tests/test_kernel.py). Here the same linearisations are applied
without ever forming a 13 x 13 matrix:

- Each branch carries an affine map of its 6 unknown bottom loads (paper eq. 16-18): the
  state at every connection point is z = Z [m_b, q_b, 1], Z held as 7 columns of 12 (the
  trailing 1 of z needs no row). An element maps the 7 columns of its input point to those
  of its output point with its linearised equations written out block by block: q passes
  a hinge unchanged, r gains the stretch, and so on. Column 6 is the affine one; the
  estimate z* is subtracted from it, so every column goes through the same linear map
  and the estimate's values f(z*) are added to column 6 only.
- A hinge's equations are solved in its mid frame F (F^T q, F^T m, the deformation d and
  phi are local there), where F^T [q]x F = [F^T q]x and F^T F = I remove most of the
  products of elements.py; its 6 x 6 Newton matrix g_y is reduced to a 3 x 3 Schur
  complement because its upper-left block is the identity.
- The same pass records, per hinge and per body, the affine maps of their Newmark
  variables (d, phi) and r_C, so that after the boundary solve every quantity is one
  7-term sum.

The 3-vectors and 3 x 3 matrices of the linearisations are numba tuples (row-major
9-tuples for matrices): they live in registers, so the inner loop allocates nothing.
All work arrays are allocated once, by :func:`workspace`.

Entry points compiled (and cached on disk) by numba: :func:`_run_steps` (many steps in one
call, also used for one step), :func:`_static` (the static equilibrium) and
:func:`_pass_entry` (one pass, for checking against assembly.run_pass).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .assembly import AssemblyData, Estimate, History, PassResult
from .kernel_data import (  # noqa: F401  (re-exported: the kernel's public names)
    EXTRAPOLATED,
    EXTRAPOLATION_RATIO,
    HELD_STEPS,
    LEFT_WORKSPACE,
    MAX_DOUBLINGS,
    NEWMARK,
    NON_FINITE,
    NOT_CONVERGED,
    OK,
    PLAIN,
    RICCATI,
    KernelBase,
    KernelModel,
    kernel_model,
    load_estimate,
    predictor_buffers,
    result,
    state_buffers,
)

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

NCOL = 7        # columns of a branch map: 6 unknown bottom loads (m_b, q_b), then affine
AFF = 6         # the affine column
RUIZ_SWEEPS = 4  # as assembly.equilibrate

# numpy's error model: a division by zero gives inf or NaN (caught by the finiteness check
# of a step, as on the numpy path) instead of raising, and spares the zero tests
_jit = njit(cache=True, error_model="numpy", fastmath={"contract"})



class Workspace(NamedTuple):
    """Work arrays of the compiled code, allocated once per layout.

    Two result buffers (index 0: the last accepted step, 1: the pass being computed) so
    that a failed step leaves the last good state in place; the states have a third, the
    step before the last (the extrapolated predictor's).
    """

    z: Array          # (n, points, 7, 12) branch maps at every connection point
    y: Array          # (H, 7, 6) hinge deformation (d, phi) maps
    rc: Array         # (B, 7, 3) body centre-of-mass maps
    comp: Array       # (H, 6) 1 / (k + a1 c), per hinge direction
    system: Array     # (6n, 6n) boundary matrix
    scaled: Array     # (6n, 6n) its equilibrated copy, factorised in place
    rhs: Array        # (6n,)
    sol: Array        # (6n,)
    rows: Array       # (6n,) Ruiz row scalings
    cols: Array       # (6n,) Ruiz column scalings
    r_tmp: Array      # (6n,)
    c_tmp: Array      # (6n,)
    arms: Array       # (n, 6) platform lever arms A (l_k - l_ic), A l_k
    states: Array     # (3, n, points, 13) state vectors
    body_u: Array     # (2, B, 6) r_C, theta
    hinge_u: Array    # (2, H, 6) d, phi
    platform_u: Array  # (2, 6) r_C, theta
    loads: Array      # (2, n, 6) m, q at the branch bottoms
    body_b: Array     # (B, 6) Newmark histories (b, h) of the step
    body_h: Array
    hinge_b: Array    # (H, 6)
    hinge_h: Array
    platform_b: Array  # (6,)
    platform_h: Array
    outputs: Array    # (2n + 9,) MODEL.md outputs of the last step
    # the Riccati pass only: per branch and connection point k, the element leaving k
    ric_lu: Array     # (n, points, 6, 6) LU factors of A_k^T (row swaps in ric_piv)
    ric_piv: IntArray  # (n, points, 6)
    ric_mf: Array     # (n, points, 6) U_fx e_k + u_f, the affine part of f_(k+1)
    ric_f: Array      # (6,) scratch load vector of the back sweep
    # the extrapolated predictor's (kernel_data.predictor_buffers)
    body_a: Array     # (B, 6)
    hinge_a: Array    # (H, 6)
    platform_a: Array  # (6,)
    history: Array    # (5,)


def workspace(data: AssemblyData) -> Workspace:
    """Work arrays for ``data``'s layout; states past a short branch's top stay NaN."""
    n, points = data.n_branches, data.max_points
    nh, nb = len(data.hinge_frames), len(data.body_mass)
    size = 6 * n
    states = state_buffers(data)
    return Workspace(
        np.zeros((n, points, NCOL, 12)), np.zeros((nh, NCOL, 6)), np.zeros((nb, NCOL, 3)),
        np.zeros((nh, 6)), np.zeros((size, size)), np.zeros((size, size)), np.zeros(size),
        np.zeros(size), np.zeros(size), np.zeros(size), np.zeros(size), np.zeros(size),
        np.zeros((n, 6)), states, np.zeros((2, nb, 6)), np.zeros((2, nh, 6)),
        np.zeros((2, 6)), np.zeros((2, n, 6)), np.zeros((nb, 6)), np.zeros((nb, 6)),
        np.zeros((nh, 6)), np.zeros((nh, 6)), np.zeros(6), np.zeros(6),
        np.zeros(2 * n + 9), np.zeros((n, points, 6, 6)),
        np.zeros((n, points, 6), dtype=np.int64), np.zeros((n, points, 6)), np.zeros(6),
        *predictor_buffers(data))


# ------------------------------------------------------------- 3-vectors and 3 x 3
# Vectors are 3-tuples, matrices row-major 9-tuples; numba keeps both in registers.


@_jit
def _v(a: Array, i: int = 0) -> tuple:
    """(a[i], a[i+1], a[i+2]) of a 1-D array."""
    return (a[i], a[i + 1], a[i + 2])


@_jit
def _m(a: Array) -> tuple:
    """A (3, 3) array as a row-major 9-tuple."""
    return (a[0, 0], a[0, 1], a[0, 2], a[1, 0], a[1, 1], a[1, 2], a[2, 0], a[2, 1], a[2, 2])


@_jit
def _add(a: tuple, b: tuple) -> tuple:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@_jit
def _sub(a: tuple, b: tuple) -> tuple:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@_jit
def _scale(s: float, a: tuple) -> tuple:
    return (s * a[0], s * a[1], s * a[2])


@_jit
def _had(a: tuple, b: tuple) -> tuple:
    """Element-wise product (a diagonal matrix times a vector)."""
    return (a[0] * b[0], a[1] * b[1], a[2] * b[2])


@_jit
def _dot(a: tuple, b: tuple) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@_jit
def _cross(a: tuple, b: tuple) -> tuple:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@_jit
def _mv(a: tuple, v: tuple) -> tuple:
    """a @ v."""
    return (a[0] * v[0] + a[1] * v[1] + a[2] * v[2],
            a[3] * v[0] + a[4] * v[1] + a[5] * v[2],
            a[6] * v[0] + a[7] * v[1] + a[8] * v[2])


@_jit
def _mtv(a: tuple, v: tuple) -> tuple:
    """a^T @ v."""
    return (a[0] * v[0] + a[3] * v[1] + a[6] * v[2],
            a[1] * v[0] + a[4] * v[1] + a[7] * v[2],
            a[2] * v[0] + a[5] * v[1] + a[8] * v[2])


@_jit
def _hv(h: tuple, v: tuple) -> tuple:
    """H @ v for the angular velocity matrix H, whose entries (0,2), (1,2), (2,1) are 0."""
    return (h[0] * v[0] + h[1] * v[1], h[3] * v[0] + h[4] * v[1], h[6] * v[0] + v[2])


@_jit
def _mm(a: tuple, b: tuple) -> tuple:
    """a @ b."""
    return (a[0] * b[0] + a[1] * b[3] + a[2] * b[6],
            a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
            a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
            a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
            a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
            a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
            a[6] * b[0] + a[7] * b[3] + a[8] * b[6],
            a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
            a[6] * b[2] + a[7] * b[5] + a[8] * b[8])


@_jit
def _mtm(a: tuple, b: tuple) -> tuple:
    """a^T @ b."""
    return (a[0] * b[0] + a[3] * b[3] + a[6] * b[6],
            a[0] * b[1] + a[3] * b[4] + a[6] * b[7],
            a[0] * b[2] + a[3] * b[5] + a[6] * b[8],
            a[1] * b[0] + a[4] * b[3] + a[7] * b[6],
            a[1] * b[1] + a[4] * b[4] + a[7] * b[7],
            a[1] * b[2] + a[4] * b[5] + a[7] * b[8],
            a[2] * b[0] + a[5] * b[3] + a[8] * b[6],
            a[2] * b[1] + a[5] * b[4] + a[8] * b[7],
            a[2] * b[2] + a[5] * b[5] + a[8] * b[8])


@_jit
def _mmt(a: tuple, b: tuple) -> tuple:
    """a @ b^T."""
    return (a[0] * b[0] + a[1] * b[1] + a[2] * b[2],
            a[0] * b[3] + a[1] * b[4] + a[2] * b[5],
            a[0] * b[6] + a[1] * b[7] + a[2] * b[8],
            a[3] * b[0] + a[4] * b[1] + a[5] * b[2],
            a[3] * b[3] + a[4] * b[4] + a[5] * b[5],
            a[3] * b[6] + a[4] * b[7] + a[5] * b[8],
            a[6] * b[0] + a[7] * b[1] + a[8] * b[2],
            a[6] * b[3] + a[7] * b[4] + a[8] * b[5],
            a[6] * b[6] + a[7] * b[7] + a[8] * b[8])


@_jit
def _skew_mm(v: tuple, a: tuple) -> tuple:
    """[v]x @ a: the cross product of v with every column of a."""
    return (v[1] * a[6] - v[2] * a[3], v[1] * a[7] - v[2] * a[4], v[1] * a[8] - v[2] * a[5],
            v[2] * a[0] - v[0] * a[6], v[2] * a[1] - v[0] * a[7], v[2] * a[2] - v[0] * a[8],
            v[0] * a[3] - v[1] * a[0], v[0] * a[4] - v[1] * a[1], v[0] * a[5] - v[1] * a[2])


@_jit
def _mscale(s: float, a: tuple) -> tuple:
    return (s * a[0], s * a[1], s * a[2], s * a[3], s * a[4], s * a[5], s * a[6], s * a[7],
            s * a[8])


@_jit
def _rows(s: tuple, a: tuple) -> tuple:
    """diag(s) @ a."""
    return (s[0] * a[0], s[0] * a[1], s[0] * a[2], s[1] * a[3], s[1] * a[4], s[1] * a[5],
            s[2] * a[6], s[2] * a[7], s[2] * a[8])


@_jit
def _inv3(a: tuple) -> tuple:
    """Inverse of a 3 x 3 matrix by its adjugate."""
    c0 = a[4] * a[8] - a[5] * a[7]
    c1 = a[5] * a[6] - a[3] * a[8]
    c2 = a[3] * a[7] - a[4] * a[6]
    r = 1.0 / (a[0] * c0 + a[1] * c1 + a[2] * c2)
    return (c0 * r, (a[2] * a[7] - a[1] * a[8]) * r, (a[1] * a[5] - a[2] * a[4]) * r,
            c1 * r, (a[0] * a[8] - a[2] * a[6]) * r, (a[2] * a[3] - a[0] * a[5]) * r,
            c2 * r, (a[1] * a[6] - a[0] * a[7]) * r, (a[0] * a[4] - a[1] * a[3]) * r)


@_jit
def _so3(v: tuple, c1: float, c2: float) -> tuple:
    """I + c1 [v]x + c2 [v]x^2, the form of exp_so3 and right_jacobian_so3.

    [v]x^2 = v v^T - |v|^2 I.
    """
    vv = _dot(v, v)
    return (1.0 + c2 * (v[0] * v[0] - vv), -c1 * v[2] + c2 * v[0] * v[1],
            c1 * v[1] + c2 * v[0] * v[2],
            c1 * v[2] + c2 * v[1] * v[0], 1.0 + c2 * (v[1] * v[1] - vv),
            -c1 * v[0] + c2 * v[1] * v[2],
            -c1 * v[1] + c2 * v[2] * v[0], c1 * v[0] + c2 * v[2] * v[1],
            1.0 + c2 * (v[2] * v[2] - vv))


@_jit
def _attitude(theta: tuple) -> tuple[tuple, tuple, float]:
    """(A(theta), H(theta), cos theta_y): rotation.rotation_matrix, angular_velocity_matrix."""
    sx, sy, sz = math.sin(theta[0]), math.sin(theta[1]), math.sin(theta[2])
    cx, cy, cz = math.cos(theta[0]), math.cos(theta[1]), math.cos(theta[2])
    att = (cy * cz, sx * sy * cz - cx * sz, cx * sy * cz + sx * sz,
           cy * sz, sx * sy * sz + cx * cz, cx * sy * sz - sx * cz,
           -sy, sx * cy, cx * cy)
    h = (cy * cz, -sz, 0.0, cy * sz, cz, 0.0, -sy, 0.0, 1.0)
    return att, h, cy


# --------------------------------------------------------------------------- hinge


@_jit
def _hinge(zin: Array, zout: Array, ymap: Array, frame: tuple, s_t: tuple, s_r: tuple,
           o_t: tuple, o_r: tuple, a_in: tuple, h_in: tuple, th_in: tuple, m_e: tuple,
           q_e: tuple, d: tuple, phi: tuple) -> None:
    """Carry a branch map through a spring-damper hinge (paper eq. 2-6, 12-13).

    elements.hinge_linearisation about (z_in*, d*, phi*), applied to the 7 columns of zin:
    with F = A_I R0 exp(phi/2) the mid frame and q_l = F^T q*, the hinge law residuals
    g = (d + s_t (q_l + o_t), phi + s_r (F^T m_mid + o_r)) and their Jacobians g_y, g_x are
    formed in F, where F^T [q]x F = [q_l]x. The Newton step dy = -g_y^-1 (g + g_x dx) uses
    the Schur complement of g_y's identity block. Outputs (eq. 12-13): q_O = q_I,
    r_O = r_I + s with s = F d, m_O = m_I - s x q, A_O = A_I R0 exp(phi) R0^T, each
    linearised: ds = F (dd + omega x d), omega = F^T H_I dtheta + J_r(phi/2) dphi / 2.

    zin, zout : (7, 12) input and output maps; ymap : (7, 6) map of (d, phi).
    s_t, s_r : 1 / (k + a1 c) per direction; o_t, o_r : damping history and actuator terms.
    a_in, h_in, th_in : A, H and angles of the input body at the estimate.
    m_e, q_e, d, phi : estimates of input moment and force and of the deformation.
    """
    g0 = _mm(a_in, frame)
    half = _scale(0.5, phi)
    b = math.sqrt(_dot(half, half))
    sb, cb = math.sin(b), math.cos(b)
    # exp(phi / 2) and J_r(phi / 2), with the small-angle series of rotation.py
    if b < 1e-8:
        e_half = _so3(half, 1.0, 0.5)
    else:
        e_half = _so3(half, sb / b, (1.0 - cb) / (b * b))
    if b < 1e-6:
        jr_half = _so3(half, -0.5, 1.0 / 6.0)
    else:
        jr_half = _so3(half, -(1.0 - cb) / (b * b), (b - sb) / (b * b * b))
    jh = _mscale(0.5, jr_half)           # F^T p_phi = J_r(phi/2) / 2
    a = 2.0 * b
    if a < 1e-6:
        jr = _so3(phi, -0.5, 1.0 / 6.0)
    else:
        # sin a = 2 sin b cos b, 1 - cos a = 2 sin^2 b: no further sine or cosine
        jr = _so3(phi, -2.0 * sb * sb / (a * a), (a - 2.0 * sb * cb) / (a * a * a))
    f = _mm(g0, e_half)                  # mid frame F
    g = _mm(f, e_half)                   # A_O R0 = A_I R0 exp(phi)
    # the five entries of A_O = g R0^T that its angles need
    a00 = g[0] * frame[0] + g[1] * frame[1] + g[2] * frame[2]
    a10 = g[3] * frame[0] + g[4] * frame[1] + g[5] * frame[2]
    a20 = min(max(g[6] * frame[0] + g[7] * frame[1] + g[8] * frame[2], -1.0), 1.0)
    a21 = g[6] * frame[3] + g[7] * frame[4] + g[8] * frame[5]
    a22 = g[6] * frame[6] + g[7] * frame[7] + g[8] * frame[8]
    th_out = (math.atan2(a21, a22), -math.asin(a20), math.atan2(a10, a00))
    # H(theta_O)^-1 in closed form; sines and cosines read off A_O instead of recomputed
    sy, cy = -a20, math.sqrt(1.0 - a20 * a20)
    rho = math.hypot(a00, a10)
    cz, sz = a00 / rho, a10 / rho
    icy = 1.0 / cy
    h_out_inv = (cz * icy, sz * icy, 0.0, -sz, cz, 0.0, cz * sy * icy, sz * sy * icy, 1.0)
    w_theta = _mm(h_out_inv, h_in)
    w_phi = _mm(h_out_inv, _mm(g, jr))
    # the hinge law in the mid frame
    q_l = _mtv(f, q_e)
    bm = _mtm(f, h_in)                   # F^T H_I
    stretch = _mv(f, d)
    mm_l = _sub(_mtv(f, m_e), _scale(0.5, _cross(d, q_l)))   # F^T m_mid
    qd = 0.5 * _dot(q_l, d)
    # F^T (d m_mid / d omega_F) F = -[q_l]x [d]x / 2 + [mm_l]x, [a]x [b]x = b a^T - a.b I
    mw = (qd - 0.5 * d[0] * q_l[0], -0.5 * d[0] * q_l[1] - mm_l[2],
          -0.5 * d[0] * q_l[2] + mm_l[1],
          -0.5 * d[1] * q_l[0] + mm_l[2], qd - 0.5 * d[1] * q_l[1],
          -0.5 * d[1] * q_l[2] - mm_l[0],
          -0.5 * d[2] * q_l[0] - mm_l[1], -0.5 * d[2] * q_l[1] + mm_l[0],
          qd - 0.5 * d[2] * q_l[2])
    # g_y = [[I, B12], [B21, B22]], B21 = s_r [q_l]x / 2
    b12 = _rows(s_t, _skew_mm(q_l, jh))
    b22 = _rows(s_r, _mm(mw, jh))
    schur = _skew_mm(q_l, b12)
    hs = _scale(0.5, s_r)
    s_inv = _inv3((1.0 + b22[0] - hs[0] * schur[0], b22[1] - hs[0] * schur[1],
                   b22[2] - hs[0] * schur[2],
                   b22[3] - hs[1] * schur[3], 1.0 + b22[4] - hs[1] * schur[4],
                   b22[5] - hs[1] * schur[5],
                   b22[6] - hs[2] * schur[6], b22[7] - hs[2] * schur[7],
                   1.0 + b22[8] - hs[2] * schur[8]))
    g_t = _add(d, _had(s_t, _add(q_l, o_t)))
    g_r = _add(phi, _had(s_r, _add(mm_l, o_r)))
    half_d = _scale(0.5, d)
    for c in range(NCOL):
        zr = (zin[c, 0], zin[c, 1], zin[c, 2])
        zt = (zin[c, 3], zin[c, 4], zin[c, 5])
        zm = (zin[c, 6], zin[c, 7], zin[c, 8])
        zq = (zin[c, 9], zin[c, 10], zin[c, 11])
        if c == AFF:
            dth, dm, dq = _sub(zt, th_in), _sub(zm, m_e), _sub(zq, q_e)
        else:
            dth, dm, dq = zt, zm, zq
        av = _mv(bm, dth)                # F^T H_I dtheta
        ql = _mtv(f, dq)
        # g_x dx (+ g on the affine column)
        rt = _had(s_t, _add(_cross(q_l, av), ql))
        rr = _had(s_r, _sub(_add(_mv(mw, av), _mtv(f, dm)), _cross(half_d, ql)))
        if c == AFF:
            rt = _add(rt, g_t)
            rr = _add(rr, g_r)
        dphi = _mv(s_inv, _sub(_had(hs, _cross(q_l, rt)), rr))
        dd = _sub(_scale(-1.0, rt), _mv(b12, dphi))
        omega = _add(av, _mv(jh, dphi))
        ds = _mv(f, _add(dd, _cross(omega, d)))
        th_o = _add(_mv(w_theta, dth), _mv(w_phi, dphi))
        r_o = _add(zr, ds)
        m_o = _add(_sub(zm, _cross(stretch, zq)), _cross(q_e, ds))
        if c == AFF:
            r_o = _add(r_o, stretch)
            th_o = _add(th_o, th_out)
            dd = _add(dd, d)
            dphi = _add(dphi, phi)
        for i in range(3):
            zout[c, i] = r_o[i]
            zout[c, 3 + i] = th_o[i]
            zout[c, 6 + i] = m_o[i]
            zout[c, 9 + i] = zq[i]
            ymap[c, i] = dd[i]
            ymap[c, 3 + i] = dphi[i]


# --------------------------------------------------------------------- rigid bodies


@_jit
def _body_terms(mass: float, inertia_ref: Array, gravity: Array, a0: float, a1: float,
                hist_b: Array, hist_h: Array, theta: tuple
                ) -> tuple[tuple, tuple, tuple, tuple, tuple]:
    """elements.body_linearisation: (A, H, J = A J_ref A^T, inertial_rhs, linear_rhs).

    inertial_rhs = J (H theta_ddot + H_dot theta_dot) + omega x J omega at the estimate,
    linear_rhs = m g - m b_C (Newton-Euler of paper eq. 7 with Newmark's a = a0 u + b).
    """
    att, h, cy = _attitude(theta)
    th_d = (a1 * theta[0] + hist_h[3], a1 * theta[1] + hist_h[4], a1 * theta[2] + hist_h[5])
    th_dd = (a0 * theta[0] + hist_b[3], a0 * theta[1] + hist_b[4], a0 * theta[2] + hist_b[5])
    omega = _hv(h, th_d)
    inertia = _mmt(_mm(att, _m(inertia_ref)), att)
    # H_dot theta_dot (rotation.angular_velocity_matrix_rate)
    sy, sz, cz = -h[6], -h[1], h[4]
    dy, dz = th_d[1], th_d[2]
    h_dot_v = ((-sy * cz * dy - cy * sz * dz) * th_d[0] - cz * dz * th_d[1],
               (-sy * sz * dy + cy * cz * dz) * th_d[0] - sz * dz * th_d[1],
               -cy * dy * th_d[0])
    inertial = _add(_mv(inertia, _add(_hv(h, th_dd), h_dot_v)),
                    _cross(omega, _mv(inertia, omega)))
    linear = (mass * (gravity[0] - hist_b[0]), mass * (gravity[1] - hist_b[1]),
              mass * (gravity[2] - hist_b[2]))
    return att, h, inertia, inertial, linear


@_jit
def _body(zin: Array, zout: Array, rc: Array, att: tuple, h: tuple, inertia: tuple,
          inertial: tuple, linear: tuple, mass: float, a0: float, l_ic: tuple, l_io: tuple,
          th_e: tuple, r_e: tuple, q_e: tuple) -> None:
    """Carry a branch map through a rigid body with one input and one output (eq. 7-11).

    elements.body_transfer_matrix column by column, with w = H dtheta the rotation
    increment (Psi dtheta = w x A l, eq. 9): r_O = r_I + A l_IO, theta_O = theta_I,
    r_C = r_I + A l_IC, q_O = q_I + linear_rhs - m a0 r_C, m_O = m_I - r_IC x q_I
    - r_CO x q_O - J (a0 H dtheta) - inertial_rhs, with the lever arms turning with w
    against q_I* and q_O*. rc : (7, 3) map of r_C (body_newmark_variables).
    """
    r_ic = _mv(att, l_ic)
    r_io = _mv(att, l_io)
    r_co = _sub(r_io, r_ic)
    ma0 = mass * a0
    q_out = _sub(_add(q_e, linear), _scale(ma0, _add(r_e, r_ic)))
    for c in range(NCOL):
        zr = (zin[c, 0], zin[c, 1], zin[c, 2])
        zt = (zin[c, 3], zin[c, 4], zin[c, 5])
        zm = (zin[c, 6], zin[c, 7], zin[c, 8])
        zq = (zin[c, 9], zin[c, 10], zin[c, 11])
        w = _hv(h, _sub(zt, th_e) if c == AFF else zt)
        r_c = _add(zr, _cross(w, r_ic))
        r_o = _add(zr, _cross(w, r_io))
        if c == AFF:
            r_c = _add(r_c, r_ic)
            r_o = _add(r_o, r_io)
        q_o = _sub(zq, _scale(ma0, r_c))
        if c == AFF:
            q_o = _add(q_o, linear)
        m_o = _sub(_sub(zm, _cross(r_ic, zq)), _cross(r_co, q_o))
        m_o = _add(m_o, _add(_cross(q_e, _cross(w, r_ic)), _cross(q_out, _cross(w, r_co))))
        m_o = _sub(m_o, _scale(a0, _mv(inertia, w)))
        if c == AFF:
            m_o = _sub(m_o, inertial)
        for i in range(3):
            zout[c, i] = r_o[i]
            zout[c, 3 + i] = zt[i]
            zout[c, 6 + i] = m_o[i]
            zout[c, 9 + i] = q_o[i]
            rc[c, i] = r_c[i]


# ---------------------------------------------------------------- boundary system


@_jit
def _platform_system(mdl: KernelModel, ws: Workspace, est_states: Array, th_e: tuple,
                     a0: float, a1: float) -> tuple[tuple, tuple]:
    """The many-input platform's rows (paper eq. 14-15) on the branch-top maps.

    elements.platform_equations P z_tops = p with z_tops = Z x: writes the boundary matrix
    P Z (6n x 6n, eq. 19-20) and right-hand side -(resid + P (Z_aff - z*)) into ws.system
    and ws.rhs, rows and unknowns in the order given below. Returns (A l_ic, H) for the
    platform's own Newmark variables.
    """
    n = mdl.base_points.shape[0]
    att, h, inertia, inertial, linear = _body_terms(
        mdl.platform_mass, mdl.platform_inertia, mdl.gravity, a0, a1, ws.platform_b,
        ws.platform_h, th_e)
    l_ic = _v(mdl.platform_l_ic)
    r_ic = _mv(att, l_ic)
    ma0 = mdl.platform_mass * a0
    system, rhs, arms = ws.system, ws.rhs, ws.arms
    system[:, :] = 0.0
    # Unknowns ordered branch 1, ..., n-1, then branch 0; rows the compatibility blocks of
    # inputs 2..n, then the 6 Newton-Euler rows. Block k of rows couples only branch k and
    # branch 0, so eliminating branch k's columns first never touches the other blocks,
    # whose zeros the LU skips (partial pivoting still searches the whole column).
    ne = 6 * (n - 1)
    top0 = est_states[0, 2 * mdl.branch_body_count[0] + 1]
    r_1 = _v(top0, 0)
    res_f = _sub(_scale(ma0, _add(r_1, r_ic)), linear)
    res_m = inertial
    # sum_k [q_k]x Psi_k = -sum_k [q_k]x [r_k]x H, [q]x [r]x = r q^T - q.r I
    qr = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(n):
        top = est_states[k, 2 * mdl.branch_body_count[k] + 1]
        q_k, m_k = _v(top, 9), _v(top, 6)
        l_k = _v(mdl.platform_l_inputs[k])
        r_k = _mv(att, _sub(l_k, l_ic))
        r_1k = _mv(att, l_k)
        for i in range(3):
            arms[k, i] = r_k[i]
            arms[k, 3 + i] = r_1k[i]
        s = _dot(q_k, r_k)
        qr = (qr[0] + s - r_k[0] * q_k[0], qr[1] - r_k[0] * q_k[1], qr[2] - r_k[0] * q_k[2],
              qr[3] - r_k[1] * q_k[0], qr[4] + s - r_k[1] * q_k[1], qr[5] - r_k[1] * q_k[2],
              qr[6] - r_k[2] * q_k[0], qr[7] - r_k[2] * q_k[1], qr[8] + s - r_k[2] * q_k[2])
        res_f = _sub(res_f, q_k)
        res_m = _sub(res_m, _add(m_k, _cross(r_k, q_k)))
        if k > 0:
            pos = _sub(_sub(_v(top, 0), r_1), r_1k)
            for i in range(3):
                rhs[6 * (k - 1) + i] = 0.0     # angles: all tops estimated at theta*
                rhs[6 * (k - 1) + 3 + i] = pos[i]
    # rows[3:6, TH] of platform_equations: a0 J H + sum_k [q_k]x Psi_k
    m_theta = _mm((a0 * inertia[0] + qr[0], a0 * inertia[1] + qr[1], a0 * inertia[2] + qr[2],
                   a0 * inertia[3] + qr[3], a0 * inertia[4] + qr[4], a0 * inertia[5] + qr[5],
                   a0 * inertia[6] + qr[6], a0 * inertia[7] + qr[7], a0 * inertia[8] + qr[8]),
                  h)
    for i in range(3):
        rhs[ne + i] = res_f[i]
        rhs[ne + 3 + i] = res_m[i]
    # P applied to every column of every branch's top map
    for j in range(n):
        p_top = 2 * mdl.branch_body_count[j] + 1
        zt = ws.z[j, p_top]
        top = est_states[j, p_top]
        r_j = (arms[j, 0], arms[j, 1], arms[j, 2])
        for c in range(NCOL):
            vr = (zt[c, 0], zt[c, 1], zt[c, 2])
            vt = (zt[c, 3], zt[c, 4], zt[c, 5])
            vm = (zt[c, 6], zt[c, 7], zt[c, 8])
            vq = (zt[c, 9], zt[c, 10], zt[c, 11])
            if c == AFF:
                vr, vt, vm, vq = (_sub(vr, _v(top, 0)), _sub(vt, th_e), _sub(vm, _v(top, 6)),
                                  _sub(vq, _v(top, 9)))
            col = 6 * ((j - 1) % n) + c
            out_f = _scale(-1.0, vq)
            out_m = _sub(_scale(-1.0, vm), _cross(r_j, vq))
            if j == 0:
                w = _hv(h, vt)
                out_f = _add(out_f, _scale(ma0, _add(vr, _cross(w, r_ic))))
                out_m = _add(out_m, _mv(m_theta, vt))
                for k in range(1, n):
                    r_1k = (arms[k, 3], arms[k, 4], arms[k, 5])
                    pos = _add(vr, _cross(w, r_1k))
                    for i in range(3):
                        if c == AFF:
                            rhs[6 * (k - 1) + i] -= vt[i]
                            rhs[6 * (k - 1) + 3 + i] -= pos[i]
                        else:
                            system[6 * (k - 1) + i, col] = -vt[i]
                            system[6 * (k - 1) + 3 + i, col] = -pos[i]
            else:
                for i in range(3):
                    if c == AFF:
                        rhs[6 * (j - 1) + i] += vt[i]
                        rhs[6 * (j - 1) + 3 + i] += vr[i]
                    else:
                        system[6 * (j - 1) + i, col] = vt[i]
                        system[6 * (j - 1) + 3 + i, col] = vr[i]
            for i in range(3):
                if c == AFF:
                    rhs[ne + i] += out_f[i]
                    rhs[ne + 3 + i] += out_m[i]
                else:
                    system[ne + i, col] = out_f[i]
                    system[ne + 3 + i, col] = out_m[i]
    for i in range(rhs.shape[0]):
        rhs[i] = -rhs[i]
    return r_ic, h


@_jit
def _solve_boundary(ws: Workspace, equilibrate: bool) -> None:
    """assembly.solve_boundary: Ruiz equilibration, then LU with partial pivoting.

    Solves ws.system ws.sol = ws.rhs. The equilibration (METHOD.md, Known pitfalls) brings
    every row and column of the 1e14-conditioned matrix to unit max norm. With
    ``equilibrate`` False the scalings in ws.rows, ws.cols are reused: a step's later
    passes change the matrix by a Newton correction only, which leaves it as well scaled,
    and any positive scaling cancels exactly in x = C (R A C)^-1 R b.
    """
    a, s, x = ws.system, ws.scaled, ws.sol
    rows, cols, r, cs = ws.rows, ws.cols, ws.r_tmp, ws.c_tmp
    size = a.shape[0]
    if equilibrate:
        rows[:] = 1.0
        cols[:] = 1.0
        s[:, :] = a
        for sweep in range(RUIZ_SWEEPS):
            cs[:] = 0.0
            for i in range(size):
                big = 0.0
                row = s[i]
                for k in range(size):
                    v = abs(row[k])
                    big = max(big, v)
                    cs[k] = max(cs[k], v)
                r[i] = 1.0 / math.sqrt(big)
            for k in range(size):
                cs[k] = 1.0 / math.sqrt(cs[k])
            for i in range(size):
                rows[i] *= r[i]
            for k in range(size):
                cols[k] *= cs[k]
            if sweep < RUIZ_SWEEPS - 1:   # the last sweep only gives the scalings
                for i in range(size):
                    row, ri = s[i], r[i]
                    for k in range(size):
                        row[k] = ri * row[k] * cs[k]
    for i in range(size):
        x[i] = rows[i] * ws.rhs[i]
        row, src, ri = s[i], a[i], rows[i]
        for k in range(size):
            row[k] = ri * src[k] * cols[k]
    # LU with partial pivoting (first largest pivot, as LAPACK's idamax), rhs alongside;
    # rows are updated through slices, whose non-negative indices let LLVM vectorise
    for k in range(size):
        p, big = k, abs(s[k, k])
        for i in range(k + 1, size):
            v = abs(s[i, k])
            if v > big:
                p, big = i, v
        if p != k:
            top, other = s[k, k:], s[p, k:]
            for m in range(top.shape[0]):
                top[m], other[m] = other[m], top[m]
            x[k], x[p] = x[p], x[k]
        pivot_row = s[k, k + 1:]
        inv = 1.0 / s[k, k]
        x_k = x[k]
        for i in range(k + 1, size):
            f = s[i, k] * inv
            if f != 0.0:       # the compatibility rows are zero in other branches' columns
                row = s[i, k + 1:]
                for m in range(row.shape[0]):
                    row[m] -= f * pivot_row[m]
                x[i] -= f * x_k
    for i in range(size - 1, -1, -1):
        row, later = s[i, i + 1:], x[i + 1:]
        acc = 0.0
        for m in range(row.shape[0]):
            acc += row[m] * later[m]
        x[i] = (x[i] - acc) / s[i, i]
    for i in range(size):
        x[i] *= cols[i]


# ------------------------------------------------------------------ Riccati sweep


@_jit
def _riccati_step(zmap: Array, lu: Array, piv: IntArray, mf: Array) -> None:
    """Turn an element's output map into the Riccati relation at its output point.

    riccati.riccati_sweep without the 13 x 13 matrix: the element functions were given
    the input point's map in its own loads f_k (columns c < 6: [S_k e_c, e_c], affine
    column [e_k, 0]), so their output map ``zmap`` (7, 12) holds B_k = U_xx S_k + U_xf
    (pose rows, columns c), A_k = U_fx S_k + U_ff (load rows), and in its affine column
    m_x = U_xx e_k + u_x and m_f = U_fx e_k + u_f. With S_(k+1) = B_k A_k^-1, i.e.
    A_k^T S_(k+1)^T = B_k^T, and e_(k+1) = m_x - S_(k+1) m_f, ``zmap`` is overwritten by
    the output point's map in its own loads f_(k+1): columns [S_(k+1) e_c, e_c], affine
    [e_(k+1), 0]. B_k^T and S_(k+1)^T are both zmap[0:6, 0:6] (row c, pose entry i), so
    the solve is in place.

    lu, piv : (6, 6), (6,) the LU factors of A_k^T with partial pivoting (P A^T = L U,
    rows swapped k <-> piv[k] in order), and mf (6,) m_f, for :func:`_riccati_back`.
    """
    for c in range(6):
        for i in range(6):
            lu[c, i] = zmap[c, 6 + i]
        mf[c] = zmap[AFF, 6 + c]
    # Gaussian elimination on [A^T | B^T], keeping the factors
    for k in range(6):
        p, big = k, abs(lu[k, k])
        for i in range(k + 1, 6):
            v = abs(lu[i, k])
            if v > big:
                p, big = i, v
        piv[k] = p
        if p != k:
            for m in range(6):
                lu[k, m], lu[p, m] = lu[p, m], lu[k, m]
                zmap[k, m], zmap[p, m] = zmap[p, m], zmap[k, m]
        inv = 1.0 / lu[k, k]
        for i in range(k + 1, 6):
            f = lu[i, k] * inv
            lu[i, k] = f
            for m in range(k + 1, 6):
                lu[i, m] -= f * lu[k, m]
            for m in range(6):
                zmap[i, m] -= f * zmap[k, m]
    for k in range(5, -1, -1):
        inv = 1.0 / lu[k, k]
        for m in range(6):
            acc = zmap[k, m]
            for i in range(k + 1, 6):
                acc -= lu[k, i] * zmap[i, m]
            zmap[k, m] = acc * inv
    # e_(k+1) = m_x - S_(k+1) m_f, then the load part of the new map: identity, 0
    for i in range(6):
        acc = zmap[AFF, i]
        for c in range(6):
            acc -= zmap[c, i] * mf[c]
        zmap[AFF, i] = acc
    for c in range(NCOL):
        for i in range(6):
            zmap[c, 6 + i] = 1.0 if c == i else 0.0


@_jit
def _riccati_back(lu: Array, piv: IntArray, mf: Array, f_next: Array, f: Array) -> None:
    """f = A_k^-1 (f_next - m_f): the loads at point k from those at k + 1.

    With P A^T = L U (lu, piv of :func:`_riccati_step`), A = U^T L^T P: solve U^T y = r
    (forward), L^T w = y (backward, unit diagonal), then f = P^T w (the swaps undone in
    reverse order).
    """
    for i in range(6):
        acc = f_next[i] - mf[i]
        for k in range(i):
            acc -= lu[k, i] * f[k]
        f[i] = acc / lu[i, i]
    for i in range(4, -1, -1):
        acc = f[i]
        for k in range(i + 1, 6):
            acc -= lu[k, i] * f[k]
        f[i] = acc
    for k in range(5, -1, -1):
        p = piv[k]
        if p != k:
            f[k], f[p] = f[p], f[k]


# ------------------------------------------------------------------------- a pass


@_jit
def _pass(mdl: KernelModel, ws: Workspace, est: int, out: int, a0: float, a1: float,
          pose: Array, forces: Array, equilibrate: bool) -> None:
    """assembly.run_pass: linearise, multiply along the branches, solve, recover; with
    mdl.transfer RICCATI, riccati.run_pass_riccati: the same linearisation, but each
    element's output map is turned into the Riccati relation x = S f + e at its output
    point (:func:`_riccati_step`), so the platform system is one for the branch-top loads
    and the recovery sweeps down the branches (:func:`_riccati_back`).

    The estimate is read from result buffer ``est`` (its states; the angles and hinge
    deformations from ws.body_u, ws.hinge_u, ws.platform_u [out]) and the result written to
    buffer ``out``; est may equal out, as every estimate is read before it is overwritten.
    ws.comp must hold 1 / (k + a1 c) and ws.*_b, ws.*_h the step's Newmark histories.
    equilibrate: compute new Ruiz scalings (else reuse the last ones, see _solve_boundary).
    """
    n = mdl.base_points.shape[0]
    riccati = mdl.transfer == RICCATI
    est_states = ws.states[est]
    body_e, hinge_e, plat_e = ws.body_u[out], ws.hinge_u[out], ws.platform_u[out]
    th_base = _v(pose, 3)
    a_base, h_base, _ = _attitude(th_base)
    for j in range(n):
        z = ws.z[j]
        z[0, :, :] = 0.0
        for c in range(6):
            z[0, c, 6 + c] = 1.0                # the unknown bottom moment and force
        r_bottom = _add(_v(pose, 0), _mv(a_base, _v(mdl.base_points[j])))
        for i in range(3):
            z[0, AFF, i] = r_bottom[i]           # the bottom pose is known (eq. 21)
            z[0, AFF, 3 + i] = th_base[i]
        a_in, h_in, th_in = a_base, h_base, th_base
        nb = mdl.branch_body_count[j]
        for k in range(nb + 1):
            hn = mdl.branch_hinges[j, k]
            act = mdl.hinge_actuator[hn]
            f_act = forces[act] if act >= 0 else 0.0
            comp, damp, hist = ws.comp[hn], mdl.hinge_damping[hn], ws.hinge_h[hn]
            ze = est_states[j, 2 * k]
            _hinge(z[2 * k], z[2 * k + 1], ws.y[hn], _m(mdl.hinge_frames[hn]),
                   _v(comp, 0), _v(comp, 3),
                   (damp[0] * hist[0], damp[1] * hist[1], damp[2] * hist[2] + f_act),
                   (damp[3] * hist[3], damp[4] * hist[4], damp[5] * hist[5]),
                   a_in, h_in, th_in, _v(ze, 6), _v(ze, 9), _v(hinge_e[hn], 0),
                   _v(hinge_e[hn], 3))
            if riccati:
                _riccati_step(z[2 * k + 1], ws.ric_lu[j, 2 * k], ws.ric_piv[j, 2 * k],
                              ws.ric_mf[j, 2 * k])
            if k == nb:
                break
            bn = mdl.branch_bodies[j, k]
            th = _v(body_e[bn], 3)
            att, h, inertia, inertial, linear = _body_terms(
                mdl.body_mass[bn], mdl.body_inertia[bn], mdl.gravity, a0, a1,
                ws.body_b[bn], ws.body_h[bn], th)
            ze = est_states[j, 2 * k + 1]
            _body(z[2 * k + 1], z[2 * k + 2], ws.rc[bn], att, h, inertia, inertial, linear,
                  mdl.body_mass[bn], a0, _v(mdl.body_l_ic[bn]), _v(mdl.body_l_io[bn]), th,
                  _v(ze, 0), _v(ze, 9))
            if riccati:
                _riccati_step(z[2 * k + 2], ws.ric_lu[j, 2 * k + 1],
                              ws.ric_piv[j, 2 * k + 1], ws.ric_mf[j, 2 * k + 1])
            a_in, h_in, th_in = att, h, th
    th_p = _v(plat_e, 3)
    r_ic, h_p = _platform_system(mdl, ws, est_states, th_p, a0, a1)
    _solve_boundary(ws, equilibrate)
    states, loads = ws.states[out], ws.loads[out]
    if riccati:
        _riccati_recover(mdl, ws, states, loads, hinge_e, body_e)
    else:
        # every state vector and Newmark variable is its map times (loads, 1)
        for j in range(n):
            x = ws.sol[6 * ((j - 1) % n):6 * ((j - 1) % n) + 6]
            loads[j, :] = x
            nb = mdl.branch_body_count[j]
            for p in range(2 * nb + 2):
                _apply_map(ws.z[j, p], x, states[j, p, :12])
            for k in range(nb + 1):
                hn = mdl.branch_hinges[j, k]
                _apply_map(ws.y[hn], x, hinge_e[hn])
            for k in range(nb):
                bn = mdl.branch_bodies[j, k]
                _apply_map(ws.rc[bn], x, body_e[bn, :3])
                for i in range(3):
                    body_e[bn, 3 + i] = states[j, 2 * k + 1, 3 + i]
    top = states[0, 2 * mdl.branch_body_count[0] + 1]
    th_top = _v(top, 3)
    r_c = _add(_add(_v(top, 0), r_ic), _cross(_hv(h_p, _sub(th_top, th_p)), r_ic))
    for i in range(3):
        plat_e[i] = r_c[i]
        plat_e[3 + i] = th_top[i]


@_jit
def _riccati_recover(mdl: KernelModel, ws: Workspace, states: Array, loads: Array,
                     hinge_e: Array, body_e: Array) -> None:
    """The Riccati pass's recovery: from the top loads in ws.sol down every branch.

    At each point the map (x = S f + e, f) applied to the loads f gives the state
    vector; f at the point below is :func:`_riccati_back` of f here. Each element's
    Newmark maps (ws.y, ws.rc) are in the loads of its input point. The bottom pose comes
    out exactly as prescribed (S_0 = 0, e_0 = x_0).
    """
    n = mdl.base_points.shape[0]
    f = ws.ric_f
    for j in range(n):
        x = ws.sol[6 * ((j - 1) % n):6 * ((j - 1) % n) + 6]
        nb = mdl.branch_body_count[j]
        p_top = 2 * nb + 1
        _apply_map(ws.z[j, p_top], x, states[j, p_top, :12])
        for p in range(p_top - 1, -1, -1):
            _riccati_back(ws.ric_lu[j, p], ws.ric_piv[j, p], ws.ric_mf[j, p],
                          states[j, p + 1, 6:12], f)
            _apply_map(ws.z[j, p], f, states[j, p, :12])
        for i in range(6):
            loads[j, i] = states[j, 0, 6 + i]
        for k in range(nb + 1):
            hn = mdl.branch_hinges[j, k]
            _apply_map(ws.y[hn], states[j, 2 * k, 6:12], hinge_e[hn])
        for k in range(nb):
            bn = mdl.branch_bodies[j, k]
            _apply_map(ws.rc[bn], states[j, 2 * k + 1, 6:12], body_e[bn, :3])
            for i in range(3):
                body_e[bn, 3 + i] = states[j, 2 * k + 1, 3 + i]


@_jit
def _apply_map(zmap: Array, x: Array, out: Array) -> None:
    """out = zmap[6] + sum_c zmap[c] x[c]: a quantity from its map and the bottom loads."""
    for i in range(out.shape[0]):
        acc = zmap[AFF, i]
        for c in range(6):
            acc += zmap[c, i] * x[c]
        out[i] = acc


@_jit
def _set_compliance(mdl: KernelModel, ws: Workspace, a1: float) -> None:
    """ws.comp = 1 / (k + a1 c): the hinge compliances of the step size in use."""
    for hn in range(ws.comp.shape[0]):
        for i in range(6):
            ws.comp[hn, i] = 1.0 / (mdl.hinge_stiffness[hn, i] + a1 * mdl.hinge_damping[hn, i])


@_jit
def _accept(ws: Workspace) -> None:
    """Copy the result buffer 1 to buffer 0, the last accepted result (and the states of
    buffer 0 to 2)."""
    ws.states[2] = ws.states[0]
    ws.states[0] = ws.states[1]
    ws.body_u[0] = ws.body_u[1]
    ws.hinge_u[0] = ws.hinge_u[1]
    ws.platform_u[0] = ws.platform_u[1]
    ws.loads[0] = ws.loads[1]


@_jit
def _pass_entry(mdl: KernelModel, ws: Workspace, a0: float, a1: float, pose: Array,
                forces: Array) -> None:
    """One pass about the estimate in buffer 0 (states) and buffer 1 (angles, deformations),
    result in buffer 1: the compiled twin of assembly.run_pass, for checking."""
    _set_compliance(mdl, ws, a1)
    _pass(mdl, ws, 0, 1, a0, a1, pose, forces, True)


# ------------------------------------------------------------------- time stepping


@_jit
def _newmark_start(u: Array, v: Array, a: Array, hist_b: Array, hist_h: Array, pred: Array,
                   dt: float, beta: float, gamma: float, a0: float) -> None:
    """newmark.newmark_history and newmark_predictor for one element's variables."""
    for i in range(u.shape[0]):
        b = -a0 * u[i] - v[i] / (beta * dt) - (0.5 / beta - 1.0) * a[i]
        hist_b[i] = b
        hist_h[i] = v[i] + dt * (1.0 - gamma) * a[i] + gamma * dt * b
        pred[i] = u[i] + dt * v[i] + 0.5 * dt ** 2 * a[i]


@_jit
def _extrapolated_predictor(a: Array, a_prev: Array, pred: Array, dt: float,
                            beta: float) -> None:
    """newmark.extrapolated_predictor from _newmark_start's predictor: the acceleration at
    the step's end taken as 2 a - a_prev."""
    for i in range(a.shape[0]):
        pred[i] += beta * dt * dt * (a[i] - a_prev[i])


@_jit
def _extrapolate_states(ws: Workspace) -> None:
    """simulation.extrapolated_states into buffer 1: 2 z_0 - z_prev."""
    ws.states[1] = 2.0 * ws.states[0] - ws.states[2]


@_jit
def _extrapolation_held(ws: Workspace) -> bool:
    """simulation.extrapolation_held on the state buffers (1: the pass, 0: the last step,
    2: the step before)."""
    err = np.zeros(4)
    step = np.zeros(4)
    z0, z1, zp = ws.states[0], ws.states[1], ws.states[2]
    for j in range(z0.shape[0]):
        for p in range(z0.shape[1]):
            for i in range(12):
                e = abs(z1[j, p, i] - 2.0 * z0[j, p, i] + zp[j, p, i])
                d = abs(z1[j, p, i] - z0[j, p, i])
                # comparisons, as C's maxd: NaN (past a short branch) takes no part
                if e > err[i // 3]:
                    err[i // 3] = e
                if d > step[i // 3]:
                    step[i // 3] = d
    for g in range(4):
        if not err[g] <= EXTRAPOLATION_RATIO * step[g]:
            return False
    return True


@_jit
def _newmark_end(state: Array, u: Array, hist_b: Array, hist_h: Array, a0: float,
                 a1: float) -> None:
    """newmark.newmark_update: state (3, 6) <- (u, a1 u + h, a0 u + b)."""
    for i in range(u.shape[0]):
        state[0, i] = u[i]
        state[1, i] = a1 * u[i] + hist_h[i]
        state[2, i] = a0 * u[i] + hist_b[i]


@_jit
def _outputs(mdl: KernelModel, ws: Workspace, hinge_state: Array, forces: Array,
             out: Array) -> None:
    """simulation.outputs_of from the accepted buffer: the MODEL.md outputs."""
    n = mdl.base_points.shape[0]
    for i in range(6):
        out[i] = ws.platform_u[0, i]
    for j in range(n):
        hn = mdl.motor_hinges[j]
        act = mdl.hinge_actuator[hn]
        f_act = forces[act] if act >= 0 else 0.0
        out[6 + j] = ws.hinge_u[0, hn, 2]
        out[6 + n + j] = (mdl.hinge_stiffness[hn, 2] * ws.hinge_u[0, hn, 2]
                          + mdl.hinge_damping[hn, 2] * hinge_state[hn, 1, 2] + f_act)
    for i in range(3):
        total = 0.0
        for j in range(n):
            total += ws.loads[0, j, 3 + i]
        out[6 + 2 * n + i] = -total


@_jit
def _run_steps(mdl: KernelModel, ws: Workspace, body: Array, hinge: Array, platform: Array,
               dt: float, beta: float, gamma: float, iterations: int, poses: Array,
               forces: Array, sample: IntArray, samples: Array, sample_states: Array,
               workspace_limit: float) -> tuple[int, int]:
    """Advance len(poses) steps of MS-DT-TMM (simulation.Simulation.step, repeated).

    body (B, 3, 6), hinge (H, 3, 6), platform (3, 6): Newmark u, v, a, updated in place;
    ws.states[0] holds the last step's state vectors (the first linearisation point).
    poses (N, 6) and forces (N, m): base pose and actuator forces at each new time.
    After step i, if sample[i] >= 0, the outputs go to samples[sample[i]] and, if
    sample_states has rows, the state vectors to sample_states[sample[i]].
    Returns (status, steps done): NON_FINITE leaves the state of the step before,
    LEFT_WORKSPACE that of the failed step (as Simulation.step does).
    """
    a0 = 1.0 / (beta * dt ** 2)
    a1 = gamma / (beta * dt)
    _set_compliance(mdl, ws, a1)
    nb, nh = body.shape[0], hinge.shape[0]
    for step in range(poses.shape[0]):
        # the extrapolated predictor needs the step before, taken at the same dt
        extrapolated = (mdl.predictor == EXTRAPOLATED and ws.history[0] >= 1.0
                        and ws.history[1] == dt)
        for b in range(nb):
            _newmark_start(body[b, 0], body[b, 1], body[b, 2], ws.body_b[b], ws.body_h[b],
                           ws.body_u[1, b], dt, beta, gamma, a0)
            if extrapolated:
                _extrapolated_predictor(body[b, 2], ws.body_a[b], ws.body_u[1, b], dt, beta)
        for hn in range(nh):
            _newmark_start(hinge[hn, 0], hinge[hn, 1], hinge[hn, 2], ws.hinge_b[hn],
                           ws.hinge_h[hn], ws.hinge_u[1, hn], dt, beta, gamma, a0)
            if extrapolated:
                _extrapolated_predictor(hinge[hn, 2], ws.hinge_a[hn], ws.hinge_u[1, hn], dt,
                                        beta)
        _newmark_start(platform[0], platform[1], platform[2], ws.platform_b, ws.platform_h,
                       ws.platform_u[1], dt, beta, gamma, a0)
        if extrapolated:
            _extrapolated_predictor(platform[2], ws.platform_a, ws.platform_u[1], dt, beta)
            _extrapolate_states(ws)
        pose, force = poses[step], forces[step]
        _pass(mdl, ws, 1 if extrapolated else 0, 1, a0, a1, pose, force, True)
        # one pass once the extrapolation has held for HELD_STEPS steps in a row, twice as
        # many after each failure on one pass (see ckernel.c)
        held = extrapolated and _extrapolation_held(ws)
        needed = HELD_STEPS * 2.0 ** ws.history[4]
        if not held and ws.history[3] > needed:
            ws.history[4] = min(ws.history[4] + 1.0, MAX_DOUBLINGS)
        ws.history[3] = ws.history[3] + 1.0 if held else 0.0
        passes = 1 if held and ws.history[3] > needed else iterations
        for _ in range(passes - 1):
            _pass(mdl, ws, 1, 1, a0, a1, pose, force, False)
        ws.history[2] += passes
        finite = True
        for hn in range(nh):
            for i in range(6):
                finite = finite and math.isfinite(ws.hinge_u[1, hn, i])
        for b in range(nb):
            for i in range(6):
                finite = finite and math.isfinite(ws.body_u[1, b, i])
        if not finite:
            return NON_FINITE, step
        # the accelerations of the step's start become the history of the next
        ws.body_a[:, :] = body[:, 2]
        ws.hinge_a[:, :] = hinge[:, 2]
        ws.platform_a[:] = platform[2]
        for b in range(nb):
            _newmark_end(body[b], ws.body_u[1, b], ws.body_b[b], ws.body_h[b], a0, a1)
        for hn in range(nh):
            _newmark_end(hinge[hn], ws.hinge_u[1, hn], ws.hinge_b[hn], ws.hinge_h[hn], a0, a1)
        _newmark_end(platform, ws.platform_u[1], ws.platform_b, ws.platform_h, a0, a1)
        _accept(ws)
        ws.history[0] = 1.0
        ws.history[1] = dt
        _outputs(mdl, ws, hinge, force, ws.outputs)
        row = sample[step]
        if row >= 0:
            samples[row] = ws.outputs
            if sample_states.shape[0] > 0:
                sample_states[row] = ws.states[0]
        if abs(ws.outputs[2] - pose[2]) > workspace_limit:
            return LEFT_WORKSPACE, step + 1
    return OK, poses.shape[0]


@_jit
def _max_nan(a: float, b: float) -> float:
    """The larger, or NaN if b is NaN (max drops it): a NaN change must end the statics as
    non-finite."""
    return b if (b > a or b != b) else a


@_jit
def _static(mdl: KernelModel, ws: Workspace, pose: Array, forces: Array, tolerance: float,
            max_passes: int) -> int:
    """simulation.solve_static: the pass with a0 = a1 = 0 and no history, iterated.

    Starts from zero deformations and loads with every body at the base's angles and stops
    when angles and deformations move less than ``tolerance``. Result in buffer 0.
    """
    n = mdl.base_points.shape[0]
    ws.body_b[:, :] = 0.0
    ws.body_h[:, :] = 0.0
    ws.hinge_h[:, :] = 0.0
    ws.platform_b[:] = 0.0
    ws.platform_h[:] = 0.0
    for j in range(n):
        for p in range(2 * mdl.branch_body_count[j] + 2):
            ws.states[0, j, p, :12] = 0.0
            ws.states[0, j, p, 12] = 1.0
    for b in range(ws.body_u.shape[1]):
        for i in range(3):
            ws.body_u[0, b, 3 + i] = pose[3 + i]
    ws.hinge_u[0, :, :] = 0.0
    for i in range(3):
        ws.platform_u[0, 3 + i] = pose[3 + i]
    _set_compliance(mdl, ws, 0.0)
    ws.history[0] = 0.0
    ws.history[4] = 0.0
    for _ in range(max_passes):
        ws.body_u[1] = ws.body_u[0]
        ws.hinge_u[1] = ws.hinge_u[0]
        ws.platform_u[1] = ws.platform_u[0]
        _pass(mdl, ws, 0, 1, 0.0, 0.0, pose, forces, True)
        change = 0.0
        for b in range(ws.body_u.shape[1]):
            for i in range(3, 6):
                change = _max_nan(change, abs(ws.body_u[1, b, i] - ws.body_u[0, b, i]))
        for hn in range(ws.hinge_u.shape[1]):
            for i in range(6):
                change = _max_nan(change, abs(ws.hinge_u[1, hn, i] - ws.hinge_u[0, hn, i]))
        for i in range(3, 6):
            change = _max_nan(change, abs(ws.platform_u[1, i] - ws.platform_u[0, i]))
        _accept(ws)
        if not math.isfinite(change):
            return NON_FINITE
        if change < tolerance:
            return OK
    return NOT_CONVERGED


# ------------------------------------------------------------------ Python side


def run_pass(data: AssemblyData, est: Estimate, hist: History, a0: float, a1: float,
             base_pose: Array, actuator_forces: Array, riccati: bool = False) -> PassResult:
    """assembly.run_pass, compiled: one pass about ``est`` (for checks; allocates); with
    ``riccati``, riccati.run_pass_riccati."""
    mdl, ws = kernel_model(data, riccati), workspace(data)
    load_estimate(ws, est, hist)
    _pass_entry(mdl, ws, float(a0), float(a1), np.asarray(base_pose, dtype=np.float64),
                np.asarray(actuator_forces, dtype=np.float64))
    return result(ws, 1)


class Kernel(KernelBase):
    """The compiled solver bound to one layout: its constants and work arrays.

    ``riccati``: every pass, of the time steps and of the statics, solves the boundary
    problem by the Riccati sweep (``transfer="riccati"`` of simulation.Simulation)
    instead of the product of the branch maps. ``extrapolated``: the extrapolated
    predictor (kernel_data.KernelModel.predictor).
    """

    def __init__(self, data: AssemblyData, riccati: bool = False,
                 extrapolated: bool = False) -> None:
        self.data = data
        self.riccati = riccati
        self.model = kernel_model(data, riccati, extrapolated)
        self.ws = workspace(data)

    def static(self, base_pose: Array, actuator_forces: Array, tolerance: float = 1e-13,
               max_passes: int = 100) -> tuple[int, PassResult]:
        """(status, result) of simulation.solve_static's iteration, compiled."""
        status = _static(self.model, self.ws, np.asarray(base_pose, dtype=np.float64),
                         np.asarray(actuator_forces, dtype=np.float64), tolerance, max_passes)
        return status, result(self.ws)

    def run(self, body: Array, hinge: Array, platform: Array, dt: float, beta: float,
            gamma: float, iterations: int, poses: Array, forces: Array, sample: IntArray,
            samples: Array, sample_states: Array, workspace_limit: float) -> tuple[int, int]:
        """:func:`_run_steps` on the loaded state; body, hinge, platform change in place."""
        return _run_steps(self.model, self.ws, body, hinge, platform, dt, beta, gamma,
                          iterations, poses, forces, sample, samples, sample_states,
                          workspace_limit)
