"""Stream pacing (``telemetry.StreamTable.due``): a raised rate or a clock that went back must give
the stream its new rate, not one message per telemetry run."""

from __future__ import annotations

import pytest

from firmware_py.modules.telemetry import StreamTable

RUN_S = 0.02  # the 50 Hz telemetry task


def _count(t: StreamTable, name: str, k0: int, runs: int) -> int:
    return sum(name in t.due((k0 + k) * RUN_S) for k in range(runs))


@pytest.mark.parametrize("phase", range(5))
@pytest.mark.parametrize("new_hz", [25.0, 30.0, 40.0])
def test_raised_param_rate_streams_at_the_new_rate(phase, new_hz):
    hz = {"TEL_ASMC_HZ": 10.0, "TEL_ROTOR_HZ": 10.0, "TEL_TASK_HZ": 5.0}
    t = StreamTable(lambda p: hz[p])
    start = 100 + phase
    assert _count(t, "ASMC_STATUS", 0, start) == pytest.approx(start * RUN_S * 10.0, abs=1)
    hz["TEL_ASMC_HZ"] = new_hz
    assert _count(t, "ASMC_STATUS", start, 250) == pytest.approx(250 * RUN_S * new_hz, abs=2)


def test_clock_reset_streams_at_the_rate_again():
    t = StreamTable(lambda p: 10.0)
    _count(t, "ATTITUDE", 5000, 500)  # 100 s on
    assert _count(t, "ATTITUDE", 0, 250) == pytest.approx(250 * RUN_S * 10.0, abs=1)  # 10 Hz, not 50


def test_steady_streams_keep_their_phase():
    t = StreamTable(lambda p: 20.0)
    sent = [k for k in range(100) if "ATTITUDE" in t.due(k * RUN_S)]
    assert len(sent) == 20 and sent[0] == 0  # 10 Hz from the first run
    assert {b - a for a, b in zip(sent, sent[1:])} <= {4, 5, 6}  # on its phase (float rounding: +-1 run)
