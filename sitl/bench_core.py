"""Benchmark of the flight-control core (prints figures; no assertions).

    python -m sitl.bench_core

µs per plant RK4 step (rigid and thesis models; the rigid one also in the C kernel of
``sitl/_rk4_rigid.c``, one step and the three of a 400 Hz lockstep step, where it is built), per
controller step (outer, inner), per mixer call, per trajectory evaluation, and the in-process
closed loop's real-time factor; ratios are to the rigid plant's Python step measured in the same
run (the unit they had before the C kernel). The closed loop's factor is given per wall second
and per CPU second of this process (on a loaded machine the two part).
"""

from __future__ import annotations

import time

from firmware_py.lib.control import make_controller
from firmware_py.lib.mixer import Mixer
from firmware_py.lib.trajectory import thesis_trajectory
from firmware_py.topics import PositionReference, VehicleState
from sitl.plant import Plant, VehicleParams
from sitl.sim import SimConfig, run


def _per_call_us(fn, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1e6


def main() -> int:
    p = VehicleParams()
    w = p.hover_omega_rad_s()
    figs: dict[str, float] = {}
    for model in ("rigid", "thesis"):
        pl = Plant(p, model=model, pos_ned_m=(0.0, 0.0, -50.0))
        pl.set_motor_commands([w * 1.001] * 4)
        native = pl._nk is not None
        pl._nk = None  # the Python step: the unit of the ratios below, as before the C kernel
        figs[f"plant step ({model}, RK4)"] = _per_call_us(lambda pl=pl: pl.step(1), 20000)
        if native:
            pl = Plant(p, model=model, pos_ned_m=(0.0, 0.0, -50.0))
            pl.set_motor_commands([w * 1.001] * 4)
            figs[f"plant step ({model}, RK4, C)"] = _per_call_us(lambda pl=pl: pl.step(1), 20000)
            figs[f"plant 400 Hz step ({model}, RK4, C, 3 steps)"] = _per_call_us(
                lambda pl=pl: pl.step(3), 20000)
    st = VehicleState(time_s=0.0, pos_ned_m=(0.01, -0.02, -1.0), vel_ned_m_s=(0.1, 0.0, 0.0),
                      euler_rad=(0.01, -0.01, 0.0), euler_rate_rad_s=(0.0, 0.0, 0.0))
    ref = PositionReference(pos_ned_m=(0.0, 0.0, -1.0))
    for name in ("asmc", "smc", "asmc_fixed"):
        try:
            c = make_controller(name)
        except ImportError:
            continue
        if hasattr(c, "start"):
            c.start()
            for i in range(2000):  # through the lift-off phase: time runs, the vehicle climbs
                c.update_position(VehicleState(time_s=i * 0.01, pos_ned_m=(0, 0, -0.1),
                                               vel_ned_m_s=(0, 0, -0.3), euler_rad=(0, 0, 0),
                                               euler_rate_rad_s=(0, 0, 0), accel_ned_m_s2=(0.0, 0.0, -1.0)),
                                  ref, 0.01)
                if c.airborne:
                    break
            if not c.airborne:  # the inner-step row would time the spool-up's early return
                raise RuntimeError(f"bench_core: {name} did not lift off")
        figs[f"{name} outer step"] = _per_call_us(lambda c=c: c.update_position(st, ref, 0.01), 5000)
        figs[f"{name} inner step"] = _per_call_us(lambda c=c: c.update_attitude(st, 0.0025), 5000)
    mx = Mixer()
    figs["mixer (unsaturated)"] = _per_call_us(lambda: mx.mix(4.9, 0.001, -0.001, 0.0001), 20000)
    figs["mixer (saturated)"] = _per_call_us(lambda: mx.mix(200.0, 5.0, -5.0, 1.0), 20000)
    tr = thesis_trajectory()
    ts = iter([i * 0.01 for i in range(10**6)])
    figs["trajectory sample"] = _per_call_us(lambda: tr.sample(next(ts)), 20000)
    from sitl import _native

    print(f"plant backend of the closed loop: {_native.BACKEND} (sitl/_native.py)")
    base = figs["plant step (rigid, RK4)"]
    for k, v in figs.items():
        print(f"{k:36s} {v:8.2f} us   ({v / base:5.2f}x rigid plant step)")
    t, c = time.perf_counter(), time.process_time()
    r = run(SimConfig(controller="asmc", mass_kg=0.5))
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    sim_s = r.metrics["sim_time_s"]
    # last line (tools read it): the real-time factor, and the same from this process's CPU time
    # (less sensitive to other sessions' load on a shared machine)
    print(f"closed loop, thesis mission in-process: {sim_s:.1f} s simulated in "
          f"{wall:.2f} s wall ({cpu:.2f} s CPU): real-time factor {sim_s / wall:.1f}x "
          f"(per CPU second {sim_s / cpu:.1f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
