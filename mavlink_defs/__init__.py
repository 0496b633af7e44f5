"""The project's MAVLink dialect ``asmc`` (``asmc.xml`` = ardupilotmega.xml, itself common.xml +
ArduPilot's messages, + ASMC_STATUS, ROTOR_STATUS, TASK_STATS, ESTIMATOR_INNOVATIONS, ids
46000-46003) and how to use it with pymavlink.

- ``load_dialect()`` returns the generated module ``mavlink_defs.generated.asmc`` (a normal
  pymavlink dialect module: ``MAVLink`` encoder/parser class, ``MAVLink_*_message`` classes,
  enum constants). ``from mavlink_defs import dialect`` gives the same module.
- ``mavlink_connection(device, **kw)`` is ``pymavlink.mavutil.mavlink_connection`` speaking our
  dialect in MAVLink 2.

How mavutil is made to use a module outside its package: ``mavutil.set_dialect(name)`` does
``__import__("pymavlink.dialects.v20." + name)`` and then walks the attributes
``pymavlink -> dialects -> v20 -> name``. ``register_with_pymavlink()`` puts our module into
``sys.modules`` under ``pymavlink.dialects.v20.asmc`` and sets it as attribute ``asmc`` of the
``pymavlink.dialects.v20`` package, so that import and that walk both find it; nothing is copied
into site-packages. Then ``mavlink_connection(..., dialect="asmc")`` selects it. Note that
``set_dialect`` is process-global: afterwards ``mavutil.mavlink`` is our module for every
connection created later in the process (harmless: our dialect is a superset of common and of ardupilotmega).
MAVProxy run as a separate program cannot see it this way; it ignores our messages (unknown ids
are dropped by its parser).

MAVLink 2: importing this package sets ``os.environ["MAVLINK20"] = "1"`` before pymavlink's
``mavutil`` is imported here; ``set_dialect`` reads that variable on every call, so even if
mavutil had been imported earlier in MAVLink 1 mode, the ``set_dialect("asmc")`` done by
``mavlink_connection`` picks the v20 module and the connection speaks MAVLink 2. Our messages
have ids above 255 and cannot be sent in MAVLink 1 at all.
"""

from __future__ import annotations

import os
import sys
from types import ModuleType
from typing import Any

os.environ["MAVLINK20"] = "1"

DIALECT_NAME = "asmc"
#: Message ids of the project's messages (see asmc.xml for why this range).
MSG_ID_RANGE = range(46000, 46100)

_PYMAVLINK_MODNAME = f"pymavlink.dialects.v20.{DIALECT_NAME}"


def load_dialect() -> ModuleType:
    """Return the generated dialect module (``mavlink_defs.generated.asmc``)."""
    from mavlink_defs.generated import asmc

    return asmc


def register_with_pymavlink() -> ModuleType:
    """Make ``mavutil.set_dialect("asmc")`` find our generated module; returns the module."""
    import pymavlink.dialects.v20 as v20

    mod = load_dialect()
    sys.modules.setdefault(_PYMAVLINK_MODNAME, mod)
    if sys.modules[_PYMAVLINK_MODNAME] is not mod:
        raise RuntimeError(f"{_PYMAVLINK_MODNAME}: another module is already registered under this name")
    setattr(v20, DIALECT_NAME, mod)
    return mod


def mavlink_connection(device: str, **kw: Any):
    """``pymavlink.mavutil.mavlink_connection(device, dialect="asmc", **kw)`` in MAVLink 2.

    ``device`` is any mavutil device string (``udpin:127.0.0.1:14550``, ``udpout:...``,
    ``tcp:...``, a serial port, a ``.tlog`` file). Passing ``dialect`` in ``kw`` is an error.
    """
    if "dialect" in kw:
        raise TypeError("mavlink_connection: 'dialect' is fixed to asmc; use pymavlink directly for others")
    os.environ["MAVLINK20"] = "1"
    register_with_pymavlink()
    from pymavlink import mavutil

    return mavutil.mavlink_connection(device, dialect=DIALECT_NAME, **kw)


def __getattr__(name: str) -> Any:
    # ``from mavlink_defs import dialect`` -> the generated module, imported lazily.
    if name == "dialect":
        return load_dialect()
    raise AttributeError(f"module 'mavlink_defs' has no attribute {name!r}")


__all__ = [
    "DIALECT_NAME",
    "MSG_ID_RANGE",
    "dialect",
    "load_dialect",
    "mavlink_connection",
    "register_with_pymavlink",
]
