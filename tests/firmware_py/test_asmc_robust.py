"""The float ASMC's observers (issue 12) and its noise-robust lift-off test (issue 10, controller half)."""

import math
import random

import pytest

from firmware_py.lib.control import make_controller
from firmware_py.lib.control.asmc import (
    DEFAULT_TUNING,
    AsmcParams,
    AttObsState,
    ObserverParams,
    TransObsState,
    attitude_observer_step,
    default_asmc_params,
    translation_observer_step,
    xy_state_step,
)
from firmware_py.topics import PositionReference, VehicleState
from sitl.sim import SimConfig, run

G = 9.8


def _state(t, acc=(0.0, 0.0, 0.0), rate=(0.0, 0.0, 0.0), pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0)):
    return VehicleState(time_s=t, pos_ned_m=pos, vel_ned_m_s=vel, euler_rad=(0.0, 0.0, 0.0),
                        euler_rate_rad_s=rate, accel_ned_m_s2=acc)


def test_translation_observer_finds_the_lumped_disturbance_and_the_mass():
    # true 0.75 kg, level, 7 N of thrust (sinking at 0.47 m/s^2) and a 0.2 N north wind
    p = default_asmc_params().pos
    o = ObserverParams()
    m_true, thrust = 0.75, 7.0
    acc = (0.2 / m_true, 0.0, G - thrust / m_true)
    st, m_hat = TransObsState(mass_liftoff_kg=0.5), 0.5
    for k in range(600):  # 6 s at 100 Hz
        st, m_hat = translation_observer_step(st, _state(k * 0.01, acc), thrust, m_hat, p, o, 0.01)
    # lumped: m_hat (a - g e_z) - F, with m_hat -> T / (g + a_up) = 0.75 kg
    assert m_hat == pytest.approx(m_true, rel=0.02)
    assert st.d_hat[0] == pytest.approx(m_hat * acc[0], abs=1e-3)
    assert abs(st.d_hat[2]) < 0.05  # the weight is in the mass now, not in d_hat
    # projection: a disturbance beyond the bound is clipped at dist_ratio * m_liftoff * g
    st2 = TransObsState(mass_liftoff_kg=0.5)
    for k in range(100):
        st2, _ = translation_observer_step(st2, _state(k * 0.01, (50.0, 0.0, 0.0)), G * 0.5, 0.5, p,
                                           ObserverParams(tau_mass_s=0.0), 0.01)
    assert st2.d_hat[0] == pytest.approx(o.dist_ratio * 0.5 * G)


def test_attitude_observer_learns_the_inertia_from_excitation_and_ignores_a_constant_torque():
    ap = default_asmc_params().att
    o = ObserverParams()
    j_true = 3.0 * ap.ixx_kg_m2  # the vehicle is 3x the design inertia about x
    dt, rate, st, k = 1.0 / 400.0, 0.0, AttObsState(), (1.0, 1.0, 1.0)
    for n in range(4000):  # 10 s: a 1 Hz torque square wave plus a constant 0.01 N m disturbance
        u = 0.05 * math.copysign(1.0, math.sin(2.0 * math.pi * n * dt))
        rate += (u + 0.01) / j_true * dt  # the torque acts over the step ...
        st = st._replace(u_applied=(u, 0.0, 0.0))  # ... and the observer knows it (rotor-lag model)
        st, k = attitude_observer_step(st, _state(n * dt, rate=(rate, 0.0, 0.0)), k, ap, o, dt, learn=True)
    assert k[0] == pytest.approx(3.0, rel=0.1)
    assert k[1] == k[2] == 1.0  # no excitation: no learning (dead zone)
    # the torque observer with the learnt inertia sees the constant disturbance
    assert st.d_hat[0] == pytest.approx(0.01, abs=3e-3)


def test_torque_observer_box_holds_a_heavy_vehicles_weak_rotor_torque_with_a_small_inertia_prior():
    # 5 kg airframe (linear hypothesis: 10x the design inertia), inertia estimate still at the
    # geometric-mean prior sqrt(10) = 3.16; the weak rotor's torque is 40 rad/s^2 of the largest
    # hypothesis' inertia, i.e. 127 rad/s^2 of the estimate's: more than a box sized on the estimate
    ap, o = default_asmc_params().att, ObserverParams()
    k_prior, k_bound = math.sqrt(10.0), 10.0
    torque = 40.0 * ap.ixx_kg_m2 * k_bound  # [N m]
    j_true, dt = k_bound * ap.ixx_kg_m2, 1.0 / 400.0

    def settle(bound_scale):
        st, rate, k, mid = AttObsState(), 0.0, (k_prior, k_prior, k_prior), 0.0
        for n in range(400):  # 1 s; the law cancels the estimate, u = -d_hat
            mid = rate if n == 200 else mid
            u = -st.d_hat[0]
            rate += (torque + u) / j_true * dt
            st = st._replace(u_applied=(u, 0.0, 0.0))
            st, _ = attitude_observer_step(st, _state(n * dt, rate=(rate, 0.0, 0.0)), k, ap, o, dt,
                                           learn=False, bound_scale=bound_scale)
        return st.d_hat[0], rate - mid  # the rate gained over the last 0.5 s

    d_hat, rate = settle(k_bound)  # the box from the hypotheses holds the torque: it is cancelled
    assert d_hat == pytest.approx(torque, rel=1e-3)
    d_hat0, rate0 = settle(0.0)  # a box on the estimate alone (the former bound) clips it ...
    assert d_hat0 == pytest.approx(o.att_dist_max_rad_s2 * ap.ixx_kg_m2 * k_prior)
    assert torque > d_hat0 and torque < o.att_dist_max_hyp_rad_s2 * ap.ixx_kg_m2 * k_bound
    assert abs(rate) < 0.05 and rate0 > 2.0  # ... and the vehicle keeps rolling (8 rad/s^2 left)


