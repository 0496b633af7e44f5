"""Physical constants shared by the firmware, the plant and the tools (one definition each).

G_M_S2: gravitational acceleration [m/s^2] of the thesis model (Table 5.1 uses g = 9.8); the
plant, the controllers, the estimator and the mixer's hover figures all use this value.
G0_M_S2: standard gravity [m/s^2] (ISO 80000), only where a *unit* is defined by it: the milli-g
of HIL_STATE_QUATERNION's accelerations.
"""

G_M_S2 = 9.8
G0_M_S2 = 9.80665
