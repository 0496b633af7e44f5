"""GUIDED position targets (SET_POSITION_TARGET_LOCAL_NED / SET_POSITION_TARGET_GLOBAL_INT).

Only position targets are supported (velocity/acceleration bits must be ignored); frames
LOCAL_NED, LOCAL_OFFSET_NED, GLOBAL(_INT) and GLOBAL_RELATIVE_ALT(_INT). A target becomes one
minimum-jerk move of the navigator from the current reference; targets closer than 0.5 m to the
ground are raised to 0.5 m. Non-finite targets are refused with a STATUSTEXT.
"""

from __future__ import annotations

import math
from typing import Any

from firmware_py.modules import commander as cm
from mavlink_defs import dialect as d

SEV_WARNING = d.MAV_SEVERITY_WARNING


def handle_position_target(v: Any, msg: Any) -> None:
    """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT in GUIDED: a minimum-jerk move to the target."""
    if v.mode != cm.GUIDED or not v.airborne:
        v.text("Position target ignored: not flying in GUIDED", SEV_WARNING)
        return
    if int(msg.type_mask) & 0b111:  # position ignored: velocity/acceleration targets unsupported
        v.text("Position target: only position targets supported", SEV_WARNING)
        return
    pos = v.pos()
    here = v.nav.sample(v.now_s)[0] if v.nav.proc != "idle" else pos
    if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
        if msg.coordinate_frame == d.MAV_FRAME_LOCAL_NED:
            target = (msg.x, msg.y, msg.z)
        elif msg.coordinate_frame == d.MAV_FRAME_LOCAL_OFFSET_NED:
            target = (here[0] + msg.x, here[1] + msg.y, here[2] + msg.z)
        else:
            v.text(f"Position target: frame {msg.coordinate_frame} unsupported", SEV_WARNING)
            return
    else:
        f = v.frame
        if f is None:
            return
        n, e, _ = f.to_ned(msg.lat_int / 1e7, msg.lon_int / 1e7, f.alt0_m)
        if msg.coordinate_frame in (d.MAV_FRAME_GLOBAL_INT, d.MAV_FRAME_GLOBAL):
            down = f.alt0_m - msg.alt
        elif msg.coordinate_frame in (d.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                      d.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            down = -msg.alt
        else:
            v.text(f"Position target: frame {msg.coordinate_frame} unsupported", SEV_WARNING)
            return
        target = (n, e, down)
    if not all(math.isfinite(c) for c in target):
        v.text("Position target refused: not a finite position", SEV_WARNING)
        return
    if target[2] > v.nav.ground_alt_m * -1.0 - 0.5:  # keep targets at least 0.5 m up
        target = (target[0], target[1], -v.nav.ground_alt_m - 0.5)
    v.nav.goto(v.now_s, pos, target)
