"""A scripted autopilot for the ground-station tests: real pymavlink framing over real loopback UDP.

It answers what `../shared/reference/interop-notes.md` documents for ArduCopter 4.7-dev and PX4
(and the project's firmware identity), nothing more:

* HEARTBEAT from component 1 (ArduPilot: autopilot 3, ArduCopter mode numbers; PX4: autopilot 12,
  main/sub modes in custom_mode); AUTOPILOT_VERSION on REQUEST_MESSAGE 148 (project:
  flight_custom_version b"asmcpy\\0\\0"); HOME_POSITION on REQUEST_MESSAGE 242.
* Mission upload, lost messages as ArduCopter (MissionItemProtocol.cpp): an out-of-sequence or
  duplicate item gets MISSION_ACK(INVALID_SEQUENCE) and nothing else; the expected item is
  re-requested 1 s after the last request; 8 s without an item cancel the upload
  (OPERATION_CANCELLED). PX4 and the project re-request at once.
  An item outside an upload: ArduCopter MISSION_ACK(MAV_MISSION_ERROR), the
  project's firmware its final ACK again for a copy of the last item (``_item_outside_upload``).
  ArduCopter asks with the legacy MISSION_REQUEST and stores like ArduCopter:
  INT frames as their non-INT twins, altitude in cm, params it does not use as 0, item 0 replaced
  by its own home; a float MISSION_ITEM keeps only float32 lat/lon (the precision loss of issue 13).
  PX4 and the project ask with MISSION_REQUEST_INT and store what they get.
* Boot (``boot_s``): ArduCopter answers MISSION_COUNT with MISSION_ACK(NO_SPACE) and the STATUSTEXT
  "Only 0 items are supported" until its mission storage is up, then says "ArduPilot Ready".
* Position (``position_s``, ``start_mode``): a booting ArduCopter starts in STABILIZE and refuses
  the modes that need a position (FAILED, "Mode change to GUIDED failed: requires position").
* Arming: ArduCopter refuses in AUTO/RTL/LAND ("Arm: AUTO mode not armable"); a landed AUTO
  mission starts with MISSION_START (ArduCopter) or on entering AUTO while armed (PX4, project).
* Flight: a kinematic point flying to each target at `speed_m_s`; MISSION_CURRENT on change and at
  2 Hz, MISSION_ITEM_REACHED per item except a final NAV_LAND on ArduCopter; landing disarms and
  ArduCopter stays in AUTO (so the next `fly` must change mode to arm).
* Parameters: PARAM_REQUEST_READ of a known name -> PARAM_VALUE (ArduCopter WPNAV_RADIUS in cm).
"""

from __future__ import annotations

import math
import select
import socket
import struct
import threading
import time
from typing import Any

import mavlink_defs

DIALECT = mavlink_defs.load_dialect()
R_EARTH_M = 6_371_000.0
AP_REREQUEST_S = 1.0  # MissionItemProtocol::update(): wp_recv_timeout_ms = 1000
AP_UPLOAD_TIMEOUT_S = 8.0  # MissionItemProtocol: upload_timeout_ms = 8000
PARAMS = {
    "arducopter": {"WPNAV_RADIUS": 200.0, "WPNAV_SPEED": 1000.0, "LAND_SPEED": 50.0, "RTL_ALT": 1500.0},
    "px4": {"NAV_ACC_RAD": 2.0, "MPC_XY_CRUISE": 5.0, "MPC_LAND_SPEED": 0.7, "RTL_RETURN_ALT": 30.0},
    "asmc": {"MIS_ACC_RAD_M": 0.5, "MIS_SPEED_M_S": 2.0, "LAND_SPEED": 0.5},
}


def _px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


