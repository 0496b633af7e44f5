"""The controllers on noisy inputs (issue 10): white noise on the controller inputs vs modelled
sensors through the fusion estimator, on the thesis trajectory.

    python -m sitl.sensor_study [--segment S] [--jobs N] [--json FILE] [--profiles P ...]
    python -m sitl.sensor_study --tv        # the 0.1 kg pairs only: the TV floor, exit 1 if missed

Cases: for each of ``white`` (ideal profile + :class:`sitl.sensors.WhiteInputNoise`, the issue's
experiment: position 1 cm, velocity 2 cm/s, attitude 2 mrad, rates 0.01 rad/s, acceleration
0.1 m/s^2), ``mocap`` and ``gps``: asmc at 0.5 and 6 kg, and asmc and smc at 0.1 kg (smc's design
mass, where the study compares their control total variation). Printed per case: when the
controller declared lift-off and when the plant really left the ground, the mass it learnt then,
peak true tracking error per axis and 3-D, control total variation; per profile the smc/asmc TV
ratio. Every number is of the *true* position (the plant's state), not of the estimate.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
import time

from sitl.sim import SimConfig, run

PROFILES = ("white", "mocap", "gps")
CASES = (("asmc", 0.5), ("asmc", 6.0), ("asmc", 0.1), ("smc", 0.1))


def _cfg(prof: str, ctl: str, mass: float, seg: float | None) -> SimConfig:
    if prof == "white":
        return SimConfig(controller=ctl, mass_kg=mass, segment_s=seg, white_input_noise=True)
    return SimConfig(controller=ctl, mass_kg=mass, segment_s=seg, sensors=prof)


def _one(args) -> dict:
    prof, ctl, mass, seg = args
    t0 = time.perf_counter()
    m = run(_cfg(prof, ctl, mass, seg)).metrics
    pk = m["peak_error_m"]
    return {"profile": prof, "controller": ctl, "mass_kg": mass, "peak_error_m": pk,
            "peak_error_3d_m": m["peak_error_3d_m"], "rms_error_m": m["rms_error_m"],
            "declared_liftoff_s": m["ref_start_s"], "true_liftoff_s": m["true_liftoff_s"],
            "mass_hat_at_liftoff_kg": m["mass_hat_at_liftoff_kg"], "mass_hat_end_kg": m["mass_hat_end_kg"],
            "control_tv_per_s": m["control_tv_per_s"], "saturated": m["saturated"],
            "wall_s": time.perf_counter() - t0}


def false_liftoff(r: dict) -> bool:
    """Declared while the plant was still on the ground (or it never left it)."""
    if r["controller"] != "asmc":
        return False
    d, t = r["declared_liftoff_s"], r["true_liftoff_s"]
    return t is None or (d is not None and math.isfinite(d) and d < t - 0.005)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.sensor_study", description=__doc__.split("\n")[0])
    ap.add_argument("--segment", type=float, default=None, help="segment duration s (default: thesis 40 s)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    ap.add_argument("--tv", action="store_true",
                    help="only the 0.1 kg smc/asmc pairs (the TV floor); exit 1 when a ratio is below 1")
    ap.add_argument("--profiles", nargs="+", choices=PROFILES, default=list(PROFILES), metavar="P",
                    help=f"profiles to fly (default: {' '.join(PROFILES)})")
    a = ap.parse_args(argv)
    cases = [(c, m) for c, m in CASES if m == 0.1] if a.tv else CASES
    jobs = [(p, c, m, a.segment) for p in a.profiles for c, m in cases]
    ctx = mp.get_context("fork") if sys.platform != "win32" else mp.get_context()
    with ctx.Pool(a.jobs) as pool:
        rows = pool.map(_one, jobs)
    print("| profile | ctl | mass kg | lift-off declared / true s | m_hat at lift-off kg "
          "| peak x / y / z / 3-D m | TV U1..U4 /s |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        pk = r["peak_error_m"]
        tv = r["control_tv_per_s"]
        mh = r["mass_hat_at_liftoff_kg"]
        tl = r["true_liftoff_s"]
        print(f"| {r['profile']} | {r['controller']} | {r['mass_kg']} | {r['declared_liftoff_s']:.3f} / "
              f"{'never' if tl is None else f'{tl:.3f}'}{' FALSE' if false_liftoff(r) else ''} | "
              f"{'-' if mh is None else f'{mh:.3g}'} | {pk['x']:.3g} / {pk['y']:.3g} / {pk['z']:.3g} / "
              f"{r['peak_error_3d_m']:.3g} | " + " / ".join(f"{tv[k]:.3g}" for k in ("U1", "U2", "U3", "U4"))
              + " |")
    print()
    below = []
    for p, ratios in tv_ratios(rows).items():
        below += [f"{p} {k}" for k, v in ratios.items() if not v >= 1.0]  # NaN: not met
        below += [f"{p} {r['controller']} flight (peak error not finite)" for r in rows
                  if r["profile"] == p and r["mass_kg"] == 0.1 and not math.isfinite(r["peak_error_3d_m"])]
        print(f"{p}: control TV smc/asmc at 0.1 kg: "
              + ", ".join(f"{k} {v:.3g}x" for k, v in ratios.items()))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    if a.tv:
        print("TV floor (asmc no rougher than smc on every channel): "
              + ("met" if not below else "MISSED on " + ", ".join(below)))
        return 1 if below else 0
    return 0


def tv_ratios(rows: list[dict]) -> dict[str, dict[str, float]]:
    """Per profile with both controllers flown at 0.1 kg: smc's control TV over asmc's, per channel
    (>= 1: asmc the smoother)."""
    out = {}
    for p in dict.fromkeys(r["profile"] for r in rows):
        sel = {r["controller"]: r["control_tv_per_s"] for r in rows
               if r["profile"] == p and r["mass_kg"] == 0.1}
        if "asmc" in sel and "smc" in sel:
            out[p] = {k: sel["smc"][k] / sel["asmc"][k] if sel["asmc"][k] > 0 else float("inf")
                      for k in ("U1", "U2", "U3", "U4")}
    return out


if __name__ == "__main__":
    raise SystemExit(main())
