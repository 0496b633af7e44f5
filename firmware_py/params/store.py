"""Firmware parameters: declared once, validated, persisted, served over MAVLink, documented.

Design (after PX4's ``*_params.yaml`` and ArduPilot's ``@Param`` tables):

- Every runtime setting (gain, limit, rate, failsafe) is one :class:`ParamDef` in
  ``firmware_py/params/table.py``: name, default, range, unit, doc, MAVLink type. Nothing else
  declares a default. The :class:`ParamTable` checks the declarations once at import time and
  fixes each parameter's index = its position in the declaration order. Indices are what the
  MAVLink parameter protocol uses to fill gaps in a download; a new parameter is appended to
  its group, so the indices after it move between firmware versions, as in ArduPilot and PX4, and
  a ground station re-reads the list (``docs/parameters.md`` lists the indices; ``--check``
  catches a table and a document that disagree).
- :class:`ParamStore` holds the values. Values are float32, as on the wire: a ground station
  can only send a float32, so the stored value, the range check and the echo all use float32
  rounding (otherwise ``0.1`` sent by a GCS could fail a ``max=0.1`` check). ``set`` rejects
  unknown names, NaN/inf, out-of-range values and non-integers for INT32 parameters; a rejected
  set keeps the old value. Every accepted change bumps ``version`` and calls the subscribers,
  so the controller re-reads gains only when something changed.
- Persistence: a JSON file (``{"format": "asmc-params", "version": 1, "params": {NAME: value}}``)
  holding only the values that differ from their defaults, so a changed default reaches
  vehicles that never touched that parameter (ArduPilot does the same). Written atomically
  (temporary file in the same directory, fsync, ``os.replace``) after each accepted set.
  Loading ignores unknown names and invalid or out-of-range values, each with a warning string
  in ``store.warnings``. A corrupt file (not JSON, wrong structure) -> **fallback to defaults**:
  the file is renamed to ``<name>.corrupt`` (kept for inspection, not overwritten by the next
  save) and a warning says so; ``strict=True`` raises :class:`ParamFileError` instead.
- :class:`ParamProtocol` serves the MAVLink parameter microservice with a pymavlink
  ``MAVLink`` encoder object (any dialect that includes common):

  * PARAM_REQUEST_LIST: every PARAM_VALUE with ``param_index``/``param_count``. Paced: the first
    ``stream_burst`` come back from ``handle``, the rest from ``poll(now_wall_s)``, at most
    ``stream_burst`` every ``stream_interval_s`` seconds of wall time (the link's clock, not sim
    time), so a long table does not flood a radio link. A new request restarts the stream.
    ``stream_burst=None`` returns the whole list from ``handle``.
  * PARAM_REQUEST_READ: by index when ``param_index >= 0`` (the name is then ignored, as the
    spec says), else by name. Unknown -> no PARAM_VALUE (the common-dialect protocol has no
    error reply; PARAM_ERROR exists only in the development dialect), plus a STATUSTEXT.
  * PARAM_SET: apply, then ALWAYS broadcast PARAM_VALUE with the current value (the new one, or
    the old one when rejected, so the GCS sees the set failed); a rejection or a
    reboot-required change also yields a STATUSTEXT saying why. Unknown name -> STATUSTEXT only.
  * Requests addressed to another system or component are ignored (0 = broadcast).
  * Names: char[16], NUL-terminated only when shorter than 16. pymavlink cuts at the first NUL;
    :func:`normalize_param_id` also accepts raw bytes, cuts at NUL, limits to 16 characters and
    upper-cases (MAVProxy upper-cases too).
  * INT32 parameters use the **C-cast** encoding (``param_value = float(int_value)``, the
    ArduPilot convention, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), not PX4's byte-wise
    union. Reason: MAVProxy decodes byte-wise only for PX4 autopilots and otherwise shows
    ``param_value`` as is, and its ``param set`` sends REAL32 with the plain float unless it
    learnt a PX4 type; the project's identity is ArduPilot-like (see interop notes). So a
    PARAM_SET's value is read numerically whatever ``param_type`` it carries, and PARAM_VALUE
    reports the declared type (MAV_PARAM_TYPE_INT32 or REAL32). ``int_encoding="bytewise"``
    switches to the PX4 convention for both directions. If the vehicle sends
    AUTOPILOT_VERSION, set the matching capability bit.
- ``python -m firmware_py.params --doc`` writes ``docs/parameters.md`` from the table;
  ``--check`` exits 1 when that file is stale.
"""

from __future__ import annotations

import json
import math
import os
import re
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

NAME_MAX_LEN = 16
_NAME_RE = re.compile(r"^[A-Z][A-Z0-9_]*$")
PARAM_TYPES = ("REAL32", "INT32")
# MAV_PARAM_TYPE values (common.xml), kept here so this module does not need a dialect import.
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
_MAV_TYPE_OF = {"REAL32": MAV_PARAM_TYPE_REAL32, "INT32": MAV_PARAM_TYPE_INT32}
FILE_FORMAT = "asmc-params"
FILE_VERSION = 1
DEFAULT_FILENAME = "params.json"
# MAV_SEVERITY values used in STATUSTEXT replies.
_SEV_WARNING = 4
_SEV_NOTICE = 5


