"""`fly`: upload, verify, arm, AUTO, follow the mission until landed and disarmed, log, summary.

Works on any autopilot profile (ground_station.profiles):

1. identify the autopilot (AUTOPILOT_VERSION, at most 2 s), then send the optional requests ONCE
   and without waiting: data stream rates, HOME_POSITION, message intervals of the report's
   streams (the project's ASMC_STATUS / ROTOR_STATUS only to the project's firmware), and the
   parameters the report needs (in the autopilot's own names and units). Nothing optional can
   delay or abort a flight; what did not arrive is a note in the report.
2. upload and verify by download with the semantic comparison (clients.upload_and_verify).
3. if the vehicle is in a mode it does not arm in (ArduCopter after an AUTO landing: AUTO), switch
   to the profile's arm mode; arm (re-tried while the vehicle is not ready, up to --arm-timeout);
   AUTO; MISSION_START where the profile needs it. Commands that change the vehicle's state are
   re-sent up to 8 times (adaptive time-out), and a lost mode ACK is resolved by the HEARTBEAT.
4. follow: progress line (item, distance, altitude, mode) until the vehicle disarms; the link
   counts as lost only when nothing at all came from the vehicle for --link-lost-s.
5. the report decides completion (a final NAV_LAND/RTL followed by a disarm is complete without
   MISSION_ITEM_REACHED, which ArduCopter does not send for it).

``--truth CONN``: a second, receive-only link (:class:`TruthTap`) on which a simulator sends its
truth, SIM_STATE (+ the SYSTEM_TIME stamp the project's plant sends before each); both go into
the same tlog and record, so the report draws estimate vs truth. Nothing is ever sent on it.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from ground_station.clients import load_mission, to_vehicle, upload_and_verify
from ground_station.link import (
    EXIT_INTERRUPTED,
    EXIT_MISSION_FAILED,
    EXIT_REFUSED,
    EXIT_USAGE,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_MISSION_START,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_DATA_STREAM_ALL,
    MAV_RESULT_ACCEPTED,
    MSG_ID_HOME_POSITION,
    CliError,
    Vehicle,
    open_vehicle,
    result_name,
)
from ground_station.output import Out, ProgressBar

#: Messages the report is built from, streamed at --telemetry-hz during `fly` (common.xml ids).
REPORT_STREAMS = {"ATTITUDE": 30, "LOCAL_POSITION_NED": 32, "GLOBAL_POSITION_INT": 33, "MISSION_CURRENT": 42}
#: The project's dialect (asmc.xml): only its firmware has them.
PROJECT_STREAMS = {"ASMC_STATUS": 46000, "ROTOR_STATUS": 46001}
STATE_RETRIES = 8
#: Refusals `arm` waits out (the vehicle is not ready yet): TEMPORARILY_REJECTED, DENIED, FAILED.
RETRIED_RESULTS = frozenset({1, 2, 4})


@dataclass
class FlyState:
    armed_by_us: bool = False
    notes: list[str] = field(default_factory=list)


def report_param_names(v: Vehicle) -> list[str]:
    from ground_station.report import NAV_PARAM_DEFAULTS

    if v.profile.minimum_jerk_reference:
        return list(NAV_PARAM_DEFAULTS)
    return [u.name for u in v.profile.units.values()]


def request_optional(v: Vehicle, rate_hz: float, *, first: bool) -> None:
    """Fire-and-forget setup requests (never waited for, never fatal)."""
    v.master.mav.request_data_stream_send(v.sysid, v.compid, MAV_DATA_STREAM_ALL, 10, 1)
    v.request(MAV_CMD_REQUEST_MESSAGE, [MSG_ID_HOME_POSITION])
    streams = dict(REPORT_STREAMS)
    if first and v.profile.project_streams:
        streams.update(PROJECT_STREAMS)
    for msg_id in streams.values():
        v.request(MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id, 1e6 / rate_hz])
    if first:
        for name in report_param_names(v):
            v.param_request(name)


def _refused(v: Vehicle, what: str, res: int, rec: Any) -> CliError:
    last = next((t for _t, t in reversed(rec.statustext)), "")
    return CliError(
        f"{v.conn_str}: {what} refused ({result_name(res)}){': ' + last if last else ''}", EXIT_REFUSED
    )


def _to_armable_mode(v: Vehicle, bar: ProgressBar) -> tuple[int, str]:
    """Switch to the profile's arm mode when the current one is not armable; (result, what)."""
    if v.mode_name not in v.profile.not_armable:
        return MAV_RESULT_ACCEPTED, ""
    name = v.profile.arm_mode
    what = f"mode {name} (to arm from {v.mode_name})"
    return v.set_mode(name, retries=STATE_RETRIES, on_retry=bar.retry), what


