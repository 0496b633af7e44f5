"""The state-estimate stage: sensor sample in, :class:`VehicleState` out.

Pipeline position (``docs/architecture.md``)::

    HAL sensors --SensorSample--> estimator --VehicleState--> navigator / control --> mixer --> HAL motors

Today this stage is a pass-through of the simulator's ideal state (what the PX4 simulator
interface calls the "ground truth" messages: HIL_STATE_QUATERNION + LOCAL_POSITION_NED +
HIL_SENSOR's accelerometer): it only changes representation (quaternion -> ZYX Euler angles,
body rates -> Euler-angle rates, specific force body FRD -> acceleration NED). Every HAL (the UDP
HIL link of SITL, the in-memory HAL of ``sitl.sim``) hands it the same :class:`SensorSample`, so
the controllers see bit-identical inputs in both; a real estimator replaces
:class:`PassThroughEstimator` behind the same interface.

Rotor gyro term: the firmware has no rotor speed sensor, so Omega = w1 - w2 + w3 - w4 (thesis
eq. 3.22) is formed from the last *commanded* rotor speeds, as the motor HAL reports them back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from firmware_py.lib.physics import G_M_S2
from firmware_py.lib.rotation import quat_to_euler_zyx, rotate_body_to_ned
from firmware_py.topics import SensorSample, VehicleState


class PassThroughEstimator:
    """Ideal-state estimator (see the module docstring): sample -> VehicleState."""

    def __init__(self) -> None:
        self.state: VehicleState | None = None

    def update(self, sample: SensorSample, omega_cmd_rad_s: Sequence[float]) -> VehicleState:
        roll, pitch, yaw = quat_to_euler_zyx(sample.quat_wxyz)
        p, q, r = sample.rates_body_rad_s
        sr, cr = math.sin(roll), math.cos(roll)
        cp = math.cos(pitch)
        if abs(cp) < 1e-6:
            cp = 1e-6 if cp >= 0.0 else -1e-6
        tp = math.sin(pitch) / cp
        qs_rc = q * sr + r * cr
        euler_rate = (p + qs_rc * tp, q * cr - r * sr, qs_rc / cp)
        f = sample.specific_force_body_m_s2
        if f is not None:
            ax, ay, az = rotate_body_to_ned(sample.quat_wxyz, f)
            acc = (ax, ay, az + G_M_S2)
        else:
            acc = (0.0, 0.0, 0.0)
        o = omega_cmd_rad_s
        st = VehicleState(
            time_s=sample.time_us * 1e-6, pos_ned_m=sample.pos_ned_m, vel_ned_m_s=sample.vel_ned_m_s,
            euler_rad=(roll, pitch, yaw), euler_rate_rad_s=euler_rate, rates_body_rad_s=(p, q, r),
            accel_ned_m_s2=acc, rotor_gyro_rad_s=o[0] - o[1] + o[2] - o[3],
        )
        self.state = st
        return st
