"""Topology as data: the bodies, hinges and branches that the solvers loop over.

A :class:`Layout` is what every solver of the project consumes (the DT-TMM, the
Newton-Euler reference, the Exudyn model): a prescribed base, a free platform with one
input per branch, and branches of hinge - body - hinge - body - hinge (paper Fig. 4).
Nothing here is specific to three branches; the 3-UPU is one preset built by
:func:`three_upu_layout`.

Every body frame is parallel to the inertial frame in the reference configuration, so
all angles start at zero, far from the Euler-angle singularity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .model import Hinge, IsolatorModel

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RigidBodySpec:
    """A rigid body in the reference configuration.

    Attributes
    ----------
    name : str
    mass : float, kg
    inertia : (3, 3) array, kg m^2, about the centre of mass, in inertial axes at the
        reference pose (body axes are parallel to them there).
    com : (3,) array, m, centre-of-mass position in the reference pose.
    """

    name: str
    mass: float
    inertia: Array
    com: Array


@dataclass(frozen=True)
class HingeSpec:
    """A massless spatial spring-damper hinge of zero length (MODEL.md, Hinges).

    stiffness and damping hold (x, y, z) translation then (x, y, z) rotation values in
    the local frame; frame's columns are x_l, y_l, z_l in inertial axes at reference.
    actuator is the index of the actuator force acting along z_l, or -1 for none.
    """

    name: str
    position: Array
    frame: Array
    stiffness: Array
    damping: Array
    actuator: int = -1


@dataclass(frozen=True)
class Branch:
    """One leg, a serial chain from base to platform: hinge, body, hinge, ..., hinge.

    ``len(hinges) == len(bodies) + 1``; hinges[k] joins bodies[k-1] (the base for
    k = 0) to bodies[k] (the platform for the last). lower_point lies on the base,
    upper_point on the platform; hinges[motor_index] is the motor whose stroke and force
    are the branch outputs. The 3-UPU leg is hinge - half - motor - half - hinge.
    """

    name: str
    lower_point: Array
    upper_point: Array
    hinges: tuple[HingeSpec, ...]
    bodies: tuple[RigidBodySpec, ...]
    motor_index: int = 1

    def __post_init__(self) -> None:
        if len(self.hinges) != len(self.bodies) + 1:
            raise ValueError(f"{self.name}: need one hinge more than bodies")
        if not 0 <= self.motor_index < len(self.hinges):
            raise ValueError(f"{self.name}: motor_index out of range")

    @property
    def motor(self) -> HingeSpec:
        return self.hinges[self.motor_index]


@dataclass(frozen=True)
class Layout:
    """A parallel isolator: base (prescribed), platform (free), branches in order."""

    base: RigidBodySpec
    platform: RigidBodySpec
    branches: tuple[Branch, ...]
    gravity: Array

    @property
    def free_bodies(self) -> list[RigidBodySpec]:
        return [b for br in self.branches for b in br.bodies] + [self.platform]

    @property
    def hinges(self) -> list[HingeSpec]:
        return [h for br in self.branches for h in br.hinges]


def triangle_plate(name: str, side: float, thickness: float, density: float,
                   com: Array) -> RigidBodySpec:
    """Uniform equilateral triangular plate: I_zz = m a^2/12, I_xx = I_yy = m a^2/24 + m t^2/12."""
    mass = density * math.sqrt(3.0) / 4.0 * side**2 * thickness
    i_xx = mass * side**2 / 24.0 + mass * thickness**2 / 12.0
    inertia = np.diag([i_xx, i_xx, mass * side**2 / 12.0])
    return RigidBodySpec(name, mass, inertia, np.asarray(com, dtype=float))


def cylinder(name: str, diameter: float, length: float, density: float,
             axis_frame: Array, com: Array) -> RigidBodySpec:
    """Uniform solid cylinder whose axis is the third column of axis_frame."""
    r = 0.5 * diameter
    mass = density * math.pi * r**2 * length
    i_t = mass * (3.0 * r**2 + length**2) / 12.0
    local = np.diag([i_t, i_t, 0.5 * mass * r**2])
    return RigidBodySpec(name, mass, axis_frame @ local @ axis_frame.T,
                         np.asarray(com, dtype=float))


def branch_frame(lower: Array, upper: Array, x_hint: Array | None = None) -> Array:
    """Hinge frame [x_l, y_l, z_l]: z_l along the leg, x_l horizontal, y_l = z_l x x_l.

    x_hint, when given, is projected normal to z_l; otherwise x_l = unit(e_z x z_l).
    """
    z = (upper - lower) / np.linalg.norm(upper - lower)
    x = np.cross([0.0, 0.0, 1.0], z) if x_hint is None else np.asarray(x_hint, float)
    x = x - z * (x @ z)
    if np.linalg.norm(x) < 1e-12:
        raise ValueError("leg is vertical: give an x_l direction for its hinge frame")
    x = x / np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def hinge_values(h: Hinge) -> tuple[Array, Array]:
    """(stiffness, damping) 6-vectors, translation then rotation, of a Hinge."""
    k = np.array([*h.k_translation, *h.k_rotation], dtype=float)
    c = np.array([*h.c_translation, *h.c_rotation], dtype=float)
    return k, c


def three_upu_layout(model: IsolatorModel) -> Layout:
    """The 3-UPU of MODEL.md (any number of branches at the given joint angles)."""
    g = model.geometry
    r_b, r_p = g.lower_side / math.sqrt(3.0), g.upper_side / math.sqrt(3.0)
    h0 = math.sqrt(g.branch_length**2 - (r_b - r_p) ** 2)
    base = triangle_plate("lower_platform", g.lower_side, g.lower_thickness, g.density,
                          np.array([0.0, 0.0, -0.5 * g.lower_thickness]))
    platform = triangle_plate("upper_platform", g.upper_side, g.upper_thickness,
                              g.density, np.array([0.0, 0.0, h0 + 0.5 * g.upper_thickness]))
    m = model.motor
    motor_k = np.array([m.k_lateral, m.k_lateral, m.k_axial, *m.k_rotation], dtype=float)
    motor_c = np.array([m.c_lateral, m.c_lateral, m.c_axial, *m.c_rotation], dtype=float)
    lower_k, lower_c = hinge_values(model.lower_hinge)
    upper_k, upper_c = hinge_values(model.upper_hinge)
    branches = []
    for i, angle in enumerate(np.radians(g.joint_angles_deg)):
        radial = np.array([math.cos(angle), math.sin(angle), 0.0])
        lower = r_b * radial
        upper = r_p * radial + np.array([0.0, 0.0, h0])
        frame = branch_frame(lower, upper, np.array([-math.sin(angle), math.cos(angle), 0]))
        branches.append(make_branch(
            f"branch{i + 1}", lower, upper, frame, (lower_k, lower_c),
            (motor_k, motor_c), (upper_k, upper_c), g.motor_diameter, g.density, i))
    gravity = np.array([0.0, 0.0, -model.gravity.g if model.gravity.enabled else 0.0])
    return Layout(base, platform, tuple(branches), gravity)


def make_branch(name: str, lower: Array, upper: Array, frame: Array,
                lower_hinge: tuple[Array, Array], motor: tuple[Array, Array],
                upper_hinge: tuple[Array, Array], diameter: float, density: float,
                actuator: int) -> Branch:
    """A leg from B to P: hinge at B, motor halves split at the middle M, hinge at P."""
    middle = 0.5 * (lower + upper)
    half = 0.5 * float(np.linalg.norm(upper - lower))
    hinges = (
        HingeSpec(f"{name}_lower_hinge", lower, frame, *lower_hinge),
        HingeSpec(f"{name}_motor", middle, frame, *motor, actuator=actuator),
        HingeSpec(f"{name}_upper_hinge", upper, frame, *upper_hinge),
    )
    bodies = (
        cylinder(f"{name}_lower_half", diameter, half, density, frame,
                 0.5 * (lower + middle)),
        cylinder(f"{name}_upper_half", diameter, half, density, frame,
                 0.5 * (middle + upper)),
    )
    return Branch(name, lower, upper, hinges, bodies)


def output_names(branch_count: int) -> list[str]:
    """The MODEL.md output names, in CSV column order."""
    names = [f"platform_{c}" for c in ("x", "y", "z", "rx", "ry", "rz")]
    names += [f"branch{i + 1}_stroke" for i in range(branch_count)]
    names += [f"branch{i + 1}_force" for i in range(branch_count)]
    names += ["base_force_x", "base_force_y", "base_force_z"]
    return names
