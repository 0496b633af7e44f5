"""Flight-control laws: pure discrete-time step functions plus thin controller classes.

Every controller class implements :class:`firmware_py.lib.control.interface.Controller` (the
firmware's control glue uses nothing else).
"""

CONTROLLERS = ("asmc", "smc", "asmc_thesis", "asmc_fixed")
#: Each law's design mass [kg] (its CTL_MASS_KG when flown as designed): the project's 0.5 kg,
#: the thesis's 0.1 kg for its SMC and ASMC.
DESIGN_MASS_KG = {"asmc": 0.5, "asmc_fixed": 0.5, "smc": 0.1, "asmc_thesis": 0.1}


def make_controller(name: str, controller_mass_kg: float | None = None):
    """Build a controller by name with its design mass (0.5 kg project, 0.1 kg thesis)."""
    if name == "asmc":
        from firmware_py.lib.control.asmc import AsmcController, ObserverParams, default_asmc_params

        return AsmcController(default_asmc_params(controller_mass_kg or DESIGN_MASS_KG[name],
                                                  observers=ObserverParams()))
    if name == "asmc_fixed":
        from firmware_py.lib.control.asmc_fixed import AsmcFixedController

        return AsmcFixedController(design_mass_kg=controller_mass_kg or DESIGN_MASS_KG[name])
    if name == "smc":
        from firmware_py.lib.control.smc import SmcController

        return SmcController(design_mass_kg=controller_mass_kg or DESIGN_MASS_KG[name])
    if name == "asmc_thesis":
        from firmware_py.lib.control.asmc_thesis import AsmcThesisController

        return AsmcThesisController(design_mass_kg=controller_mass_kg or DESIGN_MASS_KG[name])
    raise ValueError(f"unknown controller {name!r} (one of {', '.join(CONTROLLERS)})")