@pytest.mark.parametrize("order", [1, 2])
def test_yaw_gate_skips_a_spike_and_follows_a_persistent_change_float_and_fixed_alike(order):
    """The yaw torque observer's innovation gate: a one-step jump of the estimate beyond 4 boxes x
    the filter gain (a touchdown's yaw-rate spike) is not taken; a change that persists is taken
    after yaw_gate_max_steps held steps and followed from then on; below the gate nothing is held.
    With the order-2 Q filter the gate tests the first stage (d_mid, gain of tau / 2) and holds
    both stages (both orders here, the stages set alike). The integer gate (asmc_fixed) makes the
    same decisions on the same numbers."""
    from dataclasses import replace as dc_replace

    from firmware_py.lib.control import asmc_fixed_obs as ob
    from firmware_py.lib.control.asmc import att_dist_gain, yaw_gate_step

    ctl, dt = make_controller("asmc"), 1.0 / 400.0
    ctl.set_params(dc_replace(ctl.p, obs=dc_replace(ctl.p.obs, att_dist_order=order)))
    o = ctl.p.obs
    ctl.tobs = TransObsState(mass_liftoff_kg=0.5)  # bound scale 1: box = 100 rad/s^2 x J_design,z
    box = ctl.p.att.izz_kg_m2 * o.att_dist_max_rad_s2
    gate = att_dist_gain(dt, o.tau_att_dist_s, order) * o.yaw_gate_boxes * box
    oq = ob.quantize_observers(o, ctl.p.att)
    assert oq.att_dist_order == order
    rq = ob.obs_rate_constants(o, dt)
    jz_q, one = int(round(ctl.p.att.izz_kg_m2 * 2 ** 30)), 1 << 24

    def both(old, new, n_fixed):
        ctl.aobs = AttObsState(d_hat=(0.0, 0.0, old), d_mid=(0.0, 0.0, old))
        gain = att_dist_gain(dt, o.tau_att_dist_s, order)
        step = AttObsState(d_hat=(0.0, 0.0, new), d_mid=(0.0, 0.0, new))
        out, ctl._yaw_gated = yaw_gate_step(ctl.aobs, step, ctl._yaw_gated, ctl._yaw_box_nm(), gain, o)
        d = out.d_hat[2]
        assert out.d_mid[2] == d  # both stages held, or neither
        dq, n_fixed = ob.yaw_gate_q(int(old * 2 ** 24), int(new * 2 ** 24), one, jz_q, one, oq, rq, n_fixed)
        assert (d == new) == (dq == int(new * 2 ** 24)) and ctl._yaw_gated == n_fixed
        return d, n_fixed

    n = 0
    d, n = both(0.01, 0.01 + 0.9 * gate, n)  # inside the gate: taken
    assert d == 0.01 + 0.9 * gate and n == 0
    for i in range(o.yaw_gate_max_steps):  # a spike (or the first steps of a step change): held
        d, n = both(0.01, 0.01 + 1.5 * gate, n)
        assert d == 0.01 and n == i + 1
    d, n = both(0.01, 0.01 + 1.5 * gate, n)  # still there after 8 steps: a real change, followed
    assert d == 0.01 + 1.5 * gate
    d, n = both(0.01 + 1.5 * gate, 0.01 + 3.0 * gate, n)
    assert d == 0.01 + 3.0 * gate
    d, n = both(0.0, 0.5 * gate, n)  # back inside: the gate re-arms
    assert n == 0
    d, n = both(0.0, -1.2 * gate, n)  # either sign
    assert d == 0.0 and n == 1


def _spool_on_ground(ctl, noise: bool, seconds: float, seed: int = 1):
    """Spool up on the ground (the vehicle at rest) with issue 10's white noise on the inputs."""
    rnd = random.Random(seed)
    ref = PositionReference(pos_ned_m=(0.0, 0.0, 0.0))
    ctl.start()
    n = int(seconds * 100)
    for k in range(n):
        def w(s):
            return (rnd.gauss(0, s), rnd.gauss(0, s), rnd.gauss(0, s)) if noise else (0.0, 0.0, 0.0)
        st = VehicleState(time_s=k * 0.01, pos_ned_m=w(0.01), vel_ned_m_s=w(0.02), euler_rad=w(0.002),
                          euler_rate_rad_s=w(0.01), accel_ned_m_s2=w(0.1))
        ctl.update_position(st, ref, 0.01)
        if ctl.airborne:
            return k * 0.01
    return None


def test_no_false_liftoff_on_a_noisy_ground():
    # thrust grows from 0.05 N as exp(t): 8 s reach ~150 N, above the weight of any vehicle here
    for seed in range(3):
        assert _spool_on_ground(make_controller("asmc", 0.5), noise=True, seconds=8.0, seed=seed) is None
    # the former test (climb rate OR acceleration) fires within a step on the same noise
    old = make_controller("asmc", 0.5)
    old.set_params(default_asmc_params(0.5))
    assert _spool_on_ground(old, noise=True, seconds=8.0) is not None and old.liftoff_time_s < 0.1


def test_liftoff_declared_on_a_real_climb():
    ctl = make_controller("asmc", 0.5)
    ref = PositionReference(pos_ned_m=(0.0, 0.0, 0.0))
    ctl.start()
    v = 0.0
    for k in range(100):
        st = VehicleState(time_s=k * 0.01, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, -v),
                          euler_rad=(0.0, 0.0, 0.0), euler_rate_rad_s=(0.0, 0.0, 0.0),
                          accel_ned_m_s2=(0.0, 0.0, -1.0 if k >= 50 else 0.0))
        ctl.update_position(st, ref, 0.01)
        if k >= 50:
            v += 0.01
        if ctl.airborne:
            break
    assert ctl.airborne and 0.5 < ctl.liftoff_time_s < 0.56


@pytest.mark.slow
def test_payload_step_and_weak_rotor_flights():
    # half the mass dropped mid-trajectory: the observer holds the altitude (was 0.19 m)
    m = run(SimConfig(mass_kg=0.5, segment_s=5.0, payload_step=(7.0, 0.25))).metrics
    assert m["lifted_off"] and m["peak_error_m"]["z"] < 0.05
    # one rotor at 80 % thrust: the torque observer covers it (was 0.032 m per axis)
    m = run(SimConfig(mass_kg=0.5, segment_s=5.0, rotor_efficiency=(0.8, 1.0, 1.0, 1.0))).metrics
    assert max(m["peak_error_m"].values()) < 0.02




