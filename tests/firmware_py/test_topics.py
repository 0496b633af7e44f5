"""The hot topics' hand-written constructors behave as the dataclass-generated ones would."""

import dataclasses
import inspect

import pytest

from firmware_py.topics import AttitudeSetpoint, ControlSignals, PositionReference, VehicleState

FAST = (VehicleState, PositionReference, AttitudeSetpoint, ControlSignals)


@pytest.mark.parametrize("cls", FAST)
def test_signature_matches_fields_and_defaults(cls):
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    fields = dataclasses.fields(cls)
    assert [p.name for p in params] == [f.name for f in fields]
    for p, f in zip(params, fields):
        want = inspect.Parameter.empty if f.default is dataclasses.MISSING else f.default
        assert p.default == want, (cls.__name__, f.name)


@pytest.mark.parametrize("cls", FAST)
def test_frozen_dataclass_semantics(cls):
    names = [f.name for f in dataclasses.fields(cls)]
    vals = [float(i) + 0.5 for i in range(len(names))]
    a, b = cls(*vals), cls(**dict(zip(names, vals)))
    assert a == b and hash(a) == hash(b)
    assert [getattr(a, n) for n in names] == vals  # every field stored, in order
    assert dataclasses.asdict(a) == dict(zip(names, vals))
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(a, names[0], 1.0)
    c = dataclasses.replace(a, **{names[-1]: -1.0})
    assert getattr(c, names[-1]) == -1.0 and c != a and getattr(a, names[-1]) == vals[-1]
    assert repr(a).startswith(cls.__name__ + "(")


def test_defaults_apply():
    st = VehicleState(1.0, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.1, 0.2, 0.3), (0.0, 0.0, 0.0))
    assert st.rates_body_rad_s == (0.0, 0.0, 0.0) and st.rotor_gyro_rad_s == 0.0
    assert AttitudeSetpoint(0.1, 0.2, 0.3).thrust_n == 0.0
    assert PositionReference((1.0, 2.0, 3.0)).yaw_rate_rad_s == 0.0