class ParamTableError(ValueError):
    """A parameter declaration is invalid; the message names the parameter and the reason."""


class ParamFileError(ValueError):
    """The parameter file cannot be used; the message names the file and the reason."""


def f32(x: float) -> float:
    """Round to the nearest float32 (what a MAVLink float field carries)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


@dataclass(frozen=True)
class ParamDef:
    """One parameter declaration.

    name: <= 16 characters, ``[A-Z][A-Z0-9_]*``. default/min/max in ``unit``.
    type: "REAL32" or "INT32" (MAV_PARAM_TYPE). reboot_required: the firmware reads the value
    only at start; a change is stored but takes effect after a restart.
    """

    name: str
    default: float
    min: float
    max: float
    unit: str
    doc: str
    type: str = "REAL32"
    reboot_required: bool = False

    @property
    def mav_type(self) -> int:
        return _MAV_TYPE_OF[self.type]


class ParamTable:
    """Validated, ordered parameter declarations; index = declaration order."""

    def __init__(self, defs: Iterable[ParamDef]) -> None:
        self.defs: tuple[ParamDef, ...] = tuple(defs)
        self._index: dict[str, int] = {}
        for i, d in enumerate(self.defs):
            self._validate(d)
            if d.name in self._index:
                first = self._index[d.name]
                raise ParamTableError(f"parameter {d.name}: declared twice (indices {first} and {i})")
            self._index[d.name] = i
        if len(self.defs) > 0x7FFF:
            raise ParamTableError(f"parameter table: {len(self.defs)} parameters exceed int16 param_index")

    @staticmethod
    def _validate(d: ParamDef) -> None:
        if not isinstance(d.name, str) or not d.name:
            raise ParamTableError(f"parameter {d.name!r}: name must be a non-empty string")
        if len(d.name) > NAME_MAX_LEN:
            raise ParamTableError(f"parameter {d.name}: name longer than {NAME_MAX_LEN} characters")
        if not _NAME_RE.match(d.name):
            raise ParamTableError(f"parameter {d.name}: name must match [A-Z][A-Z0-9_]*")
        if d.type not in PARAM_TYPES:
            raise ParamTableError(f"parameter {d.name}: type {d.type!r} not one of {PARAM_TYPES}")
        for field in ("default", "min", "max"):
            v = getattr(d, field)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ParamTableError(f"parameter {d.name}: {field} {v!r} is not a finite number")
        if d.min > d.max:
            raise ParamTableError(f"parameter {d.name}: min {d.min} > max {d.max}")
        if not d.min <= d.default <= d.max:
            raise ParamTableError(f"parameter {d.name}: default {d.default} outside [{d.min}, {d.max}]")
        if d.type == "INT32":
            for field in ("default", "min", "max"):
                v = getattr(d, field)
                if v != int(v) or abs(v) > 2**24:
                    raise ParamTableError(
                        f"parameter {d.name}: INT32 {field} {v} must be an integer with |v| <= 2**24 "
                        "(exact in the float32 C-cast encoding)"
                    )
        if not d.doc.strip():
            raise ParamTableError(f"parameter {d.name}: doc is empty")

    def __len__(self) -> int:
        return len(self.defs)

    def __iter__(self):
        return iter(self.defs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def index(self, name: str) -> int:
        """Index of ``name``; KeyError if unknown."""
        return self._index[name]

    def get_def(self, name: str) -> ParamDef:
        return self.defs[self._index[name]]

    def names(self) -> list[str]:
        return [d.name for d in self.defs]


Subscriber = Callable[[str, float], None]


class ParamStore:
    """Current parameter values, with validation, persistence and change notification.

    ``path=None``: in memory only. ``autosave``: write the file after each accepted set.
    ``strict``: a corrupt file raises ParamFileError instead of falling back to defaults.
    """

    def __init__(self, table: ParamTable, path: Path | None = None, *, autosave: bool = True,
                 strict: bool = False) -> None:
        self.table = table
        self.path = Path(path) if path is not None else None
        self.autosave = autosave
        self.warnings: list[str] = []
        self.version = 0
        self.reboot_pending: set[str] = set()
        self._values: list[float] = [f32(float(d.default)) for d in table.defs]
        self._subscribers: list[Subscriber] = []
        if self.path is not None and self.path.exists():
            self._load(strict=strict)

    # --- access -------------------------------------------------------------------------------

    def get(self, name: str) -> float:
        """Current value of ``name`` (float; KeyError naming the parameter if unknown)."""
        try:
            return self._values[self.table.index(name)]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r}") from None

    def get_int(self, name: str) -> int:
        """Current value of an INT32 parameter as int."""
        return int(self.get(name))

    def get_by_index(self, index: int) -> float:
        return self._values[index]

    def snapshot(self) -> dict[str, float]:
        """All values by name (a copy)."""
        return {d.name: v for d, v in zip(self.table.defs, self._values, strict=True)}

    def subscribe(self, callback: Subscriber) -> None:
        """Call ``callback(name, new_value)`` after every accepted change of a value."""
        self._subscribers.append(callback)

    # --- change -------------------------------------------------------------------------------

    def check(self, name: str, value: Any) -> tuple[bool, str, float]:
        """Validate without applying: (ok, reason, value as it would be stored)."""
        if name not in self.table:
            return False, f"unknown parameter {name!r}", math.nan
        d = self.table.get_def(name)
        try:
            v = float(value)
        except (TypeError, ValueError):
            return False, f"{name}: value {value!r} is not a number", math.nan
        if not math.isfinite(v):
            return False, f"{name}: value {v} is not finite", v
        v32 = f32(v)
        if not f32(d.min) <= v32 <= f32(d.max):
            return False, f"{name}: {v:g} outside [{d.min:g}, {d.max:g}] {d.unit}".rstrip(), v32
        if d.type == "INT32" and v32 != int(v32):
            return False, f"{name}: {v:g} is not an integer (INT32)", v32
        return True, "", v32

    def set(self, name: str, value: Any) -> tuple[bool, str]:
        """Apply ``value``; returns (ok, reason). Rejected -> old value kept, reason says why."""
        ok, reason, v32 = self.check(name, value)
        if not ok:
            return False, reason
        i = self.table.index(name)
        if self._values[i] == v32:
            return True, "unchanged"
        self._values[i] = v32
        self.version += 1
        d = self.table.defs[i]
        if d.reboot_required:
            self.reboot_pending.add(name)
        if self.autosave and self.path is not None:
            self.save()
        for cb in list(self._subscribers):
            cb(name, v32)
        return True, "reboot required" if d.reboot_required else ""

    def reset_to_defaults(self) -> None:
        """All values back to defaults (one version bump, subscribers told of each change)."""
        changed = []
        for i, d in enumerate(self.table.defs):
            dv = f32(float(d.default))
            if self._values[i] != dv:
                self._values[i] = dv
                changed.append((d.name, dv))
        if changed:
            self.version += 1
            if self.autosave and self.path is not None:
                self.save()
            for name, v in changed:
                for cb in list(self._subscribers):
                    cb(name, v)

    # --- persistence --------------------------------------------------------------------------

    def to_json(self) -> str:
        pairs = zip(self.table.defs, self._values, strict=True)
        non_default = {d.name: v for d, v in pairs if v != f32(float(d.default))}
        doc = {"format": FILE_FORMAT, "version": FILE_VERSION, "params": non_default}
        return json.dumps(doc, indent=2, sort_keys=True) + "\n"

    def save(self, path: Path | None = None) -> Path:
        """Write the non-default values atomically to ``path`` (default: self.path)."""
        target = Path(path) if path is not None else self.path
        if target is None:
            raise ParamFileError("parameter store has no file path to save to")
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{target.name}.tmp{os.getpid()}")
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(self.to_json())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
        return target

    def _load(self, *, strict: bool) -> None:
        assert self.path is not None
        try:
            entries = _read_param_file(self.path)
        except ParamFileError as exc:
            if strict:
                raise
            aside = self.path.with_name(self.path.name + ".corrupt")
            os.replace(self.path, aside)
            self.warnings.append(f"{exc}; using defaults; file moved to {aside.name}")
            return
        for name, value in entries.items():
            if name not in self.table:
                self.warnings.append(f"{self.path.name}: unknown parameter {name!r} ignored")
                continue
            ok, reason, v32 = self.check(name, value)
            if not ok:
                self.warnings.append(f"{self.path.name}: {reason}; default kept")
                continue
            self._values[self.table.index(name)] = v32


def _read_param_file(path: Path) -> Mapping[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ParamFileError(f"{path}: corrupt parameter file ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != FILE_FORMAT:
        raise ParamFileError(f"{path}: not a parameter file (missing format {FILE_FORMAT!r})")
    if doc.get("version") != FILE_VERSION:
        raise ParamFileError(f"{path}: unsupported parameter file version {doc.get('version')!r}")
    params = doc.get("params")
    if not isinstance(params, dict):
        raise ParamFileError(f"{path}: 'params' is not an object")
    return params


def normalize_param_id(raw: str | bytes | bytearray) -> str:
    """Parameter name from a char[16] field: cut at the first NUL, at most 16 chars, upper-case."""
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).split(b"\x00", 1)[0].decode("ascii", errors="replace")
    else:
        raw = raw.split("\x00", 1)[0]
    return raw[:NAME_MAX_LEN].strip().upper()


