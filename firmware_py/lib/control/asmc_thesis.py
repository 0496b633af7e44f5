"""The thesis's ASMC exactly as its appendix A writes it (for reporting its behaviour).

Appendix A (MATLAB function), with e = reference - actual in the altitude-up frame:
    s = kp e + ki int(e) + kd e',           del_hat' = lamda s
    u1 = -m (-g - k s_z - del_hat) / (cos(theta) cos(phi))
    u2 = Ixx (-k s_phi - theta' psi' (Iyy - Izz) - J omega theta' - del_hat)
    u3 = Iyy (-k s_theta - phi' psi' (Izz - Ixx) + J omega phi' - del_hat)
    u4 = Izz (-k s_psi - phi' theta' (Ixx - Iyy) - del_hat)
    kp = 350, ki = 400, kd = 200, lamda = 0.001, k = 4.75, m = 0.1 (fixed), g = 9.81.

For the attitude laws to be stable, ``u = I(-k s ...)`` needs ``e = actual - reference`` (with the
appendix's sign of e the loop would be positive feedback); we use that sign for the angles and
the appendix's sign for altitude, and say so in docs/control.md. The appendix gives no X/Y law:
the outer loop is the thesis SMC's (PI surfaces, eq. 4.26). It reuses ``u4``'s ``s_theta`` typo
corrected to ``s_psi``, and each channel adapts its own ``del_hat`` (the appendix shares one
name for all four).

Caveat, measured: ``k kd = 950 1/s`` is a stiff loop that is stable only at loop rates well
above ~500 Hz with instantaneous rotors (the thesis ran Simulink's continuous solver). The study
runs it on the thesis plant model with rotor lag 0 and every loop at the physics rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.lib.control.asmc import clamp, wrap_pi
from firmware_py.lib.control.smc import FixedGainLaw, SmcController, SmcParams
from firmware_py.topics import (
    AttitudeSetpoint,
    ControlSignals,
    PositionReference,
    SaturationFlags,
    VehicleState,
)


@dataclass(frozen=True)
class AsmcThesisParams:
    kp: float = 350.0
    ki: float = 400.0
    kd: float = 200.0
    lamda: float = 0.001
    k: float = 4.75
    mass_kg: float = 0.1
    g_m_s2: float = 9.81
    ixx_kg_m2: float = 3.8278e-3
    iyy_kg_m2: float = 3.8278e-3
    izz_kg_m2: float = 7.6566e-3
    rotor_inertia_kg_m2: float = 2.8385e-5
    int_limit: float = 100.0
    tilt_max_rad: float = 0.6


class AsmcThesisController(FixedGainLaw):
    name = "asmc_thesis"
    airborne = True

    def __init__(self, design_mass_kg: float = 0.1, params: AsmcThesisParams | None = None) -> None:
        p = params or AsmcThesisParams()
        k = design_mass_kg / 0.5  # design inertia follows the plant's mass rule (Table 5.1 at 0.5 kg)
        self.p = AsmcThesisParams(**{**p.__dict__, "mass_kg": design_mass_kg,
                                     "ixx_kg_m2": p.ixx_kg_m2 * k, "iyy_kg_m2": p.iyy_kg_m2 * k,
                                     "izz_kg_m2": p.izz_kg_m2 * k})
        self._outer = SmcController(design_mass_kg=design_mass_kg, params=SmcParams())
        self.reset()

    def reset(self) -> None:
        self.e_int = [0.0, 0.0, 0.0, 0.0]  # z, roll, pitch, yaw
        self.d_hat = [0.0, 0.0, 0.0, 0.0]
        self.sig = [0.0] * 6
        self.setpoint = AttitudeSetpoint(0.0, 0.0, 0.0)
        self.sat = SaturationFlags()
        self.hold_adaptation = False  # protocol field; the law as written never holds its adaptation

    def notify_saturation(self, flags: SaturationFlags) -> None:
        self.sat = flags

    def reset_attitude_integrators(self) -> None:
        """Ground contact (the firmware's land detector): the attitude integrals and adaptive
        terms go to zero (the altitude's are kept)."""
        self.e_int[1:] = [0.0, 0.0, 0.0]
        self.d_hat[1:] = [0.0, 0.0, 0.0]

    def _surface(self, i: int, e: float, e_dot: float, dt_s: float) -> float:
        p = self.p
        self.e_int[i] = clamp(self.e_int[i] + e * dt_s, -p.int_limit, p.int_limit)
        s = p.kp * e + p.ki * self.e_int[i] + p.kd * e_dot
        self.d_hat[i] += p.lamda * s * dt_s
        return s

    def update_position(self, state: VehicleState, ref: PositionReference, dt_s: float) -> None:
        self._outer.update_position(state, ref, dt_s)
        sp = self._outer.setpoint
        self.sig[0], self.sig[1] = self._outer.sig[0], self._outer.sig[1]
        p = self.p
        # altitude up: e = alt_ref - alt
        e = -(ref.pos_ned_m[2] - state.pos_ned_m[2])
        ed = -(ref.vel_ned_m_s[2] - state.vel_ned_m_s[2])
        s = self._surface(0, e, ed, dt_s)
        self.sig[2] = s
        cc = max(math.cos(state.euler_rad[0]) * math.cos(state.euler_rad[1]), math.cos(p.tilt_max_rad))
        u1 = -p.mass_kg * (-p.g_m_s2 - p.k * s - self.d_hat[0]) / cc
        self.setpoint = AttitudeSetpoint(sp.roll_rad, sp.pitch_rad, sp.yaw_rad,
                                         yaw_rate_rad_s=sp.yaw_rate_rad_s, thrust_n=max(u1, 0.0))

    def update_attitude(self, state: VehicleState, dt_s: float) -> ControlSignals:
        p = self.p
        sp = self.setpoint
        phi, th, psi = state.euler_rad
        dphi, dth, dpsi = state.euler_rate_rad_s
        om = state.rotor_gyro_rad_s
        s_phi = self._surface(1, phi - sp.roll_rad, dphi - sp.roll_rate_rad_s, dt_s)
        s_th = self._surface(2, th - sp.pitch_rad, dth - sp.pitch_rate_rad_s, dt_s)
        s_psi = self._surface(3, wrap_pi(psi - sp.yaw_rad), dpsi - sp.yaw_rate_rad_s, dt_s)
        self.sig[3:6] = [s_phi, s_th, s_psi]
        ix, iy, iz, j = p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2, p.rotor_inertia_kg_m2
        u2 = ix * (-p.k * s_phi - dth * dpsi * (iy - iz) / ix - j * om * dth / ix - self.d_hat[1])
        u3 = iy * (-p.k * s_th - dphi * dpsi * (iz - ix) / iy + j * om * dphi / iy - self.d_hat[2])
        u4 = iz * (-p.k * s_psi - dphi * dth * (ix - iy) / iz - self.d_hat[3])
        return ControlSignals(sp.thrust_n, u2, u3, u4)

    def internals(self) -> dict:
        return {"sigma": tuple(self.sig), "d_hat": (0.0, 0.0, self.d_hat[0], *self.d_hat[1:]),
                "mass_hat_kg": self.p.mass_kg, "inertia_scale": (1.0, 1.0, 1.0)}
