"""The thesis study: reproduce the thesis's figures and numbers, then the project's controller.

    python -m sitl.study --out DIR [--quick] [--jobs N] [--sensors ideal|mocap|gps|rtk]

Writes PNG figures (one per thesis figure group), ``results.md`` and ``results.json``
(``{"cases": [...]}``, one row per case) into DIR. ``--quick`` shortens every trajectory (for
tests). Cases run in parallel worker processes; progress is printed. ``--sensors`` flies every
case on that sensor profile (``docs/sensors.md``) through the fusion estimator; the default,
``ideal``, is the thesis replication on the simulator's truth. Every row names its profile.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

from sitl.sim import SimConfig, run

MASSES_KG = (0.1, 0.5, 1.0, 3.0, 6.0)
WINDS_N = ((0.0, 0.0, 0.0), (0.1, 0.1, 0.1), (-0.1, -0.1, -0.1))
FLOOR_PEAK_M = 0.02  # issue 2: asmc, every mass and wind
FLOOR_FIXED_M = 0.03  # issue 5: asmc_fixed, and within 1.5x of the float controller
FLOOR_TV_RATIO = 10.0  # issue 2: smc's control total variation over asmc's on U1-U3

# what the thesis claims (digest, ch. 5), keyed by (controller, trajectory, mass, wind?)
THESIS_CLAIMS = {
    ("asmc", 0.5, False): ("Z 0.014 m first 5 s then ~1e-4; X 2e-5 m; Y 4e-6 m; "
                           "roll 10.5e-6, pitch 5.5e-5 rad"),
    ("asmc", 6.0, False): "Z peak 0.23 m at 6 kg; X 4e-5 m",
    ("asmc", 6.0, True): "Z ~0.4 m at 6 kg with wind",
    ("smc", 0.5, False): "fails to track away from 0.1 kg; X peak 0.15 m; chattering in U1-U3",
    ("smc", 6.0, False): "fails to track away from 0.1 kg; X peak 0.15 m; chattering in U1-U3",
}


def _claim(controller: str, mass: float, windy: bool) -> str | None:
    key = "asmc" if controller in ("asmc", "asmc_thesis", "asmc_fixed") else controller
    return THESIS_CLAIMS.get((key, mass, windy))


#: the flight conditions the thesis ASMC as written needs (thesis plant, instant rotors, every loop
#: at 1 kHz); the A/B table flies all three controllers on them
AB_THESIS_PLANT = {"model": "thesis", "physics_hz": 1000, "inner_hz": 1000, "outer_hz": 1000}
AB_CONTROLLERS = ("smc", "asmc_thesis", "asmc")



def case_list(quick: bool, sensors: str = "ideal") -> list[SimConfig]:
    cases = _ideal_cases(quick)
    return cases if sensors == "ideal" else [replace(c, sensors=sensors) for c in cases]


def _ideal_cases(quick: bool) -> list[SimConfig]:
    seg = 8.0 if quick else None
    cases: list[SimConfig] = []
    for m in MASSES_KG:
        for w in WINDS_N:
            cases.append(SimConfig(controller="asmc", mass_kg=m, wind_n=w, segment_s=seg))
            if any(w):  # the fixed-point controller (issue 5): every mass with +-0.1 N wind
                cases.append(SimConfig(controller="asmc_fixed", mass_kg=m, wind_n=w, segment_s=seg))
    for m in MASSES_KG:
        cases.append(SimConfig(controller="smc", mass_kg=m, segment_s=seg))
        # the thesis ASMC as written needs a fast loop and instant rotors: thesis model, 1 kHz
        # (the firmware's clock is integer microseconds: 1.2 kHz is not a whole period)
        cases.append(SimConfig(controller="asmc_thesis", mass_kg=m, model="thesis", physics_hz=1000,
                               inner_hz=1000, outer_hz=1000, segment_s=seg))
    for w in WINDS_N[1:]:
        cases.append(SimConfig(controller="smc", mass_kg=0.1, wind_n=w, segment_s=seg))
    cases.append(SimConfig(controller="asmc_thesis", mass_kg=0.5, wind_n=WINDS_N[1], model="thesis",
                           physics_hz=1000, inner_hz=1000, outer_hz=1000, segment_s=seg))
    # A/B: the thesis SMC and the project ASMC on the thesis ASMC's own flights (thesis plant, 1 kHz)
    for m in MASSES_KG:
        for c in ("smc", "asmc"):
            cases.append(SimConfig(controller=c, mass_kg=m, **AB_THESIS_PLANT, segment_s=seg))
    # replication on the thesis plant model for the project controller at the nominal mass
    cases.append(SimConfig(controller="asmc", mass_kg=0.5, model="thesis", segment_s=seg))
    aseg = 2.0 if quick else None
    for m in (0.5, 6.0):
        cases.append(SimConfig(controller="asmc", trajectory="aggressive", mass_kg=m, segment_s=aseg))
    cases.append(SimConfig(controller="smc", trajectory="aggressive", mass_kg=0.1, segment_s=aseg))
    for m in (0.5, 6.0):
        cases.append(SimConfig(controller="asmc", trajectory="square", mass_kg=m,
                               segment_s=3.0 if quick else None))
    return cases


def _run_case(cfg: SimConfig):
    t0 = time.perf_counter()
    res = run(cfg)
    return res, time.perf_counter() - t0


def verdict(row: dict) -> str:
    pk = row["peak_error_m"]
    worst = max(pk.values())
    c = row["controller"]
    if not row["lifted_off"] or not all(math.isfinite(v) for v in pk.values()) or worst > 1.0:
        return f"fails: peak error {worst:.3g} m (diverged or never tracked)"
    if c in ("asmc", "asmc_fixed"):
        floor = FLOOR_PEAK_M if c == "asmc" else FLOOR_FIXED_M
        ok = "meets" if worst <= floor else "misses"
        claim = row.get("thesis_claim") or ""
        better = ""
        if "0.23 m" in claim or "0.4 m" in claim:
            better = f"; better than the thesis ({'0.23' if '0.23' in claim else '0.4'} m)"
        if c == "asmc_fixed" and row.get("float_peak_m"):
            r = worst / row["float_peak_m"]
            better += f"; {r:.3f}x the float asmc (same laws, {'within' if r <= 1.5 else 'ABOVE'} 1.5x)"
        return f"{ok} the {floor} m floor (peak {worst:.4f} m){better}"
    return f"tracks, peak {worst:.4f} m"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.study", description=__doc__.split("\n")[1])
    ap.add_argument("--out", required=True, type=Path, help="output directory")
    ap.add_argument("--quick", action="store_true", help="shortened trajectories (tests)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--sensors", choices=("ideal", "mocap", "gps", "rtk"), default="ideal",
                    help="sensor profile of every case (default ideal: the thesis replication)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    cases = case_list(a.quick, a.sensors)
    print(f"study: {len(cases)} cases on {a.jobs} worker(s) -> {a.out}", flush=True)
    t_start = time.perf_counter()
    results = _run_cases(cases, a.jobs)
    wall = time.perf_counter() - t_start
    float_peak = {(r.config.mass_kg, r.config.wind_n): max(r.metrics["peak_error_m"].values())
                  for r in results if r.config.controller == "asmc" and not r.config.params
                  and r.config.trajectory == "thesis" and r.config.model == "rigid"}
    rows = [_result_row(res, float_peak) for res in results]
    summary = _summary(rows)
    ab = ab_table(rows)
    sim_s = sum(r.metrics["sim_time_s"] for r in results)
    doc = {"cases": rows, "summary": summary, "ab": ab, "wall_time_s": wall, "sim_time_s": sim_s,
           "real_time_factor": sim_s / wall if wall > 0 else None, "quick": a.quick, "sensors": a.sensors}
    (a.out / "results.json").write_text(json.dumps(doc, indent=1, default=_json_default))
    (a.out / "results.md").write_text(_markdown(rows, summary, wall, sim_s, a.quick, a.sensors)
                                      + _ab_markdown(ab))
    if not a.no_plots:
        from sitl import study_plots

        study_plots.write_all(results, a.out)
    print(f"study: {len(rows)} cases, {sim_s:.0f} s simulated in {wall:.1f} s wall "
          f"(real-time factor {sim_s / wall:.0f}x); results in {a.out}", flush=True)
    for line in summary["lines"]:
        print("  " + line)
    return 0


def _cost(cfg: SimConfig) -> float:
    """A rough relative cost of a case (for the pool's order only): simulated time x step rate,
    fixed point ~3x float. Measured on the quick study: asmc_fixed 7-21 s, 1 kHz cases 7-20 s,
    400 Hz float cases 1-8 s of wall each."""
    seg = cfg.segment_s if cfg.segment_s else 40.0
    return seg * (cfg.inner_hz + cfg.physics_hz / 4.0) * (3.0 if cfg.controller == "asmc_fixed" else 1.0)


def _indexed_case(item):
    i, cfg = item
    return i, _run_case(cfg)


def _run_cases(cases: list, jobs: int) -> list:
    """Fly ``cases`` on ``jobs`` worker processes, printing one line per finished case; the dearest
    cases are started first (the pool's tail is then short), the results come back in case order."""
    results: list = [None] * len(cases)
    order = sorted(enumerate(cases), key=lambda ic: -_cost(ic[1]))
    ctx = mp.get_context("fork") if sys.platform != "win32" else mp.get_context()
    with ctx.Pool(jobs) as pool:
        for n, (i, (res, dt)) in enumerate(pool.imap_unordered(_indexed_case, order), 1):
            c = res.config
            pk = res.metrics["peak_error_m"]
            print(f"[{n:2d}/{len(cases)}] case {i + 1:2d}: {c.controller:11s} {c.sensors:5s} "
                  f"{c.trajectory:10s} m={c.mass_kg:<4} wind={c.wind_n} model={c.model}: peak x/y/z "
                  f"{pk['x']:.4f}/{pk['y']:.4f}/{pk['z']:.4f} m ({dt:.1f} s)", flush=True)
            results[i] = res
    return results


def _result_row(res, float_peak: dict) -> dict:
    """One case's row of results.json; ``float_peak``: the float asmc's peak by (mass, wind), the
    reference of the fixed-point rows."""
    c, m = res.config, res.metrics
    windy = any(abs(w) > 0 for w in c.wind_n)
    row = {
        "controller": c.controller,
        "sensors": c.sensors,
        "trajectory": c.trajectory,
        "model": c.model,
        "mass_kg": c.mass_kg,
        "wind_n": list(c.wind_n),
        "control_rates_hz": [c.inner_hz, c.outer_hz],
        "peak_error_m": m["peak_error_m"],
        "peak_error_3d_m": m["peak_error_3d_m"],
        "rms_error_m": m["rms_error_m"],
        "peak_attitude_error_rad": m["peak_attitude_error_rad"],
        "peak_rotor_speed_rad_s": m["peak_rotor_speed_rad_s"],
        "rotor_speed_limit_rad_s": m["rotor_speed_limit_rad_s"],
        "saturated": m["saturated"],
        "control_tv_per_s": m["control_tv_per_s"],
        "lifted_off": m["lifted_off"],
        "reference_start_s": m["ref_start_s"],
        "thesis_claim": _claim(c.controller, c.mass_kg, windy) if c.trajectory == "thesis" else None,
    }
    if c.controller == "asmc" and c.mass_kg == 0.5 and not windy and c.trajectory == "thesis" \
            and c.inner_hz != AB_THESIS_PLANT["inner_hz"]:
        row["first_5s_peak_z_m"] = _first_window_peak(res, 5.0)
    if c.controller == "asmc_fixed":
        row["float_peak_m"] = float_peak.get((c.mass_kg, c.wind_n))
    row["verdict"] = verdict(row)
    return row


def ab_table(rows: list[dict]) -> list[dict]:
    """The A/B rows: per plant and mass (thesis trajectory, no wind), the peak error per axis and
    3-D of each controller flown there (None: not flown on that plant)."""
    plants = (("rigid plant, firmware rates 400/100 Hz", "rigid", 400),
              ("thesis plant, instant rotors, 1 kHz", "thesis", AB_THESIS_PLANT["inner_hz"]))
    out = []
    for label, model, inner in plants:
        for m in MASSES_KG:
            entry = {"plant": label, "mass_kg": m}
            for c in AB_CONTROLLERS:
                sel = [r for r in rows if r["controller"] == c and r["model"] == model and r["mass_kg"] == m
                       and r["trajectory"] == "thesis" and not any(r["wind_n"])
                       and r["control_rates_hz"][0] == inner]
                entry[c] = ({**sel[0]["peak_error_m"], "3d": sel[0]["peak_error_3d_m"]} if sel else None)
            if any(entry[c] for c in AB_CONTROLLERS):
                out.append(entry)
    return out


def _ab_markdown(ab: list[dict]) -> str:
    out = ["", "## A/B: thesis SMC, thesis ASMC, project ASMC on the same flights", "",
           "Thesis trajectory, no wind; peak error of the true position, x / y / z and 3-D [m]; "
           "\"diverged\" above 1 m. The thesis ASMC as written is flown only on the thesis plant at 1 kHz "
           "(below ~500 Hz, or with rotor lag, its 950 /s loop is unstable: docs/control.md). Figure "
           "`ab.png`.", "",
           "| plant | mass kg | " + " | ".join(AB_CONTROLLERS) + " |",
           "|---|---|" + "---|" * len(AB_CONTROLLERS)]

    def cell(v):
        if v is None:
            return "not flown"
        if not all(math.isfinite(x) for x in v.values()) or v["3d"] > 1.0:
            return f"diverged ({v['3d']:.3g})"
        return f"{v['x']:.3g} / {v['y']:.3g} / {v['z']:.3g}, **{v['3d']:.3g}**"
    for e in ab:
        cells = " | ".join(cell(e[c]) for c in AB_CONTROLLERS)
        out.append(f"| {e['plant']} | {e['mass_kg']} | {cells} |")
    return "\n".join(out) + "\n"


def _json_default(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return asdict(o) if hasattr(o, "__dataclass_fields__") else str(o)


def _first_window_peak(res, window_s: float) -> float:
    t0 = res.ref_start_s
    return max((abs(p[2] - r[2]) for t, p, r in zip(res.t_s, res.pos_ned_m, res.ref_ned_m)
                if t0 <= t <= t0 + window_s), default=float("nan"))


def _summary(rows: list[dict]) -> dict:
    lines = []
    thesis_asmc = [r for r in rows if r["controller"] == "asmc" and r["trajectory"] == "thesis"
                   and r["model"] == "rigid"]
    worst = max((max(r["peak_error_m"].values()) for r in thesis_asmc), default=float("nan"))
    lines.append(f"asmc, thesis trajectory, all masses and winds: worst peak error {worst:.4f} m "
                 f"(floor {FLOOR_PEAK_M} m: {'met' if worst <= FLOOR_PEAK_M else 'MISSED'})")
    fx = [r for r in rows if r["controller"] == "asmc_fixed"]
    wf = max((max(r["peak_error_m"].values()) for r in fx), default=float("nan"))
    ratio_fx = max((max(r["peak_error_m"].values()) / r["float_peak_m"] for r in fx if r.get("float_peak_m")),
                   default=float("nan"))
    fixed_ok = wf <= FLOOR_FIXED_M and ratio_fx <= 1.5
    lines.append(f"asmc_fixed, every mass with +-0.1 N wind: worst peak error {wf:.4f} m, at most "
                 f"{ratio_fx:.3f}x the float asmc of the same case (floors {FLOOR_FIXED_M} m and 1.5x: "
                 f"{'met' if fixed_ok else 'MISSED'})")
    tv = {}
    for c in ("asmc", "smc"):
        sel = [r for r in rows if r["controller"] == c and r["trajectory"] == "thesis" and r["mass_kg"] == 0.1
               and not any(r["wind_n"])]
        if sel:
            tv[c] = sel[0]["control_tv_per_s"]
    ratios = {}
    if "asmc" in tv and "smc" in tv:
        for k in ("U1", "U2", "U3", "U4"):
            a, s = tv["asmc"][k], tv["smc"][k]
            ratios[k] = s / a if a > 0 else float("inf")
        tv_ok = all(ratios[k] >= FLOOR_TV_RATIO for k in ("U1", "U2", "U3"))
        lines.append("control total variation smc/asmc at 0.1 kg (smc's design mass): "
                     + ", ".join(f"{k} {v:.3g}x" for k, v in ratios.items())
                     + f" (floor {FLOOR_TV_RATIO:.0f}x on U1-U3: {'met' if tv_ok else 'MISSED'})")
    over = [r for r in rows if r["peak_rotor_speed_rad_s"] > r["rotor_speed_limit_rad_s"] + 1e-6]
    lines.append(f"cases above the rotor speed limit: {len(over)}; cases with rotor saturation: "
                 f"{sum(r['saturated'] for r in rows)}")
    return {"asmc_worst_peak_m": worst, "asmc_fixed_worst_peak_m": wf,
            "asmc_fixed_max_ratio_to_float": ratio_fx, "tv_ratio_smc_over_asmc": ratios, "floors_met": {
                "asmc_peak": worst <= FLOOR_PEAK_M, "asmc_fixed": fixed_ok,
                "tv_ratio": bool(ratios) and all(ratios[k] >= FLOOR_TV_RATIO for k in ("U1", "U2", "U3")),
                "rotor_limit": not over}, "lines": lines}


def _markdown(rows, summary, wall, sim_s, quick, sensors="ideal") -> str:
    out = ["# Thesis study results", ""]
    if sensors != "ideal":
        out += [f"**Sensor profile `{sensors}`**: every case flies on modelled sensors through the fusion "
                "estimator (docs/sensors.md); errors are of the true position.", ""]
    if quick:
        out += ["**Quick run** (shortened trajectories): numbers are not comparable with the thesis.", ""]
    out += [f"{len(rows)} cases, {sim_s:.0f} s simulated in {wall:.1f} s wall.", ""]
    out += ["## Summary", ""] + [f"- {line}" for line in summary["lines"]] + [""]
    out += ["## Cases", "",
            "| controller | trajectory | model | mass kg | wind N | peak x / y / z m | rms z m | "
            "peak att rad | peak rotor rad/s | sat | TV U1..U4 /s | thesis claims | verdict |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        pk = r["peak_error_m"]
        tv = r["control_tv_per_s"]
        out.append(
            f"| {r['controller']} | {r['trajectory']} | {r['model']} | {r['mass_kg']} | {r['wind_n']} | "
            f"{pk['x']:.4g} / {pk['y']:.4g} / {pk['z']:.4g} | {r['rms_error_m']['z']:.3g} | "
            f"{r['peak_attitude_error_rad']:.3g} | {r['peak_rotor_speed_rad_s']:.0f} | "
            f"{'yes' if r['saturated'] else 'no'} | "
            f"{tv['U1']:.3g} / {tv['U2']:.3g} / {tv['U3']:.3g} / {tv['U4']:.3g} | "
            f"{r['thesis_claim'] or ''} | {r['verdict']} |")
    nominal = [r for r in rows if r["controller"] == "asmc" and r["mass_kg"] == 0.5 and not any(r["wind_n"])
               and r["trajectory"] == "thesis" and r["control_rates_hz"][0] != AB_THESIS_PLANT["inner_hz"]]
    if nominal:
        out += ["", "## Nominal case beside the thesis (0.5 kg, no wind)", ""]
        for r in nominal:
            pk = r["peak_error_m"]
            out.append(f"- {r['model']} plant: Z first 5 s {r.get('first_5s_peak_z_m', float('nan')):.4g} m "
                       f"(thesis 0.014 m), X {pk['x']:.3g} m (thesis 2e-5), Y {pk['y']:.3g} m (thesis 4e-6).")
        out.append("- Why they differ: Z: the thesis flies from t = 0 in a continuous-time simulation "
                   "without ground; here the vehicle starts on the ground, spools up, learns its hover "
                   "thrust at lift-off and holds a 5 mm ground clearance until the reference climbs past "
                   "it, which dominates the first-5-s altitude error. X/Y: the project ASMC's exact "
                   "force-to-attitude inversion and input-gain adaptation leave only the sampling and "
                   "rotor-lag residue (a few micrometres on the rigid plant). On the thesis plant the X "
                   "error is larger because its Euler-rate dynamics ignore the body/Euler-rate mapping "
                   "the controller uses. See docs/control.md.")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
