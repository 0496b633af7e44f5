"""Mission files and mission transactions as the commands use them (errors become CliError).

`upload_and_verify` is the one way `upload` and `fly` put a mission on a vehicle: upload (items
as MISSION_ITEM_INT, adaptive time-outs), and when the final MISSION_ACK never comes, a download
decides: the mission the vehicle holds is compared semantically (ground_station.mission_compare)
with the one sent, and only a real difference is a failure.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground_station.link import EXIT_LINK, EXIT_REFUSED, EXIT_USAGE, CliError, Vehicle
from ground_station.mission_compare import MissionComparison, compare_missions
from ground_station.missionfile import MissionItem
from ground_station.output import Out, ProgressBar
from ground_station.profiles import ARDUCOPTER, Profile


def load_mission(path: str) -> list[MissionItem]:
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


def save_mission(path: str, items: list[MissionItem]) -> None:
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


def same_item(a: MissionItem, b: MissionItem) -> str | None:
    """None if the downloaded item b is the uploaded a for the project's vehicle, else why not
    (kept for callers of the old exact comparison; `compare_missions` is the semantic one)."""
    from ground_station.profiles import ASMC

    cmp = compare_missions([a], [b], ASMC)
    return cmp.differences[0] if cmp.differences else None


def to_vehicle(items: list[MissionItem], profile: Profile) -> list[MissionItem]:
    """The items as this autopilot numbers them: PX4 has no home item (a WPL line 0 is dropped)."""
    if profile.home_is_item0 or not items:
        return list(items)
    from dataclasses import replace

    return [replace(it, seq=i) for i, it in enumerate(items[1:])]


def _mission_call(fn: Callable[[], Any]) -> Any:
    from ground_station.mission_client import MissionProtocolError

    try:
        return fn()
    except MissionProtocolError as exc:
        msg = str(exc)
        raise CliError(msg, EXIT_REFUSED if " refused " in msg else EXIT_LINK) from None
    except ValueError as exc:
        raise CliError(str(exc), EXIT_USAGE) from None


def do_download(v: Vehicle, out: Out) -> list[MissionItem]:
    from ground_station.mission_client import download_mission

    bar = ProgressBar("download", not out.quiet)
    try:
        return _mission_call(
            lambda: download_mission(
                v.master,
                target_system=v.sysid,
                target_component=v.compid,
                progress=lambda d, t: bar(d, t, f"{d}/{t} items"),
                on_retry=bar.retry,
            )
        )
    finally:
        bar.done()


@dataclass
class UploadResult:
    mission_id: int
    verified: MissionComparison | None = None  # set when a download was made
    notes: list[str] = field(default_factory=list)


def verify(v: Vehicle, items: list[MissionItem], out: Out) -> MissionComparison:
    """Download and compare with `items`; raises CliError on a real difference."""
    got = do_download(v, out)
    cmp = compare_missions(items, got, v.profile)
    if not cmp.same:
        raise CliError(
            f"{v.conn_str}: verify failed: {cmp.differences[0]}"
            + (f" (and {len(cmp.differences) - 1} more)" if len(cmp.differences) > 1 else ""),
            EXIT_REFUSED,
        )
    return cmp


BOOT_GRACE_S = 15.0


def upload_and_verify(v: Vehicle, items: list[MissionItem], out: Out, *, always_verify: bool) -> UploadResult:
    """Upload; on a missing final ACK (or with `always_verify`) download and compare.

    An ArduCopter that refuses the MISSION_COUNT with MAV_MISSION_NO_SPACE within `BOOT_GRACE_S`
    of its first HEARTBEAT on this link may still be booting: it answers heartbeats before its
    mission storage is initialised and says "Only 0 items are supported" until "ArduPilot Ready"
    (measured on ArduCopter 4.7-dev SITL, whose boot starts when the ground station connects). The
    upload is then re-tried every second until the grace has passed, with a note; any other refusal,
    and NO_SPACE from any other autopilot (the project's firmware: a mission too long), is final at
    once. Errors carry what the vehicle said (STATUSTEXT) during the attempt and in the 0.25 s
    after the refusal."""
    from ground_station.mission_client import MAV_MISSION_NO_SPACE, MissionRefused

    while True:
        t_try = time.monotonic()
        try:
            return _upload_once(v, items, out, always_verify=always_verify, t_try=t_try)
        except MissionRefused as exc:
            v.pump(0.25)  # ArduPilot sends its reason (STATUSTEXT) just after the MISSION_ACK
            booting = v.profile is ARDUCOPTER and exc.before_items and exc.result == MAV_MISSION_NO_SPACE
            age_s = time.monotonic() - v.first_hb_s
            why = f"{exc}{v.said_since(t_try)}"
            if not (booting and age_s + 1.0 < BOOT_GRACE_S):
                raise CliError(why, EXIT_REFUSED) from None
            out.info(f"note: {why}, {age_s:.1f} s after the vehicle's first heartbeat: "
                     "it may still be booting; retrying in 1 s")
            v.pump(1.0)


def _upload_once(v: Vehicle, items: list[MissionItem], out: Out, *, always_verify: bool,
                 t_try: float) -> UploadResult:
    from ground_station.mission_client import (
        FinalAckMissing,
        MissionProtocolError,
        MissionRefused,
        upload_mission,
    )

    bar = ProgressBar("upload", not out.quiet)
    result = UploadResult(mission_id=0)
    try:
        result.mission_id = upload_mission(
            v.master,
            items,
            target_system=v.sysid,
            target_component=v.compid,
            progress=lambda d, t: bar(d, t, f"{d}/{t} items"),
            on_retry=bar.retry,
        )
    except FinalAckMissing as exc:
        bar.done()
        out.info(f"note: {exc}; downloading to see what the vehicle stored")
        result.notes.append("final MISSION_ACK lost; the mission was verified by a download")
        always_verify = True
    except MissionRefused:
        raise
    except MissionProtocolError as exc:
        bar.done()
        raise CliError(f"{exc}{v.said_since(t_try)}", EXIT_LINK) from None
    except ValueError as exc:
        raise CliError(str(exc), EXIT_USAGE) from None
    finally:
        bar.done()
    if always_verify:
        result.verified = verify(v, items, out)
    return result


def check_finite(value_text: str, what: str) -> float:
    try:
        value = float(value_text)
    except ValueError:
        raise CliError(f"{what}: value '{value_text}' is not a number", EXIT_USAGE) from None
    if not math.isfinite(value):
        raise CliError(f"{what}: value must be finite, got {value_text}", EXIT_USAGE)
    return value
