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
default udpin:0.0.0.0:14550; a serial device with --baud), --json, -q, --timeout S,
--signing-key FILE (MAVLink 2 signing: sign everything sent, accept only correctly signed frames;
64 hex digits or a passphrase, as MAVProxy's `signing key`; docs/security.md).

Exit codes: 0 success; 1 the mission did not complete; 2 bad input (usage, mission file, log);
3 link problem (no vehicle heartbeat, no reply within the time-out: the message names the
endpoint and what was expected); 4 the vehicle refused (mission ACK, COMMAND_ACK, parameter);
130 interrupted (Ctrl-C; during `fly` after arming the vehicle is first told to RTL or LAND).
Every error is one line on stderr ("asmc-gcs: error: ..."); with --json a JSON object
{"ok": false, "error": ..., "exit_code": ...} goes to stdout as well.

Autopilots: ArduCopter, PX4 multicopter and the project's firmware, told apart by HEARTBEAT and
AUTOPILOT_VERSION (ground_station.profiles; `--autopilot NAME` forces one). Mission item 0 is
home on ArduPilot-identity vehicles; a `.plan` is uploaded with its plannedHomePosition inserted
as item 0 (missionfile.with_home) and downloaded the inverse way; PX4 gets no home item.

Modules: cli (this: parsing, main), commands (upload, download, clear, params, log, replay,
report), fly, link (connection, heartbeat, identification, commands), clients (mission files and
transactions), output (lines, progress bar).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from ground_station.clients import load_mission, same_item, save_mission  # noqa: F401  (public API)
from ground_station.commands import (
    cmd_clear,
    cmd_download,
    cmd_log,
    cmd_params,
    cmd_replay,
    cmd_report,
    cmd_upload,
)
from ground_station.fly import cmd_fly
from ground_station.link import (  # noqa: F401  (public API: exit codes)
    DEFAULT_CONNECT,
    EXIT_INTERRUPTED,
    EXIT_LINK,
    EXIT_MISSION_FAILED,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_USAGE,
    CliError,
    Vehicle,
    load_signing_key,
    open_vehicle,
)
from ground_station.output import Out, ProgressBar  # noqa: F401
from ground_station.profiles import PROFILES


# --------------------------------------------------------------------------- parsing
class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        where = self.prog.removeprefix("asmc-gcs").strip()
        raise CliError(f"{where}: {message}" if where else message, EXIT_USAGE)


_COMMON_DEFAULTS = {
    "connect": DEFAULT_CONNECT,
    "baud": 115200,
    "json": False,
    "quiet": False,
    "timeout": 5.0,
    "autopilot": "auto",
    "signing_key": None,
}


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
    p.add_argument(
        "--signing-key",
        default=s,
        metavar="FILE",
        help="MAVLink 2 signing key file (64 hex digits or a passphrase); default: no signing",
    )
    p.add_argument(
        "--autopilot",
        choices=("auto", *PROFILES),
        default=s,
        help="autopilot profile (default auto: from HEARTBEAT and AUTOPILOT_VERSION)",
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
    _add_fly_options(add("fly", "upload, verify, arm, fly the mission in AUTO, log and summarise"))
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
    _add_params_actions(add("params", "list, get or set vehicle parameters"))
    return p


def _add_fly_options(sp: argparse.ArgumentParser) -> None:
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
    sp.add_argument(
        "--truth",
        default=None,
        metavar="CONN",
        help="also receive a simulator's truth (SIM_STATE, SYSTEM_TIME) on CONN, e.g. udpin:127.0.0.1:14560 "
        "for `python -m sitl --sim-state udpout:127.0.0.1:14560`; logged and reported (estimate vs truth)",
    )


def _add_params_actions(sp: argparse.ArgumentParser) -> None:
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
        if args.signing_key is not None:
            load_signing_key(args.signing_key)  # a bad key file is refused before anything is sent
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
