"""Estimator consistency and fault checks on study flights (issue 10; ``docs/sensors.md``).

    python -m sitl.estimator_check [--sensors gps] [--mass-kg 0.5] [--seed 0] [--segment-s 20]
        [--fusion NAME=VALUE]... [--no-faults] [--bench]
    python -m sitl.estimator_check --seeds 0-19 [--jobs 2] ...   # table, floor counts, exit 1 if missed

Flies the thesis trajectory through the firmware with the sensor profile and prints:

- NEES (normalised estimation error squared) of position and of velocity against the truth,
  from the estimator's own covariance (per axis the [p, v] block of its filter; the axes are
  independent filters, so the 3-D NEES is the sum of three 1-D ones; position and velocity each with
  their own variance), sampled at 10 Hz while
  airborne: the time average and the share of samples inside the single-sample 95 % chi-square
  interval (3 degrees of freedom). The samples are correlated in time, so the chi-square bound
  of the *average* over N samples (also printed) is far too narrow for them: the share and the
  average against the single-sample interval are the honest reading.
- Position error RMS of the estimate vs the GPS's own error RMS (each fix against the truth at
  its time of validity; the fixes valid in the window the estimate is sampled in -- airborne,
  tracking --, and all fixes from power-on), attitude error RMS (angle between estimated and true attitude).
- A GPS glitch (``SensorFaults.gps_glitch``: +20 m north for 5 s at 25 s of flight): the largest
  distance of the true position from the same flight without the glitch, from the glitch on.
- A gyro bias step (``SensorFaults.gyro_bias_step``: 0.05 rad/s about x at 25 s of flight): the
  largest attitude error from 10 s after the step to the end.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import fields, replace
from unittest import mock

from sitl import sim as simmod
from sitl.sensors import SensorFaults

CHI2_3_95 = (0.2158, 9.348)  # chi-square, 3 dof: 2.5 % and 97.5 % quantiles


def _chi2_mean_bounds(n: int, dof: int = 3) -> tuple[float, float]:
    """95 % interval of the mean of n independent chi-square(dof) samples (Wilson-Hilferty)."""
    k = n * dof
    out = []
    for z in (-1.959964, 1.959964):
        c = 1.0 - 2.0 / (9.0 * k) + z * math.sqrt(2.0 / (9.0 * k))
        out.append(k * c ** 3 / n)
    return out[0], out[1]


def _att_err_rad(q_true, euler_est) -> float:
    from firmware_py.lib.rotation import quat_from_euler_zyx

    qe = quat_from_euler_zyx(*euler_est)
    w = abs(sum(a * b for a, b in zip(q_true, qe)))
    return 2.0 * math.acos(min(1.0, w))


class _Recorder:
    """Wraps ``InProcessSitl.step``: truth, estimate and covariance at 10 Hz, GPS fixes vs truth."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []
        self.gps_err: list[tuple[float, float, float]] = []  # every fix's error
        self.gps_err_air: list[tuple[float, float, float]] = []  # ... of those valid while rows are taken
        self.truth_by_us: dict[int, tuple] = {}
        self.path: list[tuple[float, tuple]] = []
        self.t_ref0: float | None = None

    def step(self, orig, sim, st=None):
        ps = st if st is not None else sim.plant.state()
        t_us = sim.t_us
        orig(sim, ps)
        if self.t_ref0 is None:
            self.t_ref0 = sim.vehicle.nav.follow_t0_s
        sampled = self.t_ref0 is not None and not ps.on_ground  # the rows' window (airborne, tracking)
        self.truth_by_us[t_us] = (ps.pos_ned_m, sampled)
        if len(self.truth_by_us) > 400:
            self.truth_by_us.pop(next(iter(self.truth_by_us)))
        raw = getattr(sim.stack.estimator, "last_raw", None)
        g = raw.gps if raw is not None else None
        if g is not None and g.time_us in self.truth_by_us:
            tp, in_rows = self.truth_by_us[g.time_us]
            err = tuple(g.pos_ned_m[i] - tp[i] for i in range(3))
            self.gps_err.append(err)
            if in_rows:
                self.gps_err_air.append(err)
        if t_us % 100_000 or not sampled:
            return
        e, s = sim.stack.estimator, sim.stack.state
        cov = [(a.cov(0, 0), a.cov(0, 1), a.cov(1, 1)) for a in e.axes]
        self.rows.append((ps.time_s - self.t_ref0, ps, s, cov))
        self.path.append((ps.time_s - self.t_ref0, ps.pos_ned_m))


