"""The rotor-lag thrust compensator (firmware_py/lib/mixer_lag.py) and its use in the flight glue."""

import math

import pytest

from firmware_py.lib.mixer_lag import RotorLagCompensator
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


def test_no_loss_at_equal_steady_speeds_nor_before_the_first_command():
    c = RotorLagCompensator(TAU, B)
    assert c.loss_n() == 0.0
    for _ in range(200):
        c.update((88.0, 88.0, 88.0, 88.0), DT)
    assert c.loss_n() == pytest.approx(0.0, abs=1e-12)


def test_loss_is_what_a_first_order_rotor_misses_while_swinging():
    """Oracle: each rotor a continuous first-order lag (fine Euler steps, command held over the
    step); the thrust it gives against the lagged thrust the mixer asked for (the controllers'
    LP(U1) model). The compensator's estimate matches the true loss within 5 %."""
    c = RotorLagCompensator(TAU, B)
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


def test_bad_constants_fail_with_one_line():
    with pytest.raises(ValueError, match="tau_s and b_n_s2 must be > 0"):
        RotorLagCompensator(0.0, B)


@pytest.mark.parametrize("name, compensated", [("asmc", True), ("asmc_fixed", True), ("smc", False),
                                               ("asmc_thesis", False)])
def test_only_the_project_controllers_are_compensated(name, compensated):
    fc = FlightControl(ParamStore(TABLE, autosave=False), name, 0.5)
    assert (fc._lag is not None) == compensated


class _SwingingLaw:
    """A flying law that asks for a constant thrust and a roll torque that flips every 60 ms."""

    airborne = True

    def __init__(self):
        self.k = 0

    def update_attitude(self, state, dt_s):
        from firmware_py.topics import ControlSignals

        self.k += 1
        return ControlSignals(0.9, 0.3 if (self.k // 24) % 2 else -0.02, 0.0, 0.0)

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
        added.append(b * sum(x * x for x in w) - 0.9)  # the mixer's thrust above the law's U1
        assert added[-1] == pytest.approx(loss, abs=1e-9)
        assert fc.control_signals[0] == 0.9  # the law's U1 is what is reported
    assert max(added) > 0.01 and min(added) >= 0.0


def test_a_mixer_parameter_change_keeps_the_lag_state_and_takes_the_new_coefficient():
    params = ParamStore(TABLE, autosave=False)
    fc = FlightControl(params, "asmc", 0.5)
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
    assert fc._lag.loss_n() == pytest.approx(2.0 * before)