def test_inertia_learning_ignores_a_torque_step_and_touchdowns():
    # the 2.5 kg weak-rotor lift-off: the rotor's torque steps in when the ground lets go and tips
    # the vehicle back onto the ground, which stops its rotation at once (the plant levels it).
    # The input opposes those accelerations; no admissible inertia explains them, so they must not
    # teach the scale (before: 2.3 -> 0.17 here, in the flight 2.3 -> 0.25 and it diverged)
    ap = default_asmc_params().att
    o = ObserverParams()
    k0, j_true = 2.3, 5.0 * ap.ixx_kg_m2  # the lift-off prior under-estimates the inertia
    dt, rate, st, k, ua, k_min = 1.0 / 400.0, 0.0, AttObsState(), (k0, k0, k0), 0.0, k0
    for n in range(400):  # 1 s; the law cancels its estimate and damps the rate, rotor lag 20 ms
        rate += (ua + 0.6) / j_true * dt  # 0.6 N m about x from t = 0
        if n in (30, 70, 110):
            rate = 0.0  # touchdown
        st = st._replace(u_applied=(ua, 0.0, 0.0))
        st, k = attitude_observer_step(st, _state(n * dt, rate=(rate, 0.0, 0.0)), k, ap, o, dt, learn=True)
        ua += (1.0 - math.exp(-dt / 0.02)) * (-st.d_hat[0] - 20.0 * k[0] * ap.ixx_kg_m2 * rate - ua)
        k_min = min(k_min, k[0])
    assert k_min >= 0.95 * k0  # never learnt downwards from these samples
    assert k0 <= k[0] <= 5.5  # and what it learnt went toward the truth (5)
    # the issue-12 regression: at 2.5 kg (inertia 2.2x the lift-off prior) a rotor at 80 % diverged
    # (25 m here, 17.6 m on the robustness campaign's 20 s segments): its lift-off transient taught
    # the inertia learning a scale 0.05x the truth
    m = run(SimConfig(mass_kg=2.5, segment_s=5.0, rotor_efficiency=(1.0, 1.0, 1.0, 0.8))).metrics
    assert max(m["peak_error_m"].values()) < 0.02


def _lifted_off(ctl, up_step: int = 60, steps: int = 300, ax_m_s2: float = 0.0):
    """Spool up on a still ground, then (from outer step ``up_step``) climb at 1 m/s^2 with the
    accelerometer showing ``ax_m_s2`` north, until the lift-off test fires; its time [s]."""
    ref = PositionReference(pos_ned_m=(0.0, 0.0, 0.0))
    ctl.start()
    v = 0.0
    for k in range(steps):
        up = k >= up_step
        st = VehicleState(time_s=k * 0.01, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, -v),
                          euler_rad=(0.0, 0.0, 0.0), euler_rate_rad_s=(0.0, 0.0, 0.0),
                          accel_ned_m_s2=(ax_m_s2 if up else 0.0, 0.0, -1.0 if up else 0.0))
        ctl.update_position(st, ref, 0.01)
        v += 0.01 if up else 0.0
        if ctl.airborne:
            return k * 0.01
    raise AssertionError("no lift-off")


def _first_torque_step(name: str, t_fly_s: float, fast: bool, tau_s: float | None = None,
                       order: int | None = None) -> float:
    """The roll torque estimate after one inner step that sees a roll acceleration of 4 rad/s^2,
    ``t_fly_s`` after the declared lift-off (from a level, still vehicle: the residual is J_hat alpha).
    ``tau_s``: the torque observer's own time constant (ASMC_ADOB_TAU; None: the default);
    ``order``: its Q filter's (None: the default)."""
    from dataclasses import replace as dc_replace

    ctl = make_controller(name)
    p = ctl.p
    if tau_s is not None:
        p = dc_replace(p, obs=dc_replace(p.obs, tau_att_dist_s=tau_s))
    if order is not None:
        p = dc_replace(p, obs=dc_replace(p.obs, att_dist_order=order))
    if not fast:
        p = dc_replace(p, obs=dc_replace(p.obs, tau_att_dist_liftoff_s=0.0))
    if p is not ctl.p:
        ctl.set_params(p)
    t0 = _lifted_off(ctl)
    dt = 1.0 / 400.0
    for t, rate in ((t0 + t_fly_s - dt, 0.0), (t0 + t_fly_s, 4.0 * dt)):
        ctl.update_attitude(VehicleState(time_s=t, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, 0.0),
                                         euler_rad=(0.0, 0.0, 0.0), euler_rate_rad_s=(rate, 0.0, 0.0),
                                         accel_ned_m_s2=(0.0, 0.0, 0.0)), dt)
    return ctl.internals()["d_hat"][3]


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_a_torque_observer_faster_than_the_lift_off_window_is_not_slowed_in_it(name):
    """ASMC_ADOB_TAU below the lift-off window's 15 ms: inside the window the observer keeps the
    user's time constant (the window only ever speeds it up), float and fixed point alike."""
    o = ObserverParams()
    tau = 0.5 * o.tau_att_dist_liftoff_s
    inside = _first_torque_step(name, 0.1, True, tau_s=tau)
    plain = _first_torque_step(name, 0.1, False, tau_s=tau)
    assert plain > 0.0 and inside == plain
    # and the default (30 ms) is sped up inside the window
    assert _first_torque_step(name, 0.1, True) > _first_torque_step(name, 0.1, False)


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_torque_observer_runs_at_its_lift_off_rate_only_inside_the_window(name, order):
    """Each of the n stages of the torque estimate's Q filter has the gain
    1 - exp(-dt/(tau_att_dist_liftoff_s / n)) for att_fast_window_s after the declared lift-off
    and 1 - exp(-dt/(tau_att_dist_s / n)) after it (the first step from rest moves the estimate
    by the n-th power of that gain);
    the fixed point (Q30 gains, microsecond window) the same to its resolution."""
    from firmware_py.lib.control.asmc import att_dist_gain

    o, dt = ObserverParams(), 1.0 / 400.0
    assert 0.0 < o.tau_att_dist_liftoff_s < o.tau_att_dist_s
    n = order  # the first step moves by the n-th power of a stage's gain
    ratio = (att_dist_gain(dt, o.tau_att_dist_liftoff_s, n) / att_dist_gain(dt, o.tau_att_dist_s, n)) ** n
    inside_fast = _first_torque_step(name, 0.1, True, order=order)
    inside_slow = _first_torque_step(name, 0.1, False, order=order)
    # the fixed point's resolution: a few Q24 LSBs on a first step of ~1e-4 N m (order 2: ~1e-5)
    rel = 1e-4 if name == "asmc" else 4 * 2.0 ** -24 / inside_slow
    assert inside_slow > 0.0 and inside_fast / inside_slow == pytest.approx(ratio, rel=rel)
    if name == "asmc_fixed":  # the same first steps as the float's, to the integer resolution
        for fast in (True, False):
            fl_step = _first_torque_step("asmc", 0.1, fast, order=order)
            fx_step = _first_torque_step(name, 0.1, fast, order=order)
            assert fx_step == pytest.approx(fl_step, abs=4 * 2.0 ** -24)
    after = o.att_fast_window_s + 0.1
    fast_after = _first_torque_step(name, after, True, order=order)
    assert fast_after == _first_torque_step(name, after, False, order=order)


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_the_lift_off_inertia_prior_is_linear_below_the_design_mass_and_a_square_root_above(name):
    """k0 = (m_hat / m_design)^p with p = inertia_prior_exp_light (1) below the design mass and
    inertia_prior_exp (0.5) above (docs/control.md, "Noise in the torque demands"); the fixed point
    the same to its Q24 resolution. The lift-off of ``_lifted_off`` learns m_hat = 0.05 kg."""
    o = ObserverParams()
    assert (o.inertia_prior_exp, o.inertia_prior_exp_light) == (0.5, 1.0)
    for design_kg in (0.5, 0.02):
        ctl = make_controller(name, design_kg)
        _lifted_off(ctl, up_step=50, steps=300)
        i = ctl.internals()
        ratio = i["mass_hat_kg"] / design_kg
        want = ratio if ratio < 1.0 else ratio ** 0.5
        assert (ratio < 1.0) == (design_kg == 0.5)
        assert i["inertia_scale"] == pytest.approx((want,) * 3, rel=2e-6)


