"""Plant: hover equilibrium, free fall, ground contact, torque-free rotation, thesis model."""

import math
import os

import pytest

from sitl.plant import Plant, VehicleParams, euler_from_quat, quat_from_euler


def _set_rotors(pl: Plant, w: float) -> None:
    pl.set_motor_commands([w] * 4)
    rot, off = (pl._xt, 12) if pl.model == "thesis" else (pl._x, 13)
    for i in range(4):
        rot[off + i] = w


@pytest.mark.parametrize("model", ["rigid", "thesis"])
def test_hover_equilibrium_at_203_rad_s(model):
    p = VehicleParams()
    w = p.hover_omega_rad_s()
    assert w == pytest.approx(202.6, abs=0.1)  # thesis: ~203 rad/s at 0.5 kg
    pl = Plant(p, model=model, pos_ned_m=(0.0, 0.0, -10.0))
    _set_rotors(pl, w)
    pl.step(2400)
    st = pl.state()
    assert abs(st.pos_ned_m[2] + 10.0) < 1e-6
    assert max(abs(a) for a in st.euler_rad) < 1e-9
    # 1 % more speed climbs, 1 % less sinks
    pl2 = Plant(p, model=model, pos_ned_m=(0.0, 0.0, -10.0))
    _set_rotors(pl2, w * 1.01)
    pl2.step(1200)
    assert pl2.state().pos_ned_m[2] < -10.0


@pytest.mark.parametrize("model", ["rigid", "thesis"])
def test_free_fall(model):
    pl = Plant(VehicleParams(), model=model, pos_ned_m=(0.0, 0.0, -100.0))
    pl.step(1200)  # 1 s, motors off
    st = pl.state()
    assert st.pos_ned_m[2] == pytest.approx(-100.0 + 0.5 * 9.8, abs=1e-6)
    assert st.vel_ned_m_s[2] == pytest.approx(9.8, abs=1e-9)


def test_ground_contact_rests_and_lifts_off():
    p = VehicleParams()
    pl = Plant(p, pos_ned_m=(0.0, 0.0, -1.0))
    pl.step(1200)
    st = pl.state()
    assert st.on_ground and st.pos_ned_m[2] == 0.0 and st.vel_ned_m_s == (0.0, 0.0, 0.0)
    assert pl.touchdown_speed_m_s == pytest.approx(math.sqrt(2 * 9.8), rel=0.02)
    # thrust below weight: stays put, does not sink
    pl.set_motor_commands([p.hover_omega_rad_s() * 0.9] * 4)
    pl.step(2400)
    assert pl.state().pos_ned_m[2] == 0.0 and pl.state().on_ground
    pl.set_motor_commands([p.hover_omega_rad_s() * 1.1] * 4)
    pl.step(2400)
    assert pl.state().pos_ned_m[2] < -0.1 and not pl.state().on_ground


