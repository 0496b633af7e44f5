"""The airframe: rotor geometry and the thesis vehicle's constants, declared once.

Used by the mixer (``firmware_py.lib.mixer``: its default configuration and named geometries), by the
parameter table (the ``MOT_*`` defaults) and by the plant (``sitl.plant.VehicleParams``), so the
vehicle the firmware is configured for and the vehicle the simulator flies cannot drift apart.

Rotor geometry: per rotor i = 1..4 a ``(roll_factor, pitch_factor, yaw_factor)`` triple that
multiplies ``(b l, b l, d)``: roll torque ``U2 = b l sum(roll_i w_i^2)``, pitch ``U3 = b l
sum(pitch_i w_i^2)``, yaw ``U4 = d sum(yaw_i w_i^2)`` (body FRD). The sign of the yaw factor is
the spin direction (negative: the rotor spins about body +z), hence the gyroscopic rotor sum
``Omega = w1 - w2 + w3 - w4`` (thesis eq. 3.22) for every named geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

RotorFactors = tuple[float, float, float]
Geometry = tuple[RotorFactors, RotorFactors, RotorFactors, RotorFactors]

_S = 1.0 / math.sqrt(2.0)

#: Named geometries. "thesis" is eq. 3.44 exactly (a diagonal-coupled layout with full arm l);
#: "plus": rotor 1 front, 2 right, 3 back, 4 left; "x": arms at 45 degrees (moment arm l / sqrt 2).
GEOMETRIES: dict[str, Geometry] = {
    "thesis": ((1.0, 1.0, -1.0), (-1.0, 1.0, 1.0), (-1.0, -1.0, -1.0), (1.0, -1.0, 1.0)),
    "plus": ((0.0, 1.0, -1.0), (-1.0, 0.0, 1.0), (0.0, -1.0, -1.0), (1.0, 0.0, 1.0)),
    "x": ((_S, _S, -1.0), (-_S, _S, 1.0), (-_S, -_S, -1.0), (_S, -_S, 1.0)),
}
#: MOT_GEOMETRY parameter value -> geometry name.
GEOMETRY_NAMES: tuple[str, ...] = ("thesis", "plus", "x")


@dataclass(frozen=True)
class Airframe:
    """A quadrotor's constants (SI units). Defaults: thesis Table 5.1, plus the choices the
    thesis leaves open (rotor lag and speed limits are ours)."""

    mass_kg: float = 0.5
    ixx_kg_m2: float = 3.8278e-3
    iyy_kg_m2: float = 3.8278e-3
    izz_kg_m2: float = 7.6566e-3
    rotor_inertia_kg_m2: float = 2.8385e-5
    b_n_s2: float = 2.9842e-5  # thrust coefficient: thrust per rotor b w^2 [N]
    d_n_m_s2: float = 3.2320e-7  # drag-torque coefficient: torque per rotor d w^2 [N m]
    arm_m: float = 0.5
    motor_tau_s: float = 0.02  # first-order rotor lag (not in the thesis; chosen)
    omega_min_rad_s: float = 0.0
    omega_max_rad_s: float = 1000.0  # thrust/weight ~2 at 6 kg (not in the thesis; chosen)
    geometry: str = "thesis"


THESIS_AIRFRAME = Airframe()
