"""Integer observers of the fixed-point ASMC: the float controller's "Robust ASMC" laws.

Same laws as ``ObserverParams``, ``translation_observer_step``, ``attitude_observer_step`` and
``AsmcController._lifted`` in ``firmware_py.lib.control.asmc`` (docs/control.md, "Robust ASMC"),
on int32 values in the Q-formats of :mod:`firmware_py.lib.control.fixed` (formats, ranges and
per-step error bounds in docs/fixed-point.md, section "Observers"):

- translation lumped-disturbance observer ``d_hat <- Proj(d_hat + b (m_hat (a - g e_z) + T b3 - d_hat))``
  (d_hat Q24 N, projection ``|d_hat| <= dist_ratio m_lift g``) and the in-flight mass learning
  ``m_hat <- Proj(m_hat + b_m (T_up / max(g + a_up, g/2) - m_hat))`` (Q27 kg; one ``fixed.recip``
  per outer step, argument >= g/2);
- attitude torque observer ``d_hat <- Proj(d_hat + b_a (J_hat alpha - u - f - d_hat))`` (Q24 N m,
  ``|d_hat| <= att_dist_max J_hat``), alpha the finite difference of the Euler rates (Q16
  rad/s^2), and the inertia-scale learning: normalised gradient on the high-passed signals with
  the excitation gate, ``1/(a_h^2 + a_min^2)`` by ``fixed.recip`` (argument >= a_min^2);
- the noise-adaptive lift-off test (filtered climb acceleration AND climb rate above
  ``max(floor, min(cap, k_sigma RMS))``, RMS the running mean square over the warm-up: one
  ``fixed.recip`` of the sample count per warm-up step, one ``fixed.sqrt_q`` when it ends).

Filter gains ``1 - exp(-dt/tau)`` are loop-period constants (Q30, :func:`obs_rate_constants`).
No float in any ``*_q`` function or in :meth:`LiftoffTestQ.step`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from firmware_py.lib.control import fixed as fx
from firmware_py.lib.control.asmc import AttitudeParams, ObserverParams
from firmware_py.lib.control.fixed import (
    Q_DT,
    Q_EST,
    Q_GAIN,
    Q_INERTIA,
    Q_KIN,
    Q_MASS,
    Q_RATE,
    Q_UNIT,
    add,
    mul,
    recip,
    rshift,
    sat32,
    sub,
)

Q_INV_J = 16  # 1/J_design [1/(kg m^2)], +-32768: J_design >= 3.1e-5 kg m^2 (checked)
# the lift-off test's inputs, filtered climb acceleration and rate [m/s^2], [m/s], thresholds: +-128,
# 6e-8 resolution, so that the integer test crosses its 3 mm/s / 0.1 m/s^2 thresholds on the float
# test's step (in Q16 the inputs' rounding alone moved the decision one outer step late:
# docs/fixed-point.md); the signals are used only on the ground, where they are far inside the range
Q_LO = 24
Q_MS = 30  # mean squares of the lift-off test's filtered signals [(m/s^2)^2], [(m/s)^2]; +-2
_ONE_UNIT = 1 << Q_UNIT
_ONE_EST = 1 << Q_EST


@dataclass(frozen=True, slots=True)
class ObserverParamsQ:
    """Quantised :class:`ObserverParams` (see docs/fixed-point.md for each format)."""

    enabled: bool
    mass_learn: bool  # tau_mass_s > 0
    dist_ratio: int  # Q30
    mass_ratio_min: int  # Q24
    mass_ratio_max: int  # Q24
    att_dist_max: int  # Q16 rad/s^2, of the estimated inertia
    att_dist_max_hyp: int  # Q16 rad/s^2, of the largest-hypothesis inertia J_design m_lift/m_design
    inv_j: tuple[int, int, int]  # Q16 1/(kg m^2), 1/J_design per axis
    gamma_inertia: int  # Q24 1/s
    excite_min: int  # Q16 rad/s^2
    nu2: int  # Q32 (rad/s^2)^2, excite_min^2 (int64 constant)
    learn_delay_us: int
    prior_half_powers: int  # inertia prior exponent in halves: 0, 1 or 2
    prior_half_powers_light: int  # the same below the design mass (m_hat < m_design)
    lo_accel: int  # Q24 (Q_LO) m/s^2 floor
    lo_climb: int  # Q24 (Q_LO) m/s floor
    lo_window_us: int
    lo_k_sigma: int  # Q24
    lo_warmup_us: int
    lo_accel_cap: int  # Q24 (Q_LO)
    lo_climb_cap: int  # Q24 (Q_LO)
    yaw_gate: int = 0  # Q16, the yaw torque observer's innovation gate in boxes (0 off)
    yaw_gate_max: int = 0  # inner steps in a row the gate may hold
    fast_window_us: int = 0  # the torque estimate's lift-off gain b_att_lift applies this long (0 off)
    att_dist_order: int = 1  # stages of the torque observer's Q filter (1 or 2), each of tau / order
    lo_ms_floor_a: int = 0  # Q30, (liftoff_accel_m_s2 / k_sigma)^2: the lift-off noise clip's least
    lo_ms_floor_v: int = 0  # Q30, (liftoff_climb_m_s / k_sigma)^2


def quantize_observers(o: ObserverParams, att: AttitudeParams) -> ObserverParamsQ:
    """Float observer parameters -> integers (ValueError naming the parameter if out of range)."""
    c = fx.to_q_checked
    halves, halves_light = o.inertia_prior_exp * 2.0, o.inertia_prior_exp_light * 2.0
    for name, h in (("inertia_prior_exp", halves), ("inertia_prior_exp_light", halves_light)):
        if h not in (0.0, 1.0, 2.0):
            raise ValueError(f"asmc_fixed: obs.{name} must be 0, 0.5 or 1, got {h / 2.0!r}")
    for name, v in (("tau_dist_s", o.tau_dist_s), ("tau_att_dist_s", o.tau_att_dist_s),
                    ("tau_att_dist_liftoff_s", o.tau_att_dist_liftoff_s),
                    ("tau_excite_s", o.tau_excite_s), ("liftoff_tau_s", o.liftoff_tau_s),
                    ("tau_mass_s", o.tau_mass_s), ("liftoff_noise_tau_s", o.liftoff_noise_tau_s)):
        if not v >= 0.0:
            raise ValueError(f"asmc_fixed: obs.{name} must be >= 0, got {v!r}")
    if o.att_dist_order not in (1, 2):
        raise ValueError(f"asmc_fixed: obs.att_dist_order must be 1 or 2, got {o.att_dist_order!r}")
    em = c("obs.excite_min_rad_s2", o.excite_min_rad_s2, Q_KIN)
    if em <= 0:
        raise ValueError(f"asmc_fixed: obs.excite_min_rad_s2 must be > 0, got {o.excite_min_rad_s2!r}")
    inv_j = tuple(c(f"1/att.{n}", 1.0 / j, Q_INV_J) for n, j in
                  (("ixx_kg_m2", att.ixx_kg_m2), ("iyy_kg_m2", att.iyy_kg_m2), ("izz_kg_m2", att.izz_kg_m2)))

    def us(name: str, s: float) -> int:
        if not 0.0 <= s < 2000.0:
            raise ValueError(f"asmc_fixed: obs.{name} must be in [0, 2000) s, got {s!r}")
        return int(round(s * 1e6))

    return ObserverParamsQ(
        enabled=o.enabled, mass_learn=o.tau_mass_s > 0.0,
        dist_ratio=c("obs.dist_ratio", o.dist_ratio, Q_UNIT),
        mass_ratio_min=c("obs.mass_ratio_min", o.mass_ratio_min, Q_GAIN),
        mass_ratio_max=c("obs.mass_ratio_max", o.mass_ratio_max, Q_GAIN),
        att_dist_max=c("obs.att_dist_max_rad_s2", o.att_dist_max_rad_s2, Q_KIN),
        att_dist_max_hyp=c("obs.att_dist_max_hyp_rad_s2", o.att_dist_max_hyp_rad_s2, Q_KIN),
        inv_j=(inv_j[0], inv_j[1], inv_j[2]),
        gamma_inertia=c("obs.gamma_inertia_1_s", o.gamma_inertia_1_s, Q_GAIN), excite_min=em, nu2=em * em,
        learn_delay_us=us("inertia_learn_delay_s", o.inertia_learn_delay_s), prior_half_powers=int(halves),
        prior_half_powers_light=int(halves_light),
        lo_accel=c("obs.liftoff_accel_m_s2", o.liftoff_accel_m_s2, Q_LO),
        lo_climb=c("obs.liftoff_climb_m_s", o.liftoff_climb_m_s, Q_LO),
        lo_window_us=us("liftoff_window_s", o.liftoff_window_s),
        lo_k_sigma=c("obs.liftoff_k_sigma", o.liftoff_k_sigma, Q_GAIN),
        lo_warmup_us=us("liftoff_warmup_s", o.liftoff_warmup_s),
        lo_accel_cap=c("obs.liftoff_accel_cap_m_s2", o.liftoff_accel_cap_m_s2, Q_LO),
        lo_climb_cap=c("obs.liftoff_climb_cap_m_s", o.liftoff_climb_cap_m_s, Q_LO),
        yaw_gate=c("obs.yaw_gate_boxes", o.yaw_gate_boxes, Q_KIN), yaw_gate_max=int(o.yaw_gate_max_steps),
        fast_window_us=us("att_fast_window_s", o.att_fast_window_s) if o.tau_att_dist_liftoff_s > 0.0 else 0,
        att_dist_order=int(o.att_dist_order),
        lo_ms_floor_a=c("(liftoff_accel / k_sigma)^2", (o.liftoff_accel_m_s2 / o.liftoff_k_sigma) ** 2, Q_MS),
        lo_ms_floor_v=c("(liftoff_climb / k_sigma)^2", (o.liftoff_climb_m_s / o.liftoff_k_sigma) ** 2, Q_MS),
    )


@dataclass(frozen=True, slots=True)
class ObsRates:
    """Loop-period constants of the observers: low-pass gains 1 - exp(-dt/tau) in Q30 (1 for
    tau = 0, as ``asmc.lp_gain``), and dt in microseconds."""

    b_dist: int  # translation observer (tau_dist_s); also filters T_up, a_up
    b_mass: int  # mass learning (tau_mass_s)
    b_att: int  # attitude observer and the fast filters of the inertia learning (tau_att_dist_s)
    b_excite: int  # slow filters of the inertia learning (tau_excite_s)
    b_liftoff: int  # lift-off test filters (liftoff_tau_s)
    dt_us: int
    b_att_lift: int = 0  # a torque-estimate stage's gain after lift-off (tau_att_dist_liftoff_s / order)
    b_att_d: int = 0  # a torque-estimate stage's gain (tau_att_dist_s / att_dist_order; 0: b_att)
    b_lo_noise: int = 0  # the lift-off test's noise after the warm-up (liftoff_noise_tau_s; 0: held)


def obs_rate_constants(o: ObserverParams, dt_s: float) -> ObsRates:
    def b(tau: float) -> int:
        return fx.to_q_checked("1 - exp(-dt/tau)", 1.0 - math.exp(-dt_s / tau) if tau > 0.0 else 1.0, Q_UNIT)

    n = o.att_dist_order if o.att_dist_order > 1 else 1  # the stages of the torque estimate's Q filter
    tau_lift = min(o.tau_att_dist_liftoff_s, o.tau_att_dist_s)  # never slower than ASMC_ADOB_TAU
    return ObsRates(b_dist=b(o.tau_dist_s), b_mass=b(o.tau_mass_s), b_att=b(o.tau_att_dist_s),
                    b_excite=b(o.tau_excite_s), b_liftoff=b(o.liftoff_tau_s), dt_us=int(round(dt_s * 1e6)),
                    b_att_lift=b(tau_lift / n) if o.tau_att_dist_liftoff_s > 0.0 else 0,
                    b_att_d=b(o.tau_att_dist_s / n),
                    b_lo_noise=b(o.liftoff_noise_tau_s) if o.liftoff_noise_tau_s > 0.0 else 0)


def lp_q(y: int, x: int, b: int) -> int:
    """One first-order low-pass step ``y + b (x - y)``, ``b`` Q30 in (0, 1], ``x, y`` int32 in any
    common format. The innovation ``x - y`` (33 bits) is kept in int64, not saturated: the result
    lies between ``x`` and ``y`` and fits int32."""
    return add(y, mul(b, x - y, Q_UNIT))


def body_z_q(sc: tuple[tuple[int, int], tuple[int, int], tuple[int, int]]) -> tuple[int, int, int]:
    """Third column of R (ZYX) from ((sin, cos) of roll, pitch, yaw) in Q30: body z axis in NED, Q30."""
    (sf, cf), (st, ct), (sp, cp) = sc
    cst = rshift(cf * st, Q_UNIT)
    return (sat32(rshift(cst * cp + sf * sp, Q_UNIT)), sat32(rshift(cst * sp - sf * cp, Q_UNIT)),
            rshift(cf * ct, Q_UNIT))


# --------------------------------------------------------------------------- translation
@dataclass(frozen=True, slots=True)
class TransObsStateQ:
    d_hat: tuple[int, int, int] = (0, 0, 0)  # Q24 N (NED)
    t_up: int = 0  # Q24 N, filtered vertical thrust
    a_up: int = 0  # Q16 m/s^2, filtered climb acceleration
    lim: int = 0  # Q24 N, dist_ratio m_lift g (set at lift-off)
    m_lo: int = 0  # Q27 kg, mass projection set (set at lift-off)
    m_hi: int = 0


def trans_obs_liftoff_q(d_xy: tuple[int, int], m: int, t_up: int, a_up: int, g: int, mass_min: int,
                        mass_max: int, o: ObserverParamsQ) -> TransObsStateQ:
    """Observer state at lift-off (m Q27 the lift-off estimate: centre of the projection sets)."""
    mg = mul(m, g, Q_MASS + Q_KIN - Q_EST)  # Q24 N
    lo = mul(m, o.mass_ratio_min, Q_GAIN)
    hi = mul(m, o.mass_ratio_max, Q_GAIN)  # saturates at 16 kg, then mass_max <= 10 kg
    return TransObsStateQ(d_hat=(d_xy[0], d_xy[1], 0), t_up=t_up, a_up=a_up,
                          lim=mul(mg, o.dist_ratio, Q_UNIT), m_lo=lo if lo > mass_min else mass_min,
                          m_hi=hi if hi < mass_max else mass_max)


def translation_observer_step_q(st: TransObsStateQ, bz: tuple[int, int, int], acc: tuple[int, int, int],
                                thrust: int, m: int, g: int, o: ObserverParamsQ,
                                r: ObsRates) -> tuple[TransObsStateQ, int]:
    """Integer ``translation_observer_step``: bz Q30, acc Q16 m/s^2 NED, thrust Q24 N (rotor-lag
    model of U1), m Q27 kg, g Q16. Returns the new state and mass (Q27)."""
    b = r.b_dist
    t_up, a_up = st.t_up, st.a_up
    if o.mass_learn:
        t_up = lp_q(t_up, mul(thrust, bz[2], Q_UNIT), b)
        a_up = lp_q(a_up, -acc[2], b)
        den = add(g, a_up) if a_up > -(g >> 1) else g - (g >> 1)  # Q16, >= g/2
        y, s = recip(den)  # 1/den_value = y 2**-s 2**16
        m_meas = sat32(rshift(t_up * y, s - 16 + Q_EST - Q_MASS))  # Q24 N / (m/s^2) -> Q27 kg
        m = fx.clamp(lp_q(m, m_meas, r.b_mass), st.m_lo, st.m_hi)
    ma = Q_MASS + Q_KIN - Q_EST  # m (Q27) * a (Q16) -> Q24 N
    lim, d = st.lim, st.d_hat
    # m a_i + T b3_i: both products accumulated in int64, saturated once (the weight term alone
    # may exceed the Q24 range when the thrust cancels most of it)
    meas = (sat32(rshift(m * acc[0], ma) + rshift(thrust * bz[0], Q_UNIT)),
            sat32(rshift(m * acc[1], ma) + rshift(thrust * bz[1], Q_UNIT)),
            sat32(rshift(m * (acc[2] - g), ma) + rshift(thrust * bz[2], Q_UNIT)))
    d_new = (fx.clamp(lp_q(d[0], meas[0], b), -lim, lim), fx.clamp(lp_q(d[1], meas[1], b), -lim, lim),
             fx.clamp(lp_q(d[2], meas[2], b), -lim, lim))
    return TransObsStateQ(d_hat=d_new, t_up=t_up, a_up=a_up, lim=lim, m_lo=st.m_lo, m_hi=st.m_hi), m


# --------------------------------------------------------------------------- attitude
@dataclass(frozen=True, slots=True)
class AttObsStateQ:
    d_hat: tuple[int, int, int] = (0, 0, 0)  # Q24 N m
    rate_prev: tuple[int, int, int] | None = None  # Q16 rad/s
    u_applied: tuple[int, int, int] = (0, 0, 0)  # Q24 N m, rotor-lag model of U2..U4
    a_fast: tuple[int, int, int] = (0, 0, 0)  # Q16 rad/s^2, LP(alpha)
    a_slow: tuple[int, int, int] = (0, 0, 0)
    y_fast: tuple[int, int, int] = (0, 0, 0)  # Q16 rad/s^2, LP((u + f) / J_design)
    y_slow: tuple[int, int, int] = (0, 0, 0)
    hp_started: bool = False  # the excitation high-passes have restarted (first learning step)
    d_mid: tuple[int, int, int] = (0, 0, 0)  # Q24 N m, first stage of the order-2 Q filter


def inertia_learn_q(k: int, ah: int, yh: int, o: ObserverParamsQ, k_min: int, k_max: int, dt: int) -> int:
    """``k + gamma dt a_h (y_h - k a_h) / (a_h^2 + a_min^2)``, projected: k Q24, a_h y_h Q16, dt Q31.

    ``g_h = a_h / (a_h^2 + a_min^2)`` (|g_h| <= 1/(2 a_min)) in Q30 by ``recip`` (argument >= a_min^2,
    int64); the ratio ``(y_h - k a_h) g_h`` saturates at +-2048 (Q20), i.e. a step of 5 /s * dt."""
    err = sub(yh, mul(k, ah, Q_EST))  # Q16
    y, s = recip(ah * ah + o.nu2)  # Q32 argument: 1/value = y 2**-s 2**32
    gh = sat32(rshift(ah * y, s - (32 + Q_UNIT - Q_KIN)))  # Q30: a_h 2**-16 y 2**(32-s) 2**30
    ratio = mul(err, gh, Q_KIN + Q_UNIT - Q_RATE)  # Q20
    rate = mul(o.gamma_inertia, ratio, Q_GAIN)  # Q20 1/s
    return fx.clamp(add(k, mul(rate, dt, Q_RATE + Q_DT - Q_EST)), k_min, k_max)


def _admissible(ah: int, yh: int, k_min: int, k_max: int) -> bool:
    """``k_min a_h^2 <= a_h y_h <= k_max a_h^2`` (the sample's own ratio inside the projection set),
    exactly, as ``k_min |a_h| <= sgn(a_h) y_h <= k_max |a_h|`` in int64 (Q40; a_h != 0 here)."""
    if ah < 0:
        ah, yh = -ah, -yh
    y40 = yh << Q_EST
    return k_min * ah <= y40 <= k_max * ah


def _att_obs_axis_q(i: int, st: AttObsStateQ, alpha: int, ji: int, jb: int, f: int, k: int,
                    o: ObserverParamsQ, r: ObsRates, learn: bool, k_min: int, k_max: int,
                    dt: int, b_d: int) -> tuple[int, ...]:
    """One axis: (d_hat, a_fast, a_slow, y_fast, y_slow, k, d_mid); ``jb`` (Q30) the largest-hypothesis
    inertia J_design k_bound of the projection box; ``b_d`` (Q30) a torque-estimate stage's gain
    (order 2: the first stage d_mid, then d_hat, each projected)."""
    u = st.u_applied[i]
    lim = mul(o.att_dist_max, ji, Q_KIN + Q_INERTIA - Q_EST)  # Q24 N m
    lim_h = mul(o.att_dist_max_hyp, jb, Q_KIN + Q_INERTIA - Q_EST)
    lim = lim if lim > lim_h else lim_h
    meas = sub(sub(mul(ji, alpha, Q_INERTIA + Q_KIN - Q_EST), u), f)
    m = st.d_mid[i]
    if o.att_dist_order > 1:
        m = fx.clamp(add(m, mul(b_d, sub(meas, m), Q_UNIT)), -lim, lim)
        meas = m
    d = fx.clamp(add(st.d_hat[i], mul(b_d, sub(meas, st.d_hat[i]), Q_UNIT)), -lim, lim)
    y = mul(add(u, f), o.inv_j[i], Q_EST + Q_INV_J - Q_KIN)  # Q16 rad/s^2
    a_f = lp_q(st.a_fast[i], alpha, r.b_att)
    y_f = lp_q(st.y_fast[i], y, r.b_att)
    a_s = lp_q(st.a_slow[i], a_f, r.b_excite)
    y_s = lp_q(st.y_slow[i], y_f, r.b_excite)
    ah, yh = sub(a_f, a_s), sub(y_f, y_s)
    em = o.excite_min
    if learn and o.gamma_inertia > 0 and (ah > em or ah < -em) and (yh > em or yh < -em) \
            and _admissible(ah, yh, k_min, k_max):
        k = inertia_learn_q(k, ah, yh, o, k_min, k_max, dt)
    return d, a_f, a_s, y_f, y_s, k, m


def yaw_gate_q(old: int, new: int, kz: int, jz: int, bound_k: int, o: ObserverParamsQ, r: ObsRates,
               n: int, b_d: int = 0) -> tuple[int, int]:
    """Integer yaw gate (``asmc.yaw_gate_step``): old/new yaw torque estimates Q24 N m, kz
    and bound_k Q24, jz (design) Q30; ``n`` the steps held in a row; ``b_d`` the estimate's gain
    this step (Q30; 0: ``r.b_att_d`` or ``r.b_att``). Order 2: old/new are the first stage's (d_mid),
    the one that sees a spike of the residual. Returns (estimate, n)."""
    sh = Q_KIN + Q_INERTIA - Q_EST
    box = mul(o.att_dist_max, mul(jz, kz, Q_EST), sh)
    box_h = mul(o.att_dist_max_hyp, mul(jz, bound_k, Q_EST), sh)
    box = box if box > box_h else box_h
    step = sub(new, old)
    if abs(step) <= mul(mul(box, b_d or r.b_att_d or r.b_att, Q_UNIT), o.yaw_gate, Q_KIN):
        return new, 0
    if n >= o.yaw_gate_max:  # persistent: followed until inside again
        return new, n
    return old, n + 1


def coupling_q(j: tuple[int, int, int], rates: tuple[int, int, int], ir_om: int) -> tuple[int, int, int]:
    """f(x) of eq. 3.46 as the law cancels it (J Q30, rates Q16, I_r Omega Q24 N m s) -> Q24 N m:
    ((Jy - Jz) dth dpsi - Ir Om dth, (Jz - Jx) dphi dpsi + Ir Om dphi, (Jx - Jy) dphi dth)."""
    dphi, dth, dpsi = rates
    jx, jy, jz = j
    sh = Q_INERTIA + Q_KIN - Q_EST
    return (sub(mul(mul(sub(jy, jz), dth, sh), dpsi, Q_KIN), mul(ir_om, dth, Q_KIN)),
            add(mul(mul(sub(jz, jx), dphi, sh), dpsi, Q_KIN), mul(ir_om, dphi, Q_KIN)),
            mul(mul(sub(jx, jy), dphi, sh), dth, Q_KIN))


def attitude_observer_step_q(st: AttObsStateQ, rates: tuple[int, int, int], ir_om: int,
                             k: tuple[int, int, int], jd: tuple[int, int, int], o: ObserverParamsQ,
                             r: ObsRates, inv_dt: int, dt: int, k_min: int, k_max: int,
                             learn: bool, bound_k: int = 0,
                             b_d: int = 0) -> tuple[AttObsStateQ, tuple[int, int, int]]:
    """Integer ``attitude_observer_step``: rates Q16 rad/s, ir_om Q24, k Q24, jd (design) Q30,
    inv_dt Q16, dt Q31, bound_k (Q24) the largest inertia scale of the projection bound, b_d (Q30)
    a torque-estimate stage's gain (0: ``r.b_att_d`` or ``r.b_att``). Returns the state and the
    inertia scales."""
    if st.rate_prev is None:
        return replace(st, rate_prev=rates), k
    if learn and not st.hp_started:  # restart the high-passes at the operating point
        st = replace(st, a_slow=st.a_fast, y_slow=st.y_fast, hp_started=True)
    j = (mul(jd[0], k[0], Q_EST), mul(jd[1], k[1], Q_EST), mul(jd[2], k[2], Q_EST))
    f = coupling_q(j, rates, ir_om)
    jb = [mul(jd[i], bound_k, Q_EST) for i in range(3)]
    out = [_att_obs_axis_q(i, st, mul(sub(rates[i], st.rate_prev[i]), inv_dt, Q_KIN), j[i], jb[i], f[i],
                           k[i], o, r, learn, k_min, k_max, dt, b_d or r.b_att_d or r.b_att)
           for i in range(3)]
    d, af, as_, yf, ys, kn, dm = zip(*out)
    return AttObsStateQ(d_hat=d, rate_prev=rates, u_applied=st.u_applied, a_fast=af, a_slow=as_,
                        y_fast=yf, y_slow=ys, hp_started=st.hp_started, d_mid=dm), kn


def applied_torque_q(st: AttObsStateQ, u: tuple[int, int, int], lag_gain: int) -> AttObsStateQ:
    """The rotor-lag model of the commanded torques (Q24), after the law."""
    ua = st.u_applied
    return AttObsStateQ(d_hat=st.d_hat, rate_prev=st.rate_prev, a_fast=st.a_fast, a_slow=st.a_slow,
                        y_fast=st.y_fast, y_slow=st.y_slow, hp_started=st.hp_started, d_mid=st.d_mid,
                        u_applied=(lp_q(ua[0], u[0], lag_gain), lp_q(ua[1], u[1], lag_gain),
                                   lp_q(ua[2], u[2], lag_gain)))


def inertia_prior_q(ratio: int, half_powers: int) -> int:
    """(m_hat / m_design)^p for p = 0, 1/2, 1 (ratio Q24) -> Q24."""
    if half_powers == 0:
        return _ONE_EST
    if half_powers == 1:
        return fx.sqrt_q(ratio, Q_EST, Q_EST)
    return ratio


# --------------------------------------------------------------------------- lift-off test
class LiftoffTestQ:
    """Noise-robust lift-off test (``AsmcController._lifted`` with the observers), integer state:
    filtered climb acceleration and climb rate (Q24, ``Q_LO``) and thrust (Q24); mean squares Q30
    over the warm-up, then followed while both signals are inside their thresholds (``b_lo_noise``);
    thresholds Q24 from the warm-up's end, updated with the mean squares."""

    __slots__ = ("a", "v", "t", "held_us", "ms_a", "ms_v", "n", "spool_us", "thr_a", "thr_v")

    def __init__(self) -> None:
        self.a = self.v = self.t = 0
        self.held_us = self.ms_a = self.ms_v = self.n = self.spool_us = 0
        self.thr_a: int | None = None
        self.thr_v: int | None = None

    def _thresholds(self, o: ObserverParamsQ) -> None:
        ra = mul(o.lo_k_sigma, fx.sqrt_q(self.ms_a, Q_MS, Q_LO), Q_GAIN)
        rv = mul(o.lo_k_sigma, fx.sqrt_q(self.ms_v, Q_MS, Q_LO), Q_GAIN)
        ra = ra if ra < o.lo_accel_cap else o.lo_accel_cap
        rv = rv if rv < o.lo_climb_cap else o.lo_climb_cap
        self.thr_a = ra if ra > o.lo_accel else o.lo_accel
        self.thr_v = rv if rv > o.lo_climb else o.lo_climb

    def step(self, climb: int, a_up: int, thrust: int, o: ObserverParamsQ, r: ObsRates) -> bool:
        """climb Q24 m/s, a_up Q24 m/s^2 (``Q_LO``), thrust Q24 N (rotor-lag model); True: lifted off."""
        b = r.b_liftoff
        self.a = lp_q(self.a, a_up, b)
        self.v = lp_q(self.v, climb, b)
        self.t = lp_q(self.t, thrust, b)
        armed = self.spool_us >= o.lo_warmup_us
        if armed and self.thr_a is None:
            self._thresholds(o)
        up = armed and self.a > self.thr_a and self.v > self.thr_v
        self.held_us = self.held_us + r.dt_us if up else 0
        if not armed:  # running mean squares: ms += (x - ms) / n (an offset counts as noise)
            self.n += 1
            y, s = recip(self.n)
            xa = sat32(rshift(self.a * self.a, 2 * Q_LO - Q_MS))
            xv = sat32(rshift(self.v * self.v, 2 * Q_LO - Q_MS))
            self.ms_a = add(self.ms_a, rshift(sub(xa, self.ms_a) * y, s))
            self.ms_v = add(self.ms_v, rshift(sub(xv, self.ms_v) * y, s))
        elif r.b_lo_noise and abs(self.a) <= self.thr_a and abs(self.v) <= self.thr_v:  # while quiet,
            xa = rshift(self.a * self.a, 2 * Q_LO - Q_MS)  # each sample clipped at 2 RMS (>= 2 floor / k)
            xv = rshift(self.v * self.v, 2 * Q_LO - Q_MS)
            self.ms_a = lp_q(self.ms_a, sat32(min(xa, 4 * max(self.ms_a, o.lo_ms_floor_a))), r.b_lo_noise)
            self.ms_v = lp_q(self.ms_v, sat32(min(xv, 4 * max(self.ms_v, o.lo_ms_floor_v))), r.b_lo_noise)
            self._thresholds(o)
        self.spool_us += r.dt_us
        return up and self.held_us >= o.lo_window_us
