"""The project's adaptive sliding-mode controller (ASMC) — pure discrete-time laws.

Every channel (x, y, z translation; roll, pitch, yaw) is the same second-order law for a plant

    J * q'' = u + d - J * c(t),                    J > 0 unknown, d unknown and slowly varying,

where for translation J is the mass m [kg], u the thrust force [N] and c = -g on the vertical
(gravity), and for attitude J is the axis inertia [kg m^2] and u the torque [N m].

Sliding surface (the thesis's PID surface, normalised so the error dynamics on sigma = 0 are a
critically damped pair with the integrator):

    e = q - q_ref,   sigma = e' + k1 e + k0 * integral(e)

Control (equivalent control with the estimated input gain, exponential reaching law, optional
boundary-layer switching term — the appendix law of the thesis is continuous):

    w = q_ref'' - k1 e' - k0 e - ks sigma - eps sat(sigma / phi)
    u = J_hat (w + c) - d_hat

Adaptation (Lyapunov function V = J sigma^2 / 2 + (J_hat - J)^2 / (2 gamma_J) + (d_hat - d)^2 /
(2 gamma_d) gives V' = -J ks sigma^2 - J eps |sigma| ... <= 0):

    J_hat' = -gamma_J sigma (w + c),   d_hat' = gamma_d sigma

both with projection onto [J_min, J_max] and [-d_max, d_max], and frozen while the mixer
saturates in the direction that would wind them up. By default only the mass adapts
(gamma_mass > 0); the inertia scale is the lift-off prior (gamma_inertia = 0) and d_hat starts
from the lift-off accelerometer reading (gamma_dist = 0) — see docs/control.md.

The thesis adapts d_hat only; with the controller's mass fixed that additive term must absorb a
disturbance proportional to J, which is what makes its 60x mass range slow to converge. See
docs/control.md for the derivation.

Discrete time: forward Euler at the loop rate, integrals and estimates clamped every step; the
only divisions are by constants, by cos(roll)cos(pitch) (bounded away from zero by the tilt
limit) and by |F| (bounded away from zero by the minimum thrust).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

from firmware_py.lib.control.fast_replace import positional_replace
from firmware_py.lib.physics import G_M_S2
from firmware_py.lib.trajectory import eval_quintic, quintic_coeffs
from firmware_py.topics import (
    AttitudeSetpoint,
    ControlSignals,
    PositionReference,
    SaturationFlags,
    VehicleState,
)

_tuple_new = tuple.__new__


def clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


def sat(v: float) -> float:
    """Unit saturation (boundary-layer replacement of sgn)."""
    return -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


@dataclass(frozen=True)
class AxisGains:
    """Gains of one sliding-mode channel."""

    k1_1_s: float  # surface gain on e [1/s]
    k0_1_s2: float  # surface gain on integral(e) [1/s^2]
    ks_1_s: float  # exponential reaching gain (thesis eta/a) [1/s]
    eps: float = 0.0  # boundary-layer switching gain [units of q'']
    phi: float = 1.0  # boundary-layer width [units of sigma]
    int_limit: float = 1.0  # |integral(e)| bound [units of q * s]
    gamma_gain: float = 0.0  # adaptation rate of J_hat
    gamma_dist: float = 0.0  # adaptation rate of d_hat
    dist_limit: float = 1.0  # |d_hat| bound [N or N m]


@positional_replace
class AxisState(NamedTuple):
    e_int: float = 0.0
    d_hat: float = 0.0
    sigma: float = 0.0


def axis_step(
    st: AxisState,
    e: float,
    e_dot: float,
    acc_ref: float,
    g: AxisGains,
    dt_s: float,
    integrate: bool,
) -> tuple[AxisState, float]:
    """Advance the surface of one channel; returns the new state and the demand ``w``."""
    e_int = st.e_int
    if integrate:
        e_int = clamp(e_int + e * dt_s, -g.int_limit, g.int_limit)
    k1, k0 = g.k1_1_s, g.k0_1_s2
    sigma = e_dot + k1 * e + k0 * e_int
    w = acc_ref - k1 * e_dot - k0 * e - g.ks_1_s * sigma
    eps = g.eps
    if eps > 0.0:
        w -= eps * sat(sigma / g.phi)
    # AxisState(e_int, d_hat, sigma) positionally, without the NamedTuple's __new__ (6 per step)
    return _tuple_new(AxisState, (e_int, st.d_hat, sigma)), w


def adapt_dist(st: AxisState, g: AxisGains, dt_s: float) -> AxisState:
    if g.gamma_dist == 0.0:
        return st
    d = clamp(st.d_hat + g.gamma_dist * st.sigma * dt_s, -g.dist_limit, g.dist_limit)
    return AxisState(e_int=st.e_int, d_hat=d, sigma=st.sigma)


# --------------------------------------------------------------------------- translation
@dataclass(frozen=True)
class PositionParams:
    """Outer loop (x, y, z) of the project ASMC."""

    xy: AxisGains
    z: AxisGains
    g_m_s2: float = G_M_S2
    mass_min_kg: float = 0.05
    mass_max_kg: float = 10.0
    gamma_mass: float = 0.02  # kg per (m/s * m/s^2) per s
    tilt_max_rad: float = 0.6
    thrust_min_n: float = 0.05


@positional_replace
class PositionState(NamedTuple):
    x: AxisState = AxisState()
    y: AxisState = AxisState()
    z: AxisState = AxisState()
    mass_hat_kg: float = 0.5


class PositionOutput(NamedTuple):
    force_ned_n: tuple[float, float, float]
    thrust_n: float
    roll_rad: float
    pitch_rad: float


def position_step(
    st: PositionState,
    state: VehicleState,
    ref: PositionReference,
    p: PositionParams,
    dt_s: float,
    *,
    adapt: bool = True,
    sat_flags: SaturationFlags | None = None,
) -> tuple[PositionState, PositionOutput]:
    """One outer-loop step: desired thrust force (NED), thrust U1 and roll/pitch setpoints."""
    up = sat_flags is not None and sat_flags.thrust_upper
    lo = sat_flags is not None and sat_flags.thrust_lower
    integ = adapt and not (up or lo)
    pos, vel = state.pos_ned_m, state.vel_ned_m_s
    rp, rv, ra = ref.pos_ned_m, ref.vel_ned_m_s, ref.acc_ned_m_s2
    sx, wx = axis_step(st.x, pos[0] - rp[0], vel[0] - rv[0], ra[0], p.xy, dt_s, integ)
    sy, wy = axis_step(st.y, pos[1] - rp[1], vel[1] - rv[1], ra[1], p.xy, dt_s, integ)
    sz, wz = axis_step(st.z, pos[2] - rp[2], vel[2] - rv[2], ra[2], p.z, dt_s, integ)
    m = st.mass_hat_kg
    g = p.g_m_s2
    # thrust force the vehicle must produce: F = m_hat (w - g e_z) - d_hat
    fx = m * wx - sx.d_hat
    fy = m * wy - sy.d_hat
    fz = m * (wz - g) - sz.d_hat
    if integ:
        # Lyapunov adaptation of the mass (input gain) and of the additive disturbances
        reg = sx.sigma * wx + sy.sigma * wy + sz.sigma * (wz - g)
        m = clamp(m - p.gamma_mass * reg * dt_s, p.mass_min_kg, p.mass_max_kg)
        sx, sy, sz = adapt_dist(sx, p.xy, dt_s), adapt_dist(sy, p.xy, dt_s), adapt_dist(sz, p.z, dt_s)
    # attitude from the force direction, tilt limited; U1 gives the vertical force exactly
    fz = min(fz, -p.thrust_min_n)
    fh2 = fx * fx + fy * fy
    fh_max = -fz * math.tan(p.tilt_max_rad)
    if fh2 > fh_max * fh_max:
        k = fh_max / math.sqrt(fh2)
        fx *= k
        fy *= k
    roll_d, pitch_d = attitude_from_force(fx, fy, fz, ref.yaw_rad)
    cr = math.cos(state.euler_rad[0]) * math.cos(state.euler_rad[1])
    cr = max(cr, math.cos(p.tilt_max_rad))
    thrust = -fz / cr
    return PositionState(x=sx, y=sy, z=sz, mass_hat_kg=m), PositionOutput(
        force_ned_n=(fx, fy, fz), thrust_n=thrust, roll_rad=roll_d, pitch_rad=pitch_d
    )


def attitude_from_force(fx: float, fy: float, fz: float, yaw_rad: float) -> tuple[float, float]:
    """Roll and pitch (ZYX) that point -z_body along the NED force (fz < 0)."""
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    ux, uy, uz = -fx / n, -fy / n, -fz / n  # body z axis (down) direction
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    bx = c * ux + s * uy  # = cos(roll) sin(pitch)
    by = -s * ux + c * uy  # = -sin(roll)
    roll = math.asin(clamp(-by, -1.0, 1.0))
    pitch = math.atan2(bx, uz)
    return roll, pitch


# --------------------------------------------------------------------------- attitude
@dataclass(frozen=True)
class AttitudeParams:
    """Inner loop (roll, pitch, yaw) of the project ASMC."""

    rp: AxisGains
    yaw: AxisGains
    ixx_kg_m2: float = 3.8278e-3  # design (nominal) inertias
    iyy_kg_m2: float = 3.8278e-3
    izz_kg_m2: float = 7.6566e-3
    rotor_inertia_kg_m2: float = 2.8385e-5
    inertia_min_ratio: float = 0.1  # projection bounds, relative to the design inertia
    inertia_max_ratio: float = 20.0
    gamma_inertia: float = 0.0  # relative adaptation rate, 1/(rad/s * rad/s^2 * s)


@positional_replace
class AttitudeState(NamedTuple):
    roll: AxisState = AxisState()
    pitch: AxisState = AxisState()
    yaw: AxisState = AxisState()
    inertia_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)  # J_hat / J_design per axis


def wrap_pi(a: float) -> float:
    while a > math.pi:
        a -= 2.0 * math.pi
    while a < -math.pi:
        a += 2.0 * math.pi
    return a


def attitude_step(
    st: AttitudeState,
    state: VehicleState,
    sp: AttitudeSetpoint,
    p: AttitudeParams,
    dt_s: float,
    *,
    adapt: bool = True,
    sat_flags: SaturationFlags | None = None,
) -> tuple[AttitudeState, tuple[float, float, float]]:
    """One inner-loop step: torques U2, U3, U4 [N m]."""
    rp_sat = sat_flags is not None and (sat_flags.roll_pitch or sat_flags.thrust_upper)
    yaw_sat = sat_flags is not None and (sat_flags.yaw or rp_sat)
    phi, th, psi = state.euler_rad
    dphi, dth, dpsi = state.euler_rate_rad_s
    sr, w_r = axis_step(st.roll, phi - sp.roll_rad, dphi - sp.roll_rate_rad_s, 0.0, p.rp, dt_s,
                        adapt and not rp_sat)
    sp_, w_p = axis_step(st.pitch, th - sp.pitch_rad, dth - sp.pitch_rate_rad_s, 0.0, p.rp, dt_s,
                         adapt and not rp_sat)
    sy, w_y = axis_step(st.yaw, wrap_pi(psi - sp.yaw_rad), dpsi - sp.yaw_rate_rad_s, 0.0, p.yaw,
                        dt_s, adapt and not yaw_sat)
    kx, ky, kz = st.inertia_scale
    jx, jy, jz = p.ixx_kg_m2 * kx, p.iyy_kg_m2 * ky, p.izz_kg_m2 * kz
    ir_om = p.rotor_inertia_kg_m2 * state.rotor_gyro_rad_s
    # f(x) of eq. 3.46 with estimated inertias, cancelled as in the thesis
    u2 = jx * w_r - sr.d_hat - (jy - jz) * dth * dpsi + ir_om * dth
    u3 = jy * w_p - sp_.d_hat - (jz - jx) * dphi * dpsi - ir_om * dphi
    u4 = jz * w_y - sy.d_hat - (jx - jy) * dphi * dth
    if adapt:
        g = p.gamma_inertia
        lo, hi = p.inertia_min_ratio, p.inertia_max_ratio
        if not rp_sat:
            kx = clamp(kx - g * sr.sigma * w_r * dt_s, lo, hi)
            ky = clamp(ky - g * sp_.sigma * w_p * dt_s, lo, hi)
            sr, sp_ = adapt_dist(sr, p.rp, dt_s), adapt_dist(sp_, p.rp, dt_s)
        if not yaw_sat:
            kz = clamp(kz - g * sy.sigma * w_y * dt_s, lo, hi)
            sy = adapt_dist(sy, p.yaw, dt_s)
    return AttitudeState(roll=sr, pitch=sp_, yaw=sy, inertia_scale=(kx, ky, kz)), (u2, u3, u4)


# --------------------------------------------------------------------------- observers
@dataclass(frozen=True)
class ObserverParams:
    """Lumped-disturbance observers and in-flight gain learning (docs/control.md, "Robust ASMC").

    Translation: ``d_hat = LP_tau[m_hat (a - g e_z) - F_thrust]`` per axis (NED), projected onto
    ``|d_hat| <= dist_ratio m_hat g``; the mass follows the hover relation
    ``m = T_up / (g + a_up)`` with time constant ``tau_mass_s``. Attitude: ``d_hat = LP_tau[J_hat
    alpha - u - f(x)]`` per axis, projected onto ``|d_hat| <= J_design max(att_dist_max k,
    att_dist_max_hyp m_lift / m_design)``; the inertia
    scale learns from the high-passed (excitation) part of ``J alpha = u + f + d`` by a normalised
    gradient with a dead zone on the excitation. Everything freezes while the mixer saturates.
    """

    enabled: bool = True
    tau_dist_s: float = 0.05  # translation observer time constant
    dist_ratio: float = 0.6  # |d_hat| <= dist_ratio * m_liftoff * g (projection)
    tau_mass_s: float = 1.0  # in-flight hover-thrust (mass) learning time constant (0 = off)
    mass_ratio_min: float = 0.4  # in flight m_hat in [min, max] * m_liftoff (projection)
    mass_ratio_max: float = 2.5
    tau_att_dist_s: float = 0.03  # attitude observer time constant (the mean delay of its Q filter)
    # order of the torque observer's Q filter (docs/control.md, "Noise in the torque demands"):
    # 1 = one stage of tau (a rate feedback of J / tau on the gyro noise); 2 (the default) = two
    # first-order stages of tau / 2 (same mean delay, the noise rolled off). With an inertia
    # over-estimate r its closed loop has complex poles of damping 1/sqrt(r): the default only
    # with the light prior below (r <= 1 below the design mass; with the former 2.2x prior a
    # 0.1 kg mocap flight went to 0.54 m)
    att_dist_order: int = 2
    # projection of the torque estimate (docs/control.md, "The torque observer's box"):
    # |d_hat| <= J_design * max(att_dist_max * k, att_dist_max_hyp * m_lift / m_design) per axis
    att_dist_max_rad_s2: float = 100.0  # of the estimated inertia J_design k
    att_dist_max_hyp_rad_s2: float = 50.0  # of the largest-hypothesis inertia J_design m_lift/m_design
    tau_excite_s: float = 0.5  # high-pass (excitation) time constant of the inertia learning
    gamma_inertia_1_s: float = 3.0  # normalised-gradient rate of the inertia scale (0 = off)
    excite_min_rad_s2: float = 2.0  # dead zone: no inertia learning below this excitation
    # no inertia learning this long after lift-off (5 tau_att_dist_s: the torque observer has
    # converged on the torque that stepped in when the ground let go), then the high-passes of the
    # regression restart from where they are, so that step is DC to it, not excitation
    inertia_learn_delay_s: float = 0.15
    # innovation gate of the yaw torque observer (docs/control.md, "The yaw gate"): a step of the
    # yaw estimate larger than yaw_gate_boxes x (its filter gain x its box) is not taken, for at
    # most yaw_gate_max_steps inner steps in a row (a persistent change is then followed); 0 = off.
    # Yaw, because the mixer gives it up first and its estimate is then held: a spike is latched
    yaw_gate_boxes: float = 4.0
    yaw_gate_max_steps: int = 8
    # lift-off inertia prior k0 = (m_hat / m_design)^p: p = 0 the design airframe whatever the mass,
    # p = 1 the plant's linear mass-inertia rule; 0.5 is the geometric mean of the two hypotheses
    # (payload at the centre vs. the airframe scaled), which halves the worst-case log ratio.
    # Below the design mass, inertia_prior_exp_light (docs/control.md, "Noise in the torque
    # demands"): an under-estimate costs bandwidth only (pole r / tau_a), an over-estimate scales
    # every noise path of the torque by r, so a light vehicle starts from the linear rule
    inertia_prior_exp: float = 0.5
    inertia_prior_exp_light: float = 1.0
    # robust lift-off: filtered climb acceleration AND climb rate above thresholds (each the larger
    # of a floor and k_sigma times the RMS of that filtered signal seen on the ground), for a window
    liftoff_tau_s: float = 0.01
    liftoff_accel_m_s2: float = 0.1  # floor of the acceleration threshold
    liftoff_climb_m_s: float = 0.001  # floor of the climb-rate threshold (noise-free sensors)
    liftoff_window_s: float = 0.0
    liftoff_k_sigma: float = 6.0
    liftoff_warmup_s: float = 0.5  # the first spool-up time: noise RMS learnt, no lift-off test
    liftoff_noise_tau_s: float = 0.25  # then the noise RMS followed while quiet (0: held from the warm-up)
    # caps of the learnt thresholds: a vehicle already climbing during the warm-up (a light one
    # lifted by the armed spin) must not teach the test that its climb is noise
    liftoff_accel_cap_m_s2: float = 0.45
    liftoff_climb_cap_m_s: float = 0.05
    # the torque observer's time constant for the first att_fast_window_s after the declared
    # lift-off (docs/control.md, "A faster torque observer after lift-off"): the torque that the
    # ground reacted (a weak rotor's) steps in when it lets go; 0 = tau_att_dist_s throughout
    tau_att_dist_liftoff_s: float = 0.015
    att_fast_window_s: float = 0.5

    def __post_init__(self) -> None:
        if self.att_dist_order not in (1, 2):  # as the fixed point (asmc_fixed_obs.quantize_observers)
            raise ValueError(f"asmc: obs.att_dist_order must be 1 or 2, got {self.att_dist_order!r}")
        if not self.liftoff_noise_tau_s >= 0.0:
            raise ValueError(f"asmc: obs.liftoff_noise_tau_s must be >= 0, got {self.liftoff_noise_tau_s!r}")
        if not self.liftoff_k_sigma > 0.0:
            raise ValueError(f"asmc: obs.liftoff_k_sigma must be > 0, got {self.liftoff_k_sigma!r}")


def lp_gain(dt_s: float, tau_s: float) -> float:
    """Discrete first-order low-pass gain (exact for a constant input over the step)."""
    return 1.0 - math.exp(-dt_s / tau_s) if tau_s > 0.0 else 1.0


@positional_replace
class TransObsState(NamedTuple):
    d_hat: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass_liftoff_kg: float = 0.5  # the lift-off estimate: centre of the projection sets
    t_up_lp_n: float = 0.0  # filtered vertical thrust (mass learning)
    a_up_lp_m_s2: float = 0.0  # filtered climb acceleration


def body_z_ned(euler_rad: tuple[float, float, float]) -> tuple[float, float, float]:
    """Third column of R(roll, pitch, yaw) (ZYX): body z axis (down) in NED."""
    phi, th, psi = euler_rad
    cf, sf, ct, st_, cp, sp = (math.cos(phi), math.sin(phi), math.cos(th), math.sin(th),
                               math.cos(psi), math.sin(psi))
    return (cf * st_ * cp + sf * sp, cf * st_ * sp - sf * cp, cf * ct)


def translation_observer_step(
    st: TransObsState, state: VehicleState, thrust_n: float, mass_hat_kg: float,
    p: PositionParams, o: ObserverParams, dt_s: float,
) -> tuple[TransObsState, float]:
    """One outer-loop step of the lumped-disturbance observer and the mass learning.

    ``thrust_n``: the thrust the rotors produce now (rotor-lag model of U1). Returns the new state
    and the new mass estimate."""
    g = p.g_m_s2
    bz = body_z_ned(state.euler_rad)
    a = state.accel_ned_m_s2
    m = mass_hat_kg
    if o.tau_mass_s > 0.0:
        b = lp_gain(dt_s, o.tau_dist_s)
        t_up = st.t_up_lp_n + b * (thrust_n * bz[2] - st.t_up_lp_n)
        a_up = st.a_up_lp_m_s2 + b * (-a[2] - st.a_up_lp_m_s2)
        m_meas = t_up / max(g + a_up, 0.5 * g)
        m0 = st.mass_liftoff_kg
        m = clamp(m + lp_gain(dt_s, o.tau_mass_s) * (m_meas - m),
                  max(p.mass_min_kg, o.mass_ratio_min * m0), min(p.mass_max_kg, o.mass_ratio_max * m0))
    else:
        t_up, a_up = st.t_up_lp_n, st.a_up_lp_m_s2
    b = lp_gain(dt_s, o.tau_dist_s)
    lim = o.dist_ratio * st.mass_liftoff_kg * g
    d = st.d_hat
    d_new = (
        clamp(d[0] + b * (m * a[0] + thrust_n * bz[0] - d[0]), -lim, lim),
        clamp(d[1] + b * (m * a[1] + thrust_n * bz[1] - d[1]), -lim, lim),
        clamp(d[2] + b * (m * (a[2] - g) + thrust_n * bz[2] - d[2]), -lim, lim),
    )
    return TransObsState(d_hat=d_new, mass_liftoff_kg=st.mass_liftoff_kg, t_up_lp_n=t_up,
                         a_up_lp_m_s2=a_up), m


@positional_replace
class AttObsState(NamedTuple):
    d_hat: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rate_prev: tuple[float, float, float] | None = None
    u_applied: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rotor-lag model of U2..U4
    a_fast: tuple[float, float, float] = (0.0, 0.0, 0.0)  # LP(alpha)
    a_slow: tuple[float, float, float] = (0.0, 0.0, 0.0)  # slower LP(alpha): high-pass = fast - slow
    y_fast: tuple[float, float, float] = (0.0, 0.0, 0.0)  # LP(u + f), per unit design inertia
    y_slow: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hp_started: bool = False  # the high-passes have restarted (the first learning step)
    d_mid: tuple[float, float, float] = (0.0, 0.0, 0.0)  # first stage of the order-2 Q filter


def att_dist_gain(dt_s: float, tau_s: float, order: int) -> float:
    """Gain of one stage of the torque observer's Q filter: ``order`` stages of ``tau_s / order``."""
    return lp_gain(dt_s, tau_s / order) if order > 1 else lp_gain(dt_s, tau_s)


