"""Mission-upload torture trials: the real vehicle (``python -m sitl``) and a spec-following
mission client talking through the fault-injecting proxy (tests/support/faultlink.py).

Run the benchmark (prints the figures; a few minutes per profile)::

    .venv/bin/python tests/support/torture_missions.py                        # every profile, 200 trials
    .venv/bin/python tests/support/torture_missions.py --profile drop30 --trials 200 --seed 1
    .venv/bin/python tests/support/torture_missions.py --upload-500           # clean-loopback 500-item upload

One trial: a new plan (5-12 items, random coordinates, so every plan differs from the stored one)
is uploaded through the proxy; then the stored mission is downloaded over a second, CLEAN link
of the same vehicle (its own ``--out``), and the trial is classified:

- ``exact``: the download equals the new plan (``exact_reported_failure`` if the client had
  nevertheless reported a failure: it lost the final ACK for good);
- ``clean``: the download equals the mission stored before the trial and the client reported a
  failure;
- ``corrupt``: anything else, confirmed by a second download (including ``false success``: the
  client was told ACCEPTED but the old mission is still there).

The client (:class:`SpecMissionClient`) follows the MAVLink mission protocol: it answers a
request only for the item it sent last or the next one (a request for any other item is a stale
request of an abandoned upload), treats INVALID_SEQUENCE as not final and ACCEPTED as final only
after its last item, re-sends its last message after `item_timeout_s` (the spec's 250 ms) up to
`retries` times without progress, and cancels with MISSION_ACK(OPERATION_CANCELLED) when it gives
up. Everything runs on 127.0.0.1 with free ports; every process and thread is stopped at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import select
import socket
import struct
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from faultlink import FaultLink, FaultProfile  # tests/support (this script's directory)
from sitl_process import SitlProcess

import mavlink_defs
from sitl.__main__ import free_udp_port
from sitl.plant_proc import ADAMA_HOME

ROOT = Path(__file__).resolve().parents[1]
D = mavlink_defs.load_dialect()

MAV_MISSION_ACCEPTED = 0
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_OPERATION_CANCELLED = 15
F_REL_INT = 6
CMD_WAYPOINT, CMD_LAND, CMD_TAKEOFF = 16, 21, 22

#: Fault profiles of the issue's floors (both directions alike, each with its own random stream).
#: "outage" is 9 s every 25 s scaled by 0.1 (0.9 s every 2.5 s) so a trial meets several outages;
#: the down direction's outages are shifted by 0.3 s (the two directions fail at different times;
#: a round trip is impossible for 1.2 s of every 2.5 s).
PROFILES: dict[str, tuple[FaultProfile, FaultProfile]] = {
    "clean": (FaultProfile(), FaultProfile()),
    "drop30": (FaultProfile(drop=0.3), FaultProfile(drop=0.3)),
    "outage": (FaultProfile(drop=0.05, outage_every_s=2.5, outage_s=0.9),
               FaultProfile(drop=0.05, outage_every_s=2.5, outage_s=0.9, outage_phase_s=0.3)),
    "outage_full": (FaultProfile(outage_every_s=25.0, outage_s=9.0),
                    FaultProfile(outage_every_s=25.0, outage_s=9.0, outage_phase_s=3.0)),
    "chaos": (FaultProfile(drop=0.1, duplicate=0.1, reorder=0.1, corrupt=0.05, delay_s=0.005, jitter_s=0.02,
                           reorder_hold_s=0.03),
              FaultProfile(drop=0.1, duplicate=0.1, reorder=0.1, corrupt=0.05, delay_s=0.005, jitter_s=0.02,
                           reorder_hold_s=0.03)),
}


def f32(v: float) -> float:
    """`v` as MAVLink's float fields carry it."""
    return struct.unpack("<f", struct.pack("<f", v))[0]


@dataclass(frozen=True)
class Item:
    """A MISSION_ITEM_INT's content (x, y as sent: degE7)."""

    frame: int
    command: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    def key(self) -> tuple:
        return (self.frame, self.command, *(None if math.isnan(v) else f32(v) for v in
                                            (self.param1, self.param2, self.param3, self.param4)),
                self.x, self.y, f32(self.z))


def same_plan(a: list[Item] | None, b: list[Item] | None) -> bool:
    return a is not None and b is not None and [i.key() for i in a] == [i.key() for i in b]