def arm(v: Vehicle, args: argparse.Namespace, rec: Any, state: FlyState, bar: ProgressBar) -> None:
    """Arm in a mode the profile arms in; keep trying (the mode change too) while the vehicle is
    not ready: ArduCopter refuses GUIDED and arming there until its EKF has a position, which
    keeps a vehicle that is still booting from arming where AUTO would then be refused."""
    deadline = time.monotonic() + args.arm_timeout
    while True:
        res, what = _to_armable_mode(v, bar)
        if res == MAV_RESULT_ACCEPTED:
            what = "arming"
            res = v.command(
                MAV_CMD_COMPONENT_ARM_DISARM, [1.0], what="arm", retries=STATE_RETRIES, on_retry=bar.retry
            )
            if res == MAV_RESULT_ACCEPTED:
                state.armed_by_us = True
                return
        if time.monotonic() >= deadline or res not in RETRIED_RESULTS:
            last = next((t for _t, t in reversed(rec.statustext)), "")
            waited = f" for {args.arm_timeout:g} s" if res in RETRIED_RESULTS else ""
            raise CliError(
                f"{v.conn_str}: {what} refused ({result_name(res)}){waited}{': ' + last if last else ''}",
                EXIT_REFUSED,
            )
        v.pump(1.0)


def start_mission(v: Vehicle, rec: Any, state: FlyState, out: Out, bar: ProgressBar) -> None:
    res = v.set_mode("AUTO", retries=STATE_RETRIES, on_retry=bar.retry)
    if res != MAV_RESULT_ACCEPTED:
        raise _refused(v, "mode AUTO", res, rec)
    if v.profile.mission_start:
        res = v.command(
            MAV_CMD_MISSION_START, [0.0, 0.0], what="MISSION_START", retries=STATE_RETRIES, on_retry=bar.retry
        )
        if res != MAV_RESULT_ACCEPTED:
            state.notes.append(f"MISSION_START answered {result_name(res)} (AUTO starts the mission)")
            out.info(f"note: {state.notes[-1]}")
    out.info(f"armed, {v.mode_name}: flying")


def _distance_text(rec: Any, items: list[Any], seq: int) -> str:
    from ground_station.geo import ne_from_geo

    _t, lat, lon, rel = rec.gpos[-1]
    dist = float("nan")
    home = items[0] if items else None
    if home is not None and 0 < seq < len(items):
        tgt = items[seq]
        if tgt.frame in (0, 3, 5, 6) and (tgt.x or tgt.y):
            n, e = ne_from_geo(lat, lon, tgt.x, tgt.y)
            up_t = tgt.z - home.z if tgt.frame in (0, 5) else tgt.z
            dist = math.sqrt(n * n + e * e + (rel - up_t) ** 2)
    return f"dist {dist:5.1f} m alt {rel:5.1f} m"