def _q_stages(m: float, d: float, resid: float, b: float, lim: float, two: bool) -> tuple[float, float]:
    """The torque estimate's Q filter, one step: (first stage, estimate), each projected on +-lim."""
    if two:
        m = clamp(m + b * (resid - m), -lim, lim)
        resid = m
    return m, clamp(d + b * (resid - d), -lim, lim)


def attitude_observer_step(
    st: AttObsState, state: VehicleState, inertia_scale: tuple[float, float, float], p: AttitudeParams,
    o: ObserverParams, dt_s: float, learn: bool, bound_scale: float = 0.0, tau_dist_s: float = 0.0,
) -> tuple[AttObsState, tuple[float, float, float]]:
    """One inner-loop step of the torque observer and the inertia learning (before the law).

    Model per axis ``J alpha = u + f(x) + d`` with ``alpha`` the finite difference of the Euler
    rates, ``u`` the applied torque (rotor-lag model of the previous commands) and ``f`` the
    coupling terms of eq. 3.46 with the estimated inertias. ``bound_scale``: m_lift / m_design, the
    largest inertia scale (box of d_hat ``J_design max(att_dist_max k, att_dist_max_hyp bound_scale)``).
    ``tau_dist_s``: the estimate's time constant this step (0: tau_att_dist_s, which the learning
    keeps; order 2: two stages of tau / 2, ``d_mid`` the first). Returns the state and the scale."""
    rate = state.euler_rate_rad_s
    if st.rate_prev is None:
        return st._replace(rate_prev=rate), inertia_scale
    dphi, dth, dpsi = rate
    jd = (p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2)
    k = inertia_scale
    jx, jy, jz = jd[0] * k[0], jd[1] * k[1], jd[2] * k[2]
    ir_om = p.rotor_inertia_kg_m2 * state.rotor_gyro_rad_s
    f = ((jy - jz) * dth * dpsi - ir_om * dth, (jz - jx) * dphi * dpsi + ir_om * dphi, (jx - jy) * dphi * dth)
    u = st.u_applied
    if learn and not st.hp_started:
        st = st._replace(a_slow=st.a_fast, y_slow=st.y_fast, hp_started=True)
    bf, bs = lp_gain(dt_s, o.tau_att_dist_s), lp_gain(dt_s, o.tau_excite_s)
    bd = att_dist_gain(dt_s, tau_dist_s or o.tau_att_dist_s, o.att_dist_order)  # one stage's gain
    m_new, af, as_, yf, ys, k_new = [], [], [], [], [], []  # m_new: (first stage, estimate) per axis
    # the loop's invariants as locals (every inner step; the same values, the same arithmetic)
    r_prev, dh, dm = st.rate_prev, st.d_hat, st.d_mid
    a_fast, a_slow, y_fast, y_slow = st.a_fast, st.a_slow, st.y_fast, st.y_slow
    dist_max, dist_hyp = o.att_dist_max_rad_s2, o.att_dist_max_hyp_rad_s2 * bound_scale
    emin, gam, k_lo, k_hi = o.excite_min_rad_s2, o.gamma_inertia_1_s, p.inertia_min_ratio, p.inertia_max_ratio
    learning = learn and gam > 0.0
    for i in range(3):
        alpha = (rate[i] - r_prev[i]) / dt_s
        ki, jdi = k[i], jd[i]
        ji = jdi * ki
        lim = jdi * max(dist_max * ki, dist_hyp)
        ui, fi, dhi = u[i], f[i], dh[i]
        m_new.append(_q_stages(dm[i], dhi, ji * alpha - ui - fi, bd, lim, o.att_dist_order > 1))
        y = (ui + fi) / jdi
        a_f = a_fast[i] + bf * (alpha - a_fast[i])
        y_f = y_fast[i] + bf * (y - y_fast[i])
        a_s = a_slow[i] + bs * (a_f - a_slow[i])
        y_s = y_slow[i] + bs * (y_f - y_slow[i])
        ah, yh = a_f - a_s, y_f - y_s
        # learn only when the known input excites (|y_h| too): a disturbance step moves alpha with
        # no input and would read as a small inertia; and only from samples that an admissible
        # inertia explains (y_h / a_h inside the projection set): where the input opposes the
        # acceleration (a torque stepping in, a touchdown) the sample is disturbance, not inertia
        if learning and abs(ah) > emin and abs(yh) > emin and k_lo * ah * ah <= ah * yh <= k_hi * ah * ah:
            # normalised gradient on yh = k ah (the slowly varying disturbance is high-passed away)
            nu2 = emin * emin
            ki = clamp(ki + gam * dt_s * ah * (yh - ki * ah) / (ah * ah + nu2), k_lo, k_hi)
        af.append(a_f), as_.append(a_s), yf.append(y_f), ys.append(y_s), k_new.append(ki)
    new = AttObsState(d_hat=(m_new[0][1], m_new[1][1], m_new[2][1]), rate_prev=rate, u_applied=u,
                      a_fast=(af[0], af[1], af[2]), a_slow=(as_[0], as_[1], as_[2]),
                      y_fast=(yf[0], yf[1], yf[2]), y_slow=(ys[0], ys[1], ys[2]), hp_started=st.hp_started,
                      d_mid=(m_new[0][0], m_new[1][0], m_new[2][0]))
    return new, (k_new[0], k_new[1], k_new[2])