def random_plan(rng: random.Random, n_min: int = 5, n_max: int = 12) -> list[Item]:
    n = rng.randint(n_min, n_max)
    lat0, lon0 = int(ADAMA_HOME[0] * 1e7), int(ADAMA_HOME[1] * 1e7)
    items = [Item(F_REL_INT, CMD_TAKEOFF, 0.0, 0.0, 0.0, math.nan, lat0, lon0, float(rng.randint(5, 20)))]
    for _ in range(n - 2):
        items.append(Item(F_REL_INT, CMD_WAYPOINT, float(rng.randint(0, 3)), 0.0, 0.0, math.nan,
                          lat0 + rng.randint(-20000, 20000), lon0 + rng.randint(-20000, 20000),
                          rng.randint(20, 200) / 4.0))
    items.append(Item(F_REL_INT, CMD_LAND, 0.0, 0.0, 0.0, math.nan, lat0 + rng.randint(-20000, 20000),
                      lon0 + rng.randint(-20000, 20000), 0.0))
    return items


# ------------------------------------------------------------------------------ client
class SpecMissionClient:
    """A spec-following mission client on a plain UDP socket (see the module docstring)."""

    def __init__(self, dest: tuple[str, int] | None = None, *, bind_port: int = 0, sysid: int = 255,
                 compid: int = 190, target: tuple[int, int] = (1, 1)) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", bind_port))
        self.dest = dest  # None: answer whoever sent to us last (the vehicle's udpout)
        self.mav = D.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.ids = (sysid, compid)
        self.target = target
        self._pending: list[Any] = []

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: Any) -> None:
        if self.dest is None:
            return
        self.sock.sendto(msg.pack(self.mav), self.dest)

    def recv(self, until_s: float) -> Any | None:
        """The next mission message from the target addressed to us, or None at `until_s`."""
        while True:
            while self._pending:
                m = self._pending.pop(0)
                if self._ours(m):
                    return m
            left = until_s - time.monotonic()
            if left <= 0:
                return None
            r, _, _ = select.select([self.sock], [], [], left)
            if not r:
                return None
            try:
                data, addr = self.sock.recvfrom(65535)
            except OSError:
                continue
            if self.dest is None:
                self.dest = addr
            try:
                self._pending.extend(self.mav.parse_buffer(data) or [])
            except Exception:  # noqa: BLE001 - a corrupted datagram must not stop the client
                continue

    def wait_for_vehicle(self, timeout_s: float) -> bool:
        """Until a HEARTBEAT of the target arrives (the vehicle is up and the path is open)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            r, _, _ = select.select([self.sock], [], [], 0.1)
            if not r:
                continue
            data, addr = self.sock.recvfrom(65535)
            if self.dest is None:
                self.dest = addr
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001
                continue
            if any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == self.target[0] for m in msgs):
                return True
        return False

    def _ours(self, m: Any) -> bool:
        t = m.get_type()
        if not t.startswith("MISSION_") or m.get_srcSystem() != self.target[0] or \
                m.get_srcComponent() != self.target[1]:
            return False
        if getattr(m, "target_system", 0) not in (0, self.ids[0]) or \
                getattr(m, "target_component", 0) not in (0, self.ids[1]):
            return False
        return getattr(m, "mission_type", 0) == 0

    def _item_msg(self, seq: int, it: Item, legacy: bool) -> Any:
        ts, tc = self.target
        if legacy:
            return self.mav.mission_item_encode(ts, tc, seq, it.frame, it.command, 0, 1, it.param1, it.param2,
                                                it.param3, it.param4, it.x / 1e7, it.y / 1e7, it.z, 0)
        return self.mav.mission_item_int_encode(ts, tc, seq, it.frame, it.command, 0, 1, it.param1, it.param2,
                                                it.param3, it.param4, it.x, it.y, it.z, 0)

    def upload(self, plan: list[Item], *, item_timeout_s: float = 0.25, retries: int = 5) -> tuple[bool, str]:
        """(True, "") on the final ACCEPTED, else (False, why)."""
        ts, tc = self.target
        n = len(plan)
        count_msg = self.mav.mission_count_encode(ts, tc, n, 0)
        last = count_msg
        self.send(last)
        highest = -1        # highest seq sent in THIS upload
        tries_left = retries
        deadline = time.monotonic() + item_timeout_s
        while True:
            m = self.recv(deadline)
            if m is None:
                if tries_left == 0:
                    self.send(self.mav.mission_ack_encode(ts, tc, MAV_MISSION_OPERATION_CANCELLED, 0))
                    return False, f"timeout waiting after item {highest} of {n}"
                tries_left -= 1
                self.send(last)
                deadline = time.monotonic() + item_timeout_s
                continue
            t = m.get_type()
            if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                seq = int(m.seq)
                if not 0 <= seq < n or seq > highest + 1 or seq < highest:
                    continue  # not a request of this upload (a stale one of an abandoned upload)
                last = self._item_msg(seq, plan[seq], legacy=t == "MISSION_REQUEST")
                self.send(last)
                if seq > highest:
                    highest = seq
                    tries_left = retries
                deadline = time.monotonic() + item_timeout_s
            elif t == "MISSION_ACK":
                if m.type == MAV_MISSION_ACCEPTED:
                    if highest == n - 1:
                        return True, ""
                    continue  # a late ACK of an earlier transaction
                if m.type == MAV_MISSION_INVALID_SEQUENCE:
                    continue  # not final (ArduPilot sends it for a duplicate)
                return False, f"MISSION_ACK {m.type} after item {highest} of {n}"

    def download(self, *, timeout_s: float = 0.3, retries: int = 10) -> list[Item] | None:
        """The stored mission, or None if the vehicle did not answer."""
        ts, tc = self.target
        req = self.mav.mission_request_list_encode(ts, tc, 0)
        cnt = self._ask(req, lambda m: m.get_type() == "MISSION_COUNT", timeout_s, retries)
        if cnt is None:
            return None
        out: list[Item] = []
        for seq in range(int(cnt.count)):
            r = self.mav.mission_request_int_encode(ts, tc, seq, 0)
            m = self._ask(r, lambda m, seq=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq,
                          timeout_s, retries)
            if m is None:
                return None
            out.append(Item(m.frame, m.command, m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z))
        self.send(self.mav.mission_ack_encode(ts, tc, MAV_MISSION_ACCEPTED, 0))
        return out

    def _ask(self, msg: Any, accept, timeout_s: float, retries: int) -> Any | None:
        for _ in range(retries + 1):
            self.send(msg)
            end = time.monotonic() + timeout_s
            while True:
                m = self.recv(end)
                if m is None:
                    break
                if accept(m):
                    return m
        return None


# ------------------------------------------------------------------------------ vehicle
@dataclass
class Bench:
    """A running vehicle, a proxy in front of its first link, a client on each side."""

    vehicle: SitlProcess
    link: FaultLink
    lossy: SpecMissionClient
    clean: SpecMissionClient
    tmp: Any = None

    @classmethod
    def start(cls, up: FaultProfile, down: FaultProfile, seed: int, workdir: Path | None = None,
              speedup: str = "max") -> Bench:
        tmp = None
        if workdir is None:
            tmp = tempfile.TemporaryDirectory(prefix="torture_")
            workdir = Path(tmp.name)
        link = FaultLink(up=FaultProfile(), down=FaultProfile(), seed=seed)
        clean_port = free_udp_port()
        clean = SpecMissionClient(bind_port=clean_port)
        lossy = SpecMissionClient(("127.0.0.1", link.client_port))
        vehicle = None
        try:
            vehicle = SitlProcess(workdir, ports=[link.server_port, clean_port], speedup=speedup)
            if not clean.wait_for_vehicle(20.0):
                raise RuntimeError(f"no heartbeat from the vehicle: {vehicle.stderr()[-500:]}")
            # open the proxied path (the proxy learns both addresses), then switch the faults on
            lossy.send(lossy.mav.heartbeat_encode(6, 8, 0, 0, 4))
            if not lossy.wait_for_vehicle(10.0):
                raise RuntimeError("no heartbeat through the proxy")
            link.set_profiles(up=up, down=down)
        except BaseException:
            if vehicle is not None:
                vehicle.stop()
            link.close()
            lossy.close()
            clean.close()
            if tmp is not None:
                tmp.cleanup()
            raise
        return cls(vehicle, link, lossy, clean, tmp)

    def close(self) -> int:
        rc = self.vehicle.stop()[0]
        self.link.close()
        self.lossy.close()
        self.clean.close()
        if self.tmp is not None:
            self.tmp.cleanup()
        return rc


@dataclass
class TrialResult:
    kind: str          # exact | exact_reported_failure | clean | corrupt
    reported_ok: bool
    duration_s: float
    n_items: int
    detail: str = ""


@dataclass
class Summary:
    profile: str
    trials: list[TrialResult] = field(default_factory=list)

    def counts(self) -> Counter:
        return Counter(t.kind for t in self.trials)

    @property
    def exact(self) -> int:
        c = self.counts()
        return c["exact"] + c["exact_reported_failure"]

    @property
    def corrupt(self) -> int:
        return self.counts()["corrupt"]

    def line(self) -> str:
        c = self.counts()
        n = len(self.trials)
        durs = sorted(t.duration_s for t in self.trials if t.kind == "exact") or [math.nan]
        return (f"{self.profile}: {n} trials: exact {self.exact} ({100.0 * self.exact / max(n, 1):.1f} %; "
                f"of which final ACK lost for good: {c['exact_reported_failure']}), clean failure "
                f"{c['clean']}, corrupt {c['corrupt']}; exact upload time median "
                f"{durs[len(durs) // 2]:.2f} s, max {durs[-1]:.2f} s")


def run_trials(bench: Bench, profile: str, trials: int, seed: int, *, log=None) -> Summary:
    rng = random.Random(seed)
    out = Summary(profile)
    old = bench.clean.download()
    if old is None:
        raise RuntimeError("cannot download the mission over the clean link")
    for i in range(trials):
        plan = random_plan(rng)
        t0 = time.monotonic()
        ok, why = bench.lossy.upload(plan)
        dt = time.monotonic() - t0
        got = bench.clean.download()
        if same_plan(got, plan):
            kind = "exact" if ok else "exact_reported_failure"
        elif same_plan(got, old) and not ok:
            kind = "clean"
        else:
            again = bench.clean.download()  # confirm: anything else must be seen twice
            if same_plan(again, plan):
                kind = "exact" if ok else "exact_reported_failure"
            elif same_plan(again, old) and not ok:
                kind = "clean"
            else:
                kind = "corrupt"
                why = (f"reported {'ACCEPTED' if ok else why!r}; stored "
                       f"{None if again is None else len(again)} items, plan {len(plan)}, old {len(old)}")
            got = again
        out.trials.append(TrialResult(kind, ok, dt, len(plan), why))
        if got is not None:
            old = got
        if log is not None:
            print(f"  trial {i:3d}: {kind:22s} {dt:6.2f} s  {len(plan):2d} items  {why}", file=log,
                  flush=True)
    return out


def upload_500(bench: Bench, n: int = 500) -> tuple[float, bool]:
    """Seconds for an n-item upload over the clean link (and whether it was exact)."""
    rng = random.Random(500)
    plan = random_plan(rng, n, n)
    t0 = time.monotonic()
    ok, _ = bench.clean.upload(plan)
    dt = time.monotonic() - t0
    return dt, ok and same_plan(bench.clean.download(), plan)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", action="append", choices=sorted(PROFILES), default=None,
                    help="fault profile (repeatable; default drop30, outage, chaos, outage_full)")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--outage-full-trials", type=int, default=20,
                    help="trials of the unscaled 9 s / 25 s outage profile (slow)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--upload-500", action="store_true", help="only time a clean 500-item upload")
    ap.add_argument("--speedup", default="max", help="python -m sitl --speedup (default max)")
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    ap.add_argument("-v", "--verbose", action="store_true", help="one line per trial")
    a = ap.parse_args(argv)
    results: dict[str, Any] = {}
    if a.upload_500:
        bench = Bench.start(FaultProfile(), FaultProfile(), a.seed, speedup=a.speedup)
        try:
            times = []
            for _ in range(3):
                dt, ok = upload_500(bench)
                times.append(dt)
                print(f"clean loopback 500-item upload through python -m sitl --speedup {a.speedup}: "
                      f"{dt:.3f} s ({'exact' if ok else 'NOT exact'})", flush=True)
            results["upload_500_s"] = times
        finally:
            bench.close()
    else:
        for name in a.profile or ["drop30", "outage", "chaos", "outage_full"]:
            up, down = PROFILES[name]
            n = a.outage_full_trials if name == "outage_full" else a.trials
            bench = Bench.start(up, down, a.seed, speedup=a.speedup)
            try:
                s = run_trials(bench, name, n, a.seed, log=sys.stdout if a.verbose else None)
            finally:
                rc = bench.close()
            print(s.line() + ("" if rc == 0 else f" (sitl exit code {rc})"), flush=True)
            for t in s.trials:
                if t.kind == "corrupt":
                    print(f"  CORRUPT: {t.detail}")
            results[name] = {"counts": dict(s.counts()), "trials": len(s.trials),
                             "exact_fraction": s.exact / max(len(s.trials), 1),
                             "link_stats": {k: vars(v) for k, v in bench.link.stats.items()}}
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
