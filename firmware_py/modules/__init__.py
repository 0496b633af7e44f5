"""Modules: the commander (arming, modes, failsafes), navigator and mission executor, the
state estimator, the control glue, and the MAVLink services (router, command handlers, mission
and parameter servers, telemetry)."""