def fly(cfg, faults: SensorFaults | None = None, fusion: dict | None = None) -> _Recorder:
    """One study flight with ``faults`` in the plant's sensors and ``fusion`` overriding
    :class:`~firmware_py.modules.estimator.FusionParams` fields (tuning experiments)."""
    rec = _Recorder()
    orig_step = simmod.InProcessSitl.step
    orig_init = simmod.InProcessSitl.__init__

    def init(sim, *a, **k):
        orig_init(sim, *a, **k)
        if sim.sensor_model is not None:
            sim.sensor_model.faults = faults
        if fusion:
            e = sim.stack.estimator
            e.p = replace(e.p, **fusion)

    def step(sim, st=None):
        rec.step(orig_step, sim, st)

    with mock.patch.object(simmod.InProcessSitl, "step", step), \
            mock.patch.object(simmod.InProcessSitl, "__init__", init):
        simmod.run(cfg)
    return rec


def _nees(rows):
    """Per sample: (position NEES, velocity NEES), each the sum over the three axes."""
    out = []
    for _, ps, s, cov in rows:
        npos = nvel = 0.0
        for i in range(3):
            ep = s.pos_ned_m[i] - ps.pos_ned_m[i]
            ev = s.vel_ned_m_s[i] - ps.vel_ned_m_s[i]
            _, _, pvv = cov[i]
            npos += ep * ep / cov[i][0]
            nvel += ev * ev / pvv
        out.append((npos, nvel))
    return out


def _rms(xs) -> float:
    return math.sqrt(sum(x * x for x in xs) / max(1, len(xs)))


def report(rec: _Recorder, out=sys.stdout) -> dict:
    nees = _nees(rec.rows)
    n = len(nees)
    lo, hi = CHI2_3_95
    mlo, mhi = _chi2_mean_bounds(n)
    res = {}
    for k, name in ((0, "position"), (1, "velocity")):
        v = [x[k] for x in nees]
        avg = sum(v) / n
        inside = sum(1 for x in v if lo <= x <= hi) / n
        res[name] = (avg, inside)
        verdict = "inside" if lo <= avg <= hi else "OUTSIDE"
        print(f"NEES {name:8s}: mean {avg:8.3g} over {n} samples at 10 Hz ({verdict} the single-sample 95 % "
              f"chi2(3) interval [{lo:.3g}, {hi:.3g}]; mean-of-{n} bound [{mlo:.3g}, {mhi:.3g}]); "
              f"{100 * inside:.0f} % of samples inside [{lo:.3g}, {hi:.3g}] (95 % expected)", file=out)
    est_err = [math.dist(s.pos_ned_m, ps.pos_ned_m) for _, ps, s, _ in rec.rows]
    gps_err = [math.hypot(*e) for e in rec.gps_err_air]
    gps_all = [math.hypot(*e) for e in rec.gps_err]
    att = [_att_err_rad(ps.quat_wxyz, s.euler_rad) for _, ps, s, _ in rec.rows]
    res.update(est_rms_m=_rms(est_err), gps_rms_m=_rms(gps_err), gps_all_rms_m=_rms(gps_all),
               att_rms_deg=math.degrees(_rms(att)))
    for k, name in ((0, "position"), (1, "velocity")):
        pick = (lambda x: x.pos_ned_m) if k == 0 else (lambda x: x.vel_ned_m_s)
        per = [_rms([pick(s)[i] - pick(ps)[i] for _, ps, s, _ in rec.rows]) for i in range(3)]
        sd = [math.sqrt(sum(c[i][0 if k == 0 else 2] for _, _, _, c in rec.rows) / n) for i in range(3)]
        print(f"{name} error RMS N/E/D {per[0]:.3f} / {per[1]:.3f} / {per[2]:.3f}; the filter's RMS sigma "
              f"{sd[0]:.3f} / {sd[1]:.3f} / {sd[2]:.3f}", file=out)
    print(f"position error RMS (3-D): estimate {res['est_rms_m']:.3f} m, GPS fixes {res['gps_rms_m']:.3f} m "
          f"({len(gps_err)} fixes valid in the same window; all {len(gps_all)} fixes "
          f"{res['gps_all_rms_m']:.3f} m); "
          f"attitude error RMS {res['att_rms_deg']:.3f} deg "
          f"(peak {math.degrees(max(att)):.2f} deg)", file=out)
    return res