def _clearance_after_liftoff(name: str, ax_m_s2: float) -> float:
    """Lift a controller off (as test_liftoff_declared_on_a_real_climb) with the accelerometer showing
    ``ax_m_s2`` north at lift-off; its take-off clearance [m]."""
    ctl = make_controller(name, 0.5)
    _lifted_off(ctl, up_step=50, steps=100, ax_m_s2=ax_m_s2)
    assert ctl.airborne and ctl.takeoff_clearance
    return ctl.clearance_m if name == "asmc" else ctl.clearance / 65536.0


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_take_off_clearance_grows_with_the_lean_the_lift_off_disturbance_needs(name):
    """h = ground_clearance_m + clearance_per_lean_m * tan(lean), tan = |a_h| / g at lift-off, capped
    at tan(tilt_max); the fixed point the same to its Q16 resolution."""
    p = default_asmc_params(0.5)
    h0, c, g = p.ground_clearance_m, p.clearance_per_lean_m, p.pos.g_m_s2
    assert c > 0.0
    assert _clearance_after_liftoff(name, 0.0) == pytest.approx(h0, abs=2e-5)
    assert _clearance_after_liftoff(name, 0.3 * g) == pytest.approx(h0 + 0.3 * c, abs=2e-5)
    tan_max = math.tan(make_controller("asmc", 0.5).p.pos.tilt_max_rad)
    assert _clearance_after_liftoff(name, 3.0 * g) == pytest.approx(h0 + tan_max * c, abs=2e-5)


def _fly_after_liftoff(ctl, t0: float, steps: int, alt_m: float = 0.0, ax_m_s2: float = 0.0) -> None:
    """``steps`` outer steps (10 ms) after the lift-off at ``t0``: level and still at ``alt_m`` (the
    estimate), the accelerometer showing ``ax_m_s2`` north; the reference on the ground."""
    ref = PositionReference(pos_ned_m=(0.0, 0.0, 0.0))
    for k in range(1, steps + 1):
        ctl.update_position(VehicleState(time_s=t0 + 0.01 * k, pos_ned_m=(0.0, 0.0, -alt_m),
                                         vel_ned_m_s=(0.0, 0.0, 0.0), euler_rad=(0.0, 0.0, 0.0),
                                         euler_rate_rad_s=(0.0, 0.0, 0.0),
                                         accel_ned_m_s2=(ax_m_s2, 0.0, 0.0)), ref, 0.01)


def _clearance_of(ctl) -> float:
    return ctl.clearance_m if ctl.name == "asmc" else ctl.clearance / 65536.0


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_take_off_clearance_is_lowered_to_the_mean_lean_over_its_window(name):
    """One accelerometer sample carries the rotor vibration: over ``clearance_window_s`` after the
    lift-off the disturbance (m_hat a_xy + T b_z,xy) is averaged and the clearance lowered to the
    mean's if smaller. A spike of 0.3 g at the lift-off sample alone: the window (lift-off sample and
    the five outer steps to 50 ms) gives the clearance of 0.3 g / 6; the same force held throughout
    keeps the lift-off sample's clearance (a real wind is not averaged away)."""
    p = default_asmc_params(0.5)
    h0, c, g = p.ground_clearance_m, p.clearance_per_lean_m, p.pos.g_m_s2
    assert p.clearance_window_s == pytest.approx(0.05)
    for ax_after, want in ((0.0, h0 + 0.05 * c), (0.3 * g, h0 + 0.3 * c)):
        ctl = make_controller(name, 0.5)
        t0 = _lifted_off(ctl, up_step=50, steps=100, ax_m_s2=0.3 * g)
        assert _clearance_of(ctl) == pytest.approx(h0 + 0.3 * c, abs=2e-5)
        _fly_after_liftoff(ctl, t0, 4, ax_m_s2=ax_after)
        assert _clearance_of(ctl) == pytest.approx(h0 + 0.3 * c, abs=2e-5)  # the window still open at 40 ms
        _fly_after_liftoff(ctl, t0 + 0.04, 3, ax_m_s2=ax_after)  # closes at 50 ms, then nothing moves it
        assert _clearance_of(ctl) == pytest.approx(want, abs=2e-5), ax_after


def _ff_rates(name: str, noise: bool, jerk_y_m_s3: float, seconds: float = 2.0):
    """Outer steps after lift-off with white position/velocity noise (1 cm, 2 cm/s) or none, the
    reference's y acceleration ramping at ``jerk_y_m_s3``: (setpoint roll rates, setpoint rolls,
    the controller)."""
    from dataclasses import replace as dc_replace

    ctl = make_controller(name)
    ctl.set_params(dc_replace(ctl.p, ff_feedback_tau_s=0.04))  # the option (off by default)
    t0 = _lifted_off(ctl) + 0.01
    rnd = random.Random(5)
    rates, rolls = [], []
    for k in range(int(seconds * 100)):
        t = k * 0.01

        def w(s):
            return tuple(rnd.gauss(0.0, s) for _ in range(3)) if noise else (0.0, 0.0, 0.0)
        j = jerk_y_m_s3
        ref = PositionReference(pos_ned_m=(0.0, j * t ** 3 / 6.0, -1.0),
                                vel_ned_m_s=(0.0, 0.5 * j * t * t, 0.0), acc_ned_m_s2=(0.0, j * t, 0.0))
        p, v = w(0.01), w(0.02)
        st = VehicleState(time_s=t0 + t, pos_ned_m=(p[0], ref.pos_ned_m[1] + p[1], -1.0 + p[2]),
                          vel_ned_m_s=(v[0], ref.vel_ned_m_s[1] + v[1], v[2]), euler_rad=(0.0, 0.0, 0.0),
                          euler_rate_rad_s=(0.0, 0.0, 0.0), accel_ned_m_s2=(0.0, 0.0, 0.0))
        ctl.update_position(st, ref, 0.01)
        rates.append(ctl.setpoint.roll_rate_rad_s)
        rolls.append(ctl.setpoint.roll_rad)
    return rates, rolls, ctl


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_rate_feed_forward_follows_the_reference_and_filters_the_feedback_noise(name):
    """docs/control.md, "Noise in the torque demands": the roll-rate feed-forward is the rate of
    the reference's attitude (a reference whose acceleration ramps gives the ramp's roll rate)
    plus the setpoint feedback part's rate through two 40 ms stages; on white position/velocity
    noise its step-to-step change is a small fraction of what the one-step difference of the
    setpoint (the former feed-forward) gives on the same noise."""
    rates, rolls, _ = _ff_rates(name, True, 0.0)
    old_ff, old = [], 0.0
    for i in range(1, len(rolls)):  # the former feed-forward: (delta setpoint)/dt, a = 0.5
        old = 0.5 * old + 0.5 * (rolls[i] - rolls[i - 1]) / 0.01
        old_ff.append(old)
    tv_new = sum(abs(b - a) for a, b in zip(rates[50:], rates[51:]))
    tv_old = sum(abs(b - a) for a, b in zip(old_ff[50:], old_ff[51:]))
    assert tv_old > 0.0 and tv_new < 0.15 * tv_old, (tv_new, tv_old)
    # noise-free, the reference's acceleration ramping at 0.5 m/s^3 along y: the reference part of
    # the feed-forward is the rate of atan(a_y / g), 0.5/g /(1 + (a_y/g)^2) rad/s, one step late
    _, _, ctl = _ff_rates(name, False, 0.5)
    a_y = 0.5 * 1.99
    ff = ctl._rate_ff[0] * (2.0 ** -16 if name == "asmc_fixed" else 1.0)
    assert ff == pytest.approx((0.5 / 9.81) / (1.0 + (a_y / 9.81) ** 2), rel=0.02)