def follow(v: Vehicle, args: argparse.Namespace, rec: Any, items: list[Any], out: Out) -> None:
    """Show progress until the vehicle disarms; raise on a lost link or --max-flight-s."""
    t_status = 0.0
    seen_armed = v.armed
    bar = ProgressBar("fly", not out.quiet)
    nav_total = max(1, len(items) - 1)
    v.last_rx_s = time.monotonic()
    try:
        while True:
            v.master.recv_match(blocking=True, timeout=0.2)
            now = time.monotonic()
            seen_armed = seen_armed or v.armed
            if seen_armed and not v.armed:
                return
            if now - v.last_rx_s > args.link_lost_s:
                raise CliError(
                    f"{v.conn_str}: nothing from {v.sysid}/{v.compid} for {args.link_lost_s:g} s "
                    "(link lost during the flight)",
                    3,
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
                text = f"item {seq}/{nav_total} {_distance_text(rec, items, seq)} mode {v.mode_name}"
                if bar.enabled:
                    bar(max(0, seq - 1), nav_total, text)
                else:
                    out.info(text)
    finally:
        bar.done()


class TruthTap:
    """``--truth CONN``: receive a simulator's SIM_STATE and SYSTEM_TIME on their own link (a
    thread), write them into the flight's tlog and feed them to the record under ``lock`` (the
    record is also fed from the vehicle's link). Other messages on that link are ignored."""

    TYPES = ("SIM_STATE", "SYSTEM_TIME")

    def __init__(self, conn_str: str, writer: Any, feed: Any, lock: threading.Lock) -> None:
        import mavlink_defs

        if not conn_str.startswith("udpin:"):
            raise CliError(f"--truth {conn_str!r}: want udpin:HOST:PORT (the simulator sends there)",
                           EXIT_USAGE)
        try:
            self.conn = mavlink_defs.mavlink_connection(conn_str)
        except Exception as exc:  # noqa: BLE001 - pymavlink raises OSError, ValueError, ...
            raise CliError(f"--truth {conn_str}: cannot open ({exc})", EXIT_USAGE) from None
        self._writer, self._feed, self._lock = writer, feed, lock
        self.count = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="truth-tap", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        stamp = None  # a SYSTEM_TIME waiting for its SIM_STATE: both go in under one lock, adjacent,
        # so that no vehicle message comes between them (the record pairs a truth with the stamp
        # its sender sent just before it)
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(type=list(self.TYPES), blocking=True, timeout=0.2)
            except OSError:
                return  # closed
            if m is None:
                continue
            if m.get_type() == "SYSTEM_TIME":
                stamp = m
                continue
            msgs = [x for x in (stamp, m) if x is not None]
            stamp = None
            with self._lock:
                self._writer.write_many([x.get_msgbuf() for x in msgs])
                for x in msgs:
                    self._feed(x, time.time())
            self.count += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()


def _on_interrupt(v: Vehicle | None, args: argparse.Namespace, state: FlyState) -> CliError:
    if v is None or not state.armed_by_us:
        return CliError(f"interrupted before arming; log in {args.log}", EXIT_INTERRUPTED)
    name = "LAND" if args.on_interrupt == "land" else "RTL"
    try:
        answer = result_name(v.set_mode(name))
    except CliError as exc:
        answer = str(exc)
    return CliError(
        f"interrupted: asked the vehicle to {name} ({answer}); log in {args.log}", EXIT_INTERRUPTED
    )


def _fly_steps(
    v: Vehicle, args: argparse.Namespace, out: Out, rec: Any, items: list[Any], state: FlyState
) -> None:
    v.wait_vehicle()
    profile = v.identify()
    out.info(f"autopilot: {profile.label}")
    rec.profile_name = profile.name
    sent = to_vehicle(items, profile)
    rec.uploaded = list(sent)
    request_optional(v, args.telemetry_hz, first=True)
    res = upload_and_verify(v, sent, out, always_verify=True)
    state.notes += res.notes
    if res.verified is not None and res.verified.notes:
        out.info(
            f"note: {len(res.verified.notes)} harmless difference(s) in the stored mission, "
            f"e.g. {res.verified.notes[0]}"
        )
    out.info(f"mission of {len(sent)} items uploaded and verified")
    if rec.home is None:
        request_optional(v, args.telemetry_hz, first=False)
    bar = ProgressBar("arm", not out.quiet)
    try:
        arm(v, args, rec, state, bar)
        start_mission(v, rec, state, out, bar)
    finally:
        bar.done()
    follow(v, args, rec, sent, out)


def cmd_fly(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    from ground_station.report import FlightRecord, analyse, summary_lines, write_report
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
    state = FlyState()
    lock = threading.Lock()  # the record is fed from the vehicle's link and from --truth's thread
    tap: TruthTap | None = None

    def feed(_c: Any, m: Any) -> None:
        with lock:
            rec.feed(m, time.time())

    try:
        if getattr(args, "truth", None):
            tap = TruthTap(args.truth, writer, rec.feed, lock)
        v = open_vehicle(args, out, wait=False)
        record_link(v.master, writer)
        v.master.message_hooks.append(feed)
        _fly_steps(v, args, out, rec, items, state)
        v.pump(0.5)  # the final events (MISSION_ITEM_REACHED, STATUSTEXT) go into the log
    except KeyboardInterrupt:
        raise _on_interrupt(v, args, state) from None
    finally:
        if tap is not None:
            tap.close()
            if tap.count == 0:
                state.notes.append(f"--truth {args.truth}: no SIM_STATE received")
        writer.close()
        if v is not None:
            v.close()
    summary = analyse(rec, source=str(args.log)).summary
    if args.report is not None:
        summary = write_report(rec, args.report, source=str(args.log))
    summary["notes"] = list(summary.get("notes", [])) + state.notes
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