class ScriptedAutopilot:
    def __init__(self, kind: str, gcs_port: int, *, home=(-35.363261, 149.165230, 584.09), speed_m_s=12.0,
                 boot_s: float = 0.0, position_s: float = 0.0, start_mode: str | None = None):
        self.kind = kind
        self.position_s = position_s  # ArduCopter: no EKF position (position modes refused) until then
        self.boot_s = boot_s  # ArduCopter: MISSION_COUNT refused (NO_SPACE) until then, as while booting
        self.ready_said = boot_s <= 0.0
        self.count_refusals = 0
        self.final_acks_to_drop = 0  # tests: the next N final MISSION_ACK(ACCEPTED) are not sent
        self.requests_to_drop: set[int] = set()  # tests: the first request for these items is not sent
        self.timer_rerequests = 0  # requests sent by the 1-s timer (ArduCopter)
        self.item_copies_to_drop: dict[int, int] = {}  # tests: the first N copies of these items are lost
        self.stale_ack_on_copy: tuple[int, int] | None = None  # tests: (seq, n): a stale INVALID_SEQUENCE
        self.item_copies: dict[int, int] = {}  # copies of each item that reached the vehicle (or were lost)
        self.max_items_ahead = 0  # the furthest an item arrived ahead of the one the upload expected
        self.armed_in: list[str] = []  # the mode of every accepted arm
        self.apm = kind in ("arducopter", "asmc")
        self.modes = (
            {"AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "STABILIZE": 0, "ALT_HOLD": 2}
            if self.apm
            else {
                "AUTO": _px4_mode(4, 4),
                "HOLD": _px4_mode(4, 3),
                "RTL": _px4_mode(4, 5),
                "LAND": _px4_mode(4, 6),
            }
        )
        self.mode = self.modes[start_mode or ("LOITER" if self.apm else "HOLD")]
        self.home = home
        self.speed_m_s = speed_m_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", gcs_port)
        self.mav = DIALECT.MAVLink(self, srcSystem=1, srcComponent=1)
        self.rx = DIALECT.MAVLink(None)
        self.rx.robust_parsing = True
        self.items: list[Any] = []  # stored, as MISSION_ITEM_INT fields dicts
        self.upload: dict[str, Any] | None = None
        self.armed = False
        self.running = False
        self.pos = [0.0, 0.0, 0.0]  # north, east, up from home [m]
        self.seq = 0
        self.received: list[str] = []
        self.legacy_items = 0
        self.arm_refusals = 0
        self.flights = 0
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # transport
    def write(self, buf: bytes) -> None:
        try:
            self.sock.sendto(buf, self.dest)
        except OSError:
            pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()

    def _ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000)

    def _run(self) -> None:
        next_hb = next_tel = 0.0
        last = time.monotonic()
        while not self._stop.is_set():
            r, _w, _x = select.select([self.sock], [], [], 0.01)
            if r:
                try:
                    data, addr = self.sock.recvfrom(65536)
                except OSError:
                    data = b""
                else:
                    self.dest = addr
                for m in self.rx.parse_buffer(data) or []:
                    if m.get_type() != "BAD_DATA":
                        self.received.append(m.get_type())
                        self._handle(m)
            now = time.monotonic()
            # a starved thread (the ground station under test shares the GIL) slows the flight
            # down instead of jumping it past a waypoint between two telemetry samples
            self._fly(min(now - last, 0.05))
            self._upload_timers(now)
            last = now
            if now >= next_hb:
                next_hb = now + 0.2
                self._heartbeat()
            if not self.ready_said and now - self._t0 >= self.boot_s:
                self.ready_said = True
                self.mav.statustext_send(DIALECT.MAV_SEVERITY_INFO, b"ArduPilot Ready")
            if now >= next_tel:
                next_tel = now + 0.05
                self._telemetry()

    # messages out
    def _heartbeat(self) -> None:
        base = 1 | (128 if self.armed else 0)
        self.mav.heartbeat_send(2, 3 if self.apm else 12, base, self.mode, 4)

    def _telemetry(self) -> None:
        lat, lon = self._geo(self.pos[0], self.pos[1])
        self.mav.global_position_int_send(
            self._ms(),
            int(lat * 1e7),
            int(lon * 1e7),
            int((self.home[2] + self.pos[2]) * 1000),
            int(self.pos[2] * 1000),
            0,
            0,
            0,
            0,
        )
        if int(time.monotonic() * 2) % 2 == 0:
            self.mav.mission_current_send(self.seq)

    def _geo(self, n: float, e: float) -> tuple[float, float]:
        lat = self.home[0] + math.degrees(n / R_EARTH_M)
        lon = self.home[1] + math.degrees(e / (R_EARTH_M * math.cos(math.radians(self.home[0]))))
        return lat, lon

    def _ack(self, cmd: int, result: int) -> None:
        self.mav.command_ack_send(cmd, result)

    # handlers
    def _handle(self, m: Any) -> None:
        t = m.get_type()
        fn = getattr(self, f"_on_{t.lower()}", None)
        if fn is not None:
            fn(m)

    def _on_command_long(self, m: Any) -> None:
        c = m.command
        if c == 512 and int(m.param1) == 148:
            custom = b"asmcpy\0\0" if self.kind == "asmc" else b"4.7.0dev"
            self.mav.autopilot_version_send(4 | 1 << 2, 0, 0, 0, 0, custom, bytes(8), bytes(8), 0, 0, 1)
            self._ack(c, 0)
        elif c == 512 and int(m.param1) == 242:
            self.mav.home_position_send(
                int(self.home[0] * 1e7),
                int(self.home[1] * 1e7),
                int(self.home[2] * 1000),
                0,
                0,
                0,
                [1, 0, 0, 0],
                0,
                0,
                0,
            )
            self._ack(c, 0)
        elif c == 511:
            self._ack(c, 0)
        elif c == 176:
            self._set_mode(m)
        elif c == 400:
            self._arm(m)
        elif c == 300:
            if self.kind == "px4" or not self.armed:
                self._ack(c, 4 if not self.armed else 3)
            else:
                self.mode = self.modes["AUTO"]
                self._start()
                self._ack(c, 0)
        else:
            self._ack(c, 3)

    def _set_mode(self, m: Any) -> None:
        want = int(m.param2) if self.apm else _px4_mode(int(m.param2), int(m.param3))
        if want not in self.modes.values():
            self._ack(176, 4)
            return
        name = next(k for k, v in self.modes.items() if v == want)
        if (self.kind == "arducopter" and name not in ("STABILIZE", "LAND")
                and time.monotonic() - self._t0 < self.position_s):
            self.mav.statustext_send(4, f"Mode change to {name} failed: requires position".encode())
            self._ack(176, 4)
            return
        self.mode = want
        self._ack(176, 0)
        if want == self.modes["AUTO"] and self.armed and self.kind != "arducopter":
            self._start()
        if want == self.modes["RTL"] and self.armed:
            self.running = False

    def _arm(self, m: Any) -> None:
        if m.param1 != 1.0:
            self.armed = False
            self._ack(400, 0)
            return
        if self.armed:
            self._ack(400, 0)
            return
        names = {v: k for k, v in self.modes.items()}
        if names[self.mode] in ("AUTO", "RTL", "LAND") and self.kind == "arducopter":
            self.arm_refusals += 1
            self.mav.statustext_send(3, f"Arm: {names[self.mode]} mode not armable".encode())
            self._ack(400, 4)
            return
        self.armed = True
        self.armed_in.append(names[self.mode])
        self._ack(400, 0)

    def _start(self) -> None:
        if not self.running and self.items:
            self.running = True
            self.flights += 1
            self.seq = 1 if self.apm else 0
            self.mav.mission_current_send(self.seq)

    # mission protocol
    def _on_mission_count(self, m: Any) -> None:
        if time.monotonic() - self._t0 < self.boot_s:  # ArduCopter 4.7-dev before "ArduPilot Ready"
            self.count_refusals += 1  # (other kinds: NO_SPACE as for a mission too long)
            self.mav.mission_ack_send(255, 190, DIALECT.MAV_MISSION_NO_SPACE)
            if self.kind == "arducopter":
                self.mav.statustext_send(DIALECT.MAV_SEVERITY_WARNING, b"Only 0 items are supported")
            return
        if m.count == 0:
            self.items = []
            self.mav.mission_ack_send(255, 190, 0)
            return
        self.upload = {"count": m.count, "items": {}, "item_s": time.monotonic()}
        self._request(0)

    def _upload_timers(self, now: float) -> None:
        """ArduCopter's MissionItemProtocol::update(): the expected item is re-requested 1 s after
        the last request, and the upload is cancelled 8 s after the last item taken."""
        up = self.upload
        if up is None or self.kind != "arducopter":
            return
        if now - up["item_s"] > AP_UPLOAD_TIMEOUT_S:
            self.upload = None
            self.mav.mission_ack_send(255, 190, DIALECT.MAV_MISSION_OPERATION_CANCELLED)
        elif now - up["request_s"] > AP_REREQUEST_S:
            self.timer_rerequests += 1
            self._request(len(up["items"]))

    def _request(self, seq: int) -> None:
        if self.upload is not None:
            self.upload["request_s"] = time.monotonic()
        if seq in self.requests_to_drop:  # as if lost on the way (once)
            self.requests_to_drop.discard(seq)
            return
        if self.kind == "arducopter":
            self.mav.mission_request_send(255, 190, seq)
        else:
            self.mav.mission_request_int_send(255, 190, seq)

    def _store(self, m: Any, legacy: bool) -> dict[str, Any]:
        f = {
            k: getattr(m, k)
            for k in (
                "frame",
                "command",
                "current",
                "autocontinue",
                "param1",
                "param2",
                "param3",
                "param4",
                "z",
            )
        }
        if legacy:
            self.legacy_items += 1
            f32 = [struct.unpack("<f", struct.pack("<f", v))[0] for v in (m.x, m.y)]
            f["x"], f["y"] = round(f32[0] * 1e7), round(f32[1] * 1e7)
        else:
            f["x"], f["y"] = m.x, m.y
        if self.kind == "arducopter":
            f["frame"] = {5: 0, 6: 3, 11: 10}.get(f["frame"], f["frame"])
            f["z"] = round(f["z"] * 100) / 100
            if f["command"] == 16:
                f["param2"] = f["param3"] = f["param4"] = 0.0
            if f["command"] == 21:
                f["param1"], f["param4"] = 0.0, 1.0
            if f["command"] == 20:
                f["frame"] = 0
            f["autocontinue"] = 1
        return f

    def _item(self, m: Any, legacy: bool) -> None:
        up = self.upload
        n = self.item_copies[m.seq] = self.item_copies.get(m.seq, 0) + 1
        if self.stale_ack_on_copy == (m.seq, n):  # a late answer to an earlier duplicate arrives now
            self.mav.mission_ack_send(255, 190, 13)
        if n <= self.item_copies_to_drop.get(m.seq, 0):  # as if lost on the way
            return
        if up is not None:
            self.max_items_ahead = max(self.max_items_ahead, m.seq - len(up["items"]))
        if up is None:
            self._item_outside_upload(m)
            return
        expected = len(up["items"])
        if m.seq != expected:  # ArduCopter: INVALID_SEQUENCE only (its timer re-requests)
            self.mav.mission_ack_send(255, 190, 13)
            if self.kind != "arducopter":
                self._request(expected)
            return
        up["items"][m.seq] = self._store(m, legacy)
        up["item_s"] = time.monotonic()
        if len(up["items"]) < up["count"]:
            self._request(m.seq + 1)
            return
        self.items = [up["items"][i] for i in range(up["count"])]
        if self.kind == "arducopter":
            self.items[0].update(
                frame=0,
                x=int(self.home[0] * 1e7),
                y=int(self.home[1] * 1e7),
                z=round(self.home[2] * 100) / 100,
            )
        self.upload = None
        if self.final_acks_to_drop > 0:  # as if lost on the way
            self.final_acks_to_drop -= 1
            return
        self.mav.mission_ack_send(255, 190, 0)

    def _item_outside_upload(self, m: Any) -> None:
        """ArduCopter answers an item outside an upload with MISSION_ACK(MAV_MISSION_ERROR)
        (GCS_Common.cpp, handle_mission_item: `!prot->receiving`), also the copy of the last item
        a ground station re-sends when the final ACK was lost; the project's firmware repeats its
        final ACK for such a copy (firmware_py.modules.mission_upload). The px4 identity gives no
        answer here (current PX4 answers a copy of the last item with ACCEPTED when no transfer
        runs, any other item with MAV_MISSION_ERROR: not modelled)."""
        if self.kind == "arducopter":
            self.mav.mission_ack_send(255, 190, DIALECT.MAV_MISSION_ERROR)
        elif self.kind == "asmc" and self.items and m.seq == len(self.items) - 1:
            self.mav.mission_ack_send(255, 190, 0)

    def _on_mission_item_int(self, m: Any) -> None:
        self._item(m, legacy=False)

    def _on_mission_item(self, m: Any) -> None:
        self._item(m, legacy=True)

    def _on_mission_request_list(self, m: Any) -> None:
        self.mav.mission_count_send(255, 190, len(self.items))

    def _on_mission_request_int(self, m: Any) -> None:
        if 0 <= m.seq < len(self.items):
            f = self.items[m.seq]
            self.mav.mission_item_int_send(
                255,
                190,
                m.seq,
                f["frame"],
                f["command"],
                0,
                f["autocontinue"],
                f["param1"],
                f["param2"],
                f["param3"],
                f["param4"],
                f["x"],
                f["y"],
                f["z"],
            )

    def _on_param_request_read(self, m: Any) -> None:
        name = m.param_id
        table = PARAMS[self.kind]
        if name in table:
            names = list(table)
            self.mav.param_value_send(name.encode(), table[name], 9, len(names), names.index(name))

    # flight
    def _target(self) -> tuple[list[float], int] | None:
        if not 0 <= self.seq < len(self.items):
            return None
        f = self.items[self.seq]
        c = f["command"]
        if c == 20:
            return [0.0, 0.0, 0.0], c
        if f["x"] == 0 and f["y"] == 0:
            n, e = self.pos[0], self.pos[1]
        else:
            n = math.radians(f["x"] * 1e-7 - self.home[0]) * R_EARTH_M
            e = math.radians(f["y"] * 1e-7 - self.home[1]) * R_EARTH_M * math.cos(math.radians(self.home[0]))
        up = 0.0 if c == 21 else (f["z"] - self.home[2] if f["frame"] in (0, 5) else f["z"])
        if c == 22:
            n, e = self.pos[0], self.pos[1]
        return [n, e, up], c

    def _fly(self, dt_s: float) -> None:
        rtl = self.armed and self.mode == self.modes["RTL"]
        if not self.armed or not (self.running or rtl):
            return
        tgt = ([0.0, 0.0, 0.0], 20) if rtl else self._target()
        if tgt is None:
            self.running = False
            return
        p, c = tgt
        d = math.dist(p, self.pos)
        step = self.speed_m_s * dt_s
        if d > step:
            self.pos = [self.pos[k] + (p[k] - self.pos[k]) * step / d for k in range(3)]
            return
        self.pos = list(p)
        self._telemetry()  # the position at which the item was reached is always seen
        last = self.seq == len(self.items) - 1
        if c in (20, 21) and (last or rtl):
            if not (c == 21 and self.kind == "arducopter"):
                self.mav.mission_item_reached_send(self.seq)
            self.armed = False
            self.running = False
            return
        self.mav.mission_item_reached_send(self.seq)
        self.seq += 1
        self.mav.mission_current_send(self.seq)
