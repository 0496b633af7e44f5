"""Test doubles of the HAL: a hand-advanced clock and a motor output that records."""

from __future__ import annotations

from collections.abc import Sequence

from firmware_py.hal.sitl import SimClock


class ManualClock(SimClock):
    """Test double: a SimClock advanced by hand."""

    def advance_us(self, dt_us: int) -> int:
        self.set_time_us(self.now_us + int(dt_us))
        return self.now_us


class RecordingMotorOutput:
    """Test double: records (time_us, omegas, armed)."""

    def __init__(self) -> None:
        self.writes: list[tuple[int, tuple[float, ...], bool]] = []
        self.last_omega_rad_s: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def write(self, time_us: int, omega_rad_s: Sequence[float], armed: bool) -> None:
        self.last_omega_rad_s = tuple(float(w) for w in omega_rad_s[:4])  # type: ignore[assignment]
        self.writes.append((time_us, self.last_omega_rad_s, armed))

    def resend(self) -> None:
        pass
