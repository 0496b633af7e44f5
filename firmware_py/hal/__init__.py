"""Hardware abstraction layer: what the FlightStack (``firmware_py.runtime``) is plugged into.

Interfaces (duck-typed; every implementation below honours them):

- sensors: ``sample() -> SensorSample | None`` (the step's values) and ``home`` (lat, lon, alt or
  None until a fix);
- motors: ``write(time_us, omega_rad_s[4], armed)``, ``last_omega_rad_s`` (what was commanded),
  ``last_time_us``, ``resend()``;
- links: ``link_id``, ``recv_pending() -> [MAVLink message]``, ``send(msg)``, ``close()``.

Implementations: ``sitl`` (UDP HIL link to the plant process, pymavlink GCS links, the wall and
lockstep clocks), ``memory`` (in-process simulator: float32-exact sample and controls, a MAVLink
link over in-memory byte queues), ``doubles`` (test doubles).
"""

from firmware_py.hal.doubles import ManualClock, RecordingMotorOutput
from firmware_py.hal.memory import MemoryLink, MemoryMotorOutput, MemorySensorInput, f32_round
from firmware_py.hal.sitl import (
    GpsFix,
    HalError,
    HilMotorOutput,
    HilSensorInput,
    MavLink,
    SimClock,
    UdpHilLink,
    parse_udp_endpoint,
    wall_s,
)

__all__ = ["GpsFix", "HalError", "HilMotorOutput", "HilSensorInput", "ManualClock", "MavLink", "MemoryLink",
           "MemoryMotorOutput", "MemorySensorInput", "RecordingMotorOutput", "SimClock", "UdpHilLink",
           "f32_round", "parse_udp_endpoint", "wall_s"]
