"""The rotor-lag thrust compensator (firmware_py/lib/mixer_lag.py) and its use in the flight glue."""

import math
import random

import pytest

from firmware_py.lib.control import fixed as fx
from firmware_py.lib.mixer_fixed import FixedMixer
from firmware_py.lib.mixer_lag import FixedRotorLagCompensator, RotorLagCompensator
from firmware_py.modules.flight_control import FlightControl
from firmware_py.params import ParamStore
from firmware_py.params.table import TABLE

B = 3.0e-5  # N s^2
TAU = 0.02  # s
DT = 1.0 / 400.0


def _swing(t_s: float) -> tuple[float, float, float, float]:
    """Rotors 1/3 against 2/4 at 8 Hz, +-40 rad/s around 88 (a 0.1 kg vehicle's lift-off swing)."""
    d = 40.0 * math.copysign(1.0, math.sin(2.0 * math.pi * 8.0 * t_s))
    return (88.0 - d, 88.0 + d, 88.0 - d, 88.0 + d)


BOTH = pytest.mark.parametrize("cls", [RotorLagCompensator, FixedRotorLagCompensator],
                               ids=["float", "fixed"])


@BOTH
def test_no_loss_at_equal_steady_speeds_nor_before_the_first_command(cls):
    c = cls(TAU, B)
    assert c.loss_n() == 0.0
    for _ in range(200):
        c.update((88.0, 88.0, 88.0, 88.0), DT)
    assert c.loss_n() == pytest.approx(0.0, abs=1e-12)


@BOTH
def test_loss_is_what_a_first_order_rotor_misses_while_swinging(cls):
    """Oracle: each rotor a continuous first-order lag (fine Euler steps, command held over the
    step); the thrust it gives against the lagged thrust the mixer asked for (the controllers'
    LP(U1) model). The compensator's estimate matches the true loss within 5 %."""
    c = cls(TAU, B)
    w_act = [88.0] * 4
    lp_u1 = 4.0 * B * 88.0 * 88.0
    n_fine = 50
    worst_rel, peak_loss = 0.0, 0.0
    for k in range(400):  # 1 s
        w = _swing(k * DT)
        c.update(w, DT)
        for _ in range(n_fine):
            h = DT / n_fine
            for i in range(4):
                w_act[i] += h / TAU * (w[i] - w_act[i])
            lp_u1 += h / TAU * (B * sum(x * x for x in w) - lp_u1)
        true_loss = lp_u1 - B * sum(x * x for x in w_act)
        if k > 100:  # after the start transient
            peak_loss = max(peak_loss, true_loss)
            worst_rel = max(worst_rel, abs(c.loss_n() - true_loss) / max(true_loss, 0.02))
    assert peak_loss > 0.05  # a sizeable fraction of a 0.1 kg vehicle's weight (0.98 N)
    assert worst_rel < 0.05, worst_rel


@BOTH
def test_bad_constants_fail_with_one_line(cls):
    with pytest.raises(ValueError, match="tau_s and b_n_s2 must be > 0"):
        cls(0.0, B)


def _fixed_vs_float_bound_n(a: float, w_max: float, b: float) -> float:
    """docs/fixed-point.md (L1)-(L3): |fixed - float| of the loss for speeds in [0, w_max] that
    are Q16 values, the smallest lag gain ``a`` of the flight, thrust coefficient ``b``."""
    h16, h6, h30, ef = 2.0 ** -17, 2.0 ** -7, 2.0 ** -31, 2.0 ** -52
    e1 = (h30 * w_max + h16 + 2 * ef * w_max) / a  # (L1) LP w, Q16
    e2 = (h30 * w_max ** 2 + (1 + a) * h6 + 3 * ef * w_max ** 2) / a  # (L1) LP w^2, Q6
    dv = e2 + e1 * (2 * w_max + e1) + h6  # (L2) one rotor's LP w^2 - (LP w)^2
    return b * 4 * dv + b * 2.0 ** -30 * w_max ** 2 + h16 + 4 * ef * b * w_max ** 2  # (L3)


@pytest.mark.parametrize("tau_s, b, w_max", [(0.02, 3.0e-5, 200.0), (0.05, 1.2e-4, 1000.0),
                                              (0.01, 8.0e-6, 3000.0)])
