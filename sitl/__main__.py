"""``python -m sitl``: start the plant and the firmware as two processes, lockstep over UDP.

Usage: ``python -m sitl [--mass KG] [--wind N E D] [--gust] [--seed S] [--home LAT LON ALT]
[--speedup N|max] [--out udpout:127.0.0.1:PORT]... [--serial DEV --baud B] [--state-dir DIR]
[--controller asmc|smc|asmc_thesis|asmc_fixed] [--duration S] [--signing-key FILE]
[--sensors ideal|mocap|gps|rtk]`` (also installed as ``asmc-sitl``). ``--sensors`` goes to both
processes: the plant models those sensors (``sitl.sensors``) and the firmware flies on them
(``docs/sensors.md``); default ``gps``, as ArduPilot's and PX4's SITL fly on a simulated GPS
(``ideal``: the plant's truth, the thesis replication).

- The firmware (``python -m firmware_py``) listens for the plant on a free UDP port of
  127.0.0.1; the plant (``python -m sitl.plant_proc``) sends its lockstep steps there. The
  firmware is started first and given the home position, so ground stations see the vehicle
  at once; the plant re-sends its first step every 0.1 s until answered, so start-up order is
  not critical.
- Ground-station links: by default the vehicle sends to UDP 127.0.0.1:14550 (QGroundControl,
  MAVProxy: ``mavproxy.py --master udpin:127.0.0.1:14550``) and 127.0.0.1:14540 (MAVSDK:
  ``udp://:14540`` / ``udpin://0.0.0.0:14540``) and answers whoever talks to it there. Repeated
  ``--out`` options replace the defaults; ``--serial DEV`` adds a serial link.
- Ctrl-C / SIGTERM: both children get SIGTERM (SIGKILL after 5 s) and the exit code is 0. If a
  child dies on its own, a one-line message names it and the exit code is 1; when it is the
  plant, the firmware keeps answering for :data:`PLANT_LOSS_GRACE_S` (3 s) first, so ground
  stations see its sensor-timeout failsafe (STATUSTEXT, HEARTBEAT CRITICAL or EMERGENCY) rather
  than silence; when it is the firmware, the plant is stopped at once. With ``--duration`` the
  plant ends after that much simulated time and the run
  ends normally (exit 0).
- ``--signing-key FILE``: MAVLink 2 signing on every GCS link (64 hex digits, or a passphrase
  whose SHA-256 is the key, as MAVProxy's ``signing key PASSPHRASE``); the file is checked here
  and handed to the firmware. Without it a key stored by SETUP_SIGNING in the state directory
  is used (``docs/security.md``).
- ``--sim-state udpout:HOST:PORT``: the plant sends its truth as SIM_STATE there (10 Hz of sim time)
  for tools comparing the estimate with it; the firmware never sees it. Not on a ground station's
  own port: a pymavlink/MAVProxy ``udpin`` replies to whoever sent last, which would then be the
  plant.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from sitl.plant_proc import add_plant_options

DEFAULT_OUTS = ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540")
STOP_GRACE_S = 5.0


PLANT_LOSS_GRACE_S = 3.0  # wall seconds the firmware keeps answering after the plant died


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that was free a moment ago (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def build_arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sitl", description="ASMC quadcopter SITL: plant + firmware")
    add_plant_options(ap, sensors_default="gps")
    ap.add_argument("--out", action="append", default=None, metavar="DEVICE",
                    help="GCS link (pymavlink string), repeatable; default udpout:127.0.0.1:14550 and :14540")
    ap.add_argument("--serial", default=None, help="also serve a GCS on this serial device")
    ap.add_argument("--baud", type=int, default=57600, help="serial baud rate (default 57600)")
    ap.add_argument("--state-dir", default="sitl_state",
                    help="firmware state: params, mission (default ./sitl_state)")
    ap.add_argument("--controller", default=None, help="control law (default: parameter CTL_TYPE)")
    ap.add_argument("--duration", type=float, default=0.0,
                    help="stop after this many sim seconds (0 = never)")
    ap.add_argument("--log", default=None, help="plant trajectory CSV log")
    ap.add_argument("--sim-state", default=None, metavar="udpout:HOST:PORT",
                    help="the plant also sends the truth as SIM_STATE (10 Hz) there, for tools; use a "
                         "port of its own (a ground station's udpin answers its last sender)")
    ap.add_argument("--cpu", default="auto",
                    help="placement of plant and firmware: 'auto' (both on the CPU idlest at start, only "
                         "with --speedup max and 2+ CPUs: the lockstep hand-over then stays on one core, "
                         "the fastest here), 'split' (firmware on the first CPU, plant on the last; also "
                         "only with --speedup max), a CPU number (both on it) or 'none'")
    ap.add_argument("--signing-key", default=None, metavar="FILE",
                    help="MAVLink 2 signing key file (64 hex digits or a passphrase, as MAVProxy's "
                         "`signing key`); default: STATE_DIR/signing.key if present, else no signing")
    ap.add_argument("--hil", choices=("udp", "tcp"), default="udp",
                    help="lockstep HIL transport: udp (the firmware listens, the plant sends) or tcp "
                         "(PX4's simulator interface: the plant listens, the firmware connects as PX4 "
                         "does to port 4560); default udp")
    ap.add_argument("--vehicle-class", default=None, help=argparse.SUPPRESS)
    return ap


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + STOP_GRACE_S
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _persisted_omega_max(state_dir: Path) -> float | None:
    """MOT_OMEGA_MAX from the firmware's persisted parameters (the HIL motor-command scale)."""
    from firmware_py.params import ParamStore
    from firmware_py.params.table import TABLE

    path = Path(state_dir) / "params.json"
    if not path.exists():
        return None
    return ParamStore(TABLE, path, autosave=False).get("MOT_OMEGA_MAX")