def test_torque_free_rotation_conserves_momentum_and_energy():
    p = VehicleParams()
    pl = Plant(p, pos_ned_m=(0.0, 0.0, -1000.0))
    pl._x[10:13] = [1.0, -0.5, 2.0]
    ix, iy, iz = p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2

    def invariants():
        w, x, y, z = pl._x[6:10]
        pr, qr, rr = pl._x[10:13]
        hb = (ix * pr, iy * qr, iz * rr)
        # angular momentum in NED: R hb
        r = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
             (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
             (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
        hn = tuple(sum(r[i][j] * hb[j] for j in range(3)) for i in range(3))
        e = 0.5 * (ix * pr * pr + iy * qr * qr + iz * rr * rr)
        return hn, e

    h0, e0 = invariants()
    pl.step(3600)
    h1, e1 = invariants()
    assert e1 == pytest.approx(e0, rel=1e-6)
    for a, b in zip(h0, h1):
        assert b == pytest.approx(a, abs=1e-8)


def test_quaternion_euler_round_trip():
    for ang in [(0.1, -0.2, 0.3), (-1.0, 0.5, 3.0), (0.0, 0.0, -2.5)]:
        back = euler_from_quat(*quat_from_euler(*ang))
        assert back == pytest.approx(ang, abs=1e-12)


def test_open_loop_roll_input_rolls_the_thesis_model():
    pl = Plant(VehicleParams(motor_tau_s=0.0), model="thesis", pos_ned_m=(0.0, 0.0, -100.0))
    pl.set_motor_commands((203.0, 202.9, 203.0, 203.1))  # §3.10 roll input
    pl.step(1200)
    roll, pitch, _ = pl.state().euler_rad
    assert roll > 1e-3  # U2 = b l (w4^2 - w2^2) > 0


def test_wind_force_accelerates_and_mass_rule():
    p6 = VehicleParams.for_mass(6.0)
    assert p6.ixx_kg_m2 == pytest.approx(3.8278e-3 * 12)
    assert VehicleParams.for_mass(6.0, inertia_rule="fixed").ixx_kg_m2 == pytest.approx(3.8278e-3)
    with pytest.raises(ValueError):
        VehicleParams.for_mass(float("nan"))
    pl = Plant(VehicleParams(), wind_n=(0.5, 0.0, 0.0), pos_ned_m=(0.0, 0.0, -100.0))
    pl.step(1200)
    assert pl.state().vel_ned_m_s[0] == pytest.approx(1.0, rel=1e-6)  # 0.5 N / 0.5 kg for 1 s


def test_gust_starts_from_its_stationary_distribution():
    """The gust has been blowing before the flight: at t = 0 each axis is N(0, sigma^2) over seeds
    (not zero), the same seed gives the same gust, and the process keeps that spread."""
    from sitl.plant import GustParams

    gp = GustParams(sigma_n=(0.1, 0.2, 0.05), tau_s=2.0)
    first = [Plant(gust=gp, seed=s)._gust_n for s in range(1000)]
    for i, sig in enumerate(gp.sigma_n):
        sd = math.sqrt(sum(g[i] ** 2 for g in first) / len(first))
        assert sd == pytest.approx(sig, rel=0.08)  # ~3.5 standard errors of an RMS over 1000 draws
    pl = Plant(gust=gp, seed=5)
    assert pl._gust_n == Plant(gust=gp, seed=5)._gust_n and pl._gust_n != Plant(gust=gp, seed=6)._gust_n
    assert pl._ext_n == tuple(pl._gust_n)  # the force of the first step includes it
    assert Plant(seed=5)._gust_n == [0.0, 0.0, 0.0]  # no gust: nothing drawn
    # 250 independent plants after 1 s (0.5 tau) still have the stationary spread on x (started at
    # zero it would be sqrt(1 - exp(-1)) = 0.80 of it)
    plants = [Plant(gust=gp, seed=10_000 + s) for s in range(250)]
    for q in plants:
        for _ in range(1200):
            q._update_gust()
    sd = math.sqrt(sum(q._gust_n[0] ** 2 for q in plants) / len(plants))
    assert sd == pytest.approx(gp.sigma_n[0], rel=0.15)


@pytest.mark.parametrize("model", ["rigid", "thesis"])
def test_weak_rotor_loses_its_share_of_thrust_and_tilts(model):
    p = VehicleParams()
    w = p.hover_omega_rad_s()
    pl = Plant(p, model=model, pos_ned_m=(0.0, 0.0, -10.0), rotor_efficiency=(0.8, 1.0, 1.0, 1.0))
    _set_rotors(pl, w)
    thrust, tx, ty, tz, _om = pl._forces(w, w, w, w)
    assert thrust == pytest.approx(0.95 * p.mass_kg * p.g_m_s2, rel=1e-12)  # 3.8 of 4 rotors
    assert abs(tx) + abs(ty) > 1e-4 and abs(tz) > 1e-6  # an unbalanced roll/pitch and yaw moment
    pl.step(600)
    st = pl.state()
    assert st.pos_ned_m[2] > -10.0 and max(abs(st.euler_rad[0]), abs(st.euler_rad[1])) > 1e-3
    with pytest.raises(ValueError, match="rotor efficiency"):
        Plant(p, rotor_efficiency=(1.0, 1.0, float("nan"), 1.0))


@pytest.mark.parametrize("model", ["rigid", "thesis"])
def test_payload_step_changes_mass_in_flight(model):
    p = VehicleParams()
    w = p.hover_omega_rad_s()
    pl = Plant(p, model=model, pos_ned_m=(0.0, 0.0, -10.0))
    _set_rotors(pl, w)
    pl.step(1200)
    assert abs(pl.state().pos_ned_m[2] + 10.0) < 1e-6  # hovers at the old mass
    pl.set_mass(2.0 * p.mass_kg)
    assert pl.params.ixx_kg_m2 == p.ixx_kg_m2  # payload at the centre of mass: inertia kept
    pl.step(1200)  # 1 s at half the needed thrust: falls ~g/2 * t^2 / 2 = 2.45 m
    assert pl.state().pos_ned_m[2] + 10.0 == pytest.approx(0.25 * p.g_m_s2, rel=0.02)
    with pytest.raises(ValueError, match="mass"):
        pl.set_mass(-1.0)


def test_unrolled_rigid_rk4_equals_the_readable_one():
    """The hot-path RK4 (scalars, unrolled) does exactly the arithmetic of the generic RK4 over
    ``_deriv_rigid`` (same floats, bit for bit), with drag, wind and uneven rotors."""
    p = VehicleParams(drag_n_s_m=0.05)
    pl = Plant(p, pos_ned_m=(1.0, -2.0, -30.0), wind_n=(0.1, -0.05, 0.02), yaw_rad=0.3,
               rotor_efficiency=(1.0, 0.9, 1.1, 0.95))
    pl._x[3:6] = [0.4, -0.3, 0.2]
    pl._x[10:17] = [0.5, -0.2, 0.1, 190.0, 210.0, 205.0, 199.0]
    pl.set_motor_commands([200.0, 215.0, 190.0, 207.0])
    for _ in range(50):
        ref, k1 = pl._rk4(list(pl._x), pl._deriv_rigid, pl.h_s)
        nq = 1.0 / math.sqrt(ref[6] * ref[6] + ref[7] * ref[7] + ref[8] * ref[8] + ref[9] * ref[9])
        ref[6:10] = [ref[6] * nq, ref[7] * nq, ref[8] * nq, ref[9] * nq]
        pl._rk4_rigid(pl.h_s)
        assert pl._x == ref
        assert pl._accel == (k1[3], k1[4], k1[5])


def _random_airborne_plant(case: int, native: bool, **kw) -> Plant:
    import random

    r = random.Random(case)
    pl = Plant(VehicleParams.for_mass(r.uniform(0.1, 6.0), drag_n_s_m=r.choice((0.0, 0.05))),
               pos_ned_m=(0.0, 0.0, -r.uniform(0.02, 3.0)), wind_n=tuple(r.uniform(-1, 1) for _ in range(3)),
               rotor_efficiency=tuple(r.uniform(0.5, 1.2) for _ in range(4)), **kw)
    if not native:
        pl._nk = None
    pl.on_ground = False
    pl._x[3:6] = [r.uniform(-2.0, 2.0) for _ in range(3)]
    pl._x[10:17] = [*(r.uniform(-3.0, 3.0) for _ in range(3)), *(r.uniform(0.0, 400.0) for _ in range(4))]
    pl.set_motor_commands([r.uniform(0.0, 500.0) for _ in range(4)])
    return pl


def test_native_rigid_step_is_bit_identical_to_the_python_one():
    """The C kernel (sitl/_rk4_rigid.c) gives the Python step's floats bit for bit: random states,
    masses, drag, wind, uneven rotors, gusts, touchdowns (some start 2 cm up, falling) and the
    rests and lift-offs after them. Without a C compiler the plant steps in Python."""
    import shutil

    from sitl import _native
    from sitl.plant import GustParams

    if _native.load() is None:  # only where switched off or no C compiler exists (CI has gcc)
        off = os.environ.get("ASMC_PLANT_NATIVE") == "0"
        assert off or (shutil.which("cc") is None and shutil.which(os.environ.get("CC", "cc")) is None), \
            "a C compiler exists but the plant's kernel did not build or load"
        assert _native.BACKEND == "python" and Plant()._nk is None
        return
    touched = 0
    for seed in range(40):
        kw = {"gust": GustParams(), "seed": 7 + seed} if seed % 4 == 0 else {}
        c, py = _random_airborne_plant(seed, True, **kw), _random_airborne_plant(seed, False, **kw)
        assert c._nk is not None and py._nk is None
        for i in range(120):
            if i == 60:  # new commands mid-way, as a controller would give
                c.set_motor_commands([150.0, 260.0, 300.0, 210.0])
                py.set_motor_commands([150.0, 260.0, 300.0, 210.0])
            c.step(3)
            py.step(3)
            assert (c._x, c._accel, c.time_s, c.step_count, c.on_ground) == \
                (py._x, py._accel, py.time_s, py.step_count, py.on_ground)
        touched += c.touchdown_speed_m_s > 0.0
        assert c.touchdown_speed_m_s == py.touchdown_speed_m_s
    assert touched >= 3  # the ground path was exercised


def test_plant_pickles_and_copies_and_flies_on_identically():
    """A plant (C kernel attached or not) survives pickle and deepcopy, and the copy steps on to
    the same floats as the original."""
    import copy
    import pickle

    pl = _random_airborne_plant(3, True)
    pl.step(30)
    copies = (pickle.loads(pickle.dumps(pl)), copy.deepcopy(pl))
    pl.step(60)
    for other in copies:
        assert (other._nk is None) == (pl._nk is None)
        other.step(60)
        assert (other._x, other._accel, other.time_s) == (pl._x, pl._accel, pl.time_s)