def test_fixed_agrees_with_float_within_the_derived_bound_over_random_swings(tau_s, b, w_max):
    """Same Q16-representable speeds to both (random steps held 1-20 periods, the period switching
    between 400, 500 and 1000 Hz): the integer loss stays within the Q-format bound of the float."""
    rng = random.Random(int(w_max))
    cf, cq = RotorLagCompensator(tau_s, b), FixedRotorLagCompensator(tau_s, b)
    dts = (1 / 400, 1 / 500, 1 / 1000)
    a_min = min(1.0 - math.exp(-dt / tau_s) for dt in dts) - 2.0 ** -30
    bound = _fixed_vs_float_bound_n(a_min, w_max, b)
    w, dt, worst, peak = (0.0,) * 4, dts[0], 0.0, 0.0
    for k in range(3000):
        if k % 700 == 0:
            dt = dts[(k // 700) % 3]
        if rng.random() < 0.15:  # a new demand on some rotors
            w = tuple(fx.from_q(fx.to_q(rng.uniform(0.0, w_max), 16), 16) if rng.random() < 0.6 else x
                      for x in w)
        cf.update(w, dt)
        cq.update(w, dt)
        lf, lq = cf.loss_n(), cq.loss_n()
        worst, peak = max(worst, abs(lq - lf)), max(peak, lf)
        assert abs(lq - lf) <= bound, (k, lq, lf, bound)
    assert peak > 2000 * bound  # the swings are large against the bound: the bound is not vacuous
    assert worst > 0.0


def test_fixed_loss_is_the_q16_integer_and_zero_at_equal_speeds():
    c = FixedRotorLagCompensator(TAU, B)
    for _ in range(300):
        c.update((88.0, 88.0, 88.0, 88.0), DT)
    assert c.loss_q() == 0 and type(c.loss_q()) is int
    c.update((120.0, 60.0, 120.0, 60.0), DT)
    q = c.loss_q()
    assert q > 0 and c.loss_n() == q / 65536.0


@pytest.mark.parametrize("name, compensator", [("asmc", RotorLagCompensator),
                                               ("asmc_fixed", FixedRotorLagCompensator), ("smc", None),
                                               ("asmc_thesis", None)])
def test_only_the_project_controllers_are_compensated_the_fixed_point_one_in_integers(name, compensator):
    fc = FlightControl(ParamStore(TABLE, autosave=False), name, 0.5)
    assert type(fc._lag) is type(None) if compensator is None else type(fc._lag) is compensator


class _SwingingLaw:
    """A flying law that asks for a constant thrust and a roll torque that flips every 60 ms
    (values in the integer law's output formats, Q16 N and Q24 N m, as asmc_fixed hands them)."""

    airborne = True
    U1 = fx.from_q(fx.to_q(0.9, 16), 16)
    U2 = (fx.from_q(fx.to_q(0.3, 24), 24), fx.from_q(fx.to_q(-0.02, 24), 24))

    def __init__(self):
        self.k = 0

    def update_attitude(self, state, dt_s):
        from firmware_py.topics import ControlSignals

        self.k += 1
        return ControlSignals(self.U1, self.U2[0] if (self.k // 24) % 2 else self.U2[1], 0.0, 0.0)

    def notify_saturation(self, flags):
        pass


def test_the_glue_adds_the_loss_to_the_mixers_thrust_while_flying():
    fc = FlightControl(ParamStore(TABLE, autosave=False), "asmc", 0.5)
    fc.controller, fc.started = _SwingingLaw(), True
    b = fc.params.get("MOT_THST_COEF")
    added = []
    for _ in range(200):
        loss = fc._lag.loss_n()
        w = fc.attitude(None, DT, armed=True)
        added.append(b * sum(x * x for x in w) - _SwingingLaw.U1)  # the mixer's thrust above the law's U1
        assert added[-1] == pytest.approx(loss, abs=1e-9)
        assert fc.control_signals[0] == _SwingingLaw.U1  # the law's U1 is what is reported
    assert max(added) > 0.01 and min(added) >= 0.0


def test_the_fixed_point_glue_hands_the_integer_mixer_u1_q_plus_the_q16_loss_bit_for_bit():
    fc = FlightControl(ParamStore(TABLE, autosave=False), "asmc_fixed", 0.5)
    fc.controller, fc.started = _SwingingLaw(), True
    assert isinstance(fc.mixer, FixedMixer)
    ref = FixedMixer(fc.mixer.config)
    ref_lag = FixedRotorLagCompensator(fc._lag.tau_s, fc._lag.b_n_s2)
    ref_lag.set_period(DT)
    losses = []
    for _ in range(200):
        loss_q = ref_lag.loss_q()
        assert fc._lag.loss_q() == loss_q
        law = fc.controller
        u2 = law.U2[0] if ((law.k + 1) // 24) % 2 else law.U2[1]
        o = ref.mix_q(fx.to_q(law.U1, 16) + loss_q, fx.to_q(u2, 24), 0, 0)  # all-integer reference
        w = fc.attitude(None, DT, armed=True)
        assert w == tuple(fx.from_q(v, 16) for v in o.omega)
        ref_lag.update_q(o.omega)
        losses.append(loss_q)
    assert max(losses) > fx.to_q(0.01, 16)


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_a_mixer_parameter_change_keeps_the_lag_state_and_takes_the_new_coefficient(name):
    params = ParamStore(TABLE, autosave=False)
    fc = FlightControl(params, name, 0.5)
    lag = fc._lag
    for k in range(40):  # a swing: rotors against each other
        w = 120.0 if k % 2 else 60.0
        lag.update((w, 180.0 - w, w, 180.0 - w), 0.0025)
    before = lag.loss_n()
    assert before > 0.0
    b = params.get("MOT_THST_COEF")
    params.set("MOT_ARM_M", params.get("MOT_ARM_M") * 1.1)  # not the thrust coefficient
    fc.on_param("MOT_ARM_M")  # as the vehicle routes a changed parameter
    assert fc._lag is lag and fc._lag.loss_n() == before
    params.set("MOT_THST_COEF", b * 2.0)
    fc.on_param("MOT_THST_COEF")
    assert fc._lag.loss_n() == pytest.approx(2.0 * before, abs=2.0 ** -16)


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_asmc_lift_ntau_reaches_the_lift_off_test_float_and_fixed(name):
    """ASMC_LIFT_NTAU is the lift-off test's noise-following time constant (liftoff_noise_tau_s):
    set in flight through the parameter store it is the controller's (and, in fixed point, its
    per-period filter shift); 0 holds the noise from the warm-up (no shift)."""
    from firmware_py.lib.control.asmc_fixed import rate_constants

    store = ParamStore(TABLE, autosave=False)
    fc = FlightControl(store, name, 0.5)
    assert fc.controller.p.obs.liftoff_noise_tau_s == 0.25
    shifts = []
    for v in (1.0, 0.0):
        assert store.set("ASMC_LIFT_NTAU", v)[0]
        fc.on_param("ASMC_LIFT_NTAU")
        assert fc.controller.p.obs.liftoff_noise_tau_s == v
        shifts.append(rate_constants(fc.controller.p, 0.01).obs.b_lo_noise)
    assert shifts[0] > 0 and shifts[1] == 0