def feed_forward_step(rate_ff: tuple[float, float], ff_fb: tuple[float, float, float, float],
                      sp: tuple[float, float], sp_prev: tuple[float, float], fb: tuple[float, float],
                      fb_prev: tuple[float, float], dt_s: float, tau_s: float):
    """One outer step of the roll/pitch rate feed-forward [rad/s]: the reference attitude's rate
    (``sp``, one-step filter a = 0.5) and the setpoint feedback part's rate (``fb``, two
    first-order stages of ``tau_s``). Returns (rate_ff, ff_fb = (roll1, pitch1, roll2, pitch2))."""
    a = 0.5
    rate_ff = (a * rate_ff[0] + (1 - a) * (sp[0] - sp_prev[0]) / dt_s,
               a * rate_ff[1] + (1 - a) * (sp[1] - sp_prev[1]) / dt_s)
    b = lp_gain(dt_s, tau_s)
    r1, p1, r2, p2 = ff_fb
    r1 += b * ((fb[0] - fb_prev[0]) / dt_s - r1)
    p1 += b * ((fb[1] - fb_prev[1]) / dt_s - p1)
    return rate_ff, (r1, p1, r2 + b * (r1 - r2), p2 + b * (p1 - p2))


def xy_state_step(pv: tuple[float, float, float, float], pos: tuple[float, float, float],
                  vel: tuple[float, float, float], acc: tuple[float, float], dt_s: float,
                  gain: float) -> tuple[float, float, float, float]:
    """One outer step of the position loop's horizontal state (x, y, vx, vy): predicted over the
    step with the model's acceleration ``acc`` [m/s^2] (NED), then moved by ``gain``
    (1 - exp(-bw dt)) towards the measured position and velocity: the measurements below bw, the
    integrated model above it."""
    x, y, vx, vy = pv
    x += dt_s * vx + 0.5 * dt_s * dt_s * acc[0]
    y += dt_s * vy + 0.5 * dt_s * dt_s * acc[1]
    vx += dt_s * acc[0]
    vy += dt_s * acc[1]
    return (x + gain * (pos[0] - x), y + gain * (pos[1] - y),
            vx + gain * (vel[0] - vx), vy + gain * (vel[1] - vy))


