"""The one interface every control law implements (checked by tests/firmware_py/test_controller_protocol.py).

The firmware's control glue (``firmware_py.modules.vehicle``) talks to a controller only through this
protocol: no attribute probing, no writes to a controller's private state.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from firmware_py.topics import (
    AttitudeSetpoint,
    ControlSignals,
    PositionReference,
    SaturationFlags,
    VehicleState,
)


@runtime_checkable
class Controller(Protocol):
    """Outer loop ``update_position`` (POS_RATE_HZ), inner loop ``update_attitude`` (ATT_RATE_HZ).

    - ``reset()``: forget the flight (disarm); ``start()``: armed, begin the lift-off phase
      (a no-op for laws without one, which then report ``airborne`` at once).
    - ``airborne``: lift-off has happened; the navigator's reference clocks start here.
    - ``hold_adaptation``: set by the firmware while touchdown is suspected.
    - ``notify_saturation(flags)``: the mixer's limits of the last step (adaptation freezes).
    - ``apply_tuning(tuning)``: the one typed update of the tunable gains (``AsmcTuning``).
    - ``hold_level(yaw_rad, thrust_n, now_s)``: level attitude, heading held (STABILIZE).
    - ``reset_attitude_integrators()``: ground contact in a final descent (the land detector's
      first stage): the attitude integrals and torque estimates go to zero (ArduCopter resets its
      rate I-terms at land_complete_maybe, PX4 at maybe_landed).
    - ``setpoint``, ``mass_estimate_kg``, ``design_inertia_kg_m2``, ``internals()``: read-outs.
    """

    name: str
    setpoint: AttitudeSetpoint
    hold_adaptation: bool

    def reset(self) -> None: ...

    def start(self) -> None: ...

    @property
    def airborne(self) -> bool: ...

    @property
    def mass_estimate_kg(self) -> float: ...

    @property
    def design_inertia_kg_m2(self) -> tuple[float, float, float]: ...

    def notify_saturation(self, flags: SaturationFlags) -> None: ...

    def apply_tuning(self, tuning: Any) -> None: ...

    def hold_level(self, yaw_rad: float, thrust_n: float, now_s: float) -> None: ...

    def reset_attitude_integrators(self) -> None: ...

    def update_position(self, state: VehicleState, ref: PositionReference, dt_s: float) -> None: ...

    def update_attitude(self, state: VehicleState, dt_s: float) -> ControlSignals: ...

    def internals(self) -> dict: ...
