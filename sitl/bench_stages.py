"""``python -m sitl.bench_stages [--controller NAME] [--json]``: where a SITL step's CPU goes.

Flies the thesis mission once through ``python -m sitl --speedup max`` (as ``sitl.bench`` (b))
with a CPU-time accumulator (``time.thread_time``) around each stage of the two lockstep
processes, and prints per stage the CPU per 400 Hz step and per call: the firmware's tasks,
estimator, scheduler, HIL input, GCS service and telemetry builders, the plant's physics step,
``state()`` and rotor commands. The accumulators are installed from outside: a
``sitecustomize`` module written to a temporary directory on the children's ``PYTHONPATH``
wraps the methods after import, so the firmware carries no measuring code. Each wrapped call
costs ~0.7 us, included in its own figure and its callers'; nested rows overlap (``sched.tick``
holds the tasks, ``stack.step`` the tick). A benchmark (prints figures, asserts nothing); the
table in ``docs/architecture.md`` ("What a step costs") was made with it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

_HOOK = r'''
import os, sys
_DIR = os.environ.get("ASMC_STAGE_DIR")


def _role():
    try:
        with open(f"/proc/{os.getpid()}/cmdline", "rb") as f:
            c = f.read()
    except OSError:
        return None
    return "fw" if b"firmware_py" in c else ("plant" if b"plant_proc" in c else None)


if _DIR and _role():
    import atexit, importlib, json, time
    _tt = time.thread_time
    _acc = {}

    def _wrap(owner, attr, key):
        f = getattr(owner, attr)
        a = _acc.setdefault(key, [0, 0.0])

        def w(*args, **kw):
            t0 = _tt()
            try:
                return f(*args, **kw)
            finally:
                a[0] += 1
                a[1] += _tt() - t0
        setattr(owner, attr, w)

    def _wrap_dict(d, prefix):
        for k in list(d):
            f, a = d[k], _acc.setdefault(prefix + k, [0, 0.0])

            def w(*args, f=f, a=a):
                t0 = _tt()
                try:
                    return f(*args)
                finally:
                    a[0] += 1
                    a[1] += _tt() - t0
            d[k] = w

    _mod = importlib.import_module
    hs = _mod("firmware_py.hal.sitl")
    if _role() == "fw":
        rt, sch = _mod("firmware_py.runtime"), _mod("firmware_py.lib.scheduler")
        est, tm = _mod("firmware_py.modules.estimator"), _mod("firmware_py.modules.telemetry")
        for m in ("step", "service_gcs", "flush_outbox", "_write_motors", "_t_attitude", "_t_position",
                  "_t_mission", "_t_telemetry", "_t_failsafe", "_t_heartbeat"):
            _wrap(rt.FlightStack, m, "stack." + m)
        _wrap(sch.Scheduler, "tick", "sched.tick")
        _wrap(hs.HilSensorInput, "update", "hil.update")
        _wrap(hs.HilSensorInput, "sample", "hil.sample")
        _wrap(hs.UdpHilLink, "recv", "hil.recv")
        _wrap(hs.MavLink, "recv_pending", "gcs.recv_pending")
        _wrap(hs.MavLink, "send", "gcs.send")
        for n, c in vars(est).items():
            if isinstance(c, type) and c.__module__ == est.__name__ and "update" in vars(c):
                _wrap(c, "update", f"est.{n}.update")
        _wrap(tm.StreamTable, "due", "tm.due")
        _wrap_dict(tm._BUILDERS, "tm.")
    else:
        pl = _mod("sitl.plant")
        for m in ("state", "step", "set_motor_commands"):
            _wrap(pl.Plant, m, "plant." + m)
        _wrap(hs.UdpHilLink, "recv", "hil.recv")
        _wrap(hs.UdpHilLink, "send_bytes", "hil.send_bytes")

    def _dump():
        with open(os.path.join(_DIR, f"{_role()}-{os.getpid()}.json"), "w") as f:
            json.dump(_acc, f)
    atexit.register(_dump)
'''


def stage_table(acc: dict[str, list], steps_key: str) -> list[tuple[str, int, float, float]]:
    """(stage, calls, us per step, us per call), largest first; steps = the calls of ``steps_key``."""
    steps = acc.get(steps_key, [0])[0]
    if not steps:
        return []
    rows = [(k, n, t / steps * 1e6, t / n * 1e6 if n else 0.0) for k, (n, t) in acc.items() if n]
    return sorted(rows, key=lambda r: -r[2])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.bench_stages", description=__doc__.split("\n")[0])
    ap.add_argument("--controller", default=None)
    ap.add_argument("--json", action="store_true", help="last line: one JSON object")
    a = ap.parse_args(argv)
    from sitl.bench import run_full

    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="asmc-stages-") as tmp:
        hook_dir, out_dir = Path(tmp) / "hook", Path(tmp) / "out"
        hook_dir.mkdir()
        out_dir.mkdir()
        (hook_dir / "sitecustomize.py").write_text(_HOOK)
        old = {k: os.environ.get(k) for k in ("PYTHONPATH", "ASMC_STAGE_DIR")}
        path = (str(hook_dir), str(root), old["PYTHONPATH"])
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in path if p)
        os.environ["ASMC_STAGE_DIR"] = str(out_dir)
        try:
            rtf, info, _ = run_full(a.controller)
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        dumps = {p.name.split("-")[0]: json.loads(p.read_text()) for p in out_dir.glob("*.json")}
    split = info.get("cpu_split_us", {})
    print(f"full stack with stage timers: {info['sim_s']:.1f} s sim, RTF {rtf:.2f}x; CPU per step "
          f"firmware {split.get('fw', float('nan')):.0f} us, plant {split.get('plant', float('nan')):.0f} us "
          f"(the timers' own cost included)")
    tables = {"fw": stage_table(dumps.get("fw", {}), "stack.step"),
              "plant": stage_table(dumps.get("plant", {}), "plant.step")}
    for role, rows in tables.items():
        print(f"{role}: stage, calls, us per 400 Hz step, us per call (whole process life)")
        for k, n, per_step, per_call in rows:
            print(f"  {k:34s} {n:8d} {per_step:9.2f} {per_call:10.2f}")
    if not tables["fw"] or not tables["plant"]:
        print("python -m sitl.bench_stages: a process wrote no stage times", file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps({"rtf": rtf, "cpu_split_us": split,
                          "stages": {r: [{"stage": k, "calls": n, "us_per_step": s, "us_per_call": c}
                                         for k, n, s, c in rows] for r, rows in tables.items()}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
