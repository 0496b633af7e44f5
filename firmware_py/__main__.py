"""The firmware process (SITL HAL): the lockstep loop around :class:`~firmware_py.runtime.FlightStack`.

Run: ``python -m firmware_py --sim udp:127.0.0.1:PORT --out udpout:127.0.0.1:14550
--out udpout:127.0.0.1:14540 --state-dir DIR [--serial /dev/pts/N --baud 57600]
[--home LAT LON ALT] [--controller asmc|smc|asmc_thesis|asmc_fixed] [--signing-key FILE]
[--sensors ideal|mocap|gps|rtk]``.

``--sensors``: ``ideal`` flies on the truth messages (HIL_STATE_QUATERNION + LOCAL_POSITION_NED,
pass-through estimator); any other profile flies on HIL_SENSOR (the step trigger), HIL_GPS and
ODOMETRY only, through ``firmware_py.modules.estimator.FusionEstimator`` (``docs/sensors.md``).

This module only owns devices: the HIL socket (``--sim udp:HOST:PORT``: this process listens, the
plant sends to it; ``--sim tcp:HOST:4560``: this process connects to a simulator listening there,
as PX4's SITL does, ``firmware_py.hal.tcp_hil``), the GCS links, and the wall clock. What runs on
a step -- task table, estimator, commander, navigator, controllers, mixer -- is
:class:`firmware_py.runtime.FlightStack`, the same object the in-process simulator (``sitl.sim``)
drives.

One step (PX4 simulator interface, lockstep)
--------------------------------------------
1. Wait on the HIL socket for the plant's step datagram: HIL_SENSOR, [HIL_GPS],
   LOCAL_POSITION_NED, HIL_STATE_QUATERNION (the trigger; its ``time_usec`` is the step's time).
2. ``FlightStack.step(time_usec)``: estimator, due tasks, HIL_ACTUATOR_CONTROLS right after the
   attitude task (same ``time_usec``), GCS service every 8 steps (see ``firmware_py.runtime``).
A re-sent step (same ``time_usec``) is answered with the previous packet and runs no task; an
older ``time_usec`` is dropped (time never goes backwards).

Without sensor data (before the first step, or when the plant stopped) the loop wakes at least
every 20 ms of wall time and calls ``FlightStack.idle``: GCS links served, a heartbeat every wall
second, and the sensor-timeout failsafe after ``FS_SENSOR_TOUT`` wall seconds without a step.

Home: ``--home`` if given, else the first HIL_GPS with a 3D fix; the Vehicle is created then.
State: ``--state-dir`` holds ``params.json`` (ParamStore) and the mission, plus
``task_stats.json`` written at exit. SIGTERM/SIGINT: clean exit, code 0.

MAVLink 2 signing (``docs/security.md``): the key is ``--signing-key FILE`` if given (64 hex
digits, or a passphrase whose SHA-256 is the key, as MAVProxy's), else ``signing.key`` of the
state directory if present (written there by SETUP_SIGNING), else signing is off. Every GCS link
signs with it; ``firmware_py.modules.security`` decides what unsigned traffic may do.
"""

from __future__ import annotations

import argparse
import importlib
import json
import select
import signal
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import mavlink_defs
from firmware_py.hal import HalError, HilMotorOutput, HilSensorInput, MavLink, UdpHilLink, tcp_hil, wall_s
from firmware_py.lib.scheduler import format_stats
from firmware_py.modules import security
from firmware_py.params import ParamStore
from firmware_py.params.table import TABLE
from firmware_py.runtime import FlightStack

IDLE_WAKE_S = 0.02


class _Stop:
    flag = False


