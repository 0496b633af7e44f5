"""The take-off clearance holds or climbs, never descends (``position_step(..., climb_only=True)``).

Right after lift-off the reference is held ``ground_clearance_m`` above the ground where the
vehicle left it. With GPS-grade height noise (centimetres against a 5 mm clearance) the estimate
can read the vehicle above that reference; the law then cut the thrust below the weight, a light
vehicle sat back down in the flying phase, its position and attitude laws wound up against the
ground, and the second lift-off tumbled it (docs/control.md, "Take-off clearance: climb only").
"""

from __future__ import annotations

import math

from firmware_py.lib.control import asmc as fl
from firmware_py.lib.control import asmc_fixed as af
from firmware_py.lib.control import fixed as fx
from firmware_py.lib.control.interface import PositionReference, VehicleState


def _flat(z_m: float, ref_z_m: float):
    vs = VehicleState(time_s=1.0, pos_ned_m=(0.0, 0.0, z_m), vel_ned_m_s=(0.0, 0.0, 0.0),
                      euler_rad=(0.0, 0.0, 0.0), euler_rate_rad_s=(0.0, 0.0, 0.0))
    ref = PositionReference(pos_ned_m=(0.0, 0.0, ref_z_m), vel_ned_m_s=(0.0, 0.0, 0.0),
                            acc_ned_m_s2=(0.0, 0.0, 0.0), yaw_rad=0.0)
    return vs, ref


def _float(p, z_m, ref_z_m, climb_only):
    st = fl.PositionState(fl.AxisState(), fl.AxisState(), fl.AxisState(), mass_hat_kg=0.13)
    vs, ref = _flat(z_m, ref_z_m)
    return fl.position_step(st, vs, ref, p.pos, 0.01, adapt=False, climb_only=climb_only)[1].thrust_n


def _fixed(pq, z_m, ref_z_m, climb_only):
    st = af.PositionStateQ(af.AxisStateQ(), af.AxisStateQ(), af.AxisStateQ(),
                           mass_hat=fx.to_q(0.13, fx.Q_MASS))
    q = lambda v: tuple(fx.to_q(x, 16) for x in v)  # noqa: E731
    out = af.position_step_q(st, q((0, 0, z_m)), q((0, 0, 0)), q((0, 0, ref_z_m)), q((0, 0, 0)),
                             q((0, 0, 0)), 0, 0, 0, pq.pos, fx.to_q(0.01, fx.Q_DT), adapt=False,
                             climb_only=climb_only)[1]
    return out.thrust * 2.0 ** -16


def test_above_the_clearance_the_law_holds_the_weight_instead_of_descending():
    p = fl.default_asmc_params(0.5)
    pq = af.quantize_params(p)
    weight_n = 0.13 * p.pos.g_m_s2
    above = (-0.05, -0.005)  # the estimate 5 cm up, the reference 5 mm up (NED)
    assert _float(p, *above, False) < weight_n - 0.05  # the plain law cuts the thrust ...
    assert math.isclose(_float(p, *above, True), weight_n, rel_tol=1e-12)  # ... climb_only holds it
    assert abs(_fixed(pq, *above, True) - weight_n) < 1e-3
    assert _fixed(pq, *above, False) < weight_n - 0.05


def test_below_the_reference_climb_only_changes_nothing():
    p = fl.default_asmc_params(0.5)
    pq = af.quantize_params(p)
    below = (0.0, -0.05)  # must climb: the law already asks for more than the weight
    assert _float(p, *below, True) == _float(p, *below, False) > 0.13 * p.pos.g_m_s2
    assert _fixed(pq, *below, True) == _fixed(pq, *below, False)