def _roll_setpoint_tv_on_noise(name: str, bw_1_s: float | None) -> float:
    """A hovering vehicle (level, at the reference, the accelerometer at 0) whose controller sees
    white position / velocity noise (1 cm, 2 cm/s, issue 10's "white"): the total variation of the
    roll setpoint over 2 s. ``bw_1_s``: ASMC_XY_BW (None: the default)."""
    from dataclasses import replace as dc_replace

    ctl = make_controller(name)
    if bw_1_s is not None:
        ctl.set_params(dc_replace(ctl.p, xy_state_bw_1_s=bw_1_s))
    t0 = _lifted_off(ctl) + 0.01
    rnd = random.Random(7)
    ref = PositionReference(pos_ned_m=(0.0, 0.0, -1.0))
    rolls = []
    for k in range(200):
        p, v = [rnd.gauss(0.0, 0.01) for _ in range(3)], [rnd.gauss(0.0, 0.02) for _ in range(3)]
        st = VehicleState(time_s=t0 + 0.01 * k, pos_ned_m=(p[0], p[1], -1.0 + p[2]), vel_ned_m_s=tuple(v),
                          euler_rad=(0.0, 0.0, 0.0), euler_rate_rad_s=(0.0, 0.0, 0.0),
                          accel_ned_m_s2=(0.0, 0.0, 0.0))
        ctl.update_position(st, ref, 0.01)
        rolls.append(ctl.setpoint.roll_rad)
    return sum(abs(b - a) for a, b in zip(rolls[20:], rolls[21:]))


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_position_loop_state_filters_white_input_noise(name):
    """docs/control.md, "The position loop's horizontal state": with the default ASMC_XY_BW the
    roll setpoint moves on white position/velocity noise by a fraction of what the measured state
    fed back (ASMC_XY_BW = 0) gives; the parameter's default is the law's."""
    assert DEFAULT_TUNING.xy_state_bw_1_s == AsmcParams.xy_state_bw_1_s > 0.0
    tv_default, tv_raw = _roll_setpoint_tv_on_noise(name, None), _roll_setpoint_tv_on_noise(name, 0.0)
    assert tv_raw > 0.0 and tv_default < 0.4 * tv_raw, (tv_default, tv_raw)


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_position_loop_state_starts_half_a_second_after_liftoff(name):
    """docs/control.md, "The position loop's horizontal state": for ``xy_state_start_s`` after the
    declared lift-off the position loop feeds back the measured state (the ground's release and a
    weak rotor's torque are where the model lags most: weak_rotor's 3-D peaks), then its own."""
    ctl = make_controller(name)
    t_lift = _lifted_off(ctl)
    assert AsmcParams.xy_state_start_s == 0.5
    ref = PositionReference(pos_ned_m=(0.0, 0.0, -1.0))
    kept = []
    for k in range(1, 80):
        st = VehicleState(time_s=t_lift + 0.01 * k, pos_ned_m=(0.0, 0.0, -1.0), vel_ned_m_s=(0.0, 0.0, 0.0),
                          euler_rad=(0.0, 0.0, 0.0), euler_rate_rad_s=(0.0, 0.0, 0.0),
                          accel_ned_m_s2=(0.0, 0.0, 0.0))
        ctl.update_position(st, ref, 0.01)
        kept.append(ctl._xy_pv is not None)
    assert not any(kept[:49]) and all(kept[49:]), kept.index(True)


def test_position_loop_state_has_no_lag_on_modelled_motion():
    """The prediction of ``xy_state_step`` is exact for a constant acceleration: a vehicle that
    accelerates as the model says (measured exactly) is followed with no lag, from any gain; a
    measurement offset is followed at the gain per step."""
    a, dt, pv = (1.5, -0.5), 0.01, (0.2, -0.1, 0.3, 0.0)
    for k in range(1, 200):
        t = k * dt
        pos = (0.2 + 0.3 * t + 0.5 * a[0] * t * t, -0.1 + 0.5 * a[1] * t * t, 0.0)
        vel = (0.3 + a[0] * t, a[1] * t, 0.0)
        pv = xy_state_step(pv, pos, vel, a, dt, 0.095)
        assert pv == pytest.approx((pos[0], pos[1], vel[0], vel[1]), abs=1e-9)
    pv = xy_state_step((0.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0), dt, 0.25)
    assert pv[0] == pytest.approx(0.25)