class Firmware:
    """The SITL HAL (HIL socket, GCS links, wall clock) around a FlightStack; :meth:`run` loops."""

    def __init__(self, *, sim_device: str, out_devices: list[str], state_dir: Path,
                 home: tuple[float, float, float] | None = None, controller_name: str | None = None,
                 baud: int = 57600, vehicle_class: str = "firmware_py.modules.vehicle:Vehicle",
                 signing_key_file: Path | None = None, log=sys.stderr, sensors: str = "ideal") -> None:
        self.log = log
        self.state_dir = Path(state_dir)
        self.state_dir.mkdir(parents=True, exist_ok=True)
        self.params = ParamStore(TABLE, self.state_dir / "params.json")
        for w in self.params.warnings:
            print(f"firmware: params: {w}", file=log, flush=True)
        sysid = self.params.get_int("SYSID_THISMAV")
        dialect = mavlink_defs.load_dialect()
        mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)
        if sim_device.startswith("tcp:"):  # PX4's way: a TCP client of the simulator (port 4560)
            self.hil = tcp_hil.connect(sim_device, mav=mav,
                                       on_wait=lambda t: print(f"firmware: {t}", file=log, flush=True))
        else:
            self.hil = UdpHilLink(sim_device, mav=mav)
        self.motors = HilMotorOutput(self.hil, self.params.get("MOT_OMEGA_MAX"))
        self.links: list[Any] = []
        try:
            for i, dev in enumerate(out_devices):
                self.links.append(MavLink(dev, link_id=i, source_system=sysid, baud=baud))
        except HalError:
            self.close()
            raise
        # ideal: the truth messages (pass-through); any other profile: raw sensors only (fusion)
        self.sensors = HilSensorInput(home, raw=sensors != "ideal")
        self.security = self._make_security(signing_key_file)
        mod_name, _, cls_name = vehicle_class.partition(":")
        vehicle_cls = getattr(importlib.import_module(mod_name), cls_name)
        self.stack = FlightStack(params=self.params, sensors=self.sensors, motors=self.motors,
                                 links=self.links, state_dir=self.state_dir, home=home,
                                 controller_name=controller_name, wall_clock=wall_s,
                                 vehicle_factory=vehicle_cls, log=log, security=self.security,
                                 estimator="passthrough" if sensors == "ideal" else "fusion",
                                 start_without_home=True)
        self.backwards = 0

    def _make_security(self, key_file: Path | None) -> security.Security:
        key_path = self.state_dir / security.KEY_FILE_NAME
        try:
            if key_file is not None:
                key, self.key_source = security.load_key_file(key_file), str(key_file)
            elif key_path.exists():
                key, self.key_source = security.load_key_file(key_path), str(key_path)
            else:
                key, self.key_source = None, ""
        except security.KeyFileError:
            self.close()
            raise

        streams: dict = {}  # one replay window for all links

        def configure(k: bytes | None, ts: int, allow_unsigned: bool) -> None:
            for link in self.links:
                link.set_signing_key(k, ts, allow_unsigned_listeners=allow_unsigned, streams=streams)

        sec = security.Security(self.params, key=key, key_path=key_path, configure_links=configure,
                                wall_clock=wall_s)
        if key is not None:
            sec.apply()
        return sec

    @property
    def vehicle(self):
        return self.stack.vehicle

    def _say(self, text: str) -> None:
        self.stack.say(text)

    def run(self, stop: _Stop) -> int:
        hil = self.hil
        sensors = self.sensors
        stack = self.stack
        last_t: int | None = None
        while not stop.flag:
            if stack.upload_in_progress:
                self._serve_transfer_until_hil(IDLE_WAKE_S)
            msgs = hil.recv(IDLE_WAKE_S)
            now_w = wall_s()
            trig = None
            for m in msgs:
                t = sensors.update(m)
                if t is not None:
                    trig = t
            if trig is not None:
                if last_t is None or trig >= last_t:
                    stack.note_sensor_data(now_w)
                if last_t is not None and trig == last_t:
                    self.motors.resend()
                elif last_t is not None and trig < last_t:
                    if self.backwards == 0:
                        self._say(f"plant time went backwards ({trig} us < {last_t} us): ignored")
                    self.backwards += 1
                elif stack.step(trig):
                    last_t = trig
                continue
            stack.idle(now_w)  # no step arrived within IDLE_WAKE_S
        return 0

    def _serve_transfer_until_hil(self, timeout_s: float) -> None:
        """While waiting for the plant's next step during an upload, answer mission messages the
        moment they arrive (select on the HIL and the GCS sockets)."""
        gcs_fds = [fd for fd in (getattr(link.conn, "fd", None) for link in self.links) if fd is not None]
        if not gcs_fds:
            return
        hil_fd = self.hil.fileno()
        end = wall_s() + timeout_s
        while True:
            left = end - wall_s()
            if left <= 0:
                return
            ready, _, _ = select.select([hil_fd, *gcs_fds], [], [], left)
            if not ready or hil_fd in ready:
                return
            self.stack.service_mission_transfer(wall_s())

    def write_stats(self) -> Path:
        p = self.state_dir / "task_stats.json"
        recs = [asdict(r) for r in self.stack.scheduler.stats()]
        p.write_text(json.dumps({"steps": self.stack.steps, "sim_time_s": self.stack.now_us * 1e-6,
                                 "tasks": recs}, indent=1))
        return p

    def close(self) -> None:
        for link in self.links:
            link.close()
        self.hil.close()


