"""Prescribed base motion and actuator forces, as functions of time.

A base motion gives the pose of the base frame, (x, y, z) in m and the paper's angles
(theta_x, theta_y, theta_z) in rad, with its first and second time derivatives.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


class BaseMotion:
    """Pose of the base frame and its derivatives; subclasses give the three."""

    def pose(self, t: float) -> Array:
        raise NotImplementedError

    def velocity(self, t: float) -> Array:
        raise NotImplementedError

    def acceleration(self, t: float) -> Array:
        raise NotImplementedError


@dataclass(frozen=True)
class HarmonicBaseMotion(BaseMotion):
    """pose_j(t) = offset_j + amplitude_j sin(omega t + phase_j) for each of 6 axes.

    amplitude in m and rad; omega in rad/s; phase in rad.
    """

    amplitude: tuple[float, ...]
    omega: float
    phase: tuple[float, ...] = (0.0,) * 6
    offset: tuple[float, ...] = (0.0,) * 6

    def pose(self, t: float) -> Array:
        return np.asarray(self.offset) + np.asarray(self.amplitude) * np.sin(
            self.omega * t + np.asarray(self.phase))

    def velocity(self, t: float) -> Array:
        return self.omega * np.asarray(self.amplitude) * np.cos(
            self.omega * t + np.asarray(self.phase))

    def acceleration(self, t: float) -> Array:
        return -self.omega**2 * np.asarray(self.amplitude) * np.sin(
            self.omega * t + np.asarray(self.phase))


def paper_base_motion(amplitude: float = 0.01, frequency_hz: float = 6.0) -> BaseMotion:
    """The paper's eq. (22): x = A sin(12 pi t), y = A cos(12 pi t), z = A sin(12 pi t)."""
    half_pi = 0.5 * math.pi
    return HarmonicBaseMotion(
        amplitude=(amplitude, amplitude, amplitude, 0.0, 0.0, 0.0),
        omega=2.0 * math.pi * frequency_hz,
        phase=(0.0, half_pi, 0.0, 0.0, 0.0, 0.0),
    )


class StaticBase(BaseMotion):
    """A base at rest at a fixed pose (default the reference pose)."""

    def __init__(self, pose: ArrayLike = (0.0,) * 6) -> None:
        self._pose = np.asarray(pose, dtype=float)

    def pose(self, t: float) -> Array:
        return self._pose.copy()

    def velocity(self, t: float) -> Array:
        return np.zeros(6)

    def acceleration(self, t: float) -> Array:
        return np.zeros(6)


class SampledBaseMotion(BaseMotion):
    """Base motion from samples, interpolated by a C2 cubic spline.

    times: (n,) strictly increasing, s; poses: (n, 6), m and rad.
    """

    def __init__(self, times: ArrayLike, poses: ArrayLike) -> None:
        t = np.asarray(times, dtype=float)
        p = np.asarray(poses, dtype=float)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("times: need at least 2 strictly increasing samples")
        if p.shape != (t.size, 6):
            raise ValueError(f"poses: expected shape ({t.size}, 6), got {p.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise ValueError("times and poses must be finite")
        # imported here: scipy.interpolate costs every command-line start ~0.3 s
        from scipy.interpolate import CubicSpline

        self._spline = CubicSpline(t, p, axis=0)

    def pose(self, t: float) -> Array:
        return np.asarray(self._spline(t), dtype=float)

    def velocity(self, t: float) -> Array:
        return np.asarray(self._spline(t, 1), dtype=float)

    def acceleration(self, t: float) -> Array:
        return np.asarray(self._spline(t, 2), dtype=float)


ActuatorForces = Callable[[float], Array]


def constant_forces(values: ArrayLike) -> ActuatorForces:
    """Actuator forces that do not change with time, N (tension positive)."""
    v = np.asarray(values, dtype=float)
    return lambda t: v


class SampledForces:
    """Actuator forces from samples, linear between them, held after the last.

    times: (n,) strictly increasing, s; forces: (n, branches), N (tension positive).
    Linear interpolation keeps a force that jumps between two samples a ramp, not an
    overshooting spline.
    """

    def __init__(self, times: ArrayLike, forces: ArrayLike) -> None:
        t = np.asarray(times, dtype=float)
        f = np.asarray(forces, dtype=float)
        if t.ndim != 1 or t.size < 1 or np.any(np.diff(t) <= 0):
            raise ValueError("times: need strictly increasing samples")
        if f.ndim != 2 or f.shape[0] != t.size:
            raise ValueError(f"forces: expected shape ({t.size}, branches), got {f.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f))):
            raise ValueError("times and forces must be finite")
        self._t, self._f = t, f

    def __call__(self, t: float) -> Array:
        return np.array([np.interp(t, self._t, col) for col in self._f.T])
