"""The MAVLink parameter protocol (PARAM_REQUEST_LIST / _READ, PARAM_SET -> PARAM_VALUE) over a
:class:`~firmware_py.params.store.ParamStore`. See ``firmware_py.params.store`` for the encoding."""

from __future__ import annotations

import struct
from typing import Any

from firmware_py.params.store import (
    _SEV_NOTICE,
    _SEV_WARNING,
    MAV_PARAM_TYPE_INT32,
    ParamDef,
    ParamStore,
    normalize_param_id,
)


class ParamProtocol:
    """MAVLink parameter microservice over a pymavlink ``MAVLink`` encoder object ``mav``.

    ``handle(msg)`` and ``poll(now_wall_s)`` return messages for the caller to send
    (``mav.send(m)`` or ``m.pack(mav)``). Our ids are ``mav.srcSystem``/``mav.srcComponent``.
    """

    def __init__(self, store: ParamStore, mav: Any, *, stream_burst: int | None = 10,
                 stream_interval_s: float = 0.05, int_encoding: str = "cast",
                 statustext: bool = True) -> None:
        if int_encoding not in ("cast", "bytewise"):
            raise ValueError(f"int_encoding {int_encoding!r}: must be 'cast' or 'bytewise'")
        if stream_burst is not None and stream_burst < 1:
            raise ValueError(f"stream_burst {stream_burst}: must be >= 1 or None")
        self.store = store
        self.mav = mav
        self.stream_burst = stream_burst
        self.stream_interval_s = float(stream_interval_s)
        self.int_encoding = int_encoding
        self.statustext = statustext
        self._queue: list[int] = []
        self._next_send_s: float | None = None
        self.last_reject: str = ""

    # --- encoding -----------------------------------------------------------------------------

    def _wire_value(self, d: ParamDef, value: float) -> float:
        if d.type == "INT32" and self.int_encoding == "bytewise":
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return value

    def _value_from_set(self, d: ParamDef, msg: Any) -> float:
        v = float(msg.param_value)
        if self.int_encoding == "bytewise" and msg.param_type == MAV_PARAM_TYPE_INT32:
            return float(struct.unpack("<i", struct.pack("<f", v))[0])
        return v

    def param_value_msg(self, index: int) -> Any:
        """PARAM_VALUE for parameter ``index`` with its current value."""
        d = self.store.table.defs[index]
        return self.mav.param_value_encode(
            d.name.encode("ascii"),
            self._wire_value(d, self.store.get_by_index(index)),
            d.mav_type,
            len(self.store.table),
            index,
        )

    def _text(self, severity: int, text: str) -> list[Any]:
        if not self.statustext:
            return []
        return [self.mav.statustext_encode(severity, text[:50].encode("ascii", errors="replace"))]

    # --- protocol -----------------------------------------------------------------------------

    def _addressed_to_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.mav.srcSystem) and tc in (0, self.mav.srcComponent)

    def handle(self, msg: Any) -> list[Any]:
        """React to one received message; non-parameter messages return []."""
        mtype = msg.get_type()
        if mtype not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            return []
        if not self._addressed_to_us(msg):
            return []
        if mtype == "PARAM_REQUEST_LIST":
            self._queue = list(range(len(self.store.table)))
            if self.stream_burst is None:
                return self._drain(len(self._queue))
            self._next_send_s = None
            return self._drain(self.stream_burst)
        if mtype == "PARAM_REQUEST_READ":
            return self._handle_read(msg)
        return self._handle_set(msg)

    def _handle_read(self, msg: Any) -> list[Any]:
        table = self.store.table
        if msg.param_index >= 0:
            if msg.param_index >= len(table):
                return self._text(_SEV_WARNING, f"PARAM read: no index {msg.param_index}")
            return [self.param_value_msg(msg.param_index)]
        name = normalize_param_id(msg.param_id)
        if name not in table:
            return self._text(_SEV_WARNING, f"PARAM read: unknown {name}")
        return [self.param_value_msg(table.index(name))]

    def _handle_set(self, msg: Any) -> list[Any]:
        table = self.store.table
        name = normalize_param_id(msg.param_id)
        if name not in table:
            self.last_reject = f"unknown parameter {name!r}"
            return self._text(_SEV_WARNING, f"PARAM set: unknown {name}")
        d = table.get_def(name)
        ok, reason = self.store.set(name, self._value_from_set(d, msg))
        out = [self.param_value_msg(table.index(name))]
        if not ok:
            self.last_reject = reason
            out += self._text(_SEV_WARNING, f"PARAM set rejected: {reason}")
        elif d.reboot_required and reason != "unchanged":
            out += self._text(_SEV_NOTICE, f"{name}: reboot required")
        return out

    def _drain(self, n: int) -> list[Any]:
        batch, self._queue = self._queue[:n], self._queue[n:]
        return [self.param_value_msg(i) for i in batch]

    @property
    def streaming(self) -> bool:
        """True while a PARAM_REQUEST_LIST answer is still being streamed."""
        return bool(self._queue)

    def poll(self, now_wall_s: float) -> list[Any]:
        """Next paced batch of a running list stream ([] when idle or not yet due)."""
        if not self._queue:
            return []
        if self._next_send_s is not None and now_wall_s < self._next_send_s:
            return []
        self._next_send_s = now_wall_s + self.stream_interval_s
        return self._drain(self.stream_burst or len(self._queue))


# --- documentation ----------------------------------------------------------------------------

