"""Shared fixtures. Test helpers live in tests/support/ (on sys.path through pyproject's
``pythonpath``): ``sitl_process`` (the one SITL launcher), ``gs_autopilot_double`` and
``gs_lossy_link`` (scripted autopilots and a lossy UDP proxy for the ground-station tests)."""

from __future__ import annotations

import pytest
from sitl_process import SitlProcess


@pytest.fixture
def sitl_process(tmp_path):
    """``start(*extra, **kw) -> SitlProcess``; every SITL started is stopped after the test."""
    started: list[SitlProcess] = []

    def start(*extra: str, tmp=None, **kw) -> SitlProcess:
        s = SitlProcess(tmp or tmp_path / f"sitl{len(started)}", *extra, **kw)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()
