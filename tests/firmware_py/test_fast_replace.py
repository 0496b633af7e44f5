"""The positional ``_replace`` of the ASMC's NamedTuple states equals NamedTuple's own."""

from __future__ import annotations

from typing import NamedTuple

import pytest

from firmware_py.lib.control import asmc
from firmware_py.lib.control.fast_replace import positional_replace


class _Plain(NamedTuple):
    a: float = 1.0
    b: tuple = (2.0, 3.0)
    c: object = None


@positional_replace
class _Fast(NamedTuple):
    a: float = 1.0
    b: tuple = (2.0, 3.0)
    c: object = None


@pytest.mark.parametrize("kw", [{}, {"a": 5.0}, {"b": (0.1,), "c": None}, {"a": 0.0, "b": (), "c": 7}])
def test_same_as_namedtuple_replace(kw):
    got = _Fast(9.0, (1.0,), "x")._replace(**kw)
    want = _Plain(9.0, (1.0,), "x")._replace(**kw)
    assert tuple(got) == tuple(want) and type(got) is _Fast


def test_unknown_field_refused():
    with pytest.raises(TypeError):
        _Fast()._replace(d=1.0)


def test_asmc_states_use_it():
    for cls in (asmc.AxisState, asmc.PositionState, asmc.AttitudeState, asmc.TransObsState, asmc.AttObsState):
        st = cls()
        f = cls._fields[0]
        r = st._replace(**{f: "marker"})
        assert r[0] == "marker" and tuple(r[1:]) == tuple(st[1:]) and type(r) is cls
