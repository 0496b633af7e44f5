"""The project ASMC in integer (fixed-point) arithmetic: same laws as control/asmc.py.

Design
------
The float module ``firmware_py.lib.control.asmc`` is the reference; this module implements the same
discrete-time laws (``axis_step``, ``adapt_dist``, ``position_step``, ``attitude_from_force``,
``attitude_step`` and the lift-off phase of ``AsmcController``; the observers, in-flight mass and
inertia learning and the robust lift-off test in :mod:`firmware_py.lib.control.asmc_fixed_obs`) on
Python ints that hold int32 values in the Q-formats of :mod:`firmware_py.lib.control.fixed` (table
in docs/fixed-point.md). With default parameters it flies the laws of ``make_controller("asmc")``:

- gains and limits are taken from the same :class:`~firmware_py.lib.control.asmc.AsmcParams`
  (``default_asmc_params``) and converted to scaled integers at construction
  (:func:`quantize_params`), so tuning of the float controller carries over; a parameter that
  does not fit its Q-format is rejected with ValueError;
- constants that depend on the loop period (``dt``, ``1/dt``, ``exp(rate dt)``,
  ``1 - exp(-dt/tau)``) are computed once per distinct period (:func:`rate_constants`), as a
  firmware computes them from its build-time loop rate; the hot path never sees a float;
- :class:`AsmcFixedController` converts ``VehicleState`` floats to integers at its boundary
  (what a sensor driver delivering fixed-point does) and converts the integer outputs back
  to floats (what the motor driver would take as integers);
- every step function (``*_q``) uses only int add/sub/multiply/shift/compare, the table/Newton
  routines of ``fixed`` and clamps; integrators and estimates are clamped in the scaled
  domain; adaptation freezes on mixer saturation as in the float controller.

Divisions: only by constants (shifts, reciprocal constants) and by ``cos(roll) cos(pitch)``
(bounded below by ``cos(tilt_max)``), ``|F|`` and ``|F_h|`` (bounded below by the minimum
thrust), ``max(g + a_up, g/2)`` (lift-off and the mass learning), ``a_h^2 + a_min^2`` (inertia
learning) and the warm-up sample count (lift-off test), all via ``fixed.recip``/``fixed.rsqrt``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from firmware_py.lib.control import asmc_fixed_obs as ob
from firmware_py.lib.control import fixed as fx
from firmware_py.lib.control.asmc import (
    AsmcParams,
    AsmcTuning,
    AxisGains,
    ObserverParams,
    default_asmc_params,
    with_tuning,
)
from firmware_py.lib.control.fixed import (
    Q_DT,
    Q_EST,
    Q_GAIN,
    Q_INERTIA,
    Q_INT,
    Q_KIN,
    Q_MASS,
    Q_RATE,
    Q_UNIT,
    add,
    mul,
    recip,
    rshift,
    rsqrt,
    sat32,
    sub,
)
from firmware_py.topics import AttitudeSetpoint, ControlSignals, SaturationFlags, VehicleState

Q_TAN = 28  # tan(tilt_max)
_ONE_KIN = 1 << Q_KIN
_ONE_UNIT = 1 << Q_UNIT
_US_TO_Q16 = int(round((1 << 42) / 1e6))  # tau_us * K >> 26 -> Q16 s


# --------------------------------------------------------------------------- quantised params
@dataclass(frozen=True, slots=True)
class AxisGainsQ:
    """One channel's gains: k1, k0, ks, eps, inv_phi, gamma_dist in Q24; int_limit Q28;
    dist_limit Q24 (N or N m)."""

    k1: int
    k0: int
    ks: int
    eps: int
    inv_phi: int
    int_limit: int
    gamma_gain: int
    gamma_dist: int
    dist_limit: int


@dataclass(frozen=True, slots=True)
class PositionParamsQ:
    xy: AxisGainsQ
    z: AxisGainsQ
    g: int  # Q16 m/s^2
    mass_min: int  # Q27 kg
    mass_max: int  # Q27 kg
    gamma_mass: int  # Q24
    tan_tilt: int  # Q28 (tilt up to 1.3 rad)
    cos_tilt: int  # Q30
    thrust_min: int  # Q16 N


@dataclass(frozen=True, slots=True)
class AttitudeParamsQ:
    rp: AxisGainsQ
    yaw: AxisGainsQ
    ixx: int  # Q30 kg m^2 (design)
    iyy: int
    izz: int
    rotor_inertia: int  # Q30 kg m^2
    k_min: int  # Q24 inertia scale bounds
    k_max: int
    gamma_inertia: int  # Q24


@dataclass(frozen=True, slots=True)
class AsmcParamsQ:
    pos: PositionParamsQ
    att: AttitudeParamsQ
    inv_design_mass: int  # Q24 1/kg
    spool_thrust_start: int  # Q24 N
    liftoff_climb: int  # Q16 m/s
    liftoff_accel: int  # Q16 m/s^2
    ground_clearance: int  # Q16 m
    clearance_per_lean: int  # Q16 m per unit tan(lean)
    clearance_window_us: int  # the clearance's window after lift-off (0: none)
    inv_g: int  # Q24 s^2/m
    inertia_from_mass: bool
    obs: ob.ObserverParamsQ  # observers, in-flight learning, robust lift-off (asmc_fixed_obs)
    ff_split: bool = False  # ff_feedback_tau_s > 0: the feed-forward in two parts (ff_attitudes_q)
    xy_state_start_us: int = 0  # the position loop's state from this long after lift-off (xy_state_int)
    # the lean-up at lift-off (AsmcParams.clearance_climb_s, lean_boost_*; takeoff_reference_q,
    # lean_boosted_att_q): the climb's duration [us] (0: held at once), 2**32 / duration [1/us],
    # 1 / duration Q16 1/s and its square Q16 1/s^2; the boost's window [us] (0: off) and
    # 1 / (clearance_per_lean lean_boost_tan) Q16 1/m
    climb_us: int = 0
    climb_inv_us: int = 0
    climb_inv: int = 0
    climb_inv2: int = 0
    boost_us: int = 0
    boost_per_m: int = 0


def _gains_q(where: str, g: AxisGains) -> AxisGainsQ:
    c = fx.to_q_checked
    if not g.phi > 0.0:
        raise ValueError(f"asmc_fixed: {where}.phi must be > 0, got {g.phi!r}")
    return AxisGainsQ(
        k1=c(f"{where}.k1_1_s", g.k1_1_s, Q_GAIN), k0=c(f"{where}.k0_1_s2", g.k0_1_s2, Q_GAIN),
        ks=c(f"{where}.ks_1_s", g.ks_1_s, Q_GAIN), eps=c(f"{where}.eps", g.eps, Q_GAIN),
        inv_phi=c(f"{where}.1/phi", 1.0 / g.phi, Q_GAIN),
        int_limit=c(f"{where}.int_limit", g.int_limit, Q_INT),
        gamma_gain=c(f"{where}.gamma_gain", g.gamma_gain, Q_GAIN),
        gamma_dist=c(f"{where}.gamma_dist", g.gamma_dist, Q_GAIN),
        dist_limit=c(f"{where}.dist_limit", g.dist_limit, Q_EST),
    )


def quantize_params(p: AsmcParams) -> AsmcParamsQ:
    """Float parameters -> scaled integers (ValueError naming the parameter if out of range)."""
    c = fx.to_q_checked
    pp, ap = p.pos, p.att
    if not 0.0 < pp.tilt_max_rad <= 1.3:
        raise ValueError(f"asmc_fixed: pos.tilt_max_rad must be in (0, 1.3] rad, got {pp.tilt_max_rad!r}")
    pos = PositionParamsQ(
        xy=_gains_q("pos.xy", pp.xy), z=_gains_q("pos.z", pp.z), g=c("pos.g_m_s2", pp.g_m_s2, Q_KIN),
        mass_min=c("pos.mass_min_kg", pp.mass_min_kg, Q_MASS),
        mass_max=c("pos.mass_max_kg", pp.mass_max_kg, Q_MASS),
        gamma_mass=c("pos.gamma_mass", pp.gamma_mass, Q_GAIN),
        tan_tilt=c("tan(pos.tilt_max_rad)", math.tan(pp.tilt_max_rad), Q_TAN),
        cos_tilt=c("cos(pos.tilt_max_rad)", math.cos(pp.tilt_max_rad), Q_UNIT),
        thrust_min=c("pos.thrust_min_n", pp.thrust_min_n, Q_KIN),
    )
    if pp.thrust_min_n <= 0.0:
        raise ValueError(f"asmc_fixed: pos.thrust_min_n must be > 0, got {pp.thrust_min_n!r}")
    att = AttitudeParamsQ(
        rp=_gains_q("att.rp", ap.rp), yaw=_gains_q("att.yaw", ap.yaw),
        ixx=c("att.ixx_kg_m2", ap.ixx_kg_m2, Q_INERTIA), iyy=c("att.iyy_kg_m2", ap.iyy_kg_m2, Q_INERTIA),
        izz=c("att.izz_kg_m2", ap.izz_kg_m2, Q_INERTIA),
        rotor_inertia=c("att.rotor_inertia_kg_m2", ap.rotor_inertia_kg_m2, Q_INERTIA),
        k_min=c("att.inertia_min_ratio", ap.inertia_min_ratio, Q_EST),
        k_max=c("att.inertia_max_ratio", ap.inertia_max_ratio, Q_EST),
        gamma_inertia=c("att.gamma_inertia", ap.gamma_inertia, Q_GAIN),
    )
    for name, j in (("ixx", ap.ixx_kg_m2), ("iyy", ap.iyy_kg_m2), ("izz", ap.izz_kg_m2)):
        if j * ap.inertia_max_ratio >= 2.0:
            raise ValueError(f"asmc_fixed: att.{name}_kg_m2 * inertia_max_ratio = "
                             f"{j * ap.inertia_max_ratio} does not fit Q30 (< 2 kg m^2)")
    return AsmcParamsQ(
        pos=pos, att=att, inv_design_mass=c("1/design_mass_kg", 1.0 / p.design_mass_kg, Q_GAIN),
        spool_thrust_start=c("spool_thrust_start_n", p.spool_thrust_start_n, Q_EST),
        liftoff_climb=c("liftoff_climb_m_s", p.liftoff_climb_m_s, Q_KIN),
        liftoff_accel=c("liftoff_accel_m_s2", p.liftoff_accel_m_s2, Q_KIN),
        ground_clearance=c("ground_clearance_m", p.ground_clearance_m, Q_KIN),
        clearance_per_lean=c("clearance_per_lean_m", p.clearance_per_lean_m, Q_KIN),
        clearance_window_us=_window_us(p.clearance_window_s),
        inv_g=c("1/pos.g_m_s2", 1.0 / pp.g_m_s2, Q_GAIN),
        inertia_from_mass=p.inertia_from_mass, obs=ob.quantize_observers(p.obs, p.att),
        ff_split=p.ff_feedback_tau_s > 0.0,
        xy_state_start_us=_start_us(p.xy_state_start_s),
        **_lean_up_q(p),
    )


def _lean_up_q(p: AsmcParams) -> dict:
    """The integer constants of the lean-up at lift-off (``AsmcParamsQ.climb_*``, ``boost_*``)."""
    c = fx.to_q_checked
    out = {}
    t_c = p.clearance_climb_s
    if t_c > 0.0:
        if not 0.01 <= t_c <= 2.0:  # 1/t_c^2 in Q16, 2^32/us in int32
            raise ValueError(f"asmc_fixed: clearance_climb_s must be 0 or in [0.01, 2] s, got {t_c!r}")
        us = int(round(t_c * 1e6))
        out.update(climb_us=us, climb_inv_us=int(round(2 ** 32 / us)),
                   climb_inv=c("1/clearance_climb_s", 1.0 / t_c, Q_KIN),
                   climb_inv2=c("1/clearance_climb_s^2", 1.0 / (t_c * t_c), Q_KIN))
    if p.lean_boost_tan > 0.0 and p.clearance_per_lean_m > 0.0 and p.lean_boost_window_s > 0.0:
        out.update(boost_us=_window_us(p.lean_boost_window_s, "lean_boost_window_s"),
                   boost_per_m=c("1/(clearance_per_lean lean_boost_tan)",
                                 1.0 / (p.clearance_per_lean_m * p.lean_boost_tan), Q_KIN))
    return out


def _start_us(s: float) -> int:
    if not 0.0 <= s <= 60.0:
        raise ValueError(f"asmc_fixed: xy_state_start_s must be in [0, 60] s, got {s!r}")
    return int(round(s * 1e6))


def _window_us(s: float, name: str = "clearance_window_s") -> int:
    if not 0.0 <= s <= 1.0:
        raise ValueError(f"asmc_fixed: {name} must be in [0, 1] s, got {s!r}")
    return int(round(s * 1e6))


def clearance_window_step_q(ctl: AsmcFixedController, acc: tuple[int, int, int], euler: tuple[int, int, int],
                            t_us: int, dt_us: int) -> tuple[tuple[int, int, int], int]:
    """Integer :func:`~firmware_py.lib.control.asmc.clearance_window_step`: acc Q16 m/s^2, euler
    Q16 rad; sums Q16 N (``m a + T b3``, as the translation observer's measurement; +-32768 N, a
    heavy vehicle's lean or vibration does not saturate them); clearance Q16 m."""
    bz = ob.body_z_q((fx.sincos(euler[0]), fx.sincos(euler[1]), fx.sincos(euler[2])))
    m, t, ma = ctl.pos_state.mass_hat, ctl.thrust_est, Q_MASS  # Q27 kg * Q16 m/s^2 >> 27: Q16 N
    sx, sy, n = ctl._clr
    sx = sat32(sx + rshift(m * acc[0], ma) + rshift(t * bz[0], Q_UNIT + Q_EST - Q_KIN))
    sy = sat32(sy + rshift(m * acc[1], ma) + rshift(t * bz[1], Q_UNIT + Q_EST - Q_KIN))
    n += 1
    if flown_us(ctl, t_us) < ctl.q.clearance_window_us - (dt_us >> 1):
        return (sx, sy, n), ctl.clearance
    y, s = recip(n * m)  # 1/(n m) = y 2**-s; a = F / (n m): Q16 * 2**27 / Q27 -> Q16 is >> (s - 27)
    h = takeoff_clearance_q(sat32(rshift(sx * y, s - 27)), sat32(rshift(sy * y, s - 27)), ctl.q)
    return (sx, sy, 0), min(ctl.clearance, h)


def min_jerk_unit_q(tau: int) -> tuple[int, int, int]:
    """:func:`~firmware_py.lib.control.asmc.min_jerk_unit` in Q16 (tau clipped to [0, 1])."""
    one = _ONE_KIN
    tau = 0 if tau < 0 else (one if tau > one else tau)
    u = one - tau
    t2 = rshift(tau * tau, Q_KIN)
    s = rshift(rshift(t2 * tau, Q_KIN) * (10 * one - 15 * tau + 6 * t2), Q_KIN)
    sd = rshift(30 * t2 * rshift(u * u, Q_KIN), Q_KIN)
    sdd = rshift(rshift(60 * tau * u, Q_KIN) * (one - 2 * tau), Q_KIN)
    return s, sd, sdd


def takeoff_reference_q(ctl: AsmcFixedController, rpos, rvel, racc, t_us: int):
    """Integer :func:`~firmware_py.lib.control.asmc.takeoff_reference` (Q16 m, m/s, m/s^2):
    ``ground + h0`` at once, the rest of the clearance along the minimum-jerk climb; a reference
    already above that climb is followed as it is."""
    q = ctl.q
    extra = ctl.clearance - q.ground_clearance
    if q.climb_us <= 0 or extra <= 0:
        floor = -(ctl.ground_alt + ctl.clearance)
        return (rpos[0], rpos[1], floor), (rvel[0], rvel[1], 0), (racc[0], racc[1], 0)
    tau = rshift(min(flown_us(ctl, t_us), q.climb_us) * q.climb_inv_us, 16)  # Q16
    s, sd, sdd = min_jerk_unit_q(tau)
    z = -(ctl.ground_alt + q.ground_clearance + mul(extra, s, Q_KIN))
    if rpos[2] <= z:
        return rpos, rvel, racc
    vz = -mul(mul(extra, sd, Q_KIN), q.climb_inv, Q_KIN)
    az = -mul(mul(extra, sdd, Q_KIN), q.climb_inv2, Q_KIN)
    return (rpos[0], rpos[1], sat32(z)), (rvel[0], rvel[1], vz), (racc[0], racc[1], az)


def lean_boosted_att_q(ctl: AsmcFixedController, t_us: int) -> AttitudeParamsQ:
    """Integer :func:`~firmware_py.lib.control.asmc.lean_boosted_att`: roll/pitch ks (Q24) times
    ``1 + min(1, (clearance - h0) / (c_lean lean_boost_tan))`` within the window after lift-off."""
    q = ctl.q
    if q.boost_us <= 0 or ctl.phase != "flying" or flown_us(ctl, t_us) >= q.boost_us:
        return q.att
    f = mul(ctl.clearance - q.ground_clearance, q.boost_per_m, Q_KIN)  # Q16 tan / lean_boost_tan
    f = _ONE_KIN + (0 if f < 0 else (_ONE_KIN if f > _ONE_KIN else f))
    return replace(q.att, rp=replace(q.att.rp, ks=mul(q.att.rp.ks, f, Q_KIN)))


def takeoff_clearance_q(ax: int, ay: int, q: AsmcParamsQ) -> int:
    """:func:`~firmware_py.lib.control.asmc.takeoff_clearance_m` in integers: accelerations Q16
    m/s^2 -> clearance Q16 m, ``h0 + c_lean min(|a_h| / g, tan(tilt_max))``."""
    a_h = fx.sqrt_q(ax * ax + ay * ay, 2 * Q_KIN, Q_KIN)  # Q16 m/s^2
    tan_lean = min(mul(a_h, q.inv_g, Q_GAIN), rshift(q.pos.tan_tilt, Q_TAN - Q_KIN))  # Q16
    return q.ground_clearance + mul(q.clearance_per_lean, tan_lean, Q_KIN)


@dataclass(frozen=True, slots=True)
class RateConstants:
    """Loop-period constants: dt Q31 s, 1/dt Q16 1/s, exp(spool_rate dt) and the rotor-lag
    filter gain 1 - exp(-dt/tau) in Q30; the observers' filter gains."""

    dt: int
    inv_dt: int
    spool_gain: int
    lag_gain: int
    obs: ob.ObsRates
    ff_fb_gain: int = 0  # Q30, 1 - exp(-dt/ff_feedback_tau_s): the feedback part's feed-forward stages
    xy_state_gain: int = 0  # Q30, 1 - exp(-dt xy_state_bw_1_s): the position loop's state (0: off)


def rate_constants(p: AsmcParams, dt_s: float) -> RateConstants:
    """Configuration-time constants for a loop period (ValueError if out of range)."""
    if not (0.0 < dt_s < 0.5):
        raise ValueError(f"asmc_fixed: loop period dt_s must be in (0, 0.5) s, got {dt_s!r}")
    g = math.exp(p.spool_rate_1_s * dt_s)
    lag = 1.0 - math.exp(-dt_s / p.motor_tau_s) if p.motor_tau_s > 0 else 1.0
    ff = 1.0 - math.exp(-dt_s / p.ff_feedback_tau_s) if p.ff_feedback_tau_s > 0 else 1.0
    xy = 1.0 - math.exp(-dt_s * p.xy_state_bw_1_s) if p.xy_state_bw_1_s > 0 and p.obs.enabled else 0.0
    c = fx.to_q_checked
    return RateConstants(dt=c("dt_s", dt_s, Q_DT), inv_dt=c("1/dt_s", 1.0 / dt_s, Q_KIN),
                         spool_gain=c("exp(spool_rate_1_s * dt_s)", g, Q_UNIT),
                         lag_gain=c("1 - exp(-dt/motor_tau_s)", lag, Q_UNIT),
                         obs=ob.obs_rate_constants(p.obs, dt_s),
                         ff_fb_gain=c("1 - exp(-dt/ff_feedback_tau_s)", ff, Q_UNIT),
                         xy_state_gain=c("1 - exp(-dt xy_state_bw_1_s)", xy, Q_UNIT))


# --------------------------------------------------------------------------- integer laws
@dataclass(frozen=True, slots=True)
class AxisStateQ:
    e_int: int = 0  # Q28
    d_hat: int = 0  # Q24
    sigma: int = 0  # Q16


def axis_step_q(st: AxisStateQ, e: int, e_dot: int, acc_ref: int, g: AxisGainsQ, dt: int,
                integrate: bool) -> tuple[AxisStateQ, int]:
    """Integer ``axis_step``: e, e_dot, acc_ref, returned w and sigma Q16; e_int Q28; dt Q31."""
    e_int = st.e_int
    if integrate:
        e_int = add(e_int, mul(e, dt, Q_KIN + Q_DT - Q_INT))  # Q16*Q31 >> 19 -> Q28
        lim = g.int_limit
        e_int = -lim if e_int < -lim else (lim if e_int > lim else e_int)
    sigma = add(add(e_dot, mul(g.k1, e, Q_GAIN)), mul(g.k0, e_int, Q_GAIN + Q_INT - Q_KIN))
    w = sub(sub(sub(acc_ref, mul(g.k1, e_dot, Q_GAIN)), mul(g.k0, e, Q_GAIN)), mul(g.ks, sigma, Q_GAIN))
    if g.eps > 0:
        s = mul(sigma, g.inv_phi, Q_GAIN)  # sigma/phi, Q16
        s = -_ONE_KIN if s < -_ONE_KIN else (_ONE_KIN if s > _ONE_KIN else s)
        w = sub(w, mul(g.eps, s, Q_GAIN))
    return AxisStateQ(e_int=e_int, d_hat=st.d_hat, sigma=sigma), w


def adapt_dist_q(st: AxisStateQ, g: AxisGainsQ, dt: int) -> AxisStateQ:
    """d_hat += gamma_dist sigma dt, clamped to +-dist_limit (Q24)."""
    if g.gamma_dist == 0:
        return st
    rate = mul(g.gamma_dist, st.sigma, Q_GAIN + Q_KIN - Q_RATE)  # Q20 per s
    d = add(st.d_hat, mul(rate, dt, Q_RATE + Q_DT - Q_EST))
    lim = g.dist_limit
    d = -lim if d < -lim else (lim if d > lim else d)
    return AxisStateQ(e_int=st.e_int, d_hat=d, sigma=st.sigma)


@dataclass(frozen=True, slots=True)
class PositionStateQ:
    x: AxisStateQ
    y: AxisStateQ
    z: AxisStateQ
    mass_hat: int  # Q27 kg


@dataclass(frozen=True, slots=True)
class PositionOutputQ:
    fx: int  # Q16 N (NED), after the tilt limit
    fy: int
    fz: int
    thrust: int  # Q16 N
    roll: int  # Q16 rad
    pitch: int  # Q16 rad


def attitude_from_force_q(f_x: int, f_y: int, f_z: int, yaw: int) -> tuple[int, int]:
    """Integer ``attitude_from_force``: force Q16 N (f_z < 0), yaw Q16 -> (roll, pitch) Q16."""
    n2 = f_x * f_x + f_y * f_y + f_z * f_z  # Q32, int64 multiply-accumulate
    y, s = rsqrt(n2)  # 1/|F| = y 2**-s * 2**16
    sh = s - Q_UNIT
    ux = sat32(rshift(-f_x * y, sh))  # Q30 unit vector
    uy = sat32(rshift(-f_y * y, sh))
    uz = sat32(rshift(-f_z * y, sh))
    sn, cs = fx.sincos(yaw)
    bx = rshift(cs * ux + sn * uy, Q_UNIT)  # cos(roll) sin(pitch), Q30
    by = rshift(cs * uy - sn * ux, Q_UNIT)  # -sin(roll)
    roll = rshift(fx.asin_q29(-by), 29 - Q_KIN)
    pitch = rshift(fx.atan2_q29(bx, uz), 29 - Q_KIN)
    return roll, pitch


def position_step_q(st: PositionStateQ, pos: tuple[int, int, int], vel: tuple[int, int, int],
                    rpos: tuple[int, int, int], rvel: tuple[int, int, int], racc: tuple[int, int, int],
                    yaw_ref: int, roll: int, pitch: int, p: PositionParamsQ, dt: int, *,
                    adapt: bool = True, sat_up: bool = False, sat_lo: bool = False,
                    tilt_cos: int | None = None) -> tuple[PositionStateQ, PositionOutputQ]:
    """Integer ``position_step``: all vectors Q16 (m, m/s, m/s^2 NED), angles Q16, dt Q31.

    ``tilt_cos``: cos(roll) cos(pitch) in Q30 if the caller has it (the observer's b3_z), else
    computed from ``roll``, ``pitch``."""
    integ = adapt and not (sat_up or sat_lo)
    sx, wx = axis_step_q(st.x, sub(pos[0], rpos[0]), sub(vel[0], rvel[0]), racc[0], p.xy, dt, integ)
    sy, wy = axis_step_q(st.y, sub(pos[1], rpos[1]), sub(vel[1], rvel[1]), racc[1], p.xy, dt, integ)
    sz, wz = axis_step_q(st.z, sub(pos[2], rpos[2]), sub(vel[2], rvel[2]), racc[2], p.z, dt, integ)
    m = st.mass_hat
    wzg = sub(wz, p.g)
    dsh = Q_EST - Q_KIN
    f_x = sub(mul(m, wx, Q_MASS), rshift(sx.d_hat, dsh))  # Q27*Q16 >> 27 -> Q16 N
    f_y = sub(mul(m, wy, Q_MASS), rshift(sy.d_hat, dsh))
    f_z = sub(mul(m, wzg, Q_MASS), rshift(sz.d_hat, dsh))
    if integ:
        reg = sat32(rshift(sx.sigma * wx + sy.sigma * wy + sz.sigma * wzg, Q_KIN))  # Q32 -> Q16
        rate = mul(p.gamma_mass, reg, Q_GAIN + Q_KIN - Q_RATE)  # Q20 kg/s
        m = sub(m, mul(rate, dt, Q_RATE + Q_DT - Q_MASS))
        m = p.mass_min if m < p.mass_min else (p.mass_max if m > p.mass_max else m)
        sx, sy, sz = adapt_dist_q(sx, p.xy, dt), adapt_dist_q(sy, p.xy, dt), adapt_dist_q(sz, p.z, dt)
    if f_z > -p.thrust_min:
        f_z = -p.thrust_min
    fh2 = f_x * f_x + f_y * f_y  # Q32 (int64)
    fh_max = mul(-f_z, p.tan_tilt, Q_TAN)  # Q16
    if fh2 > fh_max * fh_max:
        y, s = rsqrt(fh2)  # 1/|F_h| = y 2**-s 2**16
        k = rshift(fh_max * y, s - Q_UNIT)  # Q30, <= 1
        if k > _ONE_UNIT:
            k = _ONE_UNIT
        f_x = mul(f_x, k, Q_UNIT)
        f_y = mul(f_y, k, Q_UNIT)
    roll_d, pitch_d = attitude_from_force_q(f_x, f_y, f_z, yaw_ref)
    if tilt_cos is None:
        _, c1 = fx.sincos(roll)
        _, c2 = fx.sincos(pitch)
        tilt_cos = rshift(c1 * c2, Q_UNIT)
    cr = tilt_cos
    if cr < p.cos_tilt:
        cr = p.cos_tilt
    y, s = recip(cr)  # 1/cr = y 2**-s 2**30
    thrust = sat32(rshift(-f_z * y, s - Q_UNIT))
    return (PositionStateQ(x=sx, y=sy, z=sz, mass_hat=m),
            PositionOutputQ(fx=f_x, fy=f_y, fz=f_z, thrust=thrust, roll=roll_d, pitch=pitch_d))


def xy_model_acc_q(d_hat: tuple[int, int, int], thrust: int, bz: tuple[int, int, int],
                   mass_hat: int) -> tuple[int, int]:
    """The model's horizontal acceleration ``(d_hat - T b_z) / m_hat`` (``asmc.xy_state_of``):
    d_hat and T Q24 N, b_z Q30, m_hat Q27 kg -> Q16 m/s^2."""
    y, s = recip(mass_hat)  # 1/m = y 2**-s 2**27
    fxy = (sub(d_hat[0], mul(thrust, bz[0], Q_UNIT)), sub(d_hat[1], mul(thrust, bz[1], Q_UNIT)))  # Q24 N
    sh = s - (Q_MASS - Q_EST + Q_KIN)  # Q24 N * 2**27 / 2**s -> Q16 m/s^2
    return sat32(rshift(fxy[0] * y, sh)), sat32(rshift(fxy[1] * y, sh))


def xy_state_step_q(pv: tuple[int, int, int, int], pos: tuple[int, int, int], vel: tuple[int, int, int],
                    acc: tuple[int, int], dt: int, gain: int) -> tuple[int, int, int, int]:
    """Integer ``asmc.xy_state_step``: (x, y, vx, vy) Q16, acc Q16 m/s^2 (NED), dt Q31, gain Q30. The
    position's prediction ``dt (v + v_new) / 2`` is the float's ``dt v + dt^2 a / 2``."""
    x, y, vx, vy = pv
    vx1, vy1 = add(vx, mul(acc[0], dt, Q_DT)), add(vy, mul(acc[1], dt, Q_DT))
    x, y = add(x, mul(vx + vx1, dt, Q_DT + 1)), add(y, mul(vy + vy1, dt, Q_DT + 1))
    return (ob.lp_q(x, pos[0], gain), ob.lp_q(y, pos[1], gain), ob.lp_q(vx1, vel[0], gain),
            ob.lp_q(vy1, vel[1], gain))


@dataclass(frozen=True, slots=True)
class AttitudeStateQ:
    roll: AxisStateQ
    pitch: AxisStateQ
    yaw: AxisStateQ
    kx: int  # Q24 inertia scale J_hat / J_design
    ky: int
    kz: int


def attitude_step_q(st: AttitudeStateQ, euler: tuple[int, int, int], rates: tuple[int, int, int],
                    rotor_gyro: int, sp_angles: tuple[int, int, int], sp_rates: tuple[int, int, int],
                    p: AttitudeParamsQ, dt: int, *, adapt: bool = True, rp_sat: bool = False,
                    yaw_sat: bool = False) -> tuple[AttitudeStateQ, tuple[int, int, int]]:
    """Integer ``attitude_step``: angles/rates Q16, rotor_gyro Q16 rad/s; torques Q24 N m.

    ``rp_sat`` = roll_pitch or thrust_upper flag, ``yaw_sat`` = yaw flag or rp_sat (as the float
    law derives them from SaturationFlags).
    """
    phi, th, psi = euler
    dphi, dth, dpsi = rates
    sr, w_r = axis_step_q(st.roll, sub(phi, sp_angles[0]), sub(dphi, sp_rates[0]), 0, p.rp, dt,
                          adapt and not rp_sat)
    sp_, w_p = axis_step_q(st.pitch, sub(th, sp_angles[1]), sub(dth, sp_rates[1]), 0, p.rp, dt,
                           adapt and not rp_sat)
    sy, w_y = axis_step_q(st.yaw, fx.wrap_pi_q16(psi - sp_angles[2]), sub(dpsi, sp_rates[2]), 0,
                          p.yaw, dt, adapt and not yaw_sat)
    kx, ky, kz = st.kx, st.ky, st.kz
    jx = mul(p.ixx, kx, Q_EST)  # Q30 kg m^2
    jy = mul(p.iyy, ky, Q_EST)
    jz = mul(p.izz, kz, Q_EST)
    j_sh = Q_INERTIA + Q_KIN - Q_EST  # J (Q30) * rate (Q16) -> Q24
    ir_om = mul(p.rotor_inertia, rotor_gyro, j_sh)  # Q24 N m s
    f = ob.coupling_q((jx, jy, jz), rates, ir_om)  # f(x) of eq. 3.46, cancelled
    u2 = sub(sub(mul(jx, w_r, j_sh), sr.d_hat), f[0])
    u3 = sub(sub(mul(jy, w_p, j_sh), sp_.d_hat), f[1])
    u4 = sub(sub(mul(jz, w_y, j_sh), sy.d_hat), f[2])
    if adapt:
        g = p.gamma_inertia
        lo, hi = p.k_min, p.k_max
        kdt = Q_RATE + Q_DT - Q_EST
        if not rp_sat:
            if g != 0:
                kx = sub(kx, mul(mul(g, mul(sr.sigma, w_r, Q_KIN), Q_GAIN + Q_KIN - Q_RATE), dt, kdt))
                ky = sub(ky, mul(mul(g, mul(sp_.sigma, w_p, Q_KIN), Q_GAIN + Q_KIN - Q_RATE), dt, kdt))
                kx = lo if kx < lo else (hi if kx > hi else kx)
                ky = lo if ky < lo else (hi if ky > hi else ky)
            sr, sp_ = adapt_dist_q(sr, p.rp, dt), adapt_dist_q(sp_, p.rp, dt)
        if not yaw_sat:
            if g != 0:
                kz = sub(kz, mul(mul(g, mul(sy.sigma, w_y, Q_KIN), Q_GAIN + Q_KIN - Q_RATE), dt, kdt))
                kz = lo if kz < lo else (hi if kz > hi else kz)
            sy = adapt_dist_q(sy, p.yaw, dt)
    return AttitudeStateQ(roll=sr, pitch=sp_, yaw=sy, kx=kx, ky=ky, kz=kz), (u2, u3, u4)


# --------------------------------------------------------------------------- controller
def _q3(v: tuple[float, float, float]) -> tuple[int, int, int]:
    return fx.to_q(v[0], Q_KIN), fx.to_q(v[1], Q_KIN), fx.to_q(v[2], Q_KIN)


def _f(v: int, q: int = Q_KIN) -> float:
    return v / (1 << q)


def _held_q(prev: ob.AttObsStateQ, new: ob.AttObsStateQ, *, yaw_only: bool) -> ob.AttObsStateQ:
    """Integer ``asmc.held_estimates``: ``new`` with ``prev``'s torque estimates (yaw's only)."""
    if not yaw_only:
        return replace(new, d_hat=prev.d_hat, d_mid=prev.d_mid)
    d, m = new.d_hat, new.d_mid
    return replace(new, d_hat=(d[0], d[1], prev.d_hat[2]), d_mid=(m[0], m[1], prev.d_mid[2]))


def _yaw_gate_step_q(prev: ob.AttObsStateQ, new: ob.AttObsStateQ, gated: int, kz: int, izz: int, bound_k: int,
                     o: ob.ObserverParamsQ, ro: ob.ObsRates, b_d: int) -> tuple[ob.AttObsStateQ, int]:
    """Integer ``asmc.yaw_gate_step``: the gate tests the stage that sees the residual first."""
    two = o.att_dist_order > 1
    old, nw = (prev.d_mid[2], new.d_mid[2]) if two else (prev.d_hat[2], new.d_hat[2])
    dz, gated = ob.yaw_gate_q(old, nw, kz, izz, bound_k, o, ro, gated, b_d)
    return (new if dz == nw else _held_q(prev, new, yaw_only=True)), gated


def _integrators_reset_q(aobs: ob.AttObsStateQ, at: AttitudeStateQ) -> tuple[ob.AttObsStateQ, AttitudeStateQ]:
    """The torque estimates and the attitude integrals zeroed, the inertia scales kept."""
    return (replace(aobs, d_hat=(0, 0, 0), d_mid=(0, 0, 0)),
            AttitudeStateQ(roll=AxisStateQ(), pitch=AxisStateQ(), yaw=AxisStateQ(),
                           kx=at.kx, ky=at.ky, kz=at.kz))


def liftoff_attitude_state_q(q: AsmcParamsQ, ratio: int, att: AttitudeStateQ) -> AttitudeStateQ:
    """The attitude state at the lift-off, its inertia scale (Q24) from ``ratio`` = m_hat / m_design
    (Q24): with the observers the prior ``ratio^p`` (``p`` the half powers above or below the
    design mass) clamped to the projection's box, without them the mass ratio itself
    (``inertia_from_mass``); ``att`` unchanged when neither applies."""
    if not (q.obs.enabled or q.inertia_from_mass):
        return att
    k = ratio
    if q.obs.enabled:
        hp = q.obs.prior_half_powers if ratio >= 1 << Q_EST else q.obs.prior_half_powers_light
        k = fx.clamp(ob.inertia_prior_q(ratio, hp), q.att.k_min, q.att.k_max)  # the projection's box
    return AttitudeStateQ(roll=AxisStateQ(), pitch=AxisStateQ(), yaw=AxisStateQ(), kx=k, ky=k, kz=k)


class AsmcFixedController:
    """Fixed-point project ASMC with the lift-off phase; same interface as ``AsmcController``.

    ``design_mass_kg`` selects ``default_asmc_params(design_mass_kg, observers=ObserverParams())``
    (the float ``make_controller("asmc")`` default: observers on) unless ``params`` is given.
    Float in (``VehicleState``, references, ``dt_s``), float out (``ControlSignals``,
    ``setpoint``, ``internals()``); everything in between is integer.
    """

    name = "asmc_fixed"

    def __init__(self, design_mass_kg: float = 0.5, params: AsmcParams | None = None) -> None:
        self._base_p = params or default_asmc_params(design_mass_kg, observers=ObserverParams())
        self.set_params(self._base_p)
        self.reset()

    def set_params(self, params: AsmcParams) -> None:
        """New gains/limits: re-quantised here, off the hot path. With the observers on the mass
        is learnt from the hover relation and the sigma-gradient mass law is off (as the float)."""
        if params.obs.enabled and params.pos.gamma_mass != 0.0:
            params = replace(params, pos=replace(params.pos, gamma_mass=0.0))
        self.p = params
        self.q = quantize_params(params)
        self._rates: dict[float, RateConstants] = {}

    def apply_tuning(self, tuning: AsmcTuning) -> None:
        """A firmware parameter changed: tuned values on the construction-time params, re-quantised."""
        self.set_params(with_tuning(self._base_p, tuning))

    @property
    def mass_estimate_kg(self) -> float:
        return self.internals()["mass_hat_kg"]

    @property
    def design_inertia_kg_m2(self) -> tuple[float, float, float]:
        a = self.p.att
        return (a.ixx_kg_m2, a.iyy_kg_m2, a.izz_kg_m2)

    def hold_level(self, yaw_rad: float, thrust_n: float, now_s: float) -> None:
        """Level attitude at ``thrust_n`` with the heading held (STABILIZE without a pilot)."""
        self._set_sp(0, 0, fx.to_q(yaw_rad, Q_KIN), 0, 0, 0, fx.to_q(thrust_n, Q_KIN))
        self._sp_time_us = int(round(now_s * 1e6)) & 0xFFFFFFFF
        self._rate_ff, self._ff_fb = (0, 0), (0, 0, 0, 0)
        self._prev_sp, self._xy_pv = None, None  # the next setpoint starts afresh (feed-forward, xy_state)
        self._publish_sp()

    def reset_attitude_integrators(self) -> None:
        """Ground contact: as ``AsmcController.reset_attitude_integrators``."""
        self.aobs, self.att_state = _integrators_reset_q(self.aobs, self.att_state)

    def _rc(self, dt_s: float) -> RateConstants:
        rc = self._rates.get(dt_s)
        if rc is None:
            rc = self._rates[dt_s] = rate_constants(self.p, dt_s)
        return rc

    def reset(self) -> None:
        self.pos_state = PositionStateQ(x=AxisStateQ(), y=AxisStateQ(), z=AxisStateQ(),
                                        mass_hat=fx.to_q(self.p.design_mass_kg, Q_MASS))
        one = 1 << Q_EST
        self.att_state = AttitudeStateQ(roll=AxisStateQ(), pitch=AxisStateQ(), yaw=AxisStateQ(),
                                        kx=one, ky=one, kz=one)
        self.phase = "idle"
        self.spool_thrust = 0  # Q24 N
        self.thrust_est = 0  # Q24 N, rotor-lag model of U1 (the whole flight)
        self.liftoff_time_s: float | None = None
        self._liftoff_us, self._flown_long = 0, False  # flown_us
        self.ground_alt = 0  # Q16 m
        self.takeoff_clearance = False
        self.clearance = self.q.ground_clearance  # Q16 m, this take-off's (set at lift-off)
        self._clr = (0, 0, 0)  # the clearance window: sums of the disturbance (Q16 N), samples (0 closed)
        self.sp_q = (0, 0, 0, 0, 0, 0, 0)  # roll, pitch, yaw, rates (Q16), thrust Q16
        self.setpoint = AttitudeSetpoint(0.0, 0.0, 0.0)
        self.sat = SaturationFlags()
        self.hold_adaptation = False  # ground contact suspected (see AsmcController)
        self._prev_sp: tuple[int, int] | None = None
        self._sp_time_us = 0
        self._rate_ff = (0, 0)
        self._ff_fb, self._prev_fb = (0, 0, 0, 0), (0, 0)  # Q16: the feedback part's stages, its last
        self._xy_pv: tuple[int, int, int, int] | None = None  # Q16 (x, y, vx, vy): xy_state_step_q
        self.tobs = ob.TransObsStateQ()
        self.aobs = ob.AttObsStateQ()
        self.lift = ob.LiftoffTestQ()
        self._bound_k = 0  # Q24, m_lift / m_design: the torque observer's projection bound
        self._yaw_gated = 0  # inner steps in a row the yaw gate has held (asmc.yaw_gate_step)

    def start(self) -> None:
        """Arm: begin the spool-up and lift-off phase."""
        if self.phase == "idle":
            self.phase = "spool"
            self.spool_thrust = self.q.spool_thrust_start

    @property
    def airborne(self) -> bool:
        return self.phase == "flying"

    def notify_saturation(self, flags: SaturationFlags) -> None:
        self.sat = flags

    def _set_sp(self, roll: int, pitch: int, yaw: int, rr: int, pr: int, yr: int, thrust: int) -> None:
        self.sp_q = (roll, pitch, yaw, rr, pr, yr, thrust)

    def _publish_sp(self) -> None:
        """Boundary: the integer setpoint as the float AttitudeSetpoint (telemetry, interface)."""
        self.setpoint = setpoint_from_q(self.sp_q)

    def update_position(self, state: VehicleState, ref, dt_s: float) -> None:
        rc = self._rc(dt_s)
        # ---- boundary: floats -> integers
        pos, vel, acc = _q3(state.pos_ned_m), _q3(state.vel_ned_m_s), _q3(state.accel_ned_m_s2)
        euler = _q3(state.euler_rad)
        rpos, rvel, racc = _q3(ref.pos_ned_m), _q3(ref.vel_ned_m_s), _q3(ref.acc_ned_m_s2)
        yaw_ref, yaw_rate = fx.to_q(ref.yaw_rad, Q_KIN), fx.to_q(ref.yaw_rate_rad_s, Q_KIN)
        t_us = int(round(state.time_s * 1e6)) & 0xFFFFFFFF
        # the lift-off test's climb rate and acceleration at its finer resolution (sensor side)
        lo_in = None
        if self.phase == "spool":
            lo_in = (fx.to_q(-state.vel_ned_m_s[2], ob.Q_LO), fx.to_q(-state.accel_ned_m_s2[2], ob.Q_LO))
        # ---- integer step
        self._position_int(pos, vel, acc, euler, rpos, rvel, racc, yaw_ref, yaw_rate, t_us, rc, lo_in,
                           ref.xy_free)
        # ---- boundary: integers -> floats
        self._publish_sp()
        if self.phase == "flying" and self.liftoff_time_s is None:
            self.liftoff_time_s = state.time_s

    def _spool_int(self, vel, acc, yaw_ref: int, rc: RateConstants, lo_in=None) -> bool:
        """One spool-up step; True when lift-off is declared (then the caller flies this step).
        ``lo_in``: (climb rate, climb acceleration) in Q24 for the lift-off test; None: from the
        Q16 ``vel``, ``acc``."""
        q = self.q
        if q.obs.enabled:
            if lo_in is None:
                lo_in = (sat32(-vel[2] << (ob.Q_LO - Q_KIN)), sat32(-acc[2] << (ob.Q_LO - Q_KIN)))
            lifted = self.lift.step(lo_in[0], lo_in[1], self.thrust_est, q.obs, rc.obs)
        else:
            lifted = -vel[2] > q.liftoff_climb or -acc[2] > q.liftoff_accel
        if lifted:
            return True
        self.thrust_est = ob.lp_q(self.thrust_est, self.spool_thrust, rc.lag_gain)
        # the lift-off test's warm-up holds the armed-idle thrust (as the float law)
        if not q.obs.enabled or self.lift.spool_us >= q.obs.lo_warmup_us - (rc.obs.dt_us >> 1):
            self.spool_thrust = mul(self.spool_thrust, rc.spool_gain, Q_UNIT)
        self._set_sp(0, 0, yaw_ref, 0, 0, 0, rshift(self.spool_thrust, Q_EST - Q_KIN))
        return False

    def _observe_int(self, acc, euler, rc: RateConstants) -> int | None:
        """Translation observer and mass learning before the law (frozen on thrust saturation or
        ground contact); returns cos(roll) cos(pitch) in Q30 (b3_z) when it ran."""
        q, s = self.q, self.sat
        if not q.obs.enabled or self.hold_adaptation or s.thrust_upper or s.thrust_lower:
            return None
        bz = ob.body_z_q((fx.sincos(euler[0]), fx.sincos(euler[1]), fx.sincos(euler[2])))
        ps = self.pos_state
        self.tobs, m = ob.translation_observer_step_q(self.tobs, bz, acc, self.thrust_est, ps.mass_hat,
                                                      q.pos.g, q.obs, rc.obs)
        d = self.tobs.d_hat
        self.pos_state = PositionStateQ(x=_with_d(ps.x, d[0]), y=_with_d(ps.y, d[1]), z=_with_d(ps.z, d[2]),
                                        mass_hat=m)
        return bz[2]

    def _position_int(self, pos, vel, acc, euler, rpos, rvel, racc, yaw_ref, yaw_rate, t_us,
                      rc: RateConstants, lo_in=None, xy_free: bool = False) -> None:
        q = self.q
        if self.phase == "idle":
            self._set_sp(0, 0, yaw_ref, 0, 0, 0, 0)
            return
        if self.phase == "spool":
            if not self._spool_int(vel, acc, yaw_ref, rc, lo_in):
                return
            self._liftoff(pos, acc, t_us)
        elif self._clr[2]:
            self._clr, self.clearance = clearance_window_step_q(self, acc, euler, t_us, rc.obs.dt_us)
        floor = -(self.ground_alt + self.clearance)
        self.takeoff_clearance = self.takeoff_clearance and rpos[2] > floor
        if self.takeoff_clearance:
            rpos, rvel, racc = takeoff_reference_q(self, rpos, rvel, racc, t_us)
        tilt_cos = self._observe_int(acc, euler, rc)
        self._xy_pv, pos, vel = xy_state_int(self, pos, vel, euler, rc, t_us)
        rpos = (pos[0], pos[1], rpos[2]) if xy_free else rpos  # ALT_HOLD (PositionReference.xy_free)
        sat = self.sat
        self.pos_state, out = position_step_q(self.pos_state, pos, vel, rpos, rvel, racc, yaw_ref, euler[0],
                                              euler[1], q.pos, rc.dt, adapt=not self.hold_adaptation,
                                              sat_up=sat.thrust_upper, sat_lo=sat.thrust_lower,
                                              tilt_cos=tilt_cos)
        # the rotors' thrust over the next step (rotor-lag model of U1, Q24), for the observer
        t24 = sat32(out.thrust << (Q_EST - Q_KIN))
        self.thrust_est = ob.lp_q(self.thrust_est, t24, rc.lag_gain)
        sp_ff, fb = ff_attitudes_q(self.pos_state.mass_hat, q.pos, out, racc, yaw_ref, q.ff_split)
        if self._prev_sp is not None:  # the rate feed-forward (AsmcController._rate_feed_forward)
            self._rate_ff, self._ff_fb = feed_forward_step_q(self._rate_ff, self._ff_fb, sp_ff, self._prev_sp,
                                                             fb, self._prev_fb, rc)
        self._prev_sp, self._prev_fb = sp_ff, fb
        self._sp_time_us = t_us
        ff = self._ff_fb
        self._set_sp(out.roll, out.pitch, yaw_ref, add(self._rate_ff[0], ff[2]), add(self._rate_ff[1], ff[3]),
                     yaw_rate, out.thrust)

    def _liftoff(self, pos, acc, t_us: int) -> None:
        """m_hat = T / (g + climb acceleration), d_hat_xy = m_hat a_xy (integer); with the
        observers the filtered T and a_up of the test, the inertia prior (m_hat/m_design)^p."""
        q = self.q
        g = q.pos.g
        thrust, a_up = self.thrust_est, -acc[2]
        if q.obs.enabled:
            thrust, a_up = self.lift.t, rshift(self.lift.a, ob.Q_LO - Q_KIN)
        den = g + (a_up if a_up > -(g >> 1) else -(g >> 1))  # Q16, >= g/2
        y, s = recip(den)  # 1/den_value = y 2**-s 2**16
        m = sat32(rshift(thrust * y, s - 16 + Q_EST - Q_MASS))  # Q24 N / (m/s^2) -> Q27
        m = fx.clamp(m, q.pos.mass_min, q.pos.mass_max)
        lim = q.pos.xy.dist_limit
        dx = fx.clamp(mul(m, acc[0], Q_MASS + Q_KIN - Q_EST), -lim, lim)
        dy = fx.clamp(mul(m, acc[1], Q_MASS + Q_KIN - Q_EST), -lim, lim)
        self.pos_state = PositionStateQ(x=AxisStateQ(d_hat=dx), y=AxisStateQ(d_hat=dy), z=AxisStateQ(),
                                        mass_hat=m)
        ratio = mul(m, q.inv_design_mass, Q_MASS)  # m_hat / m_design: Q27 * Q24 >> 27 -> Q24
        self._bound_k = ratio
        self.att_state = liftoff_attitude_state_q(q, ratio, self.att_state)
        self.tobs = ob.trans_obs_liftoff_q((dx, dy), m, thrust, a_up, g, q.pos.mass_min, q.pos.mass_max,
                                           q.obs)
        self.aobs = ob.AttObsStateQ()
        self.phase = "flying"
        self._xy_pv = None  # the position loop's state starts from this step's measurement
        self._liftoff_us, self._flown_long = t_us, False
        self.ground_alt = -pos[2]
        self.takeoff_clearance = True
        self.clearance = takeoff_clearance_q(acc[0], acc[1], q)
        # the window's first sample: the lift-off sample m_hat a, Q16 N (not d_hat's clamped start)
        self._clr = (mul(m, acc[0], Q_MASS), mul(m, acc[1], Q_MASS), 1 if q.clearance_window_us > 0 else 0)

    def update_attitude(self, state: VehicleState, dt_s: float) -> ControlSignals:
        rc = self._rc(dt_s)
        thrust = self.sp_q[6]
        if self.phase != "flying":
            return ControlSignals(_f(thrust), 0.0, 0.0, 0.0)
        # ---- boundary: floats -> integers
        euler = _q3(state.euler_rad)
        rates = _q3(state.euler_rate_rad_s)
        gyro = fx.to_q(state.rotor_gyro_rad_s, Q_KIN)
        t_us = int(round(state.time_s * 1e6)) & 0xFFFFFFFF
        # ---- integer step
        u2, u3, u4 = self._attitude_int(euler, rates, gyro, t_us, rc)
        # ---- boundary: integers -> floats
        return ControlSignals(_f(thrust), _f(u2, Q_EST), _f(u3, Q_EST), _f(u4, Q_EST))

    def _att_observe_int(self, rates, gyro, t_us: int, rc: RateConstants) -> None:
        """Torque observer and inertia learning before the law; estimates frozen (signals
        followed) on any mixer saturation or ground contact (yaw reduced alone: only yaw's)."""
        q, s, at = self.q, self.sat, self.att_state
        frozen_rp = self.hold_adaptation or s.roll_pitch or s.thrust_upper  # yaw alone: roll/pitch learn on
        frozen = frozen_rp or s.yaw
        t_fly = flown_us(self, t_us)
        fast = q.obs.fast_window_us > 0 and t_fly < q.obs.fast_window_us
        b_d = rc.obs.b_att_lift if fast else rc.obs.b_att_d
        a = q.att
        ir_om = mul(a.rotor_inertia, gyro, Q_INERTIA + Q_KIN - Q_EST)
        aobs, k = ob.attitude_observer_step_q(self.aobs, rates, ir_om, (at.kx, at.ky, at.kz),
                                              (a.ixx, a.iyy, a.izz), q.obs, rc.obs, rc.inv_dt, rc.dt,
                                              a.k_min, a.k_max,
                                              not frozen_rp and t_fly > q.obs.learn_delay_us,
                                              self._bound_k, b_d)
        if q.obs.yaw_gate > 0:
            aobs, self._yaw_gated = _yaw_gate_step_q(self.aobs, aobs, self._yaw_gated, at.kz, a.izz,
                                                     self._bound_k, q.obs, rc.obs, b_d)
        if frozen:  # keep the estimates (only yaw's if only yaw saturated), follow the signals
            aobs = _held_q(self.aobs, aobs, yaw_only=not frozen_rp)
            k = (at.kx, at.ky, at.kz) if frozen_rp else (k[0], k[1], at.kz)
        self.aobs = aobs
        d = aobs.d_hat
        self.att_state = AttitudeStateQ(roll=_with_d(at.roll, d[0]), pitch=_with_d(at.pitch, d[1]),
                                        yaw=_with_d(at.yaw, d[2]), kx=k[0], ky=k[1], kz=k[2])

    def _attitude_int(self, euler, rates, gyro, t_us: int, rc: RateConstants) -> tuple[int, int, int]:
        roll, pitch, yaw, rr, pr, yr, _ = self.sp_q
        tau = rshift(_us_diff(t_us, self._sp_time_us) * _US_TO_Q16, 26)  # Q16 s
        sp_ang = (add(roll, mul(rr, tau, Q_KIN)), add(pitch, mul(pr, tau, Q_KIN)),
                  add(yaw, mul(yr, tau, Q_KIN)))
        obs = self.q.obs.enabled
        if obs:
            self._att_observe_int(rates, gyro, t_us, rc)
        s, pa = self.sat, lean_boosted_att_q(self, t_us)  # the lean-up's boost, else q.att
        rp_sat = s.roll_pitch or s.thrust_upper
        self.att_state, u = attitude_step_q(self.att_state, euler, rates, gyro, sp_ang, (rr, pr, yr),
                                            pa, rc.dt, adapt=not self.hold_adaptation, rp_sat=rp_sat,
                                            yaw_sat=s.yaw or rp_sat)
        if obs:
            self.aobs = ob.applied_torque_q(self.aobs, u, rc.lag_gain)
        return u

    def internals(self) -> dict:
        ps, at = self.pos_state, self.att_state
        e = Q_EST
        return {
            "sigma": (_f(ps.x.sigma), _f(ps.y.sigma), _f(ps.z.sigma), _f(at.roll.sigma),
                      _f(at.pitch.sigma), _f(at.yaw.sigma)),
            "d_hat": (_f(ps.x.d_hat, e), _f(ps.y.d_hat, e), _f(ps.z.d_hat, e), _f(at.roll.d_hat, e),
                      _f(at.pitch.d_hat, e), _f(at.yaw.d_hat, e)),
            "mass_hat_kg": _f(ps.mass_hat, Q_MASS),
            "inertia_scale": (_f(at.kx, e), _f(at.ky, e), _f(at.kz, e)),
        }


def xy_state_int(ctl: AsmcFixedController, pos, vel, euler, rc: RateConstants, t_us: int):
    """The controller's next ``xy_state_step_q`` state and ``pos``, ``vel`` (Q16) with its horizontal
    components (``asmc.xy_state_of``; off, ``xy_state_gain = 0`` or less than ``xy_state_start_us``
    after the lift-off: as measured, no state kept)."""
    start_us = ctl.q.xy_state_start_us - (rc.obs.dt_us >> 1)
    if not rc.xy_state_gain or flown_us(ctl, t_us) < start_us:
        return None, pos, vel
    if ctl._xy_pv is None:
        pv = (pos[0], pos[1], vel[0], vel[1])
    else:
        bz = ob.body_z_q((fx.sincos(euler[0]), fx.sincos(euler[1]), fx.sincos(euler[2])))
        acc = xy_model_acc_q(ctl.tobs.d_hat, ctl.thrust_est, bz, ctl.pos_state.mass_hat)
        pv = xy_state_step_q(ctl._xy_pv, pos, vel, acc, rc.dt, rc.xy_state_gain)
    return pv, (pv[0], pv[1], pos[2]), (pv[2], pv[3], vel[2])


def setpoint_from_q(sp_q: tuple[int, int, int, int, int, int, int]) -> AttitudeSetpoint:
    """The integer setpoint (roll, pitch, yaw, their rates: Q16 rad, rad/s; thrust Q16 N) as floats."""
    roll, pitch, yaw, rr, pr, yr, thrust = sp_q
    return AttitudeSetpoint(roll_rad=_f(roll), pitch_rad=_f(pitch), yaw_rad=_f(yaw), roll_rate_rad_s=_f(rr),
                            pitch_rate_rad_s=_f(pr), yaw_rate_rad_s=_f(yr), thrust_n=_f(thrust))


def ff_attitudes_q(m: int, pq: PositionParamsQ, out: PositionOutputQ, racc, yaw_ref: int, split: bool):
    """(reference attitude, setpoint minus it), Q16 rad: the reference's thrust direction m_hat
    (a_ref - g e_z) (m Q27, racc Q16) by ``attitude_from_force_q``, as the float. ``split``:
    ``AsmcParamsQ.ff_split`` (ff_feedback_tau_s > 0)."""
    if not split:  # the former feed-forward: of the whole setpoint
        return (out.roll, out.pitch), (0, 0)
    sp_ff = attitude_from_force_q(mul(m, racc[0], Q_MASS), mul(m, racc[1], Q_MASS),
                                  min(mul(m, sub(racc[2], pq.g), Q_MASS), -pq.thrust_min), yaw_ref)
    return sp_ff, (sub(out.roll, sp_ff[0]), sub(out.pitch, sp_ff[1]))


def feed_forward_step_q(rate_ff, ff_fb, sp, sp_prev, fb, fb_prev, rc: RateConstants):
    """Integer ``asmc.feed_forward_step`` (angles Q16 rad, rates Q16 rad/s)."""
    rr = mul(sub(sp[0], sp_prev[0]), rc.inv_dt, Q_KIN)
    pr = mul(sub(sp[1], sp_prev[1]), rc.inv_dt, Q_KIN)
    b = rc.ff_fb_gain
    r1, p1, r2, p2 = ff_fb
    r1 = ob.lp_q(r1, mul(sub(fb[0], fb_prev[0]), rc.inv_dt, Q_KIN), b)
    p1 = ob.lp_q(p1, mul(sub(fb[1], fb_prev[1]), rc.inv_dt, Q_KIN), b)
    return ((rshift(rate_ff[0] + rr, 1), rshift(rate_ff[1] + pr, 1)),
            (r1, p1, ob.lp_q(r2, r1, b), ob.lp_q(p2, p1, b)))


def _with_d(a: AxisStateQ, d: int) -> AxisStateQ:
    return AxisStateQ(e_int=a.e_int, d_hat=d, sigma=a.sigma)


def flown_us(ctl: AsmcFixedController, t_us: int) -> int:
    """Microseconds since the lift-off from the 32-bit wrap-around stamps (exact for 71.6 min),
    held at 2^30 (17.9 min) from then on: a signed difference turned negative 35.8 min into a flight
    and re-opened every window timed from the lift-off (the float controller's times do not wrap)."""
    if ctl._flown_long:
        return 1 << 30
    d = (t_us - ctl._liftoff_us) & 0xFFFFFFFF
    if d >= 1 << 30:
        ctl._flown_long = True
        return 1 << 30
    return d


def _us_diff(a_us: int, b_us: int) -> int:
    """Signed difference of two wrap-around 32-bit microsecond stamps."""
    d = (a_us - b_us) & 0xFFFFFFFF
    return d - (1 << 32) if d >= 1 << 31 else d
