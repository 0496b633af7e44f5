"""An in-process study flight (``sitl.sim``) brought to the start of its spool-up, for tests that
look at the lift-off: the estimator ready, one second on the ground, armed, the trajectory
started from where the estimate puts the vehicle. Cheap: no flight is flown."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def armed_on_the_ground(mass_kg: float, seed: int, sensors: str = "gps",
                        on_ground: Callable[[Any], None] | None = None) -> tuple[Any, tuple]:
    """(the ``InProcessSitl`` after arming and starting the thesis trajectory (20 s segments), the
    position estimate at arming); ``on_ground(sim)`` runs after the second on the ground, before
    arming."""
    from sitl.sim import SimConfig, _study_sitl, flight_trajectory

    cfg = SimConfig(mass_kg=mass_kg, seed=seed, sensors=sensors, segment_s=20.0)
    traj = flight_trajectory(cfg)
    sim = _study_sitl(cfg, traj)
    sim.step()
    assert sim.run_s(cfg.ready_timeout_s, until=lambda: sim.stack.estimator.ready)
    sim.run_s(1.0)
    if on_ground is not None:
        on_ground(sim)
    v = sim.vehicle
    assert v.arm()[0]
    e, t = sim.stack.state.pos_ned_m, sim.plant.state().pos_ned_m
    v.fly_trajectory(traj, (e[0] - t[0], e[1] - t[1], 0.0))
    return sim, e
