"""``python -m sitl.main_job --out DIR [--speedup max]``: the README's main job, end to end.

Steps, each a separate process started the way a user would start it:

1. ``python -m sitl --speedup S --out udpout:127.0.0.1:PORT --state-dir DIR/sitl_state --sim-state
   udpout:127.0.0.1:PORT2`` (PORT, PORT2 free UDP ports; the plant sends its truth, SIM_STATE, to
   PORT2; the state directory is emptied first so every run starts from the firmware's default
   parameters and no stored mission). Its output goes to ``DIR/sitl.log``.
2. ``python -m ground_station fly MISSION --log DIR/flight.tlog --report DIR/report --connect
   udpin:127.0.0.1:PORT --truth udpin:127.0.0.1:PORT2`` (the truth goes into the log and the
   report's estimate vs truth) with the bundled thesis mission (``ground_station/missions/
   thesis.waypoints``) unless ``--mission`` names another; its progress and summary go to this
   terminal. ``--max-flight-s`` (vehicle time) bounds a flight that never ends.
3. The SITL is stopped with SIGTERM (its documented clean stop, exit code 0); a SITL that died
   during the flight or does not stop cleanly is an error.
4. ``python -m sitl.study --out DIR/study`` (the thesis study; ``--quick-study`` passes
   ``--quick`` for a short run).

Then the paths of the log, the report, the study results and the SITL log are printed. Any step
that fails ends the job with one line ``main_job: error: ...`` naming the step and where its
output is, and exit code 1 (Ctrl-C: the SITL is stopped, exit code 130). The SITL is always
stopped before the job exits.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from sitl.__main__ import free_udp_port

ROOT = Path(__file__).resolve().parents[1]
THESIS_MISSION = ROOT / "ground_station" / "missions" / "thesis.waypoints"
SITL_STOP_S = 15.0
HEARTBEAT_WAIT_S = 30.0  # the vehicle's first heartbeat after SITL start (fly's --timeout)


class JobError(Exception):
    """A failed step (one line)."""


def _say(text: str) -> None:
    print(f"main_job: {text}", flush=True)


def _terminate(proc: subprocess.Popen) -> int | None:
    """SIGTERM and wait SITL_STOP_S: the exit code, None when it had to be killed."""
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=SITL_STOP_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None


def _stop_sitl(proc: subprocess.Popen, log_path: Path) -> None:
    """SIGTERM and wait; JobError if it had died before or does not exit 0 in time."""
    died = proc.poll()
    if died is not None:
        raise JobError(f"the SITL exited on its own with code {died} during the job; see {log_path}")
    rc = _terminate(proc)
    if rc is None:
        raise JobError(f"the SITL did not stop within {SITL_STOP_S:g} s of SIGTERM (killed); see {log_path}")
    if rc != 0:
        raise JobError(f"the SITL stopped with exit code {rc}; see {log_path}")


def _checked_paths(args: argparse.Namespace) -> tuple[Path, Path]:
    """(output directory, mission file) of valid arguments; JobError otherwise."""
    if args.speedup != "max":
        try:
            ok = float(args.speedup) >= 0.0
        except ValueError:
            ok = False
        if not ok:
            raise JobError(f"--speedup must be a number >= 0 or 'max', got {args.speedup!r}")
    out = Path(args.out).resolve()
    mission = Path(args.mission).resolve()
    if not mission.is_file():
        raise JobError(f"{mission}: mission file not found")
    return out, mission


def run(args: argparse.Namespace) -> int:
    out, mission = _checked_paths(args)
    out.mkdir(parents=True, exist_ok=True)
    state = out / "sitl_state"
    if state.exists():
        shutil.rmtree(state)
    sitl_log = out / "sitl.log"
    tlog, report, study = out / "flight.tlog", out / "report", out / "study"
    port = free_udp_port()
    truth_port = free_udp_port()
    while truth_port == port:
        truth_port = free_udp_port()
    sitl_cmd = [sys.executable, "-m", "sitl", "--speedup", args.speedup, "--out", f"udpout:127.0.0.1:{port}",
                "--state-dir", str(state), "--sim-state", f"udpout:127.0.0.1:{truth_port}"]
    _say(f"starting the SITL: python {' '.join(sitl_cmd[1:])} (output in {sitl_log})")
    with open(sitl_log, "w") as log_file:
        sitl = subprocess.Popen(sitl_cmd, cwd=ROOT, stdout=log_file, stderr=subprocess.STDOUT)
    stopped = False
    try:
        fly_s = _fly(args, mission, (port, truth_port), tlog, report, sitl, sitl_log)
        _say(f"flight done in {fly_s:.1f} s wall; stopping the SITL")
        stopped = True
        _stop_sitl(sitl, sitl_log)
    finally:
        if not stopped and sitl.poll() is None:
            _terminate(sitl)
    _run_study(args, study)
    _say("done. Results:")
    print(f"  flight log (tlog):     {tlog}", flush=True)
    print(
        f"  flight report:         {report / 'summary.md'} (figures and summary.json in {report})", flush=True
    )
    print(
        f"  thesis study:          {study / 'results.md'} (results.json and figures in {study})", flush=True
    )
    print(f"  SITL output:           {sitl_log}", flush=True)
    return 0


def _fly(args: argparse.Namespace, mission: Path, ports: tuple[int, int], tlog: Path, report: Path,
         sitl: subprocess.Popen, sitl_log: Path) -> float:
    """Step 2: ``python -m ground_station fly`` against the running SITL (vehicle link on
    ``ports[0]``, the plant's SIM_STATE on ``ports[1]``: ``--truth``); its wall time [s]."""
    fly_cmd = [sys.executable, "-m", "ground_station", "fly", str(mission), "--log", str(tlog), "--report",
               str(report), "--connect", f"udpin:127.0.0.1:{ports[0]}",
               "--truth", f"udpin:127.0.0.1:{ports[1]}",
               "--timeout", str(HEARTBEAT_WAIT_S), "--max-flight-s", str(args.max_flight_s)]
    _say(f"flying {mission.name}: python {' '.join(fly_cmd[1:])}")
    t0 = time.monotonic()
    fly = subprocess.run(fly_cmd, cwd=ROOT)
    fly_s = time.monotonic() - t0
    if sitl.poll() is not None:
        raise JobError(f"the SITL exited with code {sitl.returncode} during the flight; see {sitl_log}")
    if fly.returncode != 0:
        raise JobError(
            f"fly failed (exit code {fly.returncode}, see its message above); log {tlog}, "
            f"SITL output {sitl_log}"
        )
    return fly_s


def _run_study(args: argparse.Namespace, study: Path) -> None:
    """Step 4: the thesis study (``--quick`` with ``--quick-study``)."""
    study_cmd = [sys.executable, "-m", "sitl.study", "--out", str(study)]
    if args.quick_study:
        study_cmd.append("--quick")
    if args.jobs is not None:
        study_cmd += ["--jobs", str(args.jobs)]
    _say(f"running the thesis study: python {' '.join(study_cmd[1:])}")
    st = subprocess.run(study_cmd, cwd=ROOT)
    if st.returncode != 0:
        raise JobError(
            f"the thesis study failed (exit code {st.returncode}, see its message above); "
            f"output directory {study}"
        )


def build_arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m sitl.main_job",
        description="Start the SITL, fly the thesis mission, report, run the study.",
    )
    ap.add_argument("--out", required=True, metavar="DIR", help="output directory")
    ap.add_argument("--speedup", default="max", help="SITL pacing: N x real time, or max (default max)")
    ap.add_argument(
        "--mission",
        default=str(THESIS_MISSION),
        metavar="FILE",
        help="mission to fly (default: the bundled thesis mission)",
    )
    ap.add_argument(
        "--max-flight-s",
        type=float,
        default=600.0,
        metavar="S",
        help="give up on a flight longer than S s of vehicle time (default 600)",
    )
    ap.add_argument("--quick-study", action="store_true", help="run the study on shortened trajectories")
    ap.add_argument("--jobs", type=int, default=None, help="study worker processes (default: all CPUs)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_arg_parser().parse_args(argv)
    try:
        return run(args)
    except JobError as exc:
        print(f"main_job: error: {exc}", file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:
        print("main_job: error: interrupted (the SITL was stopped)", file=sys.stderr, flush=True)
        return 130


if __name__ == "__main__":
    sys.exit(main())