# --------------------------------------------------------------------------- controller glue
@dataclass(frozen=True)
class AsmcParams:
    pos: PositionParams
    att: AttitudeParams
    design_mass_kg: float = 0.5
    # spool-up / lift-off phase (part of the controller; see docs/control.md)
    spool_thrust_start_n: float = 0.05
    spool_rate_1_s: float = 3.0  # thrust grows as exp(rate * t) until lift-off (ASMC_SPOOL_RATE)
    liftoff_climb_m_s: float = 0.02  # climb rate that declares lift-off
    liftoff_accel_m_s2: float = 0.1  # or climb acceleration (accelerometer) that declares it
    # the controller never aims closer to the ground than this while the reference is near it,
    # so that a vehicle tracking a reference that starts on the ground does not touch down again
    ground_clearance_m: float = 0.005
    # ... plus this much per unit of the lean the lift-off disturbance needs (tan of it: the
    # horizontal specific force the accelerometer shows over g, at most tan(tilt_max)): a vehicle
    # that must lean hard the moment the ground lets go does it higher up, where the lean's
    # thrust swings do not put it back down (docs/control.md, "The lean-scaled take-off clearance")
    clearance_per_lean_m: float = 0.05
    # the lean is re-measured over this window after lift-off (the mean of the disturbance
    # acceleration a_xy + T b_z,xy / m_hat) and the clearance lowered to it if smaller: one
    # accelerometer sample carries the rotor vibration (docs/control.md, the same section)
    clearance_window_s: float = 0.05
    # the lean-up at lift-off (docs/control.md, "The lean-up at lift-off"): the lean-scaled part
    # of the clearance (above ground_clearance_m) is climbed along a minimum-jerk profile of this
    # duration, its vertical velocity and acceleration fed forward (0: held there at once, as before)
    clearance_climb_s: float = 0.3
    # ... and for lean_boost_window_s after lift-off the roll/pitch reaching gain ks is multiplied
    # by 1 + min(1, tan(lean) / lean_boost_tan), tan(lean) that of the clearance (its lean-scaled
    # part / clearance_per_lean_m): the setpoint step of a hard lean-up is followed faster, a
    # lift-off that needs no lean (a weak rotor's) keeps the gain. 0: off
    lean_boost_tan: float = 0.1
    lean_boost_window_s: float = 0.3
    motor_tau_s: float = 0.02  # rotor lag model used to estimate the thrust actually produced
    inertia_from_mass: bool = True  # prior J_hat = J_design * m_hat / m_design at lift-off
    # rate feed-forward of the setpoint's feedback part (setpoint minus the reference's attitude):
    # its difference through two first-order stages of this time constant (docs/control.md,
    # "Noise in the torque demands"); the reference's own part keeps the one-step filter a = 0.5.
    # 0: the former feed-forward, the whole setpoint's difference (a = 0.5). 15 ms: 20 ms and more
    # put the gps + vibration mission test's attitude loop off (docs/control.md)
    ff_feedback_tau_s: float = 0.015
    # the horizontal position and velocity the position loop feeds back (docs/control.md, "The
    # position loop's horizontal state"): predicted with the model's acceleration (the translation
    # observer's d_hat, the rotors' thrust T, the attitude: m_hat a = d_hat - T b_z) and corrected
    # by the measured position and velocity, each at this bandwidth [1/s]: their noise above it is
    # not fed back. 0: the measured ones. With the observers only (the robust ASMC)
    xy_state_bw_1_s: float = 10.0
    # ... from this long after the declared lift-off (the measured ones before): the ground's
    # release and a weak rotor's torque are where the model's d_hat lags most (docs/control.md)
    xy_state_start_s: float = 0.5
    obs: ObserverParams = ObserverParams(enabled=False)  # the float controller turns it on


