"""Newmark-beta time discretisation: accelerations and velocities affine in positions.

With a0 = 1/(beta dt^2) and a1 = gamma/(beta dt), the new acceleration and velocity of
any Newmark variable u are a_i = a0 u_i + b and v_i = a1 u_i + h, where b and h are
built from u, v, a at t_{i-1} (METHOD.md, "Time discretisation"). This is what turns the
equations of motion of every element into a transfer matrix for one step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class NewmarkCoefficients:
    """Step size dt (s) and the Newmark parameters beta, gamma (-)."""

    dt: float
    beta: float = 0.25
    gamma: float = 0.5

    @property
    def a0(self) -> float:
        """1/(beta dt^2), 1/s^2."""
        return 1.0 / (self.beta * self.dt**2)

    @property
    def a1(self) -> float:
        """gamma/(beta dt), 1/s."""
        return self.gamma / (self.beta * self.dt)


def newmark_history(c: NewmarkCoefficients, u: Array, v: Array, a: Array
                    ) -> tuple[Array, Array]:
    """History terms (b, h) with a_new = a0 u_new + b and v_new = a1 u_new + h."""
    b = -c.a0 * u - v / (c.beta * c.dt) - (0.5 / c.beta - 1.0) * a
    h = v + c.dt * (1.0 - c.gamma) * a + c.gamma * c.dt * b
    return b, h


def newmark_update(c: NewmarkCoefficients, u_new: Array, b: Array, h: Array
                   ) -> tuple[Array, Array]:
    """Velocity and acceleration at the new time from the new position."""
    return c.a1 * u_new + h, c.a0 * u_new + b


def newmark_predictor(c: NewmarkCoefficients, u: Array, v: Array, a: Array) -> Array:
    """Second-order Taylor estimate of the new position, the first linearisation point."""
    return u + c.dt * v + 0.5 * c.dt**2 * a


def extrapolated_predictor(c: NewmarkCoefficients, u: Array, v: Array, a: Array,
                           a_prev: Array) -> Array:
    """Newmark's new position with the new acceleration extrapolated from the last two.

    u + dt v + dt^2 ((1/2 - beta) a + beta a_new) with a_new = 2 a - a_prev: off by
    O(dt^4) on a smooth motion, against O(dt^3) for :func:`newmark_predictor`. a_prev is
    the acceleration one step (of the same dt) before a.
    """
    return newmark_predictor(c, u, v, a) + c.beta * c.dt * c.dt * (a - a_prev)