def _deviation_m(a: _Recorder, b: _Recorder, t0: float) -> float:
    pb = dict((round(t, 1), p) for t, p in b.path)
    return max((math.dist(p, pb[round(t, 1)]) for t, p in a.path if t >= t0 and round(t, 1) in pb),
               default=float("nan"))


def bench_update_us(sensors: str = "gps", n: int = 4000, repeat: int = 3, ekf: bool = False,
                    landed: bool = False) -> float:
    """Best-of-``repeat`` mean cost of one ``FusionEstimator.update`` (``ekf``: ``Ekf.update``) (400 Hz
    step, at rest, the sensor model's frames decoded by the in-memory HAL beforehand) [microseconds];
    ``landed``: the vehicle says it is landed (the ground constraint fused), else airborne."""
    import time

    from firmware_py.hal import MemorySensorInput
    from firmware_py.modules.ekf import Ekf
    from firmware_py.modules.estimator import FusionEstimator
    from sitl.plant_proc import ADAMA_HOME
    from sitl.sensors import SensorModel, profile

    model = SensorModel(profile(sensors), ADAMA_HOME, seed=0)
    hal = MemorySensorInput(ADAMA_HOME)
    raws = []
    for k in range(n):
        fr = model.step(k * 2500, pos_ned_m=(0.0, 0.0, 0.0), vel_ned_m_s=(0.0, 0.0, 0.0),
                        quat_wxyz=(1.0, 0.0, 0.0, 0.0), rates_body_rad_s=(0.0, 0.0, 0.0),
                        specific_force_body_m_s2=(0.0, 0.0, -9.80665))
        hal.put_fields(fr.time_us, fr.accel, fr.gyro, fr.mag, fr.abs_pressure_hpa, fr.fields_updated, fr.gps,
                       fr.odom)
        raws.append(hal.sample())
    best = float("inf")
    omega = (0.0, 0.0, 0.0, 0.0)
    for _ in range(repeat):
        est = Ekf() if ekf else FusionEstimator()
        est.landed = landed
        t0 = time.perf_counter()
        for r in raws:
            est.update(r, omega)
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.estimator_check", description=__doc__.split("\n")[0])
    ap.add_argument("--sensors", default="gps", choices=("gps", "rtk", "mocap"))
    ap.add_argument("--mass-kg", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--segment-s", type=float, default=20.0)
    ap.add_argument("--fault-at-s", type=float, default=25.0,
                    help="time of the faults after the reference starts")
    ap.add_argument("--fusion", action="append", default=[], metavar="NAME=VALUE",
                    help="override a FusionParams field (repeatable), e.g. kp_acc=1.0")
    ap.add_argument("--ekf-type", type=int, default=None, choices=(1, 2),
                    help="EKF_TYPE: 1 the complementary + Kalman filter, 2 the error-state EKF "
                         "(default: the parameter table's)")
    ap.add_argument("--no-faults", action="store_true", help="only the consistency figures")
    ap.add_argument("--seeds", default=None, metavar="A-B|A,B,...",
                    help="fly these sensor seeds (instead of --seed) and print one row each and the floor "
                         "counts; exit 1 when a seed misses a floor")
    ap.add_argument("--jobs", type=int, default=2, help="with --seeds: processes (default 2)")
    ap.add_argument("--bench", action="store_true",
                    help="only the estimators' cost per 400 Hz IMU step (4000 steps at rest, best of 3)")
    a = ap.parse_args(argv)
    if a.seeds is not None:
        try:
            a.seeds = _seed_range(a.seeds)
        except ValueError as exc:
            print(f"--seeds: {exc}", file=sys.stderr)
            return 2
    if not (a.mass_kg > 0.0 and math.isfinite(a.mass_kg)):
        print("--mass-kg must be a positive number", file=sys.stderr)
        return 2
    from firmware_py.modules.ekf import EkfParams
    from firmware_py.modules.estimator import FusionParams
    from firmware_py.params.table import TABLE

    ekf_type = a.ekf_type or int(next(d.default for d in TABLE if d.name == "EKF_TYPE"))
    pcls = EkfParams if ekf_type == 2 else FusionParams
    names = {f.name for f in fields(pcls) if f.type in ("float", float, "float | None")}
    fusion = {}
    for item in a.fusion:
        k, _, v = item.partition("=")
        try:
            val = float(v)
        except ValueError:
            val = float("nan")
        if k not in names or not math.isfinite(val):
            print(f"--fusion {item!r}: want NAME=VALUE with a float field of {pcls.__name__} "
                  f"({', '.join(sorted(names))}) and a finite number", file=sys.stderr)
            return 2
        fusion[k] = val
    try:  # the parameters' own checks (e.g. a fraction outside [0, 1)), before any flight
        replace(pcls(), **fusion)
    except ValueError as exc:
        print(f"--fusion: {exc}", file=sys.stderr)
        return 2
    if a.bench:
        import os

        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        for name, us in (("FusionEstimator", bench_update_us(a.sensors)),
                         ("FusionEstimator (landed)", bench_update_us(a.sensors, landed=True)),
                         ("Ekf", bench_update_us(a.sensors, ekf=True))):
            print(f"estimator: {name}.update {us:.1f} us per 400 Hz IMU step "
                  f"({a.sensors}, 4000 steps at rest, best of 3; load average {load:.2f})")
        return 0
    prm = () if a.ekf_type is None else (("EKF_TYPE", float(a.ekf_type)),)
    cfg = simmod.SimConfig(sensors=a.sensors, mass_kg=a.mass_kg, seed=a.seed, segment_s=a.segment_s,
                           params=prm)
    if a.seeds is not None:
        return _many_seeds(cfg, fusion, a.fault_at_s, not a.no_faults, a.seeds, a.jobs)
    print(f"EKF_TYPE {a.ekf_type or 'default'}, {a.sensors} profile, {a.mass_kg} kg, seed {a.seed}, "
          f"thesis trajectory, {a.segment_s} s segments")
    check(cfg, fusion, a.fault_at_s, not a.no_faults)
    return 0


def check(cfg, fusion: dict, fault_at_s: float, faults: bool, out=sys.stdout) -> dict:
    """One seed: the consistency figures (:func:`report`) and, with ``faults``, the GPS glitch's
    deviation [m] and the gyro-bias step's late attitude error [deg], printed to ``out``."""
    base = fly(cfg, fusion=fusion)
    res = report(base, out)
    if not faults:
        return res
    # faults: sensor time of the fault = reference start + fault_at (the reference starts at lift-off)
    t_fault = (base.t_ref0 or 0.0) + fault_at_s
    glitch = fly(cfg, SensorFaults(gps_glitch=(t_fault, 5.0, (20.0, 0.0, 0.0))), fusion)
    res["glitch_m"] = _deviation_m(glitch, base, fault_at_s)
    print(f"GPS glitch +20 m N for 5 s at {fault_at_s:g} s: true position at most {res['glitch_m']:.3f} m "
          f"from the unglitched flight's path (floor 1 m)", file=out)
    bias = fly(cfg, SensorFaults(gyro_bias_step=(t_fault, (0.05, 0.0, 0.0))), fusion)
    late = [_att_err_rad(ps.quat_wxyz, s.euler_rad) for t, ps, s, _ in bias.rows if t >= fault_at_s + 10.0]
    res["gyro_step_deg"] = math.degrees(max(late, default=float("nan")))
    print(f"gyro bias step 0.05 rad/s (x) at {fault_at_s:g} s: attitude error from 10 s after it "
          f"peak {res['gyro_step_deg']:.3f} deg (floor 2 deg)", file=out)
    return res


def _one_seed(args) -> dict:
    import io

    cfg, fusion, fault_at_s, faults = args
    return check(cfg, fusion, fault_at_s, faults, out=io.StringIO())


def _seed_range(text: str) -> list[int]:
    """``"0-19"`` or ``"1,13,17"`` -> the seeds."""
    out = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        try:
            a, b = int(lo), int(hi) if hi else int(lo)
        except ValueError:
            raise ValueError(f"{text!r}: want A-B or A,B,C (non-negative integers)") from None
        if b < a:
            raise ValueError(f"{text!r}: the range {part.strip()!r} is empty")
        out += list(range(a, b + 1))
    return out


def _ratio(r: dict) -> float:
    """Estimate RMS over the GPS's (NaN without fixes)."""
    return r["est_rms_m"] / r["gps_rms_m"] if r["gps_rms_m"] > 0.0 else float("nan")


def _verdicts(r: dict) -> dict[str, bool]:
    lo, hi = CHI2_3_95
    v = {"position NEES": lo <= r["position"][0] <= hi, "velocity NEES": lo <= r["velocity"][0] <= hi}
    if r["gps_rms_m"] > 0.0:  # a profile without GPS (mocap) has no fixes to compare with
        v["estimate <= GPS"] = r["est_rms_m"] <= r["gps_rms_m"]
    v["attitude <= 1 deg"] = r["att_rms_deg"] <= 1.0
    if "glitch_m" in r:
        v["glitch <= 1 m"] = r["glitch_m"] <= 1.0
        v["gyro step < 2 deg"] = r["gyro_step_deg"] < 2.0
    return v


def _many_seeds(cfg, fusion: dict, fault_at_s: float, faults: bool, seeds: list[int], jobs: int) -> int:
    """Every seed's figures as one table row, then the count of seeds meeting each floor; exit 1 if any
    seed misses one."""
    import multiprocessing as mp

    work = [(replace(cfg, seed=s), fusion, fault_at_s, faults) for s in seeds]
    if jobs > 1:
        with mp.get_context("spawn").Pool(min(jobs, len(work))) as pool:
            rows = pool.map(_one_seed, work)
    else:
        rows = [_one_seed(w) for w in work]
    print(f"{cfg.sensors} profile, {cfg.mass_kg} kg, {cfg.segment_s} s segments, "
          f"fusion {fusion or 'default'}")
    print("| seed | NEES pos | NEES vel | estimate RMS m | GPS RMS m | ratio | attitude RMS deg | glitch m "
          "| gyro step deg |\n|---|---|---|---|---|---|---|---|---|")
    for s, r in zip(seeds, rows):
        print(f"| {s} | {r['position'][0]:.2f} | {r['velocity'][0]:.2f} | {r['est_rms_m']:.3f} | "
              f"{r['gps_rms_m']:.3f} | {_ratio(r):.3f} | {r['att_rms_deg']:.3f} | "
              f"{r.get('glitch_m', float('nan')):.3f} | {r.get('gyro_step_deg', float('nan')):.2f} |")
    verdicts = [_verdicts(r) for r in rows]
    missed = False
    for name in dict.fromkeys(k for v in verdicts for k in v):
        bad = [s for s, v in zip(seeds, verdicts) if not v.get(name, True)]
        missed |= bool(bad)
        print(f"{name}: {len(seeds) - len(bad)}/{len(seeds)}" + (f" (misses seeds {bad})" if bad else ""))
    if any(r["gps_rms_m"] > 0.0 for r in rows):
        print(f"worst estimate/GPS RMS ratio {max(_ratio(r) for r in rows if r['gps_rms_m'] > 0.0):.3f}")
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
