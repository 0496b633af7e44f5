"""Round-trip time estimate of a request/answer protocol (RFC 6298: Jacobson/Karels smoothing).

Used by the vehicle's mission server (re-request interval of an expected item) and by the ground
station's mission client and command link (reply time-outs). The caller applies Karn's rule: it
samples only answers to first transmissions. Plain floats, seconds.
"""

from __future__ import annotations


class RoundTrip:
    """Smoothed round trip ``srtt_s`` (None before the first sample) and its variation
    ``rttvar_s`` [s]; ``samples``: how many were taken."""

    def __init__(self) -> None:
        self.srtt_s: float | None = None
        self.rttvar_s = 0.0
        self.samples = 0

    def sample(self, rtt_s: float) -> None:
        """One measured round trip [s]; a negative one (a clock that went backwards) is ignored."""
        if rtt_s < 0.0:
            return
        self.samples += 1
        if self.srtt_s is None:
            self.srtt_s, self.rttvar_s = rtt_s, rtt_s / 2.0
        else:
            self.rttvar_s = 0.75 * self.rttvar_s + 0.25 * abs(self.srtt_s - rtt_s)
            self.srtt_s = 0.875 * self.srtt_s + 0.125 * rtt_s

    def timeout_s(self, ceiling_s: float, floor_s: float, unsampled_s: float | None = None) -> float:
        """``srtt + 4 rttvar`` within [``floor_s``, ``ceiling_s``]; before the first sample
        ``unsampled_s`` (default ``ceiling_s``)."""
        if self.srtt_s is None:
            return ceiling_s if unsampled_s is None else unsampled_s
        return min(ceiling_s, max(floor_s, self.srtt_s + 4.0 * self.rttvar_s))
