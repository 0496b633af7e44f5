"""Collective thrust lost to the rotor lag while the rotors swing (project controllers).

The mixer inverts ``U1 = b sum(w_i^2)`` with the *commanded* speeds, but a rotor produces
``b w_act^2`` with ``w_act`` its lagged speed (first order, time constant tau). The controllers
already model the lag of the collective (``LP(U1)``, the observers' thrust estimate); what that
model misses is the loss while the rotors change speed, most while they swing against each
other: per rotor the lagged speed
squared is below the lagged square, ``(LP w)^2 <= LP(w^2)`` (an average of squares is at least
the square of the average), so

    loss = b * sum_i ( LP(w_i^2) - (LP w_i)^2 )  >= 0          [N]

is thrust the mixer asked for and the rotors do not give. At 0.1 kg, leaning into a 1 m/s^2 wind
at lift-off, the roll/pitch swing takes the rotors between ~20 and ~130 rad/s around a hover at
88 and the loss reaches 0.1-0.25 N, a quarter of the weight, with the vehicle 1 mm above the
ground (docs/control.md, "Rotor-lag thrust loss"). :class:`RotorLagCompensator` estimates it from
the commanded speeds and the flight glue adds it to the next step's ``U1``. Plain floats.
"""

from __future__ import annotations

import math


class RotorLagCompensator:
    """Per-rotor first-order lag model of the commanded speeds and the thrust it loses.

    ``tau_s``: the rotor time constant [s] (the controllers' ``motor_tau_s``); ``b_n_s2``: the
    thrust coefficient [N s^2]. :meth:`loss_n` is the estimate for the next step, :meth:`update`
    advances the model with the speeds just commanded [rad/s]."""

    __slots__ = ("tau_s", "b_n_s2", "_m1", "_m2", "_dt_s", "_a")

    def __init__(self, tau_s: float, b_n_s2: float) -> None:
        if not (tau_s > 0.0 and b_n_s2 > 0.0):
            raise ValueError(f"rotor lag compensator: tau_s and b_n_s2 must be > 0, got {tau_s!r}, "
                             f"{b_n_s2!r}")
        self.tau_s = tau_s
        self.b_n_s2 = b_n_s2
        self._dt_s = -1.0
        self._a = 0.0
        self.reset()

    def reset(self) -> None:
        self._m1: list[float] | None = None  # LP(w_i) [rad/s]
        self._m2 = [0.0, 0.0, 0.0, 0.0]  # LP(w_i^2) [rad^2/s^2]

    def loss_n(self) -> float:
        """Collective thrust the lagged rotors miss [N] (0 before the first update)."""
        m1 = self._m1
        if m1 is None:
            return 0.0
        m2 = self._m2
        s = ((m2[0] - m1[0] * m1[0]) + (m2[1] - m1[1] * m1[1])
             + (m2[2] - m1[2] * m1[2]) + (m2[3] - m1[3] * m1[3]))
        return self.b_n_s2 * s if s > 0.0 else 0.0

    def update(self, w: tuple[float, ...], dt_s: float) -> None:
        """Advance the lag model one step of ``dt_s`` with the commanded speeds ``w``."""
        m1 = self._m1
        if m1 is None:  # start at rest on the first command (no swing yet)
            self._m1 = [w[0], w[1], w[2], w[3]]
            self._m2 = [w[0] * w[0], w[1] * w[1], w[2] * w[2], w[3] * w[3]]
            return
        if dt_s != self._dt_s:
            self._dt_s = dt_s
            self._a = 1.0 - math.exp(-dt_s / self.tau_s)
        a, m2 = self._a, self._m2
        for i in range(4):
            wi = w[i]
            m1[i] += a * (wi - m1[i])
            m2[i] += a * (wi * wi - m2[i])