@dataclass(frozen=True)
class AsmcTuning:
    """What a user tunes in flight (firmware parameters ``ASMC_*``, ``ATT_TILT_MAX``,
    ``MOT_SPIN_ARM``): the one typed update that reaches the controller when one of them
    changes. The defaults here ARE the parameter defaults (``firmware_py.params.table`` reads them).

    Per channel: surface gains k1 [1/s], k0 [1/s^2], reaching gain ks [1/s];
    gamma_mass_kg_s3_m2: mass adaptation rate; spool_rate_1_s: spool-up growth rate;
    tilt_max_rad: largest roll/pitch reference; spool_thrust_start_n: spool-up start thrust.
    The rest tune the observers (:class:`ObserverParams`; the fixed-point controller reads the
    same parameters): obs_enabled (1 on, 0 off: the laws without observers),
    time constants, inertia learning rate and the lift-off test thresholds.
    """

    xy_k1_1_s: float = 4.0
    xy_k0_1_s2: float = 4.0
    xy_ks_1_s: float = 3.0
    z_k1_1_s: float = 4.0
    z_k0_1_s2: float = 4.0
    z_ks_1_s: float = 3.0
    rp_k1_1_s: float = 16.0
    rp_k0_1_s2: float = 40.0
    rp_ks_1_s: float = 12.0
    yaw_k1_1_s: float = 8.0
    yaw_k0_1_s2: float = 10.0
    yaw_ks_1_s: float = 6.0
    gamma_mass_kg_s3_m2: float = 0.05
    spool_rate_1_s: float = 3.0
    tilt_max_rad: float = math.radians(35.0)
    spool_thrust_start_n: float = 0.05
    obs_enabled: float = 1.0
    dob_tau_s: float = ObserverParams.tau_dist_s
    att_dob_tau_s: float = ObserverParams.tau_att_dist_s
    mass_tau_s: float = ObserverParams.tau_mass_s
    gamma_inertia_1_s: float = ObserverParams.gamma_inertia_1_s
    liftoff_accel_m_s2: float = ObserverParams.liftoff_accel_m_s2
    liftoff_climb_m_s: float = ObserverParams.liftoff_climb_m_s
    liftoff_window_s: float = ObserverParams.liftoff_window_s
    liftoff_noise_tau_s: float = ObserverParams.liftoff_noise_tau_s
    xy_state_bw_1_s: float = AsmcParams.xy_state_bw_1_s


DEFAULT_TUNING = AsmcTuning()


def with_tuning(base: AsmcParams, t: AsmcTuning) -> AsmcParams:
    """``base`` with the tuned values of ``t`` (everything else, e.g. limits, kept)."""
    pos = replace(base.pos,
                  xy=replace(base.pos.xy, k1_1_s=t.xy_k1_1_s, k0_1_s2=t.xy_k0_1_s2, ks_1_s=t.xy_ks_1_s),
                  z=replace(base.pos.z, k1_1_s=t.z_k1_1_s, k0_1_s2=t.z_k0_1_s2, ks_1_s=t.z_ks_1_s),
                  gamma_mass=t.gamma_mass_kg_s3_m2, tilt_max_rad=t.tilt_max_rad)
    att = replace(base.att,
                  rp=replace(base.att.rp, k1_1_s=t.rp_k1_1_s, k0_1_s2=t.rp_k0_1_s2, ks_1_s=t.rp_ks_1_s),
                  yaw=replace(base.att.yaw, k1_1_s=t.yaw_k1_1_s, k0_1_s2=t.yaw_k0_1_s2,
                              ks_1_s=t.yaw_ks_1_s))
    # a parameter can turn the observers off, never on where the construction left them off
    obs = replace(base.obs, enabled=base.obs.enabled and t.obs_enabled >= 0.5, tau_dist_s=t.dob_tau_s,
                  tau_att_dist_s=t.att_dob_tau_s, tau_mass_s=t.mass_tau_s,
                  gamma_inertia_1_s=t.gamma_inertia_1_s, liftoff_accel_m_s2=t.liftoff_accel_m_s2,
                  liftoff_climb_m_s=t.liftoff_climb_m_s, liftoff_window_s=t.liftoff_window_s,
                  liftoff_noise_tau_s=t.liftoff_noise_tau_s)
    return replace(base, pos=pos, att=att, spool_rate_1_s=t.spool_rate_1_s,
                   spool_thrust_start_n=t.spool_thrust_start_n, obs=obs, xy_state_bw_1_s=t.xy_state_bw_1_s)


def default_asmc_params(design_mass_kg: float = 0.5, tuning: AsmcTuning = DEFAULT_TUNING, *,
                        observers: ObserverParams | None = None) -> AsmcParams:
    """The project ASMC's parameters. ``observers``: the lumped-disturbance observers, in-flight
    mass/inertia learning and robust lift-off test (the float controller's default, see
    ``make_controller``); None keeps them off (the laws without observers, as ASMC_OBS_EN = 0)."""
    t = tuning
    xy = AxisGains(k1_1_s=t.xy_k1_1_s, k0_1_s2=t.xy_k0_1_s2, ks_1_s=t.xy_ks_1_s, int_limit=2.0,
                   gamma_dist=0.0, dist_limit=2.0)
    z = AxisGains(k1_1_s=t.z_k1_1_s, k0_1_s2=t.z_k0_1_s2, ks_1_s=t.z_ks_1_s, int_limit=2.0,
                  gamma_dist=0.0, dist_limit=5.0)
    rp = AxisGains(k1_1_s=t.rp_k1_1_s, k0_1_s2=t.rp_k0_1_s2, ks_1_s=t.rp_ks_1_s, int_limit=0.5,
                   gamma_dist=0.0, dist_limit=0.5)
    yaw = AxisGains(k1_1_s=t.yaw_k1_1_s, k0_1_s2=t.yaw_k0_1_s2, ks_1_s=t.yaw_ks_1_s, int_limit=0.5,
                    gamma_dist=0.0, dist_limit=0.5)
    k = design_mass_kg / 0.5
    return AsmcParams(
        pos=PositionParams(xy=xy, z=z, gamma_mass=t.gamma_mass_kg_s3_m2),
        att=AttitudeParams(rp=rp, yaw=yaw, ixx_kg_m2=3.8278e-3 * k, iyy_kg_m2=3.8278e-3 * k,
                           izz_kg_m2=7.6566e-3 * k, gamma_inertia=0.0),
        design_mass_kg=design_mass_kg,
        obs=observers if observers is not None else ObserverParams(enabled=False),
        xy_state_bw_1_s=t.xy_state_bw_1_s,
    )


def takeoff_clearance_m(ax_m_s2: float, ay_m_s2: float, p: AsmcParams) -> float:
    """The take-off clearance [m] for a lift-off whose accelerometer shows the horizontal
    specific force (ax, ay) [m/s^2] (NED): ``h0 + c_lean tan(lean)``, the lean that balances it
    ``tan = |a_h| / g`` capped at the tilt limit."""
    tan_lean = min(math.hypot(ax_m_s2, ay_m_s2) / p.pos.g_m_s2, math.tan(p.pos.tilt_max_rad))
    return p.ground_clearance_m + p.clearance_per_lean_m * tan_lean


def reference_held_at(ref: PositionReference, alt_m: float) -> PositionReference:
    """``ref`` with its altitude held at ``alt_m`` (vertical velocity and acceleration 0)."""
    return PositionReference(pos_ned_m=(ref.pos_ned_m[0], ref.pos_ned_m[1], -alt_m),
                             vel_ned_m_s=(ref.vel_ned_m_s[0], ref.vel_ned_m_s[1], 0.0),
                             acc_ned_m_s2=(ref.acc_ned_m_s2[0], ref.acc_ned_m_s2[1], 0.0),
                             yaw_rad=ref.yaw_rad, yaw_rate_rad_s=ref.yaw_rate_rad_s, xy_free=ref.xy_free)


_UNIT_STEP = quintic_coeffs(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0)  # the trajectory's rest-to-rest quintic


def min_jerk_unit(tau: float) -> tuple[float, float, float]:
    """The minimum-jerk step 0 -> 1 at ``tau`` in [0, 1] (clipped): s, ds/dtau, d2s/dtau2 (the
    mission's quintic, ``firmware_py.lib.trajectory``, over a unit duration)."""
    s, sd, sdd, _jerk = eval_quintic(_UNIT_STEP, clamp(tau, 0.0, 1.0), 1.0)
    return s, sd, sdd


def takeoff_reference(ref: PositionReference, ctl: AsmcController, t_s: float) -> PositionReference:
    """``ref`` held at the take-off clearance: ``ground + h0`` at once, the lean-scaled rest
    ``clearance - h0`` along :func:`min_jerk_unit` over ``clearance_climb_s`` from the lift-off,
    its vertical velocity and acceleration fed forward (NED: up is negative). A reference that is
    already above that climb is followed as it is (a fast climb is not held back, and the hand-over
    when the clearance ends is continuous)."""
    p = ctl.p
    h0 = ctl.ground_alt_m + p.ground_clearance_m
    extra = ctl.clearance_m - p.ground_clearance_m
    t_c = p.clearance_climb_s
    if t_c <= 0.0 or extra <= 0.0:
        return reference_held_at(ref, ctl.ground_alt_m + ctl.clearance_m)
    s, sd, sdd = min_jerk_unit((t_s - (ctl.liftoff_time_s or 0.0)) / t_c)
    if -ref.pos_ned_m[2] >= h0 + extra * s:
        return ref
    vz, az = -extra * sd / t_c, -extra * sdd / (t_c * t_c)
    return PositionReference(pos_ned_m=(ref.pos_ned_m[0], ref.pos_ned_m[1], -(h0 + extra * s)),
                             vel_ned_m_s=(ref.vel_ned_m_s[0], ref.vel_ned_m_s[1], vz),
                             acc_ned_m_s2=(ref.acc_ned_m_s2[0], ref.acc_ned_m_s2[1], az),
                             yaw_rad=ref.yaw_rad, yaw_rate_rad_s=ref.yaw_rate_rad_s, xy_free=ref.xy_free)


