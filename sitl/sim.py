"""In-process closed loop: plant + controller + mixer + minimum-jerk reference, fixed rates.

No MAVLink here: this is the fast, deterministic harness the thesis study and the controller
tests use. Rates: physics ``physics_hz`` (default 1200 Hz), inner loop (attitude) ``inner_hz``
(400 Hz), outer loop (position/altitude) ``outer_hz`` (100 Hz); physics must be an integer
multiple of the inner rate and the inner rate of the outer rate.

Timeline of a run: the vehicle rests on the ground at the first waypoint. Thesis controllers
(``smc``, ``asmc_thesis``) start tracking at t = 0 as in the thesis. The project controller
(``asmc``, ``asmc_fixed``) spools up first and the reference clock starts at lift-off (its
documented lift-off phase). Errors are measured over the reference (from its start to its end
plus ``settle_s``), always against the (float) reference at that instant. With
``asmc_fixed`` the reference, the control law and the mixer all run in integer arithmetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_py.control import make_controller
from firmware_py.control.types import PositionReference, SaturationFlags, VehicleState
from firmware_py.mixer import Mixer, MixerConfig
from firmware_py.trajectory import MinJerkTrajectory, square_trajectory, thesis_trajectory
from sitl.plant import GustParams, Plant, VehicleParams


@dataclass(frozen=True)
class SimConfig:
    controller: str = "asmc"
    trajectory: str = "thesis"
    mass_kg: float = 0.5
    wind_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    model: str = "rigid"
    physics_hz: int = 1200
    inner_hz: int = 400
    outer_hz: int = 100
    segment_s: float | None = None  # None: trajectory default (40 s thesis, 5 s aggressive)
    settle_s: float = 2.0
    max_spool_s: float = 15.0
    record_hz: float = 50.0
    seed: int = 0
    gust: GustParams | None = None
    geometry: str = "thesis"
    controller_mass_kg: float | None = None  # None: the controller's design value


@dataclass
class SimResult:
    config: SimConfig
    t_s: list[float] = field(default_factory=list)
    pos_ned_m: list[tuple] = field(default_factory=list)
    ref_ned_m: list[tuple] = field(default_factory=list)
    euler_rad: list[tuple] = field(default_factory=list)
    euler_ref_rad: list[tuple] = field(default_factory=list)
    u: list[tuple] = field(default_factory=list)
    omega_rad_s: list[tuple] = field(default_factory=list)
    internals: list[dict] = field(default_factory=list)
    ref_start_s: float = 0.0
    ref_end_s: float = 0.0
    metrics: dict = field(default_factory=dict)


def make_trajectory(name: str, segment_s: float | None) -> MinJerkTrajectory:
    if name == "thesis":
        return thesis_trajectory(segment_s or 40.0)
    if name == "aggressive":
        return thesis_trajectory(segment_s or 5.0)
    if name == "square":
        return square_trajectory(segment_s or 10.0)
    raise ValueError(f"unknown trajectory {name!r} (thesis|aggressive|square)")


def _ned_ref(s) -> PositionReference:
    """Trajectory sample (z = altitude up) -> NED reference."""
    p, v, a = s.pos_m, s.vel_m_s, s.acc_m_s2
    return PositionReference(
        pos_ned_m=(p[0], p[1], -p[2]),
        vel_ned_m_s=(v[0], v[1], -v[2]),
        acc_ned_m_s2=(a[0], a[1], -a[2]),
        yaw_rad=s.yaw_rad,
        yaw_rate_rad_s=s.yaw_rate_rad_s,
    )


def _fixed_ref(s) -> PositionReference:
    """FixedTrajectory sample (pos, vel, acc, yaw, yaw rate; z = altitude up) -> NED reference."""
    p, v, a, yaw, yaw_rate = s
    return PositionReference(pos_ned_m=(p[0], p[1], -p[2]), vel_ned_m_s=(v[0], v[1], -v[2]),
                             acc_ned_m_s2=(a[0], a[1], -a[2]), yaw_rad=yaw, yaw_rate_rad_s=yaw_rate)


def run(cfg: SimConfig) -> SimResult:
    traj = make_trajectory(cfg.trajectory, cfg.segment_s)
    vp = VehicleParams.for_mass(cfg.mass_kg, geometry=cfg.geometry)
    if cfg.model == "thesis":
        vp = VehicleParams.for_mass(cfg.mass_kg, geometry=cfg.geometry, motor_tau_s=0.0)
    start = traj.sample(traj.t0_s).pos_m
    plant = Plant(vp, model=cfg.model, physics_hz=cfg.physics_hz, wind_n=cfg.wind_n,
                  gust=cfg.gust, seed=cfg.seed, pos_ned_m=(start[0], start[1], -start[2]))
    fixed = cfg.controller == "asmc_fixed"  # the whole chain in integers: trajectory, law, mixer
    mixer_cls = Mixer
    if fixed:
        from firmware_py.mixer_fixed import FixedMixer
        from firmware_py.trajectory_fixed import FixedTrajectory

        mixer_cls = FixedMixer
        ftraj = FixedTrajectory(traj)
    mixer = mixer_cls(MixerConfig(b_n_s2=vp.b_n_s2, d_n_m_s2=vp.d_n_m_s2, arm_m=vp.arm_m,
                              geometry=cfg.geometry, omega_min_rad_s=vp.omega_min_rad_s,
                              omega_max_rad_s=vp.omega_max_rad_s))
    ctl = make_controller(cfg.controller, cfg.controller_mass_kg)
    n_phys = cfg.physics_hz // cfg.inner_hz
    n_inner = cfg.inner_hz // cfg.outer_hz
    if n_phys * cfg.inner_hz != cfg.physics_hz or n_inner * cfg.outer_hz != cfg.inner_hz:
        raise ValueError("rates must be integer multiples: physics of inner, inner of outer")
    dt_in = 1.0 / cfg.inner_hz
    dt_out = 1.0 / cfg.outer_hz
    rec_every = max(1, int(round(cfg.inner_hz / cfg.record_hz)))
    res = SimResult(config=cfg)
    has_liftoff = hasattr(ctl, "start")
    if has_liftoff:
        ctl.start()
        ref_start = None
    else:
        ref_start = 0.0
    t_end_guard = traj.duration_s + cfg.settle_s + cfg.max_spool_s
    k = 0
    ref = _ned_ref(traj.sample(traj.t0_s))
    e_peak = [0.0, 0.0, 0.0]
    e_sq = [0.0, 0.0, 0.0]
    n_e = 0
    att_peak = 0.0
    omega_peak = 0.0
    saturated = False
    tv = [0.0, 0.0, 0.0, 0.0]
    u_prev = None
    t_tv0 = None
    gyro_s = (-1.0, 1.0, -1.0, 1.0)
    while True:
        ps = plant.state()
        t = ps.time_s
        if ref_start is None and ctl.airborne:
            ref_start = t
        if ref_start is not None and t > ref_start + traj.duration_s + cfg.settle_s:
            break
        if t > t_end_guard:
            break
        om = ps.omega_rad_s
        vs = VehicleState(
            time_s=t, pos_ned_m=ps.pos_ned_m, vel_ned_m_s=ps.vel_ned_m_s, euler_rad=ps.euler_rad,
            euler_rate_rad_s=ps.euler_rate_rad_s, rates_body_rad_s=ps.rates_body_rad_s,
            accel_ned_m_s2=ps.accel_ned_m_s2,
            rotor_gyro_rad_s=-(gyro_s[0] * om[0] + gyro_s[1] * om[1] + gyro_s[2] * om[2]
                               + gyro_s[3] * om[3]),
        )
        tr = traj.t0_s + (t - ref_start if ref_start is not None else 0.0)
        if k % n_inner == 0:
            ref = _fixed_ref(ftraj.sample(tr)) if fixed else _ned_ref(traj.sample(tr))
            ctl.update_position(vs, ref, dt_out)
            ref_now = ref.pos_ned_m
        else:  # errors are judged against the reference at this very instant
            sp_ = traj.sample(tr).pos_m
            ref_now = (sp_[0], sp_[1], -sp_[2])
        u = ctl.update_attitude(vs, dt_in)
        mo = mixer.mix(u.u1_n, u.u2_nm, u.u3_nm, u.u4_nm)
        flags = SaturationFlags(thrust_upper=mo.sat_thrust_upper, thrust_lower=mo.sat_thrust_lower,
                                roll_pitch=mo.sat_roll_pitch, yaw=mo.sat_yaw)
        ctl.notify_saturation(flags)
        plant.set_motor_commands(mo.omega_rad_s)
        # metrics over the reference window
        if ref_start is not None:
            p = ps.pos_ned_m
            rp = ref_now
            for i in range(3):
                e = abs(p[i] - rp[i])
                if e > e_peak[i]:
                    e_peak[i] = e
                e_sq[i] += e * e
            n_e += 1
            sp = ctl.setpoint
            ea = max(abs(ps.euler_rad[0] - sp.roll_rad), abs(ps.euler_rad[1] - sp.pitch_rad))
            att_peak = max(att_peak, ea)
            ua = (u.u1_n, u.u2_nm, u.u3_nm, u.u4_nm)
            if u_prev is not None:
                for i in range(4):
                    tv[i] += abs(ua[i] - u_prev[i])
            else:
                t_tv0 = t
            u_prev = ua
        omega_peak = max(omega_peak, max(ps.omega_rad_s))
        if mo.saturated and ref_start is not None:
            saturated = True
        if k % rec_every == 0:
            res.t_s.append(t)
            res.pos_ned_m.append(ps.pos_ned_m)
            res.ref_ned_m.append(ref_now)
            res.euler_rad.append(ps.euler_rad)
            sp = ctl.setpoint
            res.euler_ref_rad.append((sp.roll_rad, sp.pitch_rad, sp.yaw_rad))
            res.u.append((u.u1_n, u.u2_nm, u.u3_nm, u.u4_nm))
            res.omega_rad_s.append(tuple(mo.omega_rad_s))
            if hasattr(ctl, "internals"):
                res.internals.append(ctl.internals())
        plant.step(n_phys)
        k += 1
    res.ref_start_s = ref_start if ref_start is not None else float("nan")
    res.ref_end_s = res.ref_start_s + traj.duration_s
    flight_s = (plant.time_s - t_tv0) if t_tv0 is not None else float("nan")
    n = max(n_e, 1)
    res.metrics = {
        "peak_error_m": {"x": e_peak[0], "y": e_peak[1], "z": e_peak[2]},
        "rms_error_m": {"x": math.sqrt(e_sq[0] / n), "y": math.sqrt(e_sq[1] / n),
                        "z": math.sqrt(e_sq[2] / n)},
        "peak_attitude_error_rad": att_peak,
        "peak_rotor_speed_rad_s": omega_peak,
        "rotor_speed_limit_rad_s": vp.omega_max_rad_s,
        "saturated": saturated,
        "control_tv_per_s": {f"U{i + 1}": tv[i] / flight_s for i in range(4)},
        "lifted_off": ref_start is not None,
        "ref_start_s": res.ref_start_s,
        "sim_time_s": plant.time_s,
    }
    return res
