"""Pure libraries: control laws, mixer, minimum-jerk trajectories, fixed point, rotations,
geodesy, scheduler, airframe and physical constants. Nothing here imports a module
(``firmware_py.modules``), a HAL or the parameter table."""
