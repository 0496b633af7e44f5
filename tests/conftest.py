"""Shared fixtures. Test helpers live in tests/support/ (on sys.path through pyproject's
``pythonpath``): ``sitl_process`` (the one SITL launcher), ``gs_autopilot_double`` and
``gs_lossy_link`` (scripted autopilots and a lossy UDP proxy for the ground-station tests)."""

from __future__ import annotations

import pytest
from sitl_process import SitlProcess


def pytest_collection_modifyitems(config, items):
    """The tests marked ``heavy`` (a minute or more of CPU each) first, by their marker's CPU
    estimate in seconds (``heavy(s)``, default 60), the rest in their order: `make test` runs on two
    xdist workers, and a heavy test left to the end is a tail that one worker runs while the other
    idles (longest-first scheduling)."""
    def key(it):
        m = it.get_closest_marker("heavy")
        return -(m.args[0] if m is not None and m.args else 60.0) if m is not None else 0.0
    items.sort(key=key)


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
