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

:class:`FixedRotorLagCompensator` is the integer counterpart for the fixed-point controller
(docs/fixed-point.md): ``LP w_i`` in Q16 rad/s, ``LP w_i^2`` in the integer mixer's ``Q_W2`` (Q6
rad^2/s^2), the lag gain ``1 - exp(-dt/tau)`` in Q30 (the format of every other low-pass gain of the
integer chain, ``asmc_fixed_obs.lp_q``) computed only when the period changes, the thrust
coefficient with 30 significant bits, the loss in Q16 N (the format of ``U1`` at the mixer).
"""

from __future__ import annotations

import math

from firmware_py.lib.control import fixed as fx
from firmware_py.lib.control.fixed import Q_FORCE, Q_UNIT, rshift, sat32
from firmware_py.lib.mixer_fixed import Q_OMEGA, Q_W2, _block


def _checked(tau_s: float, b_n_s2: float) -> tuple[float, float]:
    """The rotor time constant [s] and thrust coefficient [N s^2], refused unless both are > 0."""
    if not (tau_s > 0.0 and b_n_s2 > 0.0):
        raise ValueError(f"rotor lag compensator: tau_s and b_n_s2 must be > 0, got {tau_s!r}, {b_n_s2!r}")
    return tau_s, b_n_s2


class RotorLagCompensator:
    """Per-rotor first-order lag model of the commanded speeds and the thrust it loses.

    ``tau_s``: the rotor time constant [s] (the controllers' ``motor_tau_s``); ``b_n_s2``: the
    thrust coefficient [N s^2]. :meth:`loss_n` is the estimate for the next step, :meth:`update`
    advances the model with the speeds just commanded [rad/s]."""

    __slots__ = ("tau_s", "b_n_s2", "_m1", "_m2", "_dt_s", "_a")

    def __init__(self, tau_s: float, b_n_s2: float) -> None:
        self.tau_s, self.b_n_s2 = _checked(tau_s, b_n_s2)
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


#: w (Q16) squared is Q32; this shift takes it to the mixer's w^2 format
_SQ_SHIFT = 2 * Q_OMEGA - Q_W2


class FixedRotorLagCompensator:
    """Integer :class:`RotorLagCompensator` (same model, same start and clamp; module docstring).

    Hot path, plain ints: :meth:`loss_q` (Q16 N) and :meth:`update_q` (commanded speeds Q16 rad/s).
    :meth:`set_period` converts the lag gain when ``dt_s`` changes (configuration side, floats).
    :meth:`loss_n` / :meth:`update` are the float boundary the flight glue uses, as
    :meth:`FixedMixer.mix` is: the glue's speeds are the integer mixer's Q16 outputs and its ``U1``
    the integer law's Q16 output, so both conversions are exact and the mixer is handed
    ``U1_q + loss_q``, bit for bit."""

    __slots__ = ("tau_s", "_b", "_bq", "_bsh", "_m1", "_m2", "_dt_s", "_aq")

    def __init__(self, tau_s: float, b_n_s2: float) -> None:
        self.tau_s, self.b_n_s2 = _checked(tau_s, b_n_s2)
        self._dt_s = -1.0
        self._aq = 0
        self.reset()

    @property
    def b_n_s2(self) -> float:
        """Thrust coefficient [N s^2] (setting it re-quantises it; the lag state is kept)."""
        return self._b

    @b_n_s2.setter
    def b_n_s2(self, b_n_s2: float) -> None:
        self._b = b_n_s2
        (c,), f = _block((b_n_s2,))  # 30 significant bits, as the mixer's coefficients
        self._bq, self._bsh = c, f + Q_W2 - Q_FORCE  # loss Q16 = (b Qf * s Q6) >> (f + 6 - 16)

    def reset(self) -> None:
        self._m1: list[int] | None = None  # LP(w_i), Q16 rad/s
        self._m2 = [0, 0, 0, 0]  # LP(w_i^2), Q6 rad^2/s^2

    def set_period(self, dt_s: float) -> None:
        """The lag gain ``1 - exp(-dt_s/tau_s)`` in Q30, converted only when ``dt_s`` changes."""
        if dt_s != self._dt_s:
            if not dt_s > 0.0:
                raise ValueError(f"rotor lag compensator: dt_s must be > 0, got {dt_s!r}")
            self._aq = fx.to_q_checked("1 - exp(-dt/tau)", 1.0 - math.exp(-dt_s / self.tau_s), Q_UNIT)
            self._dt_s = dt_s

    # ------------------------------------------------------------ hot path (integer)
    def loss_q(self) -> int:
        """Collective thrust the lagged rotors miss, Q16 N (0 before the first update)."""
        m1 = self._m1
        if m1 is None:
            return 0
        m2, sh = self._m2, _SQ_SHIFT
        s = ((m2[0] - rshift(m1[0] * m1[0], sh)) + (m2[1] - rshift(m1[1] * m1[1], sh))
             + (m2[2] - rshift(m1[2] * m1[2], sh)) + (m2[3] - rshift(m1[3] * m1[3], sh)))
        if s <= 0:
            return 0
        return sat32(rshift(self._bq * sat32(s), self._bsh))

    def update_q(self, w: tuple[int, ...]) -> None:
        """Advance the lag model one period with the commanded speeds ``w`` (Q16 rad/s, >= 0)."""
        m1, sh = self._m1, _SQ_SHIFT
        if m1 is None:  # start at rest on the first command (no swing yet)
            self._m1 = [w[0], w[1], w[2], w[3]]
            self._m2 = [sat32(rshift(w[0] * w[0], sh)), sat32(rshift(w[1] * w[1], sh)),
                        sat32(rshift(w[2] * w[2], sh)), sat32(rshift(w[3] * w[3], sh))]
            return
        a, m2 = self._aq, self._m2
        for i in range(4):
            wi = w[i]
            m1[i] += rshift(a * (wi - m1[i]), Q_UNIT)  # between m1 and w: no saturation
            m2[i] += rshift(a * (sat32(rshift(wi * wi, sh)) - m2[i]), Q_UNIT)

    # ------------------------------------------------------------ float boundary
    def loss_n(self) -> float:
        """:meth:`loss_q` in N."""
        return fx.from_q(self.loss_q(), Q_FORCE)

    def update(self, w: tuple[float, ...], dt_s: float) -> None:
        """Float in: ``w`` [rad/s] converted to Q16, then :meth:`update_q`."""
        self.set_period(dt_s)
        self.update_q((fx.to_q(w[0], Q_OMEGA), fx.to_q(w[1], Q_OMEGA), fx.to_q(w[2], Q_OMEGA),
                       fx.to_q(w[3], Q_OMEGA)))
