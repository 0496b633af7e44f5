"""A simulated battery (as PX4's SITL battery simulator: the firmware models its own battery,
the plant sends none): capacity, a current drawn by the rotors, state of charge, voltage.

Model, per failsafe-task step ``dt_s`` (10 Hz): current ``I = BATT_IDLE_A + BATT_A_PER_N * U1``
while armed (0 disarmed) [A], ``used_mah += I dt / 3.6``, remaining ``100 (1 - used/capacity)`` %,
voltage ``cells * (3.3 V + 0.9 V * remaining/100)`` (a linear 3.3..4.2 V per cell curve). Crude on
purpose: it exists so that low-battery failsafes can be exercised, not to predict flight time.
"""

from __future__ import annotations


class BatterySim:
    def __init__(self) -> None:
        self.used_mah = 0.0
        self.current_a = 0.0

    def update(self, dt_s: float, thrust_n: float, armed: bool, *, idle_a: float, a_per_n: float) -> None:
        self.current_a = (idle_a + a_per_n * max(thrust_n, 0.0)) if armed else 0.0
        self.used_mah += self.current_a * dt_s / 3.6

    def remaining_pct(self, capacity_mah: float) -> float:
        return max(0.0, 100.0 * (1.0 - self.used_mah / capacity_mah))

    def voltage_v(self, capacity_mah: float, cells: int) -> float:
        return cells * (3.3 + 0.9 * self.remaining_pct(capacity_mah) / 100.0)
