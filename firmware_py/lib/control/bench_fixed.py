"""Per-step cost of the float vs fixed-point ASMC (outer, inner loop) and mixer, in CPython.

Run: ``python -m firmware_py.lib.control.bench_fixed [--steps N]``. Both controllers (the same
laws: observers on, as ``make_controller``) are put in flight (lift-off forced by a climbing,
accelerating state after the lift-off test's warm-up on the ground), then each loop is timed
over ``N`` calls with a slowly varying state; the mixer is timed on an unsaturated and on a
saturated demand. Prints microseconds per call and the fixed/float ratio. CPython numbers: they
measure interpreter work (the integer version does more, smaller operations), not what an MCU
would take.
"""

from __future__ import annotations

import argparse
import math
import time

from firmware_py.lib.control.asmc import AsmcController, ObserverParams, default_asmc_params
from firmware_py.lib.control.asmc_fixed import AsmcFixedController
from firmware_py.lib.mixer import Mixer
from firmware_py.lib.mixer_fixed import FixedMixer
from firmware_py.topics import PositionReference, VehicleState


def _state(i: int) -> VehicleState:
    s = 1e-3 * math.sin(0.01 * i)
    return VehicleState(time_s=1.0 + 0.0025 * i, pos_ned_m=(0.01 + s, -0.02, -1.0 + s),
                        vel_ned_m_s=(0.05, -0.01 + s, 0.02), euler_rad=(0.01 + s, -0.02, 0.1),
                        euler_rate_rad_s=(0.1, -0.05 + s, 0.02), accel_ned_m_s2=(0.01, 0.0, -0.1),
                        rotor_gyro_rad_s=12.0)


def _airborne(ctl) -> None:
    ctl.start()
    ref = PositionReference(pos_ned_m=(0.0, 0.0, -1.0))
    for k in range(120):  # 0.6 s on the ground (the warm-up), then a climb
        up = k >= 60
        st = VehicleState(time_s=0.01 * k, pos_ned_m=(0.0, 0.0, -0.01),
                          vel_ned_m_s=(0.0, 0.0, -0.1 if up else 0.0), euler_rad=(0.0, 0.0, 0.0),
                          euler_rate_rad_s=(0.0, 0.0, 0.0), accel_ned_m_s2=(0.0, 0.0, -1.0 if up else 0.0))
        ctl.update_position(st, ref, 0.01)
        if ctl.airborne:
            break
    if not ctl.airborne:
        raise RuntimeError("bench: controller did not lift off")


def _time(fn, n: int) -> float:
    t0 = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - t0) / n * 1e6


def run(steps: int = 5000) -> dict[str, tuple[float, float]]:
    """{row: (float_us, fixed_us)} per call."""
    ref = PositionReference(pos_ned_m=(0.0, 0.0, -1.0), vel_ned_m_s=(0.1, 0.0, 0.0),
                            acc_ned_m_s2=(0.01, 0.0, 0.0), yaw_rad=0.1)
    states = [_state(i) for i in range(steps)]
    out: dict[str, tuple[float, float]] = {}
    ctls = (AsmcController(default_asmc_params(0.5, observers=ObserverParams())),
            AsmcFixedController(design_mass_kg=0.5))
    for c in ctls:
        _airborne(c)
    outer = [_time(lambda i, c=c: c.update_position(states[i], ref, 0.01), steps) for c in ctls]
    inner = [_time(lambda i, c=c: c.update_attitude(states[i], 0.0025), steps) for c in ctls]
    out["outer (update_position)"] = (outer[0], outer[1])
    out["inner (update_attitude)"] = (inner[0], inner[1])
    mixers = (Mixer(), FixedMixer())
    mix_ok = [_time(lambda i, m=m: m.mix(4.9, 0.01, -0.02, 0.001), steps) for m in mixers]
    mix_sat = [_time(lambda i, m=m: m.mix(110.0, 3.0, -2.0, 0.2), steps) for m in mixers]
    out["mixer (unsaturated)"] = (mix_ok[0], mix_ok[1])
    out["mixer (saturated)"] = (mix_sat[0], mix_sat[1])
    fm = mixers[1]
    u = (4 << 16, 1 << 20, -(1 << 19), 1 << 14)
    fq = _time(lambda i: fm.mix_q(*u), steps)
    out["mixer integer core (mix_q)"] = (mix_ok[0], fq)
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000, help="calls per measurement")
    a = ap.parse_args(argv)
    rows = run(a.steps)
    print(f"{'per call':30s} {'float us':>10s} {'fixed us':>10s} {'ratio':>7s}")
    for k, (f, q) in rows.items():
        print(f"{k:30s} {f:10.2f} {q:10.2f} {q / f:7.2f}")


if __name__ == "__main__":
    main()
