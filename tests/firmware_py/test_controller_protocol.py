"""Every control law honours the one Controller protocol the firmware's glue uses."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from firmware_py.lib.control import CONTROLLERS, DESIGN_MASS_KG, make_controller
from firmware_py.lib.control.asmc import DEFAULT_TUNING
from firmware_py.lib.control.interface import Controller
from firmware_py.topics import ControlSignals, PositionReference, SaturationFlags, VehicleState

GROUND = VehicleState(time_s=0.0, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, 0.0),
                      euler_rad=(0.0, 0.0, 0.0), euler_rate_rad_s=(0.0, 0.0, 0.0))
CLIMBING = replace(GROUND, time_s=0.5, pos_ned_m=(0.0, 0.0, -0.01), vel_ned_m_s=(0.0, 0.0, -0.1),
                   accel_ned_m_s2=(0.0, 0.0, -0.5))
REF = PositionReference(pos_ned_m=(0.0, 0.0, -1.0), yaw_rad=0.2)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_protocol(name):
    c = make_controller(name)
    assert isinstance(c, Controller), f"{name} misses part of the Controller protocol"
    assert c.name == name
    assert c.mass_estimate_kg == pytest.approx(DESIGN_MASS_KG[name])
    assert all(i > 0 for i in c.design_inertia_kg_m2)
    c.reset()
    c.start()
    for k in range(300):  # through a lift-off phase, where the law has one
        c.update_position(CLIMBING if k > 5 else GROUND, REF, 0.01)
        u = c.update_attitude(CLIMBING if k > 5 else GROUND, 0.0025)
        assert isinstance(u, ControlSignals) and all(math.isfinite(x) for x in (u.u1_n, u.u2_nm, u.u3_nm))
        c.notify_saturation(SaturationFlags())
        if c.airborne:
            break
    assert c.airborne, f"{name} never reports lift-off"
    assert c.setpoint.thrust_n > 0.0
    it = c.internals()
    assert len(it["sigma"]) == 6 and len(it["d_hat"]) == 6 and it["mass_hat_kg"] > 0
    # hold_level: level attitude, heading and thrust as asked
    c.hold_level(0.7, 3.0, 1.0)
    sp = c.setpoint
    assert (sp.roll_rad, sp.pitch_rad) == (0.0, 0.0)
    assert sp.yaw_rad == pytest.approx(0.7, abs=1e-4) and sp.thrust_n == pytest.approx(3.0, abs=1e-4)
    c.hold_adaptation = True  # the firmware sets it while touchdown is suspected
    c.update_attitude(CLIMBING, 0.0025)


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_tuning_update_reaches_the_law(name):
    """The one parameter path: a typed AsmcTuning; the fixed-point law re-quantises it."""
    c = make_controller(name)
    before = c.q.pos.xy.k1 if name == "asmc_fixed" else None
    c.apply_tuning(replace(DEFAULT_TUNING, xy_k1_1_s=7.5, tilt_max_rad=0.3))
    assert c.p.pos.xy.k1_1_s == 7.5 and c.p.pos.tilt_max_rad == 0.3
    assert c.p.att.rp.k1_1_s == DEFAULT_TUNING.rp_k1_1_s  # untouched values kept
    if name == "asmc_fixed":
        assert c.q.pos.xy.k1 != before


@pytest.mark.parametrize("name", ["smc", "asmc_thesis"])
def test_thesis_laws_ignore_tuning(name):
    c = make_controller(name)
    p0 = c.p
    c.apply_tuning(replace(DEFAULT_TUNING, xy_k1_1_s=7.5))
    assert c.p is p0


@pytest.mark.parametrize("name", ["asmc", "asmc_fixed"])
def test_the_rate_feed_forward_starts_afresh_after_hold_level(name):
    """hold_level (STABILIZE) forgets the previous setpoint: the first setpoint after it has no
    feed-forward step from the one before the hold (a rate spike of (change) / dt otherwise)."""
    c = make_controller(name)
    c.start()
    for k in range(300):
        c.update_position(CLIMBING if k > 5 else GROUND, REF, 0.01)
        if c.airborne:
            break
    assert c.airborne
    away = PositionReference(pos_ned_m=(0.5, -0.5, -1.0), yaw_rad=0.2)  # a tilted setpoint
    for k in range(3):
        c.update_position(replace(CLIMBING, time_s=0.6 + 0.01 * k), REF, 0.01)
    c.hold_level(0.2, 3.0, 0.7)
    c.update_position(replace(CLIMBING, time_s=0.71), away, 0.01)
    sp = c.setpoint
    assert abs(sp.roll_rad) + abs(sp.pitch_rad) > 0.01  # the setpoint did move
    assert (sp.roll_rate_rad_s, sp.pitch_rate_rad_s) == (0.0, 0.0)
    c.update_position(replace(CLIMBING, time_s=0.72), REF, 0.01)  # and the next step has one again
    assert abs(c.setpoint.roll_rate_rad_s) + abs(c.setpoint.pitch_rate_rad_s) > 0.0


@pytest.mark.parametrize("name", CONTROLLERS)
def test_ground_contact_resets_the_attitude_integrals_and_torque_estimates(name):
    """The land detector's ground-contact stage (vehicle.task_position): level setpoint, then
    ``reset_attitude_integrators``. After a flight with a held attitude error the law's integrals
    and (asmc) torque estimates are not zero; with them reset and the adaptation held (as on the
    ground), a level vehicle at rest gets no roll/pitch torque. Without the reset it does."""
    import copy

    c = make_controller(name)
    c.reset()
    c.start()
    tilted = replace(CLIMBING, euler_rad=(0.05, -0.05, 0.2), euler_rate_rad_s=(0.3, -0.3, 0.0))
    for k in range(600):
        st = tilted if c.airborne else (CLIMBING if k > 5 else GROUND)
        c.update_position(st, REF, 0.01)
        for _ in range(4):
            c.update_attitude(st, 0.0025)
        c.notify_saturation(SaturationFlags())
    assert c.airborne
    level = replace(GROUND, time_s=7.0, euler_rad=(0.0, 0.0, 0.2))

    def torque_on_the_ground(ctl, reset: bool) -> float:
        ctl.hold_adaptation = True
        ctl.hold_level(0.2, 0.05, level.time_s)
        if reset:
            ctl.reset_attitude_integrators()
        u = ctl.update_attitude(level, 0.0025)
        return max(abs(u.u2_nm), abs(u.u3_nm))

    assert torque_on_the_ground(copy.deepcopy(c), reset=False) > 1e-4
    assert torque_on_the_ground(c, reset=True) < 1e-9
    d = c.internals()["d_hat"]
    assert d[3] == d[4] == d[5] == 0.0