def lean_boosted_att(ctl: AsmcController, t_s: float) -> AttitudeParams:
    """The attitude law's parameters this inner step: within ``lean_boost_window_s`` of the
    lift-off the roll/pitch ks times ``1 + min(1, tan(lean) / lean_boost_tan)``, the lean that of
    the take-off clearance; otherwise (and with the boost off) ``ctl.p.att`` itself."""
    p = ctl.p
    if (p.lean_boost_tan <= 0.0 or p.clearance_per_lean_m <= 0.0 or ctl.liftoff_time_s is None
            or t_s - ctl.liftoff_time_s >= p.lean_boost_window_s):
        return p.att
    tan_lean = (ctl.clearance_m - p.ground_clearance_m) / p.clearance_per_lean_m
    f = 1.0 + clamp(tan_lean / p.lean_boost_tan, 0.0, 1.0)
    return replace(p.att, rp=replace(p.att.rp, ks_1_s=p.att.rp.ks_1_s * f))


def xy_free_reference(ref: PositionReference, state: VehicleState) -> PositionReference:
    """ALT_HOLD (``ref.xy_free``): the horizontal position the position loop feeds back (``state``,
    its own filtered state) is the reference, so the horizontal position error is zero."""
    return PositionReference(pos_ned_m=(state.pos_ned_m[0], state.pos_ned_m[1], ref.pos_ned_m[2]),
                             vel_ned_m_s=ref.vel_ned_m_s, acc_ned_m_s2=ref.acc_ned_m_s2, yaw_rad=ref.yaw_rad,
                             yaw_rate_rad_s=ref.yaw_rate_rad_s)


def clearance_window_step(ctl: AsmcController, state: VehicleState,
                          dt_s: float) -> tuple[tuple[float, float, int], float]:
    """One outer step of the take-off clearance's window (open while ``ctl._clr``'s count is > 0):
    add the translation observer's measurement of the disturbance ``m_hat a_xy + T b_z,xy`` [N];
    at the window's end (``clearance_window_s`` after lift-off) the clearance becomes the smaller of
    the lift-off sample's and the mean's (over ``m_hat``, [m/s^2]). Returns (window, clearance [m])."""
    bz, a = body_z_ned(state.euler_rad), state.accel_ned_m_s2
    m, t = ctl.pos_state.mass_hat_kg, ctl.thrust_est_n
    sx, sy, n = ctl._clr
    sx, sy, n = sx + m * a[0] + t * bz[0], sy + m * a[1] + t * bz[1], n + 1
    if state.time_s - (ctl.liftoff_time_s or 0.0) < ctl.p.clearance_window_s - 0.5 * dt_s:
        return (sx, sy, n), ctl.clearance_m
    return (sx, sy, 0), min(ctl.clearance_m, takeoff_clearance_m(sx / (n * m), sy / (n * m), ctl.p))


def xy_state_of(ctl: AsmcController, state: VehicleState,
                dt_s: float) -> tuple[tuple[float, float, float, float] | None, VehicleState]:
    """The controller's next ``xy_state_step`` state (from this step's measurement when it has none)
    and ``state`` with that horizontal position and velocity. The model's acceleration is
    ``(d_hat - T b_z) / m_hat``: the translation observer's estimate and the rotors' thrust now.
    Off (``xy_state_bw_1_s = 0``, no observers, or less than ``xy_state_start_s`` after the
    lift-off): ``state`` as measured, no state kept."""
    pp, t_fly = ctl.p, state.time_s - (ctl.liftoff_time_s or 0.0)
    if pp.xy_state_bw_1_s <= 0.0 or not pp.obs.enabled or t_fly < pp.xy_state_start_s - 0.5 * dt_s:
        return None, state
    p, v = state.pos_ned_m, state.vel_ned_m_s
    if ctl._xy_pv is None:
        pv = (p[0], p[1], v[0], v[1])
    else:
        bz, d, m, t = body_z_ned(state.euler_rad), ctl.tobs.d_hat, ctl.pos_state.mass_hat_kg, ctl.thrust_est_n
        acc = ((d[0] - t * bz[0]) / m, (d[1] - t * bz[1]) / m)
        pv = xy_state_step(ctl._xy_pv, p, v, acc, dt_s, lp_gain(dt_s, 1.0 / ctl.p.xy_state_bw_1_s))
    return pv, VehicleState(state.time_s, (pv[0], pv[1], p[2]), (pv[2], pv[3], v[2]), state.euler_rad,
                            state.euler_rate_rad_s, state.rates_body_rad_s, state.accel_ned_m_s2,
                            state.rotor_gyro_rad_s)


def held_estimates(prev: AttObsState, new: AttObsState, *, yaw_only: bool) -> AttObsState:
    """``new`` (the signals followed) with ``prev``'s torque estimates, only yaw's with
    ``yaw_only`` (only the yaw torque was reduced: roll and pitch got what was asked)."""
    if not yaw_only:
        return new._replace(d_hat=prev.d_hat, d_mid=prev.d_mid)
    d, m = new.d_hat, new.d_mid
    return new._replace(d_hat=(d[0], d[1], prev.d_hat[2]), d_mid=(m[0], m[1], prev.d_mid[2]))


def yaw_gate_step(prev: AttObsState, new: AttObsState, gated: int, box_nm: float, gain: float,
                  o: ObserverParams) -> tuple[AttObsState, int]:
    """The yaw torque estimate keeps its previous value when this step's change exceeds the gate
    ``gain yaw_gate_boxes box_nm`` (a touchdown's rate spike; ``gain``: the Q filter's step gain
    this step), unless it has for ``yaw_gate_max_steps`` steps in a row (then it is followed until
    inside again). Returns (the estimates, the steps in a row the gate has held)."""
    two = o.att_dist_order > 1  # the first stage of Q is the one a spike of the residual reaches
    old, nw = (prev.d_mid if two else prev.d_hat)[2], (new.d_mid if two else new.d_hat)[2]
    if abs(nw - old) <= gain * o.yaw_gate_boxes * box_nm:
        return new, 0
    if gated >= o.yaw_gate_max_steps:  # persistent: followed until inside again
        return new, gated
    return held_estimates(prev, new, yaw_only=True), gated + 1


