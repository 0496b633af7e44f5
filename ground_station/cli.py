"""`asmc-gcs` / `python -m ground_station`: the ground station's command line.

Subcommands
-----------
upload FILE | download OUT | clear          mission protocol (missionfile + mission_client)
fly FILE --log PATH                         upload, verify, arm, AUTO, watch, log, summary
log OUT                                     record a link to a .tlog until Ctrl-C / --duration
replay LOG --out CONN [--speed N] [--start-s S]   re-send a log with its timing
report LOG --out DIR                        figures + summary.json + summary.md
params list | get NAME | set NAME VALUE     parameter protocol

Common options (before or after the subcommand): --connect CONN (pymavlink connection string,
default udpin:0.0.0.0:14550; a serial device with --baud), --json, -q, --timeout S.

Exit codes: 0 success; 1 the mission did not complete; 2 bad input (usage, mission file, log);
3 link problem (no vehicle heartbeat, no reply within the time-out: the message names the
endpoint and what was expected); 4 the vehicle refused (mission ACK, COMMAND_ACK, parameter);
130 interrupted (Ctrl-C; during `fly` after arming the vehicle is first told to RTL or LAND).
Every error is one line on stderr ("asmc-gcs: error: ..."); with --json a JSON object
{"ok": false, "error": ..., "exit_code": ...} goes to stdout as well.

Vehicle identity: an ArduPilot-identity vehicle (MAV_AUTOPILOT_ARDUPILOTMEGA, ArduCopter custom
modes AUTO=3, RTL=6, LAND=9), mission item 0 = home. A `.plan` is uploaded with its
plannedHomePosition inserted as item 0 (missionfile.with_home) and downloaded the inverse way.

The ground station sends its own HEARTBEAT (MAV_TYPE_GCS) at 1 Hz from a thread while it talks to
the vehicle, so the vehicle's GCS failsafe stays quiet and udpout/tcp peers learn our address.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import struct
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

EXIT_OK = 0
EXIT_MISSION_FAILED = 1
EXIT_USAGE = 2
EXIT_LINK = 3
EXIT_REFUSED = 4
EXIT_INTERRUPTED = 130

GCS_SYSID = 255
GCS_COMPID = 190
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MSG_ID_HOME_POSITION = 242
#: Messages the report is built from, streamed at --telemetry-hz during `fly` (ids: common.xml and
#: the project dialect): ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ASMC_STATUS, ROTOR_STATUS.
REPORT_STREAMS = {
    "ATTITUDE": 30,
    "LOCAL_POSITION_NED": 32,
    "GLOBAL_POSITION_INT": 33,
    "ASMC_STATUS": 46000,
    "ROTOR_STATUS": 46001,
}
MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
}
COPTER_AUTO, COPTER_RTL, COPTER_LAND = 3, 6, 9
MAV_DATA_STREAM_ALL = 0
MAV_PARAM_TYPE_REAL32 = 9

DEFAULT_CONNECT = "udpin:0.0.0.0:14550"


class CliError(Exception):
    """A failure reported as one line with an exit code."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


# --------------------------------------------------------------------------- output
@dataclass(frozen=True)
class Out:
    json: bool
    quiet: bool

    def line(self, text: str) -> None:
        if not self.quiet and not self.json:
            print(text, flush=True)

    def info(self, text: str) -> None:
        if not self.quiet:
            print(text, file=sys.stderr, flush=True)