def build_arg_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m firmware_py", description="ASMC quadcopter firmware (SITL)")
    ap.add_argument("--sim", required=True,
                    help="HIL link to the plant: udp:HOST:PORT (this process listens) or tcp:HOST:PORT "
                         "(this process connects to a simulator listening there, as PX4 does on 4560)")
    ap.add_argument("--out", action="append", default=None,
                    help="GCS link (pymavlink connection string), repeatable; default udpout:127.0.0.1:14550 "
                         "and udpout:127.0.0.1:14540")
    ap.add_argument("--serial", default=None, help="extra GCS link on a serial device (pyserial)")
    ap.add_argument("--baud", type=int, default=57600, help="serial baud rate (default 57600)")
    ap.add_argument("--state-dir", required=True, help="directory for params.json, mission, task_stats.json")
    ap.add_argument("--home", type=float, nargs=3, default=None, metavar=("LAT", "LON", "ALT"),
                    help="home (deg, deg, m AMSL); default: the first HIL_GPS fix")
    ap.add_argument("--controller", default=None, help="control law (default from parameter CTL_TYPE)")
    ap.add_argument("--signing-key", default=None, metavar="FILE",
                    help="MAVLink 2 signing key file (64 hex digits or a passphrase); default: "
                         "STATE_DIR/signing.key if present, else no signing")
    ap.add_argument("--sensors", choices=("ideal", "mocap", "gps", "rtk"), default="ideal",
                    help="the plant's sensor profile: ideal = fly on the truth messages (pass-through "
                         "estimator); otherwise on HIL_SENSOR, HIL_GPS and ODOMETRY only (fusion estimator)")
    ap.add_argument("--vehicle-class", default="firmware_py.modules.vehicle:Vehicle", help=argparse.SUPPRESS)
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_arg_parser().parse_args(argv)
    outs = a.out if a.out else ["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540"]
    if a.serial:
        outs = [*outs, a.serial]
    stop = _Stop()

    def on_signal(_sig, _frm):
        stop.flag = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        fw = Firmware(sim_device=a.sim, out_devices=outs, state_dir=Path(a.state_dir),
                      home=tuple(a.home) if a.home else None, controller_name=a.controller, baud=a.baud,
                      vehicle_class=a.vehicle_class, sensors=a.sensors,
                      signing_key_file=Path(a.signing_key) if a.signing_key else None)
    except (HalError, ValueError, OSError, ImportError) as e:
        print(f"firmware: error: {e}", file=sys.stderr)
        return 2
    fw._say(f"HIL on {a.sim} (port {fw.hil.port}); GCS links: {', '.join(outs)}")
    sec = fw.security
    ro = "allowed" if sec.allow_unsigned_read() else "refused"
    sig = (f"signing on (key from {fw.key_source}), unsigned read-only {ro}" if sec.signing_on
           else "signing off")
    fw._say(sig + (f"; control only from GCS sysid {sec.gcs_sysid()}" if sec.gcs_sysid() else ""))
    try:
        rc = fw.run(stop)
    finally:
        try:
            fw.write_stats()
        except OSError:
            pass
        fw._say(f"stopped after {fw.stack.steps} steps, sim time {fw.stack.now_us * 1e-6:.3f} s\n"
                f"{format_stats(fw.stack.scheduler.stats())}")
        fw.close()
    return rc


if __name__ == "__main__":
    sys.exit(main())