class AsmcController:
    """Project ASMC with its lift-off phase. Outer loop ``update_position`` (e.g. 100 Hz), inner
    loop ``update_attitude`` (e.g. 400 Hz). Phases: ``idle`` (motors at rest), ``spool`` (thrust
    ramps geometrically, attitude held level, no adaptation), ``flying``.
    """

    name = "asmc"

    def __init__(self, params: AsmcParams | None = None) -> None:
        self._base_p = params or default_asmc_params()
        self.set_params(self._base_p)
        self.reset()

    def reset(self) -> None:
        self.pos_state = PositionState(mass_hat_kg=self.p.design_mass_kg)
        self.att_state = AttitudeState()
        self.phase = "idle"
        self.spool_thrust_n = 0.0
        self.thrust_est_n = 0.0
        self.liftoff_time_s: float | None = None
        self.ground_alt_m = 0.0
        self.takeoff_clearance = False
        self.clearance_m = self.p.ground_clearance_m  # this take-off's clearance (set at lift-off)
        self._clr = (0.0, 0.0, 0)  # the clearance window: sums of the disturbance [N], samples (0 closed)
        self.setpoint = AttitudeSetpoint(0.0, 0.0, 0.0)
        self.sat = SaturationFlags()
        # set by the firmware while its land detector suspects ground contact: the ground's
        # reaction is not a disturbance to learn (like ArduPilot freezing I-terms when landing)
        self.hold_adaptation = False
        self._prev_sp: tuple[float, float] | None = None
        self._sp_time_s = 0.0
        self._rate_ff = (0.0, 0.0)
        self._ff_fb: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # feedback part's stages
        self._prev_fb, self._xy_pv = (0.0, 0.0), None  # _xy_pv: xy_state_of's (x, y, vx, vy)
        self._prev_vel_d: float | None = None
        self.tobs = TransObsState()
        self.aobs = AttObsState()
        self._lo_a = 0.0  # robust lift-off: filtered climb acceleration, climb rate, thrust
        self._lo_v, self._lo_t = 0.0, 0.0
        self._lo_s = 0.0  # time both conditions have held
        self._lo_ms_a, self._lo_ms_v = 0.0, 0.0  # mean squares of the filtered signals on the ground
        self._lo_t_spool = 0.0
        self._yaw_gated = 0  # inner steps in a row the yaw torque observer's gate has held

    def set_params(self, params: AsmcParams) -> None:
        """New gains/limits; the estimates are kept. With the observers on, the mass is learnt
        from the hover relation and the tracking-error (sigma) gradient law is off: driven by
        large errors it is what ran the mass to its clamp (docs/control.md)."""
        if params.obs.enabled and params.pos.gamma_mass != 0.0:
            params = replace(params, pos=replace(params.pos, gamma_mass=0.0))
        self.p = params

    def apply_tuning(self, tuning: AsmcTuning) -> None:
        """A firmware parameter changed: the tuned values on top of the construction-time params."""
        self.set_params(with_tuning(self._base_p, tuning))

    @property
    def mass_estimate_kg(self) -> float:
        return self.pos_state.mass_hat_kg

    @property
    def design_inertia_kg_m2(self) -> tuple[float, float, float]:
        a = self.p.att
        return (a.ixx_kg_m2, a.iyy_kg_m2, a.izz_kg_m2)

    def hold_level(self, yaw_rad: float, thrust_n: float, now_s: float) -> None:
        """Level attitude at ``thrust_n`` with the heading held (STABILIZE without a pilot)."""
        self.setpoint = AttitudeSetpoint(0.0, 0.0, yaw_rad, thrust_n=thrust_n)
        self._sp_time_s = now_s
        self._rate_ff = (0.0, 0.0)
        self._ff_fb = (0.0, 0.0, 0.0, 0.0)
        self._prev_sp, self._xy_pv = None, None  # the next setpoint starts afresh (feed-forward, xy_state)

    def reset_attitude_integrators(self) -> None:
        """Ground contact (interface.Controller): the torque estimates and attitude integrals to 0."""
        self.aobs = self.aobs._replace(d_hat=(0.0, 0.0, 0.0), d_mid=(0.0, 0.0, 0.0))
        self.att_state = AttitudeState(inertia_scale=self.att_state.inertia_scale)

    def _yaw_box_nm(self) -> float:
        """The yaw torque observer's box [N m] (its projection, ``ObserverParams``)."""
        o, bound = self.p.obs, self.tobs.mass_liftoff_kg / self.p.design_mass_kg
        return self.p.att.izz_kg_m2 * max(o.att_dist_max_rad_s2 * self.att_state.inertia_scale[2],
                                          o.att_dist_max_hyp_rad_s2 * bound)

    def start(self) -> None:
        """Arm: begin the spool-up and lift-off phase."""
        if self.phase == "idle":
            self.phase = "spool"
            self.spool_thrust_n = self.p.spool_thrust_start_n

    @property
    def airborne(self) -> bool:
        return self.phase == "flying"

    def notify_saturation(self, flags: SaturationFlags) -> None:
        self.sat = flags

    def update_position(self, state: VehicleState, ref: PositionReference, dt_s: float) -> None:
        if self.phase == "idle":
            self.setpoint = AttitudeSetpoint(0.0, 0.0, ref.yaw_rad, thrust_n=0.0)
            return
        if self.phase == "spool":
            climb = -state.vel_ned_m_s[2]
            a_up = -state.accel_ned_m_s2[2]
            if self._lifted(climb, a_up, dt_s):
                self._liftoff(state)
            else:
                a = lp_gain(dt_s, self.p.motor_tau_s)
                self.thrust_est_n += a * (self.spool_thrust_n - self.thrust_est_n)
                # the lift-off test's warm-up holds the armed-idle thrust: the ground noise is
                # learnt while the vehicle is certainly on the ground (MOT_SPIN_ARM's idle thrust
                # is 0.43 N, and a 0.1 kg vehicle at 3 /s would leave within the warm-up)
                o = self.p.obs
                if not o.enabled or self._lo_t_spool >= o.liftoff_warmup_s - 0.5 * dt_s:
                    self.spool_thrust_n *= math.exp(self.p.spool_rate_1_s * dt_s)
                self.setpoint = AttitudeSetpoint(0.0, 0.0, ref.yaw_rad, thrust_n=self.spool_thrust_n)
                return
        elif self._clr[2]:
            self._clr, self.clearance_m = clearance_window_step(self, state, dt_s)
        self.takeoff_clearance = (self.takeoff_clearance
                                  and -ref.pos_ned_m[2] < self.ground_alt_m + self.clearance_m)
        if self.takeoff_clearance:
            ref = takeoff_reference(ref, self, state.time_s)
        o = self.p.obs
        if o.enabled:
            frozen = self.hold_adaptation or self.sat.thrust_upper or self.sat.thrust_lower
            if not frozen:
                self.tobs, m = translation_observer_step(self.tobs, state, self.thrust_est_n,
                                                         self.pos_state.mass_hat_kg, self.p.pos, o, dt_s)
                ps, dh = self.pos_state, self.tobs.d_hat
                self.pos_state = ps._replace(x=ps.x._replace(d_hat=dh[0]), y=ps.y._replace(d_hat=dh[1]),
                                             z=ps.z._replace(d_hat=dh[2]), mass_hat_kg=m)
        self._xy_pv, state = xy_state_of(self, state, dt_s)
        ref = xy_free_reference(ref, state) if ref.xy_free else ref
        self.pos_state, out = position_step(self.pos_state, state, ref, self.p.pos, dt_s,
                                            adapt=not self.hold_adaptation, sat_flags=self.sat)
        # the rotors' thrust over the next step (rotor-lag model of U1), for the observer
        self.thrust_est_n += lp_gain(dt_s, self.p.motor_tau_s) * (out.thrust_n - self.thrust_est_n)
        self._rate_feed_forward(out, ref, dt_s)
        self._sp_time_s = state.time_s
        ff = self._ff_fb
        self.setpoint = AttitudeSetpoint(
            roll_rad=out.roll_rad, pitch_rad=out.pitch_rad, yaw_rad=ref.yaw_rad,
            roll_rate_rad_s=self._rate_ff[0] + ff[2], pitch_rate_rad_s=self._rate_ff[1] + ff[3],
            yaw_rate_rad_s=ref.yaw_rate_rad_s, thrust_n=out.thrust_n,
        )

    def _rate_feed_forward(self, out: PositionOutput, ref: PositionReference, dt_s: float) -> None:
        """The roll/pitch rate feed-forward [rad/s] the inner loop interpolates with, in two parts
        (docs/control.md, "Noise in the torque demands"): the rate of the reference's attitude
        (noise-free; ``_rate_ff``, one-step filter a = 0.5) and the rate of the setpoint's feedback
        part (position/velocity noise in it: two first-order stages of ``ff_feedback_tau_s``)."""
        if self.p.ff_feedback_tau_s <= 0.0:  # the former feed-forward: of the whole setpoint
            sp_ff = (out.roll_rad, out.pitch_rad)
        else:  # the reference's thrust direction m_hat (a_ref - g e_z), as ff_attitudes_q
            pp, m, ra = self.p.pos, self.pos_state.mass_hat_kg, ref.acc_ned_m_s2
            sp_ff = attitude_from_force(m * ra[0], m * ra[1], min(m * (ra[2] - pp.g_m_s2), -pp.thrust_min_n),
                                        ref.yaw_rad)
        fb = (out.roll_rad - sp_ff[0], out.pitch_rad - sp_ff[1])
        if self._prev_sp is not None:
            self._rate_ff, self._ff_fb = feed_forward_step(self._rate_ff, self._ff_fb, sp_ff, self._prev_sp,
                                                           fb, self._prev_fb, dt_s, self.p.ff_feedback_tau_s)
        self._prev_sp = sp_ff
        self._prev_fb = fb

    def _lifted(self, climb_m_s: float, a_up_m_s2: float, dt_s: float) -> bool:
        """Lift-off test. Without the observers: climb rate OR climb acceleration above its
        threshold (noise-free sensors). With them: the filtered climb acceleration AND the
        filtered climb rate above their thresholds, both held for a window, so that sensor noise
        on the ground does not declare it."""
        o = self.p.obs
        if not o.enabled:
            return climb_m_s > self.p.liftoff_climb_m_s or a_up_m_s2 > self.p.liftoff_accel_m_s2
        b = lp_gain(dt_s, o.liftoff_tau_s)
        self._lo_a += b * (a_up_m_s2 - self._lo_a)
        self._lo_v += b * (climb_m_s - self._lo_v)
        self._lo_t += b * (self.thrust_est_n - self._lo_t)
        a_f, v_f = self._lo_a, self._lo_v
        thr_a = max(o.liftoff_accel_m_s2, min(o.liftoff_accel_cap_m_s2,
                                              o.liftoff_k_sigma * math.sqrt(self._lo_ms_a)))
        thr_v = max(o.liftoff_climb_m_s, min(o.liftoff_climb_cap_m_s,
                                             o.liftoff_k_sigma * math.sqrt(self._lo_ms_v)))
        armed = self._lo_t_spool >= o.liftoff_warmup_s
        up = armed and a_f > thr_a and v_f > thr_v
        if up:
            self._lo_s += dt_s
        else:
            self._lo_s = 0.0
        if not armed:  # the noise level on the ground: mean squares over the warm-up (an offset counts)
            n = self._lo_t_spool / dt_s + 1.0
            self._lo_ms_a += (a_f * a_f - self._lo_ms_a) / n
            self._lo_ms_v += (v_f * v_f - self._lo_ms_v) / n
        elif o.liftoff_noise_tau_s > 0.0 and abs(a_f) <= thr_a and abs(v_f) <= thr_v:
            # ... and through the spool-up while both signals stay inside their thresholds (rotor
            # vibration grows with the rotor speed squared), each sample clipped at 2 RMS (at least
            # 2 floor / k_sigma) so that a rising lift-off signal cannot carry its threshold away
            # (docs/control.md, "Lift-off test")
            c, k2 = lp_gain(dt_s, o.liftoff_noise_tau_s), o.liftoff_k_sigma * o.liftoff_k_sigma
            cap_a = 4.0 * max(self._lo_ms_a, o.liftoff_accel_m_s2 * o.liftoff_accel_m_s2 / k2)
            cap_v = 4.0 * max(self._lo_ms_v, o.liftoff_climb_m_s * o.liftoff_climb_m_s / k2)
            self._lo_ms_a += c * (min(a_f * a_f, cap_a) - self._lo_ms_a)
            self._lo_ms_v += c * (min(v_f * v_f, cap_v) - self._lo_ms_v)
        self._lo_t_spool += dt_s
        return up and self._lo_s >= o.liftoff_window_s

    def _liftoff(self, state: VehicleState) -> None:
        """Learn the hover thrust: m_hat = T / (g + climb acceleration)."""
        g = self.p.pos.g_m_s2
        a_up = -state.accel_ned_m_s2[2]
        thrust = self.thrust_est_n
        if self.p.obs.enabled:  # the filtered values the test used (same delay on both)
            a_up, thrust = self._lo_a, self._lo_t
        m_hat = clamp(thrust / (g + max(a_up, -0.5 * g)), self.p.pos.mass_min_kg,
                      self.p.pos.mass_max_kg)
        # the accelerometer at lift-off also shows the horizontal disturbance (wind): d = m a
        ax, ay = state.accel_ned_m_s2[0], state.accel_ned_m_s2[1]
        lim = self.p.pos.xy.dist_limit
        self.pos_state = PositionState(
            x=AxisState(d_hat=clamp(m_hat * ax, -lim, lim)),
            y=AxisState(d_hat=clamp(m_hat * ay, -lim, lim)),
            mass_hat_kg=m_hat,
        )
        if self.p.obs.enabled:  # a prior the observers then correct
            ratio, o = m_hat / self.p.design_mass_kg, self.p.obs
            k = ratio ** (o.inertia_prior_exp if ratio >= 1.0 else o.inertia_prior_exp_light)
            k = clamp(k, self.p.att.inertia_min_ratio, self.p.att.inertia_max_ratio)  # the projection's box
            self.att_state = AttitudeState(inertia_scale=(k, k, k))
        elif self.p.inertia_from_mass:
            k = m_hat / self.p.design_mass_kg
            self.att_state = AttitudeState(inertia_scale=(k, k, k))
        ps = self.pos_state
        self.tobs = TransObsState(d_hat=(ps.x.d_hat, ps.y.d_hat, 0.0), mass_liftoff_kg=m_hat,
                                  t_up_lp_n=thrust, a_up_lp_m_s2=a_up)
        self.aobs, self._xy_pv = AttObsState(), None  # xy_state_of starts from the next measurement
        self.phase = "flying"
        self.liftoff_time_s = state.time_s
        self.ground_alt_m = -state.pos_ned_m[2]
        self.takeoff_clearance = True
        self.clearance_m = takeoff_clearance_m(ax, ay, self.p)
        # the window's first sample: the lift-off sample itself, m_hat a (not d_hat's clamped start)
        self._clr = (m_hat * ax, m_hat * ay, 1 if self.p.clearance_window_s > 0.0 else 0)

    def update_attitude(self, state: VehicleState, dt_s: float) -> ControlSignals:
        sp = self.setpoint
        if self.phase != "flying":
            return ControlSignals(sp.thrust_n, 0.0, 0.0, 0.0)
        # interpolate the 100 Hz setpoint with its rate at the inner-loop rate
        tau = state.time_s - self._sp_time_s
        sp_i = AttitudeSetpoint(
            roll_rad=sp.roll_rad + sp.roll_rate_rad_s * tau,
            pitch_rad=sp.pitch_rad + sp.pitch_rate_rad_s * tau,
            yaw_rad=sp.yaw_rad + sp.yaw_rate_rad_s * tau,
            roll_rate_rad_s=sp.roll_rate_rad_s, pitch_rate_rad_s=sp.pitch_rate_rad_s,
            yaw_rate_rad_s=sp.yaw_rate_rad_s, thrust_n=sp.thrust_n,
        )
        o = self.p.obs
        if o.enabled:
            sat = self.sat
            # yaw saturated alone: roll and pitch got what was asked, so their estimates learn on
            frozen_rp = self.hold_adaptation or sat.roll_pitch or sat.thrust_upper
            frozen = frozen_rp or sat.yaw
            at = self.att_state
            t_fly = state.time_s - (self.liftoff_time_s or 0.0)
            tau_d = o.tau_att_dist_s
            if o.tau_att_dist_liftoff_s > 0.0 and t_fly < o.att_fast_window_s:
                # never slower than the user's own torque observer (ASMC_ADOB_TAU below 15 ms)
                tau_d = min(o.tau_att_dist_liftoff_s, o.tau_att_dist_s)
            aobs, k = attitude_observer_step(self.aobs, state, at.inertia_scale, self.p.att, o, dt_s,
                                             learn=not frozen_rp and t_fly > o.inertia_learn_delay_s,
                                             bound_scale=self.tobs.mass_liftoff_kg / self.p.design_mass_kg,
                                             tau_dist_s=tau_d)
            if o.yaw_gate_boxes > 0.0:
                aobs, self._yaw_gated = yaw_gate_step(self.aobs, aobs, self._yaw_gated, self._yaw_box_nm(),
                                                      att_dist_gain(dt_s, tau_d, o.att_dist_order), o)
            if frozen:  # keep the estimates (only yaw's if only yaw saturated), follow the signals
                k = at.inertia_scale if frozen_rp else (k[0], k[1], at.inertia_scale[2])
                aobs = held_estimates(self.aobs, aobs, yaw_only=not frozen_rp)
            self.aobs = aobs
            dh = aobs.d_hat
            self.att_state = at._replace(roll=at.roll._replace(d_hat=dh[0]),
                                         pitch=at.pitch._replace(d_hat=dh[1]),
                                         yaw=at.yaw._replace(d_hat=dh[2]), inertia_scale=k)
        pa = lean_boosted_att(self, state.time_s)
        self.att_state, (u2, u3, u4) = attitude_step(self.att_state, state, sp_i, pa, dt_s,
                                                     adapt=not self.hold_adaptation, sat_flags=self.sat)
        if o.enabled:
            b = lp_gain(dt_s, self.p.motor_tau_s)
            ua = self.aobs.u_applied
            self.aobs = self.aobs._replace(u_applied=(ua[0] + b * (u2 - ua[0]), ua[1] + b * (u3 - ua[1]),
                                                      ua[2] + b * (u4 - ua[2])))
        return ControlSignals(sp.thrust_n, u2, u3, u4)

    def internals(self) -> dict:
        ps, at = self.pos_state, self.att_state
        return {
            "sigma": (ps.x.sigma, ps.y.sigma, ps.z.sigma, at.roll.sigma, at.pitch.sigma, at.yaw.sigma),
            "d_hat": (ps.x.d_hat, ps.y.d_hat, ps.z.d_hat, at.roll.d_hat, at.pitch.d_hat, at.yaw.d_hat),
            "mass_hat_kg": ps.mass_hat_kg,
            "inertia_scale": at.inertia_scale,
        }
