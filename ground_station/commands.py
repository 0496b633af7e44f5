"""The ground station's commands other than `fly` (ground_station.fly): upload, download, clear,
params, log, replay, report. Each takes the parsed arguments and an `Out`, returns the JSON result
and raises `CliError` (one line, exit code) on failure."""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

from ground_station.clients import (
    _mission_call,
    check_finite,
    do_download,
    load_mission,
    save_mission,
    to_vehicle,
    upload_and_verify,
)
from ground_station.link import (
    EXIT_INTERRUPTED,
    EXIT_LINK,
    EXIT_REFUSED,
    EXIT_USAGE,
    GCS_SYSID,
    CliError,
    one_line,
    open_connection,
    open_vehicle,
)
from ground_station.output import Out, ProgressBar


def cmd_upload(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    items = load_mission(args.file)
    v = open_vehicle(args, out)
    try:
        profile = v.identify()
        res = upload_and_verify(v, to_vehicle(items, profile), out, always_verify=False)
    finally:
        v.close()
    for note in res.notes:
        out.info(f"note: {note}")
    out.line(
        f"uploaded {len(items)} items from {args.file} to {args.connect} ({profile.label}, "
        f"mission id {res.mission_id})"
    )
    return {
        "ok": True,
        "items": len(items),
        "mission_id": res.mission_id,
        "autopilot": profile.name,
        "notes": res.notes,
    }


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
    value = check_finite(args.value, f"params set {args.name}") if args.action == "set" else None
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
        assert value is not None
        m = v.param_set(args.name, value)
        out.line(f"{m.param_id} = {m.param_value:g}")
        return {"ok": True, "name": m.param_id, "value": m.param_value}
    finally:
        v.close()


def cmd_log(args: argparse.Namespace, out: Out) -> dict[str, Any]:
    from ground_station.tlog import TlogError, TlogWriter, record_link

    try:
        writer = TlogWriter(args.out)
    except TlogError as exc:
        raise CliError(str(exc), EXIT_USAGE) from None
    try:
        master = open_connection(args.connect, args.baud)
    except CliError:
        writer.close()
        raise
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
    link = open_connection(args.out, args.baud)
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
                raise CliError(f"{args.out}: cannot send ({one_line(exc)})", EXIT_LINK) from None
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
