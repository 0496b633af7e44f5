"""Flight-control laws: pure discrete-time step functions plus thin controller classes.

Every controller class offers the same interface (used by the in-process study harness and by
the firmware's scheduled tasks):

- ``start()``: armed; begin spool-up (controllers without a lift-off phase may omit it).
- ``airborne`` (property): lift-off has happened; reference clocks start here.
- ``update_position(state: VehicleState, ref: PositionReference, dt_s)``: outer loop (100 Hz).
- ``update_attitude(state: VehicleState, dt_s) -> ControlSignals``: inner loop (400 Hz).
- ``notify_saturation(flags: SaturationFlags)``: mixer feedback (adaptation freezes on it).
- ``setpoint`` (AttitudeSetpoint) and ``internals() -> dict`` for telemetry.
"""

CONTROLLERS = ("asmc", "smc", "asmc_thesis", "asmc_fixed")


def make_controller(name: str, controller_mass_kg: float | None = None):
    """Build a controller by name with its design mass (0.5 kg project, 0.1 kg thesis)."""
    if name == "asmc":
        from firmware_py.control.asmc import AsmcController, default_asmc_params

        return AsmcController(default_asmc_params(controller_mass_kg or 0.5))
    if name == "asmc_fixed":
        from firmware_py.control.asmc_fixed import AsmcFixedController

        return AsmcFixedController(design_mass_kg=controller_mass_kg or 0.5)
    if name == "smc":
        from firmware_py.control.smc import SmcController

        return SmcController(design_mass_kg=controller_mass_kg or 0.1)
    if name == "asmc_thesis":
        from firmware_py.control.asmc_thesis import AsmcThesisController

        return AsmcThesisController(design_mass_kg=controller_mass_kg or 0.1)
    raise ValueError(f"unknown controller {name!r} (one of {', '.join(CONTROLLERS)})")