def cpu_idle_ticks() -> dict[int, int]:
    """Idle + iowait clock ticks so far per CPU (Linux /proc/stat; {} where unknown)."""
    out: dict[int, int] = {}
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith("cpu") and line[3:4].isdigit():
                    v = line.split()
                    out[int(v[0][3:])] = int(v[4]) + int(v[5])
    except (OSError, ValueError, IndexError):
        return {}
    return out


def idlest_cpu(cpus: list[int], window_s: float = 0.15, *, read=cpu_idle_ticks, sleep=time.sleep) -> int:
    """The CPU of ``cpus`` (sorted) that was idle longest over ``window_s``; the last one on a tie
    or where the system cannot tell (as before this choice existed)."""
    t0 = read()
    sleep(window_s)
    t1 = read()
    best, best_idle = cpus[-1], -1
    for c in reversed(cpus):
        if c in t0 and c in t1 and t1[c] - t0[c] > best_idle:
            best, best_idle = c, t1[c] - t0[c]
    return best


def _plan(a: argparse.Namespace) -> list[int] | None:
    """The CPUs [firmware, plant] of ``--cpu``, or None (unpinned). ``auto`` (only with
    ``--speedup max`` and 2+ CPUs): both on the idlest CPU, sampled before the processes start
    (when ``auto`` meant the last CPU, two SITLs at ``--speedup max`` shared it and each ran at
    3.4x real time, against 8.5-9.2x on a CPU each); ``split``: the firmware on the first CPU,
    the plant on the last."""
    if a.cpu == "none" or not hasattr(os, "sched_setaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if a.cpu in ("auto", "split"):
        if a.speedup > 0 or len(cpus) < 2:
            return None
        if a.cpu == "split":
            return [cpus[0], cpus[-1]]
        cpu = idlest_cpu(cpus)
        return [cpu, cpu]
    try:
        cpu = int(a.cpu)
    except ValueError:
        return None
    return [cpu, cpu] if cpu in cpus else None


def _pin(a: argparse.Namespace, pids: list[int]) -> str | None:
    """Place the lockstep pair (``--cpu``; ``pids`` = [firmware, plant]); returns where, e.g. "both on
    CPU 1" or "firmware on CPU 0, plant on CPU 1", or None (unpinned). The plant and the firmware
    hand each step to each other; on one core that hand-over is a context switch, across cores a
    cross-core wake-up (``python -m sitl.bench --cpu auto,split,none`` compares the placements)."""
    plan = _plan(a)
    return _place(pids, plan) if plan is not None else None


def _place(pids: list[int], cpus: list[int]) -> str | None:
    """Pin ``pids[i]`` to ``cpus[i]``; the placement as text, None if the system refused."""
    for pid, cpu in zip(pids, cpus, strict=True):
        try:
            os.sched_setaffinity(pid, {cpu})
        except OSError:
            return None
    if len(set(cpus)) == 1:
        return f"both on CPU {cpus[0]}"
    return f"firmware on CPU {cpus[0]}, plant on CPU {cpus[1]}"


def _connect_hint(outs: list[str]) -> str:
    """How a ground station connects to the first link: the mirror of its udpout address."""
    for o in outs:
        if o.startswith("udpout:"):
            host_port = o.split(":", 1)[1]
            port = host_port.rsplit(":", 1)[-1]
            return (f"mavproxy.py --master udpin:{host_port}; MAVSDK udpin://0.0.0.0:{port}; "
                    f"python -m ground_station --connect udpin:{host_port} ...")
    return f"mavproxy.py --master {outs[0]}" if outs else "no GCS link"


def parse_child_pids(text: str) -> list[int] | None:
    """[firmware pid, plant pid] from the launcher's start-up line ("sitl: firmware pid N, plant
    pid M, ..."), or None if ``text`` holds no such line. The line's format is defined here."""
    for line in text.splitlines():
        if "firmware pid" in line and "plant pid" in line:
            fw = int(line.split("firmware pid")[1].split(",")[0])
            pl = int(line.split("plant pid")[1].split(",")[0])
            return [fw, pl]
    return None


def _option_problem(a: argparse.Namespace) -> str | None:
    """Check the options both children would refuse, so the user gets one line, not two crashes."""
    if a.cpu not in ("auto", "split", "none"):
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        if not a.cpu.isdigit() or int(a.cpu) not in cpus:
            return f"--cpu {a.cpu!r}: expected auto, split, none or one of the CPUs {cpus}"
    finite = all(math.isfinite(v) for v in (a.mass, *a.wind, *a.home))
    if not finite:
        return "--mass, --wind and --home must be finite numbers"
    if not a.mass > 0.0:
        return f"--mass must be > 0 kg, got {a.mass:g}"
    if not (math.isfinite(a.vibration) and a.vibration >= 0.0):
        return f"--vibration {a.vibration:g}: must be an amplitude >= 0 m/s^2"
    if a.vibration > 0.0 and a.sensors == "ideal":
        return "--vibration needs a modelled sensor profile (--sensors mocap|gps|rtk)"
    if not (-90.0 <= a.home[0] <= 90.0 and -180.0 <= a.home[1] <= 180.0):
        return (f"--home latitude must be in [-90, 90] and longitude in [-180, 180], "
                f"got {a.home[0]:g} {a.home[1]:g}")
    if a.physics_hz < 1000 or a.rate_hz <= 0 or a.physics_hz % a.rate_hz or 1_000_000 % a.rate_hz:
        return (f"--physics-hz {a.physics_hz} must be >= 1000 and an integer multiple of --rate-hz "
                f"{a.rate_hz}, which must divide 1e6 (integer microsecond steps)")
    if a.signing_key is not None:
        from firmware_py.modules.security import KeyFileError, load_key_file

        try:
            load_key_file(a.signing_key)
        except KeyFileError as e:
            return str(e)
    return None


def _firmware_cmd(a: argparse.Namespace, outs: list[str], port: int) -> list[str]:
    """The firmware process's command line (lockstep HIL on ``--hil`` 127.0.0.1:``port``)."""
    py = sys.executable
    fw_cmd = [py, "-m", "firmware_py", "--sim", f"{a.hil}:127.0.0.1:{port}",
              "--state-dir", str(Path(a.state_dir)),
              "--home", *(repr(float(v)) for v in a.home)]
    for o in outs:
        fw_cmd += ["--out", o]
    if a.serial:
        fw_cmd += ["--serial", a.serial, "--baud", str(a.baud)]
    if a.controller:
        fw_cmd += ["--controller", a.controller]
    if a.vehicle_class:
        fw_cmd += ["--vehicle-class", a.vehicle_class]
    if a.signing_key:
        fw_cmd += ["--signing-key", str(Path(a.signing_key).resolve())]
    fw_cmd += ["--sensors", a.sensors]
    return fw_cmd


def _plant_cmd(a: argparse.Namespace, port: int) -> list[str]:
    """The plant process's command line."""
    py = sys.executable
    hil_opt = ["--port", str(port)] if a.hil == "udp" else ["--listen", f"tcp:127.0.0.1:{port}"]
    pl_cmd = [py, "-m", "sitl.plant_proc", *hil_opt, "--mass", repr(a.mass),
              "--inertia-rule", a.inertia_rule, "--model", a.model, "--wind", *(repr(w) for w in a.wind),
              "--home", *(repr(float(v)) for v in a.home), "--seed", str(a.seed),
              "--physics-hz", str(a.physics_hz), "--rate-hz", str(a.rate_hz),
              "--speedup", repr(a.speedup), "--motor-omega-max", repr(a.motor_omega_max),
              "--duration", repr(a.duration), "--sensors", a.sensors, "--vibration", repr(a.vibration)]
    if a.gust:
        pl_cmd.append("--gust")
    if a.log:
        pl_cmd += ["--log", a.log]
    if a.sim_state:
        pl_cmd += ["--sim-state", a.sim_state]
    return pl_cmd


def _supervise(a: argparse.Namespace, fw: subprocess.Popen, pl: subprocess.Popen, stopping: dict) -> int:
    """Wait until a signal asks to stop, the simulation's duration ends or a process dies; the
    exit code (1 when a process died). A dead plant leaves the firmware answering for
    PLANT_LOSS_GRACE_S, so ground stations see its sensor-timeout failsafe."""
    while True:
        if stopping["flag"]:
            print("sitl: stopping", flush=True)
            return 0
        frc, prc = fw.poll(), pl.poll()
        if prc is not None and prc == 0 and a.duration > 0:
            print(f"sitl: simulation ended after {a.duration:g} s sim", flush=True)
            return 0
        if frc is None and prc is not None:
            # the plant died: keep the firmware answering for a while, so ground stations see its
            # sensor-timeout failsafe (STATUSTEXT, HEARTBEAT CRITICAL/EMERGENCY), not just silence
            print(f"sitl: the plant process exited unexpectedly (code {prc}); the firmware keeps "
                  f"answering for {PLANT_LOSS_GRACE_S:g} s, then stops", file=sys.stderr, flush=True)
            end = time.monotonic() + PLANT_LOSS_GRACE_S
            while time.monotonic() < end and not stopping["flag"] and fw.poll() is None:
                time.sleep(0.05)
            return 1
        if frc is not None or prc is not None:
            print(f"sitl: the firmware process exited unexpectedly (code {frc}); stopping", file=sys.stderr,
                  flush=True)
            return 1
        time.sleep(0.05)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else list(argv)
    a = build_arg_parser().parse_args(args)
    problem = _option_problem(a)
    if problem is not None:
        print(f"sitl: error: {problem}", file=sys.stderr)
        return 2
    if not any(x == "--motor-omega-max" or x.startswith("--motor-omega-max=") for x in args):
        # the plant scales actuator controls 0..1 by the firmware's MOT_OMEGA_MAX: use the value the
        # firmware will load, so a changed (persisted) limit cannot desynchronise the two processes
        persisted = _persisted_omega_max(a.state_dir)
        if persisted is not None:
            a.motor_omega_max = persisted
    outs = list(a.out) if a.out else list(DEFAULT_OUTS)
    port = free_udp_port() if a.hil == "udp" else free_tcp_port()
    fw_cmd, pl_cmd = _firmware_cmd(a, outs, port), _plant_cmd(a, port)

    stopping = {"flag": False}

    def on_signal(_sig, _frm):
        stopping["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    env = dict(os.environ)
    procs: list[subprocess.Popen] = []
    plan = _plan(a)  # before the children start: their start-up would count as load
    try:
        fw = subprocess.Popen(fw_cmd, env=env)
        procs.append(fw)
        pl = subprocess.Popen(pl_cmd, env=env)
        procs.append(pl)
    except OSError as e:
        _stop(procs)
        print(f"sitl: cannot start a process: {e}", file=sys.stderr)
        return 1
    pinned = _place([fw.pid, pl.pid], plan) if plan is not None else None
    gcs = ", ".join(o.split(":", 1)[1] if o.startswith("udpout:") else o for o in outs)
    if a.serial:
        gcs += f", serial {a.serial} @ {a.baud}"
    print(f"sitl: firmware pid {fw.pid}, plant pid {pl.pid}, lockstep HIL on {a.hil} 127.0.0.1:{port}, "
          f"speedup {'max' if a.speedup <= 0 else a.speedup}"
          f"{f', {pinned}' if pinned is not None else ''}", flush=True)
    print(f"sitl: vehicle sends MAVLink to {gcs} -- connect a ground station there "
          f"(e.g. {_connect_hint(outs)})", flush=True)
    rc = _supervise(a, fw, pl, stopping)
    _stop(procs)
    return rc


if __name__ == "__main__":
    sys.exit(main())