def _torque_estimate_on_noise(order: int) -> tuple[float, float]:
    """A constant 0.01 N m about x, no input, white rate noise 0.01 rad/s for 5 s then none:
    (TV of the roll torque estimate during the noise, the estimate at the end)."""
    from dataclasses import replace as dc_replace

    o, dt = dc_replace(ObserverParams(), att_dist_order=order), 1.0 / 400.0
    p = make_controller("asmc").p.att
    rnd = random.Random(3)
    st, k, rate, tv, prev = AttObsState(), (1.0, 1.0, 1.0), 0.0, 0.0, 0.0
    for n in range(4000):
        rate += 0.01 / p.ixx_kg_m2 * dt
        meas = rate + rnd.gauss(0.0, 0.01) if n < 2000 else rate
        vs = VehicleState(time_s=n * dt, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, 0.0),
                          euler_rad=(0.0, 0.0, 0.0), euler_rate_rad_s=(meas, 0.0, 0.0),
                          accel_ned_m_s2=(0.0, 0.0, 0.0))
        st, k = attitude_observer_step(st, vs, k, p, o, dt, learn=False)
        if 100 <= n < 2000:
            tv += abs(st.d_hat[0] - prev)
        prev = st.d_hat[0]
    return tv, st.d_hat[0]


def test_torque_observer_order_two_rolls_off_the_gyro_noise_and_keeps_a_constant_torque():
    """docs/control.md, "Noise in the torque demands": the order-2 Q filter (two stages of tau/2,
    an option, not the default) moves its estimate on white rate noise by a fraction of order
    1's (whose gain on the noise is J/tau up to the Nyquist frequency); both estimate a constant
    torque exactly."""
    tv1, d1 = _torque_estimate_on_noise(1)
    tv2, d2 = _torque_estimate_on_noise(2)
    assert d1 == pytest.approx(0.01, rel=1e-3) and d2 == pytest.approx(0.01, rel=1e-3)
    assert tv2 < 0.35 * tv1, (tv2, tv1)


def test_an_observer_order_other_than_one_or_two_is_refused_in_float_as_in_fixed_point():
    """The float used to run order 3 silently as two stages of tau/3 (review); it refuses it now,
    as asmc_fixed_obs.quantize_observers does."""
    with pytest.raises(ValueError, match="att_dist_order"):
        ObserverParams(att_dist_order=3)
    assert ObserverParams(att_dist_order=2).att_dist_order == 2


def test_clearance_window_of_a_heavy_leaning_vehicle_is_the_same_in_fixed_point():
    """The window's sums of ``m_hat a + T b_z`` [N]: in Q24 they saturated at 128 N, a 5-8 kg vehicle
    leaning 0.5 rad got 26.8 / 18.6 mm where the float has 32.3 (review); in Q16 (+-32768 N) the
    fixed point's clearance is the float's."""
    import math
    from dataclasses import replace as dc_replace

    from firmware_py.lib.control import asmc
    from firmware_py.lib.control import asmc_fixed as af

    for mass, lean in ((0.5, 0.3), (5.0, 0.5), (8.0, 0.5)):
        f, q = make_controller("asmc", 2.0), make_controller("asmc_fixed", 2.0)
        thrust = mass * 9.80665 / math.cos(lean)
        st = VehicleState(time_s=0.0, pos_ned_m=(0.0, 0.0, -0.1), vel_ned_m_s=(0.0, 0.0, 0.0),
                          euler_rad=(lean, 0.0, 0.0), euler_rate_rad_s=(0.0, 0.0, 0.0),
                          accel_ned_m_s2=(0.0, 0.0, 0.0))
        by = asmc.body_z_ned(st.euler_rad)[1]
        f.pos_state = f.pos_state._replace(mass_hat_kg=mass)
        f.thrust_est_n, f.liftoff_time_s, f.clearance_m, f._clr = thrust, 0.0, 1.0, (0.0, thrust * by, 1)
        q.pos_state = dc_replace(q.pos_state, mass_hat=int(mass * 2 ** 27))
        q.thrust_est, q._liftoff_us, q.clearance = int(thrust * 2 ** 24), 0, 1 << 16
        q._clr = (0, int(thrust * by * 2 ** 16), 1)
        for k in range(1, 6):
            s = dc_replace(st, time_s=0.01 * k)
            f._clr, f.clearance_m = asmc.clearance_window_step(f, s, 0.01)
            q._clr, q.clearance = af.clearance_window_step_q(q, (0, 0, 0), (int(lean * 65536), 0, 0),
                                                            int(round(s.time_s * 1e6)), 10000)
        assert f._clr[2] == q._clr[2] == 0  # both windows closed
        assert q.clearance / 65536.0 == pytest.approx(f.clearance_m, abs=2e-5), mass


@pytest.mark.parametrize("noise_tau_s", [0.25, 0.0])
def test_liftoff_test_float_and_fixed_decide_alike_through_a_vibrating_spool_up(noise_tau_s):
    """The lift-off test (float ``AsmcController._lifted``, integer ``LiftoffTestQ``) on the same
    inputs: quiet ground noise, then a vibration tone growing 40x through the spool-up with no climb,
    then a real climb at 2 m/s^2. Following the noise (ASMC_LIFT_NTAU 0.25 s) neither declares on the ground
    and both declare within 100 ms of the climb's start, within 2 steps of each other; with the noise held
    from the warm-up (0) the growing vibration is declared a lift-off on the ground -- by both."""
    from dataclasses import replace as dc_replace

    from firmware_py.lib.control import asmc_fixed_obs as ob

    ctl, dt = make_controller("asmc"), 0.01
    ctl.set_params(dc_replace(ctl.p, obs=dc_replace(ctl.p.obs, liftoff_noise_tau_s=noise_tau_s)))
    o = ctl.p.obs
    oq, rq = ob.quantize_observers(o, ctl.p.att), ob.obs_rate_constants(o, dt)
    lift, rng, q = ob.LiftoffTestQ(), random.Random(3), 1 << 24
    ctl.thrust_est_n = 4.0
    t_climb, w, declared = 3.0, 2.0 * math.pi * 7.0, {}  # a rotor tone aliased to 7 Hz
    for k in range(400):
        t = k * dt
        amp = 0.005 * (1.0 if t < 1.0 else min(40.0, 1.0 + 39.0 * (t - 1.0) / 2.0))  # ~ rotor speed^2
        a = amp * math.sin(w * t) + rng.gauss(0.0, 0.002)  # the tone's acceleration and its climb rate
        climb = -amp / w * math.cos(w * t) + rng.gauss(0.0, 0.0002)
        if t >= t_climb:  # the real lift-off: 2 m/s^2 up
            a, climb = a + 2.0, climb + 2.0 * (t - t_climb + dt)
        if "float" not in declared and ctl._lifted(climb, a, dt):
            declared["float"] = t
        if "fixed" not in declared and lift.step(int(climb * q), int(a * q), int(4.0 * q), oq, rq):
            declared["fixed"] = t
    assert set(declared) == {"float", "fixed"}, declared
    assert abs(declared["float"] - declared["fixed"]) <= 2 * dt + 1e-9, declared
    if noise_tau_s > 0.0:
        assert t_climb <= declared["float"] <= t_climb + 0.1, declared
    else:
        assert declared["float"] < t_climb, declared


