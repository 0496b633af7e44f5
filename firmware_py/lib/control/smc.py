"""The thesis's sliding-mode controller (SMC, §4.5), discretised.

Surfaces (e = reference - actual, thesis sign):
    Z, roll, pitch, yaw (PID, eq. 4.27):  sigma = Kp e + Ki int(e) + Kd e'
    X, Y (PI, eq. 4.28), applied one derivative up (see below): sigma = Kp e' + Ki e
Reaching law (eq. 4.32): sigma' = -eps sgn(sigma) - eta sigma.

Laws (eq. 4.35, 4.41, 4.47, 4.53 with the digest's typos corrected: psi' not psi'' in the yaw
surface, eta sigma not a second eps sgn term, theta' psi' not theta'' psi' in the pitch law):
    U1 = m / (c phi c theta) * (g - z_d'' - (Kp e' + Ki e + eps sgn s + eta s) / Kd)    [NED z]
    U2 = Ix (phi_d'' + (Kp e' + Ki e + eps sgn s + eta s) / Kd) - (Iy - Iz) theta' psi' + Ir Om theta'
    U3 = Iy (theta_d'' + (...) / Kd) - (Iz - Ix) phi' psi' - Ir Om phi'
    U4 = Iz (psi_d'' + (...) / Kd) - (Ix - Iy) phi' theta'
X, Y: the thesis writes a PI surface on position whose derivative does not contain the input;
we read it as the PI surface of the velocity error, sigma = Kp e' + Ki e, so that
    a_cmd = x_d'' + (Ki e' + eps sgn s + eta s) / Kp
and the outer loop of eq. 4.26 gives the angles (sign chosen to agree with eq. 3.40):
    theta_d = -asin(a_x / g),   phi_d = asin(a_y / g)     (psi ~ 0; rotated by psi in general)

The controller's mass is fixed at its design value (0.1 kg in the thesis); inertias are
Table 5.1's. An optional boundary layer replaces sgn by sat(sigma / phi) (``boundary > 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.lib.control.asmc import clamp, wrap_pi
from firmware_py.topics import (
    AttitudeSetpoint,
    ControlSignals,
    PositionReference,
    SaturationFlags,
    VehicleState,
)


def sgn(v: float, boundary: float) -> float:
    if boundary > 0.0:
        return clamp(v / boundary, -1.0, 1.0)
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


@dataclass(frozen=True)
class SmcGains:
    kp: float
    ki: float
    kd: float
    eps: float
    eta: float
    boundary: float = 0.0  # 0: pure sgn (thesis); > 0: boundary-layer width
    int_limit: float = 10.0


@dataclass(frozen=True)
class SmcParams:
    z: SmcGains = SmcGains(kp=4.0, ki=4.0, kd=1.0, eps=0.5, eta=3.0)
    xy: SmcGains = SmcGains(kp=1.0, ki=1.5, kd=0.0, eps=0.1, eta=2.0)
    rp: SmcGains = SmcGains(kp=16.0, ki=64.0, kd=1.0, eps=2.0, eta=10.0)
    yaw: SmcGains = SmcGains(kp=8.0, ki=16.0, kd=1.0, eps=1.0, eta=6.0)
    mass_kg: float = 0.1
    ixx_kg_m2: float = 3.8278e-3
    iyy_kg_m2: float = 3.8278e-3
    izz_kg_m2: float = 7.6566e-3
    rotor_inertia_kg_m2: float = 2.8385e-5
    g_m_s2: float = 9.8
    tilt_max_rad: float = 0.6


def pid_surface_law(e: float, e_dot: float, e_int: float, g: SmcGains) -> tuple[float, float]:
    """Returns (sigma, v) with v = (Kp e' + Ki e + eps sgn s + eta s) / Kd."""
    s = g.kp * e + g.ki * e_int + g.kd * e_dot
    v = (g.kp * e_dot + g.ki * e + g.eps * sgn(s, g.boundary) + g.eta * s) / g.kd
    return s, v


class FixedGainLaw:
    """The parts of the Controller protocol (``firmware_py.lib.control.interface``) that are the
    same for both thesis laws: no lift-off phase, fixed gains, design mass and inertia in ``p``."""

    p: SmcParams
    setpoint: AttitudeSetpoint

    def start(self) -> None:
        """Armed: nothing to do, this law has no lift-off phase (it tracks from t = 0)."""

    def apply_tuning(self, tuning) -> None:
        """The thesis's gains are fixed (not firmware parameters): a tuning update is ignored."""

    @property
    def mass_estimate_kg(self) -> float:
        return self.p.mass_kg

    @property
    def design_inertia_kg_m2(self) -> tuple[float, float, float]:
        return (self.p.ixx_kg_m2, self.p.iyy_kg_m2, self.p.izz_kg_m2)

    def hold_level(self, yaw_rad: float, thrust_n: float, now_s: float) -> None:
        """Level attitude at ``thrust_n`` with the heading held (STABILIZE without a pilot)."""
        self.setpoint = AttitudeSetpoint(0.0, 0.0, yaw_rad, thrust_n=thrust_n)


class SmcController(FixedGainLaw):
    """Thesis SMC; same interface as the project controller, no lift-off phase."""

    name = "smc"

    def __init__(self, design_mass_kg: float = 0.1, params: SmcParams | None = None) -> None:
        p = params or SmcParams()
        k = design_mass_kg / 0.5  # design inertia follows the plant's mass rule (Table 5.1 at 0.5 kg)
        self.p = SmcParams(z=p.z, xy=p.xy, rp=p.rp, yaw=p.yaw, mass_kg=design_mass_kg,
                           ixx_kg_m2=p.ixx_kg_m2 * k, iyy_kg_m2=p.iyy_kg_m2 * k, izz_kg_m2=p.izz_kg_m2 * k,
                           rotor_inertia_kg_m2=p.rotor_inertia_kg_m2, g_m_s2=p.g_m_s2,
                           tilt_max_rad=p.tilt_max_rad)
        self.reset()

    airborne = True  # tracks from t = 0 as in the thesis

    def reset(self) -> None:
        self.ez_int = 0.0
        self.att_int = [0.0, 0.0, 0.0]
        self.sig = [0.0] * 6
        self.setpoint = AttitudeSetpoint(0.0, 0.0, 0.0)
        self.sat = SaturationFlags()
        self.hold_adaptation = False  # nothing adapts in this law; kept for the protocol

    def notify_saturation(self, flags: SaturationFlags) -> None:
        self.sat = flags

    def reset_attitude_integrators(self) -> None:
        """Ground contact (the firmware's land detector): the attitude integrals go to zero."""
        self.att_int = [0.0, 0.0, 0.0]

    def update_position(self, state: VehicleState, ref: PositionReference, dt_s: float) -> None:
        p = self.p
        pos, vel = state.pos_ned_m, state.vel_ned_m_s
        # X, Y: PI surface of the velocity error
        a = [0.0, 0.0]
        for i in range(2):
            e = ref.pos_ned_m[i] - pos[i]
            ed = ref.vel_ned_m_s[i] - vel[i]
            s = p.xy.kp * ed + p.xy.ki * e
            self.sig[i] = s
            a[i] = ref.acc_ned_m_s2[i] + (p.xy.ki * ed + p.xy.eps * sgn(s, p.xy.boundary)
                                         + p.xy.eta * s) / p.xy.kp
        c, sn = math.cos(ref.yaw_rad), math.sin(ref.yaw_rad)
        ax_b = c * a[0] + sn * a[1]
        ay_b = -sn * a[0] + c * a[1]
        g = p.g_m_s2
        lim = math.sin(p.tilt_max_rad)
        pitch_d = -math.asin(clamp(ax_b / g, -lim, lim))
        roll_d = math.asin(clamp(ay_b / g, -lim, lim))
        # Z (NED): eq. 4.53
        e = ref.pos_ned_m[2] - pos[2]
        ed = ref.vel_ned_m_s[2] - vel[2]
        if not (self.sat.thrust_upper or self.sat.thrust_lower):
            self.ez_int = clamp(self.ez_int + e * dt_s, -p.z.int_limit, p.z.int_limit)
        s, v = pid_surface_law(e, ed, self.ez_int, p.z)
        self.sig[2] = s
        cc = max(math.cos(state.euler_rad[0]) * math.cos(state.euler_rad[1]),
                 math.cos(p.tilt_max_rad))
        u1 = p.mass_kg / cc * (g - ref.acc_ned_m_s2[2] - v)
        self.setpoint = AttitudeSetpoint(roll_d, pitch_d, ref.yaw_rad, yaw_rate_rad_s=ref.yaw_rate_rad_s,
                                         thrust_n=max(u1, 0.0))

    def update_attitude(self, state: VehicleState, dt_s: float) -> ControlSignals:
        p = self.p
        sp = self.setpoint
        phi, th, psi = state.euler_rad
        dphi, dth, dpsi = state.euler_rate_rad_s
        om = state.rotor_gyro_rad_s
        errs = (sp.roll_rad - phi, sp.pitch_rad - th, wrap_pi(sp.yaw_rad - psi))
        derrs = (sp.roll_rate_rad_s - dphi, sp.pitch_rate_rad_s - dth, sp.yaw_rate_rad_s - dpsi)
        gains = (p.rp, p.rp, p.yaw)
        v = [0.0, 0.0, 0.0]
        freeze = self.sat.roll_pitch or self.sat.thrust_upper
        for i in range(3):
            if not freeze:
                self.att_int[i] = clamp(self.att_int[i] + errs[i] * dt_s, -gains[i].int_limit,
                                        gains[i].int_limit)
            s, v[i] = pid_surface_law(errs[i], derrs[i], self.att_int[i], gains[i])
            self.sig[3 + i] = s
        ix, iy, iz, ir = p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2, p.rotor_inertia_kg_m2
        u2 = ix * v[0] - (iy - iz) * dth * dpsi + ir * om * dth
        u3 = iy * v[1] - (iz - ix) * dphi * dpsi - ir * om * dphi
        u4 = iz * v[2] - (ix - iy) * dphi * dth
        return ControlSignals(sp.thrust_n, u2, u3, u4)

    def internals(self) -> dict:
        return {"sigma": tuple(self.sig), "d_hat": (0.0,) * 6, "mass_hat_kg": self.p.mass_kg,
                "inertia_scale": (1.0, 1.0, 1.0)}