class ProgressBar:
    """A one-line progress bar on stderr (only when stderr is a terminal and not -q)."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label = label
        self.enabled = enabled and sys.stderr.isatty()
        self.shown = False

    def __call__(self, done: float, total: float, extra: str = "") -> None:
        if not self.enabled:
            return
        frac = 0.0 if total <= 0 else min(1.0, max(0.0, done / total))
        n = int(frac * 30)
        sys.stderr.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {frac * 100:5.1f}% {extra}\x1b[K")
        sys.stderr.flush()
        self.shown = True

    def done(self) -> None:
        if self.shown:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self.shown = False


# --------------------------------------------------------------------------- link
def _big_receive_buffer(master) -> None:
    """Ask for a 4 MiB UDP receive buffer: a SITL running many times faster than real time streams
    telemetry in bursts that overflow the default buffer of a busy machine (lost packets, lost
    MISSION_ITEM_REACHED events). Serial and TCP links are left alone."""
    import socket

    sock = getattr(master, "port", None)
    if isinstance(sock, socket.socket) and sock.type == socket.SOCK_DGRAM:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        except OSError:
            pass


class Vehicle:
    """A pymavlink connection to one vehicle, with our heartbeat and request helpers."""

    def __init__(self, conn: str, *, baud: int, timeout_s: float, out: Out) -> None:
        import mavlink_defs

        self.conn_str = conn
        self.timeout_s = timeout_s
        self.out = out
        try:
            self.master = mavlink_defs.mavlink_connection(
                conn, baud=baud, source_system=GCS_SYSID, source_component=GCS_COMPID, autoreconnect=False
            )
        except Exception as exc:  # serial.SerialException, OSError, socket.gaierror ...
            raise CliError(f"{conn}: cannot open link ({_one_line(exc)})", EXIT_LINK) from None
        _big_receive_buffer(self.master)
        self.sysid = 1
        self.compid = 1
        self._hb_stop = threading.Event()
        self._hb_thread: threading.Thread | None = None
        self.last_vehicle_hb = 0.0

    def close(self) -> None:
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        try:
            self.master.close()
        except Exception:
            pass

    def send_heartbeat(self) -> None:
        try:
            self.master.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)
        except OSError:
            pass  # udpin before the peer is known, or a serial hiccup: the next one will do

    def _heartbeats(self) -> None:
        while not self._hb_stop.wait(1.0):
            self.send_heartbeat()

    def wait_vehicle(self) -> None:
        """Wait for a vehicle HEARTBEAT; start sending ours at 1 Hz."""
        deadline = time.monotonic() + self.timeout_s
        next_hb = 0.0
        while True:
            now = time.monotonic()
            if now >= deadline:
                raise CliError(
                    f"{self.conn_str}: no HEARTBEAT from a vehicle within {self.timeout_s:g} s "
                    "(expected an autopilot sending to this endpoint)",
                    EXIT_LINK,
                )
            if now >= next_hb:
                self.send_heartbeat()
                next_hb = now + 1.0
            m = self.master.recv_match(type="HEARTBEAT", blocking=True, timeout=min(0.25, deadline - now))
            if m is not None and m.type != MAV_TYPE_GCS and m.autopilot != MAV_AUTOPILOT_INVALID:
                self.sysid, self.compid = m.get_srcSystem(), m.get_srcComponent()
                self.master.target_system, self.master.target_component = self.sysid, self.compid
                self.last_vehicle_hb = time.monotonic()
                break
        self._hb_thread = threading.Thread(target=self._heartbeats, name="gcs-heartbeat", daemon=True)
        self._hb_thread.start()

    def from_vehicle(self, m: Any) -> bool:
        if m.get_srcSystem() != self.sysid:
            return False
        ts = getattr(m, "target_system", 0)
        return ts in (0, GCS_SYSID)

    def wait(self, types: Sequence[str], accept: Callable[[Any], bool], timeout_s: float) -> Any | None:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.master.recv_match(type=list(types), blocking=True, timeout=min(left, 0.25))
            if m is not None and self.from_vehicle(m) and accept(m):
                return m

    def command(
        self, cmd: int, params: Sequence[float], *, what: str, retries: int = 3, timeout_s: float = 1.5
    ) -> int:
        """COMMAND_LONG with re-send (confirmation + 1) until a final COMMAND_ACK; returns result."""
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(retries + 1):
            self.master.mav.command_long_send(self.sysid, self.compid, cmd, confirmation, *p)
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                ack = self.wait(["COMMAND_ACK"], lambda m: m.command == cmd, deadline - time.monotonic())
                if ack is None:
                    break
                if ack.result == MAV_RESULT_IN_PROGRESS:
                    deadline = time.monotonic() + timeout_s
                    continue
                return int(ack.result)
        raise CliError(
            f"{self.conn_str}: no COMMAND_ACK for {what} from {self.sysid}/{self.compid} after "
            f"{retries + 1} attempts of {timeout_s:g} s",
            EXIT_LINK,
        )

    def set_mode(self, custom_mode: int, name: str) -> int:
        return self.command(
            MAV_CMD_DO_SET_MODE, [MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode], what=f"DO_SET_MODE {name}"
        )

    # parameters
    def param_get(self, name: str) -> Any:
        for _ in range(3):
            self.master.mav.param_request_read_send(self.sysid, self.compid, name.encode("ascii"), -1)
            m = self.wait(["PARAM_VALUE"], lambda m: m.param_id == name, self.timeout_s / 3)
            if m is not None:
                return m
        raise CliError(
            f"{self.conn_str}: no PARAM_VALUE for {name} from {self.sysid}/{self.compid} within "
            f"{self.timeout_s:g} s (unknown parameter?)",
            EXIT_LINK,
        )

    def param_set(self, name: str, value: float) -> Any:
        current = self.param_get(name)
        for _ in range(3):
            self.master.mav.param_set_send(
                self.sysid, self.compid, name.encode("ascii"), value, current.param_type
            )
            m = self.wait(["PARAM_VALUE"], lambda m: m.param_id == name, self.timeout_s / 3)
            if m is not None:
                if _f32(m.param_value) != _f32(value):
                    raise CliError(
                        f"{self.conn_str}: vehicle refused {name} = {value:g}, kept {m.param_value:g}",
                        EXIT_REFUSED,
                    )
                return m
        raise CliError(
            f"{self.conn_str}: no PARAM_VALUE after PARAM_SET {name} within {self.timeout_s:g} s", EXIT_LINK
        )

    def param_list(self, progress: ProgressBar) -> dict[str, float]:
        self.master.mav.param_request_list_send(self.sysid, self.compid)
        values: dict[int, tuple[str, float]] = {}
        total: int | None = None
        idle_s = self.timeout_s
        asked_again = 0
        while True:
            m = self.wait(["PARAM_VALUE"], lambda m: True, idle_s if total is None else 1.0)
            if m is None:
                if total is None:
                    raise CliError(
                        f"{self.conn_str}: no PARAM_VALUE after PARAM_REQUEST_LIST within "
                        f"{self.timeout_s:g} s",
                        EXIT_LINK,
                    )
                missing = [i for i in range(total) if i not in values]
                if not missing:
                    break
                if asked_again >= 3:
                    raise CliError(
                        f"{self.conn_str}: parameter list incomplete: {len(missing)} of {total} "
                        f"missing (first index {missing[0]})",
                        EXIT_LINK,
                    )
                asked_again += 1
                for i in missing:
                    self.master.mav.param_request_read_send(self.sysid, self.compid, b"", i)
                continue
            total = int(m.param_count)
            if 0 <= m.param_index < total:
                values[int(m.param_index)] = (m.param_id, float(m.param_value))
            progress(len(values), total)
            if len(values) >= total:
                break
        progress.done()
        return {name: v for _i, (name, v) in sorted(values.items())}


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


# --------------------------------------------------------------------------- mission files
def load_mission(path: str) -> list[Any]:
    """Read and validate a WPL or .plan file; returns the items to upload (home = item 0)."""
    from ground_station import missionfile as mf

    p = Path(path)
    try:
        if p.suffix.lower() == ".plan":
            items, home = mf.read_plan(p)
            if home is None:
                raise CliError(
                    f"{p}: mission.plannedHomePosition missing; the vehicle takes item 0 as home", EXIT_USAGE
                )
            return mf.with_home(items, home)
        return mf.read_wpl(p)
    except mf.MissionFileError as exc:
        raise CliError(str(exc), EXIT_USAGE) from None


def save_mission(path: str, items: list[Any]) -> None:
    from ground_station import missionfile as mf

    p = Path(path)
    try:
        if p.suffix.lower() == ".plan":
            rest, home = mf.split_home(items)
            mf.write_plan(p, rest, home)
        else:
            mf.write_wpl(p, items)
    except OSError as exc:
        raise CliError(f"{p}: cannot write ({exc.strerror})", EXIT_USAGE) from None
    except mf.MissionFileError as exc:
        raise CliError(str(exc), EXIT_USAGE) from None


def same_item(a: Any, b: Any) -> str | None:
    """None if the downloaded item b equals the uploaded a (float32 params, 1e-7 deg), else why not."""
    for k in ("frame", "command", "autocontinue"):
        if getattr(a, k) != getattr(b, k):
            return f"{k} {getattr(b, k)} != {getattr(a, k)}"
    for k in ("param1", "param2", "param3", "param4", "z"):
        u, v = _f32(getattr(a, k)), _f32(getattr(b, k))
        if not ((math.isnan(u) and math.isnan(v)) or u == v):
            return f"{k} {v!r} != {u!r}"
    for k in ("x", "y"):
        u, v = getattr(a, k), getattr(b, k)
        if math.isnan(u):
            u = 0.0
        if not abs(u - v) <= 1.5e-7 * max(1.0, abs(u)):
            return f"{k} {v!r} != {u!r}"
    return None


def _mission_call(fn: Callable[[], Any]) -> Any:
    from ground_station.mission_client import MissionProtocolError

    try:
        return fn()
    except MissionProtocolError as exc:
        msg = str(exc)
        raise CliError(msg, EXIT_REFUSED if " refused " in msg else EXIT_LINK) from None
    except ValueError as exc:
        raise CliError(str(exc), EXIT_USAGE) from None


def do_upload(v: Vehicle, items: list[Any], out: Out) -> int:
    from ground_station.mission_client import upload_mission

    bar = ProgressBar("upload", not out.quiet)
    try:
        return _mission_call(
            lambda: upload_mission(
                v.master,
                items,
                target_system=v.sysid,
                target_component=v.compid,
                progress=lambda d, t: bar(d, t, f"{d}/{t} items"),
            )
        )
    finally:
        bar.done()


def do_download(v: Vehicle, out: Out) -> list[Any]:
    from ground_station.mission_client import download_mission

    bar = ProgressBar("download", not out.quiet)
    try:
        return _mission_call(
            lambda: download_mission(
                v.master,
                target_system=v.sysid,
                target_component=v.compid,
                progress=lambda d, t: bar(d, t, f"{d}/{t} items"),
            )
        )
    finally:
        bar.done()


# --------------------------------------------------------------------------- commands
def cmd_upload(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    items = load_mission(args.file)
    v = open_vehicle(args, out)
    try:
        opaque = do_upload(v, items, out)
    finally:
        v.close()
    out.line(f"uploaded {len(items)} items from {args.file} to {args.connect} (mission id {opaque})")
    return {"ok": True, "items": len(items), "mission_id": opaque}


def cmd_download(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    v = open_vehicle(args, out)
    try:
        items = do_download(v, out)
    finally:
        v.close()
    if not items:
        raise CliError(
            f"{args.connect}: the vehicle has no mission (MISSION_COUNT 0); {args.out} not written",
            EXIT_REFUSED,
        )
    save_mission(args.out, items)
    out.line(f"downloaded {len(items)} items from {args.connect} to {args.out}")
    return {"ok": True, "items": len(items), "file": args.out}


def cmd_clear(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    from ground_station.mission_client import clear_mission

    v = open_vehicle(args, out)
    try:
        _mission_call(lambda: clear_mission(v.master, target_system=v.sysid, target_component=v.compid))
    finally:
        v.close()
    out.line(f"cleared the mission on {args.connect}")
    return {"ok": True}


def cmd_params(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    v = open_vehicle(args, out)
    try:
        if args.action == "list":
            values = v.param_list(ProgressBar("params", not out.quiet))
            for name, val in values.items():
                out.line(f"{name:<16} {val:g}")
            return {"ok": True, "params": values}
        if args.action == "get":
            m = v.param_get(args.name)
            out.line(f"{m.param_id} = {m.param_value:g}")
            return {"ok": True, "name": m.param_id, "value": m.param_value}
        try:
            value = float(args.value)
        except ValueError:
            raise CliError(
                f"params set {args.name}: value '{args.value}' is not a number", EXIT_USAGE
            ) from None
        if not math.isfinite(value):
            raise CliError(f"params set {args.name}: value must be finite, got {args.value}", EXIT_USAGE)
        m = v.param_set(args.name, value)
        out.line(f"{m.param_id} = {m.param_value:g}")
        return {"ok": True, "name": m.param_id, "value": m.param_value}
    finally:
        v.close()


def cmd_log(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    import mavlink_defs
    from ground_station.tlog import TlogError, TlogWriter, record_link

    try:
        writer = TlogWriter(args.out)
    except TlogError as exc:
        raise CliError(str(exc), EXIT_USAGE) from None
    try:
        master = mavlink_defs.mavlink_connection(
            args.connect,
            baud=args.baud,
            source_system=GCS_SYSID,
            source_component=GCS_COMPID,
            autoreconnect=False,
        )
    except Exception as exc:
        writer.close()
        raise CliError(f"{args.connect}: cannot open link ({_one_line(exc)})", EXIT_LINK) from None
    _big_receive_buffer(master)
    record_link(master, writer)
    out.info(f"logging {args.connect} to {args.out} (Ctrl-C to stop)")
    t_end = None if args.duration is None else time.monotonic() + args.duration
    last_rx = time.monotonic()
    interrupted = False
    try:
        while t_end is None or time.monotonic() < t_end:
            m = master.recv_match(blocking=True, timeout=0.2)
            if m is not None:
                last_rx = time.monotonic()
            elif args.idle_timeout is not None and time.monotonic() - last_rx > args.idle_timeout:
                break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        writer.close()
        master.close()
    out.line(f"logged {writer.count} packets to {args.out}")
    if interrupted:
        raise CliError(f"interrupted; {writer.count} packets logged to {args.out}", EXIT_INTERRUPTED)
    return {"ok": True, "packets": writer.count, "file": args.out}


def _packet_sysid(packet: bytes) -> int:
    return packet[5] if packet[0] == 0xFD else packet[3]


def cmd_replay(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    import mavlink_defs
    from ground_station.tlog import TlogError, read_tlog

    if not (args.speed > 0 and math.isfinite(args.speed)):
        raise CliError(f"replay: --speed must be > 0, got {args.speed}", EXIT_USAGE)
    try:
        records = list(read_tlog(args.log))
    except TlogError as exc:
        raise CliError(str(exc), EXIT_USAGE) from None
    if not records:
        raise CliError(f"{args.log}: no packets in the log", EXIT_USAGE)
    if not args.all:
        records = [r for r in records if _packet_sysid(r.packet) != GCS_SYSID]
    t_first = records[0].t_us
    start_us = t_first + int(args.start_s * 1e6)
    records = [r for r in records if r.t_us >= start_us]
    if not records:
        raise CliError(f"{args.log}: nothing after --start-s {args.start_s:g} s", EXIT_USAGE)
    try:
        link = mavlink_defs.mavlink_connection(
            args.out,
            baud=args.baud,
            source_system=GCS_SYSID,
            source_component=GCS_COMPID,
            autoreconnect=False,
        )
    except Exception as exc:
        raise CliError(f"{args.out}: cannot open link ({_one_line(exc)})", EXIT_LINK) from None
    span_s = (records[-1].t_us - start_us) * 1e-6
    bar = ProgressBar("replay", not out.quiet)
    t0 = time.monotonic()
    sent = 0
    try:
        for i, r in enumerate(records):
            due = t0 + (r.t_us - start_us) * 1e-6 / args.speed
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            try:
                link.write(r.packet)
            except OSError as exc:
                raise CliError(f"{args.out}: cannot send ({_one_line(exc)})", EXIT_LINK) from None
            sent += 1
            if i % 50 == 0 or i == len(records) - 1:
                pos = (r.t_us - t_first) * 1e-6
                bar(pos - args.start_s, span_s, f"{pos:7.1f} s, {sent} packets")
    except KeyboardInterrupt:
        bar.done()
        raise CliError(f"interrupted after {sent} packets", EXIT_INTERRUPTED) from None
    finally:
        link.close()
    bar.done()
    out.line(f"replayed {sent} packets ({span_s:.1f} s of log at {args.speed:g}x) to {args.out}")
    return {"ok": True, "packets": sent, "log_span_s": span_s}


def cmd_report(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    from ground_station.report import ReportError, read_log, write_report
    from ground_station.tlog import TlogError

    try:
        rec = read_log(args.log)
        summary = write_report(rec, args.out, source=str(args.log))
    except (ReportError, TlogError) as exc:
        raise CliError(str(exc), EXIT_USAGE) from None
    out.line(
        f"report written to {args.out}: {', '.join(summary['figures'] + ['summary.json', 'summary.md'])}"
    )
    return {"ok": True, "out": str(args.out), "summary": summary}


# --------------------------------------------------------------------------- fly
def request_report_streams(v: Vehicle, rate_hz: float, out: Out) -> None:
    """Ask for HOME_POSITION once (the report's origin: the vehicle's home, not the mission's item
    0) and for the report's streams at `rate_hz` of vehicle time. A vehicle that refuses keeps
    its own rates; the report then works with those (a note says so)."""
    res = v.command(MAV_CMD_REQUEST_MESSAGE, [MSG_ID_HOME_POSITION], what="REQUEST_MESSAGE HOME_POSITION")
    if res != MAV_RESULT_ACCEPTED:
        out.info(f"note: HOME_POSITION request answered {MAV_RESULT_NAMES.get(res, res)}; report uses item 0")
    for name, msg_id in REPORT_STREAMS.items():
        res = v.command(
            MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id, 1e6 / rate_hz], what=f"SET_MESSAGE_INTERVAL {name}"
        )
        if res != MAV_RESULT_ACCEPTED:
            out.info(f"note: {name} at {rate_hz:g} Hz answered {MAV_RESULT_NAMES.get(res, res)}")


def cmd_fly(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    from ground_station.geo import ne_from_geo
    from ground_station.report import (
        NAV_PARAM_DEFAULTS,
        FlightRecord,
        analyse,
        mode_name,
        summary_lines,
        write_report,
    )
    from ground_station.tlog import TlogError, TlogWriter, record_link

    if not (math.isfinite(args.telemetry_hz) and 0.0 < args.telemetry_hz <= 400.0):
        raise CliError(f"fly: --telemetry-hz must be in (0, 400], got {args.telemetry_hz:g}", EXIT_USAGE)
    items = load_mission(args.file)
    try:
        writer = TlogWriter(args.log)
    except TlogError as exc:
        raise CliError(str(exc), EXIT_USAGE) from None
    rec = FlightRecord()
    v: Vehicle | None = None
    armed_by_us = False
    try:
        v = open_vehicle(args, out, wait=False)
        record_link(v.master, writer)
        v.master.message_hooks.append(lambda _c, m: rec.feed(m, time.time()))
        v.wait_vehicle()
        rec.uploaded = list(items)
        v.master.mav.request_data_stream_send(v.sysid, v.compid, MAV_DATA_STREAM_ALL, 10, 1)
        request_report_streams(v, args.telemetry_hz, out)
        for name in NAV_PARAM_DEFAULTS:
            try:
                v.param_get(name)  # logged: the report rebuilds the reference with them
            except CliError:
                out.info(f"note: vehicle did not report {name}; the report uses the firmware default")
        do_upload(v, items, out)
        got = do_download(v, out)
        if len(got) != len(items):
            raise CliError(
                f"{args.connect}: verify failed: vehicle has {len(got)} items, uploaded {len(items)}",
                EXIT_REFUSED,
            )
        for a, b in zip(items, got):
            why = same_item(a, b)
            if why is not None:
                raise CliError(f"{args.connect}: verify failed: item {b.seq}: {why}", EXIT_REFUSED)
        out.info(f"mission of {len(items)} items uploaded and verified")

        deadline = time.monotonic() + args.arm_timeout
        while True:
            res = v.command(MAV_CMD_COMPONENT_ARM_DISARM, [1.0], what="arm")
            if res == MAV_RESULT_ACCEPTED:
                break
            if time.monotonic() >= deadline:
                last = next((t for _t, t in reversed(rec.statustext)), "")
                raise CliError(
                    f"{args.connect}: arming refused ({MAV_RESULT_NAMES.get(res, res)}) for "
                    f"{args.arm_timeout:g} s{': ' + last if last else ''}",
                    EXIT_REFUSED,
                )
            time.sleep(1.0)
        armed_by_us = True
        res = v.set_mode(COPTER_AUTO, "AUTO")
        if res != MAV_RESULT_ACCEPTED:
            raise CliError(
                f"{args.connect}: mode AUTO refused ({MAV_RESULT_NAMES.get(res, res)})", EXIT_REFUSED
            )
        res = v.command(MAV_CMD_MISSION_START, [0.0, 0.0], what="MISSION_START")
        if res != MAV_RESULT_ACCEPTED:
            out.info(
                f"note: MISSION_START answered {MAV_RESULT_NAMES.get(res, res)} (AUTO starts the mission)"
            )
        out.info("armed, AUTO: flying")

        home = items[0]
        t_status = 0.0
        last_hb = time.monotonic()
        seen_armed = False
        bar = ProgressBar("fly", not out.quiet)
        nav_total = len(items) - 1
        while True:
            m = v.master.recv_match(blocking=True, timeout=0.2)
            now = time.monotonic()
            if m is not None and m.get_type() == "HEARTBEAT" and m.get_srcSystem() == v.sysid:
                last_hb = now
                armed = bool(m.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
                seen_armed = seen_armed or armed
                if seen_armed and not armed:
                    break
            if now - last_hb > args.link_lost_s:
                raise CliError(
                    f"{args.connect}: no HEARTBEAT from {v.sysid}/{v.compid} for {args.link_lost_s:g} s "
                    "(link lost during the flight)",
                    EXIT_LINK,
                )
            if (
                args.max_flight_s is not None
                and rec.t_vehicle_s is not None
                and rec.heartbeats
                and rec.t_vehicle_s - rec.heartbeats[0][0] > args.max_flight_s
            ):
                raise CliError(f"flight exceeded --max-flight-s {args.max_flight_s:g} s", EXIT_MISSION_FAILED)
            if now - t_status >= (0.25 if bar.enabled else 2.0) and rec.gpos:
                t_status = now
                seq = rec.current[-1][1] if rec.current else 0
                _t, lat, lon, rel = rec.gpos[-1]
                dist = float("nan")
                if 0 < seq < len(items):
                    tgt = items[seq]
                    if tgt.frame in (0, 3, 5, 6) and (tgt.x or tgt.y):
                        n, e = ne_from_geo(lat, lon, tgt.x, tgt.y)
                        up_t = tgt.z - home.z if tgt.frame in (0, 5) else tgt.z
                        dist = math.sqrt(n * n + e * e + (rel - up_t) ** 2)
                mode = mode_name(rec.heartbeats[-1][1]) if rec.heartbeats else "?"
                text = f"item {seq}/{nav_total} dist {dist:5.1f} m alt {rel:5.1f} m mode {mode}"
                if bar.enabled:
                    bar(max(0, seq - 1), nav_total, text)
                else:
                    out.info(text)
        bar.done()
    except KeyboardInterrupt:
        if v is not None and armed_by_us:
            mode, name = (COPTER_LAND, "LAND") if args.on_interrupt == "land" else (COPTER_RTL, "RTL")
            try:
                res = v.set_mode(mode, name)
                answer = MAV_RESULT_NAMES.get(res, str(res))
            except CliError as exc:
                answer = str(exc)
            writer.close()
            v.close()
            raise CliError(
                f"interrupted: asked the vehicle to {name} ({answer}); log in {args.log}", EXIT_INTERRUPTED
            ) from None
        writer.close()
        if v is not None:
            v.close()
        raise CliError(f"interrupted before arming; log in {args.log}", EXIT_INTERRUPTED) from None
    except BaseException:
        writer.close()
        if v is not None:
            v.close()
        raise
    # drain a little so the final events (MISSION_ITEM_REACHED, STATUSTEXT) are logged
    t_drain = time.monotonic() + 0.5
    while time.monotonic() < t_drain:
        v.master.recv_match(blocking=True, timeout=0.1)
    writer.close()
    v.close()
    summary = analyse(rec, source=str(args.log)).summary
    if args.report is not None:
        summary = write_report(rec, args.report, source=str(args.log))
    for ln in summary_lines(summary):
        out.line(ln)
    out.line(f"log: {args.log}" + (f", report: {args.report}" if args.report else ""))
    if not summary["completed"]:
        raise CliError(
            f"mission not completed (vehicle disarmed at item "
            f"{rec.current[-1][1] if rec.current else '?'}); log in {args.log}",
            EXIT_MISSION_FAILED,
        )
    return {"ok": True, "log": str(args.log), "summary": summary}


# --------------------------------------------------------------------------- parsing
class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        where = self.prog.removeprefix("asmc-gcs").strip()
        raise CliError(f"{where}: {message}" if where else message, EXIT_USAGE)


def open_vehicle(args: argparse.Namespace, out: Out, *, wait: bool = True) -> Vehicle:
    v = Vehicle(args.connect, baud=args.baud, timeout_s=args.timeout, out=out)
    if wait:
        try:
            v.wait_vehicle()
        except BaseException:
            v.close()
            raise
    return v


_COMMON_DEFAULTS = {"connect": DEFAULT_CONNECT, "baud": 115200, "json": False, "quiet": False, "timeout": 5.0}


def _add_common(p: argparse.ArgumentParser) -> None:
    s = argparse.SUPPRESS
    p.add_argument(
        "--connect",
        default=s,
        metavar="CONN",
        help=f"pymavlink connection string (default {DEFAULT_CONNECT}); udpin:/udpout:/tcp:/serial device",
    )
    p.add_argument("--baud", type=int, default=s, help="serial baud rate (default 115200)")
    p.add_argument("--json", action="store_true", default=s, help="machine-readable JSON result on stdout")
    p.add_argument(
        "-q", "--quiet", action="store_true", default=s, help="no progress or informational output"
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=s,
        metavar="S",
        help="seconds to wait for the vehicle's heartbeat / a reply (default 5)",
    )


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="asmc-gcs", description="ASMC quadcopter ground station (MAVLink).")
    _add_common(p)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    def add(name: str, help_: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, help=help_, description=help_)
        _add_common(sp)
        return sp

    sp = add("upload", "upload a mission file (QGC WPL 110 or .plan)")
    sp.add_argument("file")
    sp = add("download", "download the vehicle's mission to a file (.plan or WPL)")
    sp.add_argument("out")
    add("clear", "clear the vehicle's mission")
    sp = add("fly", "upload, verify, arm, fly the mission in AUTO, log and summarise")
    sp.add_argument("file")
    sp.add_argument("--log", required=True, metavar="PATH", help="telemetry log (.tlog) to write")
    sp.add_argument("--report", metavar="DIR", default=None, help="also write the report into DIR")
    sp.add_argument(
        "--on-interrupt",
        choices=("rtl", "land"),
        default="rtl",
        help="what to ask the vehicle on Ctrl-C (default rtl)",
    )
    sp.add_argument(
        "--arm-timeout",
        type=float,
        default=60.0,
        metavar="S",
        help="keep trying to arm for S seconds while the vehicle is not ready (default 60)",
    )
    sp.add_argument(
        "--link-lost-s",
        type=float,
        default=5.0,
        metavar="S",
        help="abort when the vehicle's heartbeat is missing for S seconds (default 5)",
    )
    sp.add_argument(
        "--telemetry-hz",
        type=float,
        default=25.0,
        metavar="HZ",
        help="rate (vehicle time) of the position, attitude, controller streams for the report (default 25)",
    )
    sp.add_argument(
        "--max-flight-s",
        type=float,
        default=None,
        metavar="S",
        help="give up after S seconds of vehicle time (default: no limit)",
    )
    sp = add("log", "record all telemetry from a link to a .tlog until Ctrl-C")
    sp.add_argument("out")
    sp.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    sp.add_argument(
        "--idle-timeout", type=float, default=None, metavar="S", help="stop after S seconds without a packet"
    )
    sp = add("replay", "re-send a .tlog over a MAVLink link with its timing")
    sp.add_argument("log")
    sp.add_argument("--out", required=True, metavar="CONN", help="e.g. udpout:127.0.0.1:14550")
    sp.add_argument("--speed", type=float, default=1.0, help="time scale (default 1 = original timing)")
    sp.add_argument("--start-s", type=float, default=0.0, metavar="S", help="start S seconds into the log")
    sp.add_argument("--all", action="store_true", help="also re-send ground-station packets (sysid 255)")
    sp = add("report", "figures and summary of a flight log")
    sp.add_argument("log")
    sp.add_argument("--out", required=True, metavar="DIR")
    sp = add("params", "list, get or set vehicle parameters")
    psub = sp.add_subparsers(dest="action", metavar="ACTION", parser_class=_Parser)
    psub.required = True
    a = psub.add_parser("list", help="all parameters")
    _add_common(a)
    a = psub.add_parser("get", help="one parameter")
    _add_common(a)
    a.add_argument("name")
    a = psub.add_parser("set", help="set a parameter")
    _add_common(a)
    a.add_argument("name")
    a.add_argument("value")
    return p


COMMANDS = {
    "upload": cmd_upload,
    "download": cmd_download,
    "clear": cmd_clear,
    "fly": cmd_fly,
    "log": cmd_log,
    "replay": cmd_replay,
    "report": cmd_report,
    "params": cmd_params,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (console script and `python -m ground_station`)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    want_json = "--json" in argv
    try:
        args = build_parser().parse_args(argv)
        for k, val in _COMMON_DEFAULTS.items():
            if not hasattr(args, k):
                setattr(args, k, val)
        if not (args.timeout > 0 and math.isfinite(args.timeout)):
            raise CliError(f"--timeout must be > 0 s, got {args.timeout}", EXIT_USAGE)
        out = Out(json=args.json, quiet=args.quiet)
        result = COMMANDS[args.command](args, out)
        if args.json:
            from ground_station.report import clean_json

            print(json.dumps(clean_json(result), default=_jsonable, allow_nan=False), flush=True)
        return EXIT_OK
    except CliError as exc:
        print(f"asmc-gcs: error: {exc}", file=sys.stderr, flush=True)
        if want_json:
            print(json.dumps({"ok": False, "error": str(exc), "exit_code": exc.code}), flush=True)
        return exc.code
    except KeyboardInterrupt:
        print("asmc-gcs: error: interrupted", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED


def _jsonable(v: Any) -> Any:
    if isinstance(v, float):
        return None
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    return str(v)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