def test_liftoff_prior_clamped_to_the_inertia_box_and_window_starts_unclamped_float_and_fixed():
    """At the lift-off (m_hat = 0.1 kg, design 0.5 kg) the light inertia prior 0.2 is clamped to the
    projection's box (here inertia_min_ratio 0.3), and the take-off clearance window's first sample
    is the lift-off measurement m_hat a_x = 2.5 N itself, not the disturbance estimate clamped at
    its 2 N limit. The fixed-point controller does the same in its Q formats."""
    from dataclasses import replace as dc_replace

    ax = 25.0
    for name in ("asmc", "asmc_fixed"):
        ctl = make_controller(name)
        p = ctl.p
        ctl.set_params(dc_replace(p, att=dc_replace(p.att, inertia_min_ratio=0.3)))
        lim = ctl.p.pos.xy.dist_limit
        assert lim < 0.1 * ax and 0.1 / ctl.p.design_mass_kg < 0.3
        g = ctl.p.pos.g_m_s2
        if name == "asmc":
            ctl._lo_a, ctl._lo_t = 0.0, 0.1 * g
            ctl._liftoff(VehicleState(1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                      accel_ned_m_s2=(ax, 0.0, 0.0)))
            m, k, d, clr = ctl.pos_state.mass_hat_kg, ctl.att_state.inertia_scale[0], \
                ctl.pos_state.x.d_hat, ctl._clr[0]
        else:
            ctl.lift.t, ctl.lift.a = int(0.1 * g * 2 ** 24), 0
            ctl._liftoff((0, 0, 0), (int(ax * 2 ** 16), 0, 0), 1_000_000)
            m, k = ctl.pos_state.mass_hat / 2 ** 27, ctl.att_state.kx / 2 ** 24
            d, clr = ctl.pos_state.x.d_hat / 2 ** 24, ctl._clr[0] / 2 ** 16
        assert m == pytest.approx(0.1, rel=1e-4), name
        assert k == pytest.approx(0.3, abs=1e-6), name  # unclamped: 0.2
        assert d == pytest.approx(lim, rel=1e-4) and clr == pytest.approx(0.1 * ax, rel=1e-3), name


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_alt_hold_feeds_back_no_horizontal_position_noise_with_the_xy_state(name):
    """ALT_HOLD passes the measured horizontal position as the reference (``xy_free``): the
    horizontal position error must stay zero when the position loop feeds back its own filtered
    state (ASMC_XY_BW), else it is the measurement noise with its sign flipped. On white position
    (1 cm) and velocity (2 cm/s) noise the roll setpoint's total variation with the state is a
    fraction of the measured state's (was 6.01 against 5.66 rad before the reference followed it)."""
    from dataclasses import replace as dc_replace

    def roll_tv(bw: float | None) -> float:
        ctl = make_controller(name)
        if bw is not None:
            ctl.set_params(dc_replace(ctl.p, xy_state_bw_1_s=bw))
        t0, rnd, rolls = _lifted_off(ctl) + 0.6, random.Random(7), []
        for k in range(300):
            p, v = [rnd.gauss(0.0, 0.01) for _ in range(3)], [rnd.gauss(0.0, 0.02) for _ in range(3)]
            pos = (p[0], p[1], -1.0 + p[2])
            ctl.update_position(VehicleState(t0 + 0.01 * k, pos, tuple(v), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                                PositionReference(pos_ned_m=(pos[0], pos[1], -1.0), xy_free=True), 0.01)
            rolls.append(ctl.setpoint.roll_rad)
        r = rolls[50:]
        return sum(abs(b - a) for a, b in zip(r, r[1:]))

    assert roll_tv(None) < 0.3 * roll_tv(0.0)


def test_fixed_point_time_since_lift_off_does_not_wrap_in_a_long_flight():
    """The fixed-point controller's time since lift-off from 32-bit microsecond stamps: exact at
    first, held at 2^30 us (17.9 min) later, never negative -- 40 min into a flight (past 2^31 us,
    where a signed difference turned negative and re-opened the lift-off windows) and after the
    stamps wrap at 71.6 min; a new lift-off starts it again."""
    from firmware_py.lib.control.asmc_fixed import flown_us

    ctl = make_controller("asmc_fixed")
    t0 = 0xFFFFFFFF - 5_000_000  # the stamps wrap 5 s into the flight
    ctl._liftoff_us, ctl._flown_long = t0, False
    seen = []
    for t_s in (0.0, 0.3, 5.0, 6.0, 600.0, 1100.0, 2400.0, 4400.0):
        seen.append(flown_us(ctl, (t0 + int(t_s * 1e6)) & 0xFFFFFFFF))
    assert seen[:5] == [0, 300_000, 5_000_000, 6_000_000, 600_000_000]
    assert seen[5:] == [1 << 30] * 3
    ctl._liftoff_us, ctl._flown_long = 123, False
    assert flown_us(ctl, 123 + 50_000) == 50_000


def _lean_up_after_liftoff(name: str, ax_m_s2: float):
    """A 0.5 kg lift-off whose accelerometer shows ``ax_m_s2`` north; the controller and its
    lift-off time [s]."""
    ctl = make_controller(name, 0.5)
    _lifted_off(ctl, up_step=50, steps=100, ax_m_s2=ax_m_s2)
    assert ctl.airborne and ctl.takeoff_clearance
    t0 = ctl.liftoff_time_s if name == "asmc" else ctl._liftoff_us * 1e-6
    return ctl, t0


def _takeoff_ref(ctl, t_s: float, alt_m: float = 0.0, climb_m_s: float = 0.0) -> tuple[float, float, float]:
    """(altitude, climb rate, climb acceleration) of the take-off reference at ``t_s``, the mission's
    reference at ``alt_m`` climbing at ``climb_m_s`` (default: on the ground), float or fixed point."""
    from firmware_py.lib.control.asmc import takeoff_reference
    from firmware_py.lib.control.asmc_fixed import takeoff_reference_q

    if ctl.name == "asmc":
        ref = PositionReference(pos_ned_m=(0.0, 0.0, -alt_m), vel_ned_m_s=(0.0, 0.0, -climb_m_s))
        r = takeoff_reference(ref, ctl, t_s)
        return -r.pos_ned_m[2], -r.vel_ned_m_s[2], -r.acc_ned_m_s2[2]
    q16 = lambda x: int(round(x * 65536.0))  # noqa: E731
    p, v, a = takeoff_reference_q(ctl, (0, 0, -q16(alt_m)), (0, 0, -q16(climb_m_s)), (0, 0, 0),
                                  int(round(t_s * 1e6)))
    return -p[2] / 65536.0, -v[2] / 65536.0, -a[2] / 65536.0


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_a_mission_reference_above_the_take_off_climb_is_followed_as_it_is(name):
    """A fast climb (GUIDED, a stick) is not held below its own reference while the lean-scaled
    clearance is climbed: above the minimum-jerk climb the mission's reference (its climb rate too)
    is the reference, below it the climb is (review12 M2: it was held back, then jumped)."""
    p = default_asmc_params(0.5)
    h0, c, t_c, g = p.ground_clearance_m, p.clearance_per_lean_m, p.clearance_climb_s, p.pos.g_m_s2
    ctl, t0 = _lean_up_after_liftoff(name, 0.3 * g)
    extra = 0.3 * c
    t = t0 + 0.25 * t_c  # the climb at h0 + 0.1035 extra
    curve = h0 + 0.103515625 * extra
    above = curve + 0.004
    assert _takeoff_ref(ctl, t, above, 0.2) == pytest.approx((above, 0.2, 0.0), abs=3e-5)
    alt, vz, _az = _takeoff_ref(ctl, t, curve - 0.002, 0.2)
    assert alt == pytest.approx(curve, abs=3e-5) and vz == pytest.approx(1.0546875 * extra / t_c, rel=2e-3)


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_the_controllers_fly_the_lean_up_through_its_two_functions(name, monkeypatch):
    """Wiring (review12 M1): after a leaning lift-off the position step takes its reference from the
    take-off reference function and the attitude step its parameters from the lean boost."""
    import firmware_py.lib.control.asmc as asmc_mod
    import firmware_py.lib.control.asmc_fixed as fixed_mod

    mod, ref_fn, att_fn = ((asmc_mod, "takeoff_reference", "lean_boosted_att") if name == "asmc"
                           else (fixed_mod, "takeoff_reference_q", "lean_boosted_att_q"))
    calls = {ref_fn: 0, att_fn: 0}

    def spy(fn_name):
        real = getattr(mod, fn_name)

        def wrapped(*a, **kw):
            calls[fn_name] += 1
            return real(*a, **kw)
        return wrapped

    ctl, t0 = _lean_up_after_liftoff(name, 0.3 * default_asmc_params(0.5).pos.g_m_s2)
    for fn_name in calls:
        monkeypatch.setattr(mod, fn_name, spy(fn_name))
    st = VehicleState(time_s=t0 + 0.01, pos_ned_m=(0.0, 0.0, -0.005), vel_ned_m_s=(0.0, 0.0, -0.1),
                      euler_rad=(0.0, 0.0, 0.0), euler_rate_rad_s=(0.0, 0.0, 0.0),
                      accel_ned_m_s2=(0.0, 0.0, 0.0))
    ctl.update_position(st, PositionReference(pos_ned_m=(0.0, 0.0, 0.0)), 0.01)
    ctl.update_attitude(st, 1.0 / 400.0)
    assert calls == {ref_fn: 1, att_fn: 1}


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_lean_scaled_clearance_is_climbed_along_a_minimum_jerk_with_its_feed_forward(name):
    """The take-off reference: ground + h0 at once, the lean-scaled rest of the clearance along a
    minimum-jerk climb of clearance_climb_s, its climb rate and acceleration fed forward; a lift-off
    that needs no lean keeps the reference held at h0 (no feed-forward)."""
    p = default_asmc_params(0.5)
    h0, c, t_c, g = p.ground_clearance_m, p.clearance_per_lean_m, p.clearance_climb_s, p.pos.g_m_s2
    assert t_c > 0.0
    ctl, t0 = _lean_up_after_liftoff(name, 0.3 * g)
    extra = 0.3 * c
    alt, vz, az = _takeoff_ref(ctl, t0)  # the lift-off step itself: at h0, at rest
    assert (alt, vz, az) == pytest.approx((h0, 0.0, 0.0), abs=2e-5)
    alt, vz, az = _takeoff_ref(ctl, t0 + 0.25 * t_c)  # s = 0.1035, ds = 1.0547, d2s = 5.625
    assert alt == pytest.approx(h0 + 0.103515625 * extra, abs=3e-5)
    assert vz == pytest.approx(1.0546875 * extra / t_c, rel=2e-3)
    assert az == pytest.approx(5.625 * extra / t_c ** 2, rel=2e-3)
    alt, vz, az = _takeoff_ref(ctl, t0 + 0.5 * t_c)  # half-way, fastest, no acceleration
    assert (alt, vz, az) == pytest.approx((h0 + 0.5 * extra, 1.875 * extra / t_c, 0.0), abs=3e-4)
    assert _takeoff_ref(ctl, t0 + 2.0 * t_c) == pytest.approx((h0 + extra, 0.0, 0.0), abs=3e-5)
    still, t1 = _lean_up_after_liftoff(name, 0.0)
    assert _takeoff_ref(still, t1 + 0.5 * t_c) == pytest.approx((h0, 0.0, 0.0), abs=2e-5)


def _rp_reaching_gain(ctl, t_s: float) -> float:
    from firmware_py.lib.control.asmc import lean_boosted_att
    from firmware_py.lib.control.asmc_fixed import lean_boosted_att_q

    if ctl.name == "asmc":
        return lean_boosted_att(ctl, t_s).rp.ks_1_s
    return lean_boosted_att_q(ctl, int(round(t_s * 1e6))).rp.ks / 2.0 ** 24


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_roll_pitch_reaching_gain_grows_with_the_lift_off_lean_inside_its_window(name):
    """ks_rp x (1 + min(1, tan(lean) / lean_boost_tan)) for lean_boost_window_s after lift-off, the
    lean that of the take-off clearance; the tuned ks before and after the window and without a lean."""
    p = default_asmc_params(0.5)
    ks, tan_ref, win, g = p.att.rp.ks_1_s, p.lean_boost_tan, p.lean_boost_window_s, p.pos.g_m_s2
    assert tan_ref > 0.0 and win > 0.0
    hard, t0 = _lean_up_after_liftoff(name, 0.3 * g)  # tan 0.3: doubled
    assert _rp_reaching_gain(hard, t0 + 0.5 * win) == pytest.approx(2.0 * ks, rel=1e-3)
    assert _rp_reaching_gain(hard, t0 + 1.01 * win) == pytest.approx(ks, rel=1e-6)
    half, t1 = _lean_up_after_liftoff(name, 0.5 * tan_ref * g)
    assert _rp_reaching_gain(half, t1 + 0.5 * win) == pytest.approx(1.5 * ks, rel=2e-3)
    still, t2 = _lean_up_after_liftoff(name, 0.0)
    assert _rp_reaching_gain(still, t2 + 0.5 * win) == pytest.approx(ks, rel=1e-6)
