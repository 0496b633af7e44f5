"""Quadcopter plant: the thesis model (eq. 3.50) and a full rigid-body model.

Frames and units
----------------
* Earth frame NED (x north, y east, z down), metres; gravity +g along z.
* Body frame FRD (x forward, y right, z down); thrust acts along -z_body.
* Attitude of the rigid model is a unit quaternion ``(w, x, y, z)`` rotating body -> NED,
  reported also as ZYX Euler angles (roll, pitch, yaw) in rad.
* Rotor speeds in rad/s, thrust per rotor ``b * omega**2`` [N], drag torque ``d * omega**2`` [N m].

Two models
----------
``model="rigid"`` (default): quaternion attitude (no gimbal lock), Euler's equations with the
diagonal inertia tensor, rotor gyroscopic moment, translation in NED, first-order rotor lag with
speed limits, optional linear aerodynamic drag, ground contact, constant wind force and seeded
gusts.

``model="thesis"``: the 12-state Euler-angle model of the thesis exactly as written (eq. 3.40,
3.46/3.47, state order of eq. 3.42): rotational accelerations use Euler-angle rates as if they
were body rates; no drag. Rotor lag is still applied when ``motor_tau_s > 0`` (set it to 0 for the
thesis's instantaneous rotors). Ground contact is shared by both models, because the thesis
mission starts on the ground.

Integration is classical RK4 at a fixed physics rate (default 1200 Hz, an integer multiple of the
400 Hz control rate), in plain Python floats: on this model a numpy-array RK4 step costs ~20x a
plain-float one. The rigid model's step (``_rk4_rigid``, the hot path) has its four derivative
evaluations written out; it is bit-identical to the generic ``_rk4`` over ``_deriv_rigid``, the
readable form (tests/sitl/test_plant.py compares the two). Where a C compiler is found, the
rigid model's airborne steps run in ``sitl/_rk4_rigid.c`` (built on first use by
``sitl._native``), the same arithmetic term by term and bit-identical again (~35 µs of Python per
400 Hz step becomes ~2 µs); ``ASMC_PLANT_NATIVE=0`` keeps the Python step.

Ground contact
--------------
The ground is the plane z = 0 (NED). While the vehicle touches it and the forces do not lift it
(net vertical force pointing down), it rests: position clamped to z = 0, velocity and body rates
zero, roll and pitch levelled, yaw kept. The touchdown speed is recorded.

Mass and inertia
----------------
The mass sweep uses the rule "inertia scales linearly with mass" (same airframe geometry, scaled
density): ``I = I_ref * m / m_ref`` with ``m_ref = 0.5 kg`` and Table 5.1 inertias. It is a
parameter: :meth:`VehicleParams.for_mass` takes ``inertia_rule="linear" | "fixed"``.
"""

from __future__ import annotations

import ctypes
import math
import random
from dataclasses import dataclass, replace
from typing import NamedTuple

from firmware_py.lib.airframe import GEOMETRIES as PLANT_GEOMETRIES
from firmware_py.lib.airframe import THESIS_AIRFRAME as _AF
from firmware_py.lib.physics import G_M_S2
from firmware_py.lib.rotation import quat_from_euler_zyx, quat_to_euler_zyx, rotate_ned_to_body
from sitl import _native

REFERENCE_MASS_KG = 0.5


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters (Table 5.1 defaults, plus the choices the thesis leaves open)."""

    mass_kg: float = _AF.mass_kg
    ixx_kg_m2: float = _AF.ixx_kg_m2
    iyy_kg_m2: float = _AF.iyy_kg_m2
    izz_kg_m2: float = _AF.izz_kg_m2
    rotor_inertia_kg_m2: float = _AF.rotor_inertia_kg_m2
    b_n_s2: float = _AF.b_n_s2  # thrust coefficient, N s^2
    d_n_m_s2: float = _AF.d_n_m_s2  # rotor drag-torque coefficient, N m s^2
    arm_m: float = _AF.arm_m
    g_m_s2: float = G_M_S2
    motor_tau_s: float = _AF.motor_tau_s  # first-order rotor lag (not in the thesis; chosen)
    omega_min_rad_s: float = _AF.omega_min_rad_s
    omega_max_rad_s: float = _AF.omega_max_rad_s  # thrust/weight ~2 at 6 kg (not in the thesis; chosen)
    drag_n_s_m: float = 0.0  # linear aerodynamic drag (the thesis neglects it)
    geometry: str = _AF.geometry

    @classmethod
    def for_mass(cls, mass_kg: float, *, inertia_rule: str = "linear", **overrides) -> VehicleParams:
        """Table 5.1 vehicle with ``mass_kg``; inertia by ``inertia_rule`` ("linear" or "fixed")."""
        if not (mass_kg > 0.0 and math.isfinite(mass_kg)):
            raise ValueError(f"mass must be a positive finite number of kg, got {mass_kg!r}")
        base = cls()
        if inertia_rule == "linear":
            k = mass_kg / REFERENCE_MASS_KG
        elif inertia_rule == "fixed":
            k = 1.0
        else:
            raise ValueError(f"unknown inertia rule {inertia_rule!r} (linear|fixed)")
        p = replace(
            base,
            mass_kg=mass_kg,
            ixx_kg_m2=base.ixx_kg_m2 * k,
            iyy_kg_m2=base.iyy_kg_m2 * k,
            izz_kg_m2=base.izz_kg_m2 * k,
        )
        return replace(p, **overrides) if overrides else p

    def hover_omega_rad_s(self) -> float:
        """Rotor speed at which four rotors carry the weight."""
        return math.sqrt(self.mass_kg * self.g_m_s2 / (4.0 * self.b_n_s2))


@dataclass(frozen=True)
class GustParams:
    """First-order Gauss-Markov gust force added to the constant wind, per NED axis.

    Stationary: a gust has been blowing before the flight starts, so the force at t = 0 is drawn
    from the process's stationary distribution, N(0, sigma^2) per axis (from the plant's seeded
    generator), and keeps that variance at every step. (Started at zero, its spread would grow as
    ``sigma sqrt(1 - exp(-2 t / tau))`` and a flight that lifts off early would meet a smaller gust.)
    """

    sigma_n: tuple[float, float, float] = (0.05, 0.05, 0.02)
    tau_s: float = 2.0


class PlantState(NamedTuple):
    """Truth state published by the plant (a NamedTuple: built every step, cheaply)."""

    time_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    euler_rad: tuple[float, float, float]
    euler_rate_rad_s: tuple[float, float, float]
    rates_body_rad_s: tuple[float, float, float]
    omega_rad_s: tuple[float, float, float, float]
    accel_ned_m_s2: tuple[float, float, float]
    on_ground: bool


_tuple_new = tuple.__new__


def euler_from_quat(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """ZYX (yaw-pitch-roll) Euler angles of a body->NED quaternion, rad (firmware_py.lib.rotation)."""
    return quat_to_euler_zyx((w, x, y, z))


quat_from_euler = quat_from_euler_zyx


def euler_rates_from_body(
    roll: float, pitch: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """ZYX Euler-angle rates from body rates (pitch kept away from +-90 deg)."""
    sr, cr = math.sin(roll), math.cos(roll)
    cp = math.cos(pitch)
    if abs(cp) < 1e-6:
        cp = 1e-6 if cp >= 0 else -1e-6
    tp = math.sin(pitch) / cp
    return (p + (q * sr + r * cr) * tp, q * cr - r * sr, (q * sr + r * cr) / cp)


class Plant:
    """Fixed-step, deterministic quadcopter plant.

    Motor commands (rad/s) are held between control steps; :meth:`step` advances ``n`` physics
    steps of ``1/physics_hz`` seconds each.
    """

    def __init__(
        self,
        params: VehicleParams | None = None,
        *,
        model: str = "rigid",
        physics_hz: float = 1200.0,
        wind_n: tuple[float, float, float] = (0.0, 0.0, 0.0),
        gust: GustParams | None = None,
        seed: int = 0,
        pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw_rad: float = 0.0,
        rotor_efficiency: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0),
    ) -> None:
        if model not in ("rigid", "thesis"):
            raise ValueError(f"unknown plant model {model!r} (rigid|thesis)")
        if not physics_hz >= 1000.0:
            raise ValueError(f"physics rate must be >= 1000 Hz, got {physics_hz}")
        self.params = params or VehicleParams()
        p = self.params
        if p.geometry not in PLANT_GEOMETRIES:
            raise ValueError(f"unknown rotor geometry {p.geometry!r}")
        self.model = model
        self.physics_hz = float(physics_hz)
        self.h_s = 1.0 / self.physics_hz
        self.wind_n = tuple(float(w) for w in wind_n)
        self.gust = gust
        self._rng = random.Random(seed)
        # the gust starts from its stationary distribution (GustParams): no draw without a gust
        self._gust_n = [0.0, 0.0, 0.0] if gust is None else \
            [s * self._rng.gauss(0.0, 1.0) for s in gust.sigma_n]
        self.time_s = 0.0
        self.step_count = 0
        # rigid state: n e d, vn ve vd, qw qx qy qz, p q r, w1..w4
        q0 = quat_from_euler(0.0, 0.0, yaw_rad)
        self._x = [*pos_ned_m, 0.0, 0.0, 0.0, *q0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        # thesis state (eq. 3.42): phi phid theta thetad psi psid z zd x xd y yd (+ rotors)
        self._xt = [0.0, 0.0, 0.0, 0.0, yaw_rad, 0.0, pos_ned_m[2], 0.0, pos_ned_m[0], 0.0,
                    pos_ned_m[1], 0.0, 0.0, 0.0, 0.0, 0.0]
        self._cmd = [0.0, 0.0, 0.0, 0.0]
        self._accel = (0.0, 0.0, 0.0)
        self.on_ground = pos_ned_m[2] >= 0.0
        self.touchdown_speed_m_s = 0.0
        eff = tuple(float(e) for e in rotor_efficiency)
        if len(eff) != 4 or not all(math.isfinite(e) and 0.0 <= e <= 1.5 for e in eff):
            raise ValueError(f"rotor efficiency must be four numbers in [0, 1.5], got {rotor_efficiency!r}")
        # per-rotor efficiency: scales that rotor's thrust and drag-torque coefficients together (a
        # damaged or weaker propeller); the rotor's speed and gyroscopic momentum are unchanged
        self.rotor_efficiency = eff
        self._rebuild_constants()
        self._attach_native()

    def _attach_native(self) -> None:
        """The C kernel and its buffers (sitl/_native.py); the constants and the external force
        are copied in when their tuples change (identity checked per call), the state per call."""
        self._nk = _native.load() if self.model == "rigid" else None
        if self._nk is not None:
            self._c_x, self._c_cmd = (ctypes.c_double * 17)(), (ctypes.c_double * 4)()
            self._c_acc, self._c_ext = (ctypes.c_double * 3)(), (ctypes.c_double * 3)()
            self._c_k = (ctypes.c_double * 31)()
            self._c_k_src = self._c_ext_src = None
            self._c_h = ctypes.c_double(self.h_s)

    def __getstate__(self) -> dict:
        """Pickle / copy without the C kernel's handle and buffers (attached again on load)."""
        return {k: v for k, v in self.__dict__.items() if k != "_nk" and not k.startswith("_c_")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._attach_native()

    def _rebuild_constants(self) -> None:
        p = self.params
        eff = self.rotor_efficiency
        g = PLANT_GEOMETRIES[p.geometry]
        bl = p.b_n_s2 * p.arm_m
        self._thrust_k = tuple(p.b_n_s2 * e for e in eff)
        self._roll_k = tuple(f[0] * bl * e for f, e in zip(g, eff))
        self._pitch_k = tuple(f[1] * bl * e for f, e in zip(g, eff))
        self._yaw_k = tuple(f[2] * p.d_n_m_s2 * e for f, e in zip(g, eff))
        # gyroscopic sum sign follows the spin direction (yaw factor sign): Omega = w1-w2+w3-w4
        self._gyro_sign = tuple(-math.copysign(1.0, f[2]) for f in g)
        self._inv_m = 1.0 / p.mass_kg
        self._inv_tau = 0.0 if p.motor_tau_s <= 0.0 else 1.0 / p.motor_tau_s
        ixx, iyy, izz = p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2
        self._k = (*self._thrust_k, *self._roll_k, *self._pitch_k, *self._yaw_k, *self._gyro_sign,
                   p.rotor_inertia_kg_m2, iyy - izz, izz - ixx, ixx - iyy, 1.0 / ixx, 1.0 / iyy, 1.0 / izz,
                   self._inv_m, p.drag_n_s_m, p.g_m_s2, self._inv_tau)
        # the thesis model's constants, with its quotients as eq. 3.46 writes them (a = (J_y - J_z) / J_x ...)
        self._kt = (*self._thrust_k, *self._roll_k, *self._pitch_k, *self._yaw_k, *self._gyro_sign,
                    ixx, iyy, izz, (iyy - izz) / ixx, p.rotor_inertia_kg_m2 / ixx, (izz - ixx) / iyy,
                    p.rotor_inertia_kg_m2 / iyy, (ixx - iyy) / izz, self._inv_m, p.g_m_s2, self._inv_tau)
        self._ext_n = (*self.wind_n,)  # wind + gust force [N], NED, constant over a physics step
        if hasattr(self, "_gust_n"):
            self._update_ext()

    def set_mass(self, mass_kg: float, inertia_kg_m2: tuple[float, float, float] | None = None) -> None:
        """A payload dropped or picked up in flight: new mass [kg] (and, if given, inertia [kg m^2];
        default: unchanged, a payload at the centre of mass)."""
        if not (mass_kg > 0.0 and math.isfinite(mass_kg)):
            raise ValueError(f"mass must be a positive finite number of kg, got {mass_kg!r}")
        kw = {"mass_kg": float(mass_kg)}
        if inertia_kg_m2 is not None:
            kw.update(ixx_kg_m2=inertia_kg_m2[0], iyy_kg_m2=inertia_kg_m2[1], izz_kg_m2=inertia_kg_m2[2])
        self.params = replace(self.params, **kw)
        self._rebuild_constants()

    # ---------------------------------------------------------------- inputs
    def set_motor_commands(self, omega_cmd_rad_s) -> None:
        """Rotor speed commands in rad/s, clipped to the rotor limits."""
        p = self.params
        lo, hi = p.omega_min_rad_s, p.omega_max_rad_s
        fin = math.isfinite
        o = omega_cmd_rad_s
        w0, w1, w2, w3 = float(o[0]), float(o[1]), float(o[2]), float(o[3])
        c = self._cmd  # per rotor: not finite -> lo, else clipped to [lo, hi] (unrolled: every step)
        c[0] = lo if not fin(w0) or w0 < lo else (hi if w0 > hi else w0)
        c[1] = lo if not fin(w1) or w1 < lo else (hi if w1 > hi else w1)
        c[2] = lo if not fin(w2) or w2 < lo else (hi if w2 > hi else w2)
        c[3] = lo if not fin(w3) or w3 < lo else (hi if w3 > hi else w3)
        if self._inv_tau == 0.0:  # instantaneous rotors
            rot = self._xt if self.model == "thesis" else self._x
            off = 12 if self.model == "thesis" else 13
            for i in range(4):
                rot[off + i] = c[i]

    def set_wind(self, wind_n: tuple[float, float, float]) -> None:
        self.wind_n = tuple(float(w) for w in wind_n)
        self._update_ext()

    def _update_ext(self) -> None:
        w, g = self.wind_n, self._gust_n
        self._ext_n = (w[0] + g[0], w[1] + g[1], w[2] + g[2])

    # ---------------------------------------------------------------- dynamics
    def _forces(self, w1, w2, w3, w4):
        bk = self._thrust_k
        s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
        rk, pk, yk, gs = self._roll_k, self._pitch_k, self._yaw_k, self._gyro_sign
        thrust = bk[0] * s1 + bk[1] * s2 + bk[2] * s3 + bk[3] * s4
        tx = rk[0] * s1 + rk[1] * s2 + rk[2] * s3 + rk[3] * s4
        ty = pk[0] * s1 + pk[1] * s2 + pk[2] * s3 + pk[3] * s4
        tz = yk[0] * s1 + yk[1] * s2 + yk[2] * s3 + yk[3] * s4
        om = gs[0] * w1 + gs[1] * w2 + gs[2] * w3 + gs[3] * w4
        return thrust, tx, ty, tz, om

    def _deriv_rigid(self, x):
        _, _, _, vn, ve, vd, qw, qx, qy, qz, pr, qr, rr, w1, w2, w3, w4 = x
        (b0, b1, b2, b3, rk0, rk1, rk2, rk3, pk0, pk1, pk2, pk3, yk0, yk1, yk2, yk3, gs0, gs1, gs2, gs3,
         ir, iyy_izz, izz_ixx, ixx_iyy, inv_ixx, inv_iyy, inv_izz, im, dr, g, it) = self._k
        # rotor forces and moments (the hot path: constants unpacked from one tuple)
        s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
        thrust = b0 * s1 + b1 * s2 + b2 * s3 + b3 * s4
        tx = rk0 * s1 + rk1 * s2 + rk2 * s3 + rk3 * s4
        ty = pk0 * s1 + pk1 * s2 + pk2 * s3 + pk3 * s4
        tz = yk0 * s1 + yk1 * s2 + yk2 * s3 + yk3 * s4
        om = gs0 * w1 + gs1 * w2 + gs2 * w3 + gs3 * w4
        # thrust along -z_body expressed in NED: -(third column of R)
        r13 = 2.0 * (qx * qz + qw * qy)
        r23 = 2.0 * (qy * qz - qw * qx)
        r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
        fx, fy, fz = self._ext_n
        an = (-thrust * r13 + fx - dr * vn) * im
        ae = (-thrust * r23 + fy - dr * ve) * im
        ad = (-thrust * r33 + fz - dr * vd) * im + g
        # Euler's equations with rotor gyroscopic moment (-Ir*Om*q, +Ir*Om*p, 0)
        dp = (iyy_izz * qr * rr + tx - ir * qr * om) * inv_ixx
        dq = (izz_ixx * pr * rr + ty + ir * pr * om) * inv_iyy
        dr_ = (ixx_iyy * pr * qr + tz) * inv_izz
        c = self._cmd
        return (vn, ve, vd, an, ae, ad,
                0.5 * (-qx * pr - qy * qr - qz * rr), 0.5 * (qw * pr + qy * rr - qz * qr),
                0.5 * (qw * qr + qz * pr - qx * rr), 0.5 * (qw * rr + qx * qr - qy * pr), dp, dq, dr_,
                (c[0] - w1) * it, (c[1] - w2) * it, (c[2] - w3) * it, (c[3] - w4) * it)

    def _deriv_thesis(self, x):
        """Eq. 3.40 and 3.46 exactly (Euler angles, angle rates as body rates)."""
        (b0, b1, b2, b3, rk0, rk1, rk2, rk3, pk0, pk1, pk2, pk3, yk0, yk1, yk2, yk3, gs0, gs1, gs2, gs3,
         ixx, iyy, izz, a_x, r_x, a_y, r_y, a_z, im, g, it) = self._kt
        phi, dphi, th, dth, psi, dpsi = x[0], x[1], x[2], x[3], x[4], x[5]
        w1, w2, w3, w4 = x[12], x[13], x[14], x[15]
        s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
        u1 = b0 * s1 + b1 * s2 + b2 * s3 + b3 * s4
        om = gs0 * w1 + gs1 * w2 + gs2 * w3 + gs3 * w4
        # (iyy - izz) / ixx * dth * dpsi + u2 / ixx - ir / ixx * dth * om, the quotients precomputed
        ddphi = a_x * dth * dpsi + (rk0 * s1 + rk1 * s2 + rk2 * s3 + rk3 * s4) / ixx - r_x * dth * om
        ddth = a_y * dphi * dpsi + (pk0 * s1 + pk1 * s2 + pk2 * s3 + pk3 * s4) / iyy + r_y * dphi * om
        ddpsi = a_z * dphi * dth + (yk0 * s1 + yk1 * s2 + yk2 * s3 + yk3 * s4) / izz
        cph, sph, cth, sth = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th)
        cps, sps = math.cos(psi), math.sin(psi)
        fx, fy, fz = self._ext_n
        u1m = u1 * im
        ddx = -u1m * (cph * sth * cps + sph * sps) + fx * im
        ddy = -u1m * (cph * sth * sps - sph * cps) + fy * im
        ddz = g - u1m * (cph * cth) + fz * im
        c = self._cmd
        return (dphi, ddphi, dth, ddth, dpsi, ddpsi, x[7], ddz, x[9], ddx, x[11], ddy,
                (c[0] - w1) * it, (c[1] - w2) * it, (c[2] - w3) * it, (c[3] - w4) * it)

    def _rk4(self, x, f, h):
        hh = 0.5 * h
        k1 = f(x)
        k2 = f([a + hh * k for a, k in zip(x, k1)])
        k3 = f([a + hh * k for a, k in zip(x, k2)])
        k4 = f([a + h * k for a, k in zip(x, k3)])
        h6 = h / 6.0
        return [a + h6 * (b1 + 2.0 * (b2 + b3) + b4)
                for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)], k1

    def _rk4_rigid(self, h: float) -> None:
        """One classical RK4 step of the rigid model on scalars, the four derivative evaluations
        written out (the hot path: no calls, no per-stage lists). Term by term the arithmetic of
        ``_rk4(self._x, self._deriv_rigid, h)`` followed by the quaternion renormalisation, in the
        same order, so the result is bit-identical (tests/sitl/test_plant.py checks it); change
        the two together. d(pos)/dt is the velocity, so positions take no derivative of their own."""
        (b0, b1, b2, b3, rk0, rk1, rk2, rk3, pk0, pk1, pk2, pk3, yk0, yk1, yk2, yk3, gs0, gs1, gs2, gs3,
         ir, iyy_izz, izz_ixx, ixx_iyy, inv_ixx, inv_iyy, inv_izz, im, dr, g, it) = self._k
        fx, fy, fz = self._ext_n
        c0, c1, c2, c3 = self._cmd
        x = self._x
        pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, pr, qr, rr, w1, w2, w3, w4 = x
        hh = 0.5 * h
        # stage 1: the derivative at the state itself
        s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
        thrust = b0 * s1 + b1 * s2 + b2 * s3 + b3 * s4
        om = gs0 * w1 + gs1 * w2 + gs2 * w3 + gs3 * w4
        r13 = 2.0 * (qx * qz + qw * qy)
        r23 = 2.0 * (qy * qz - qw * qx)
        r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
        an1 = (-thrust * r13 + fx - dr * vn) * im
        ae1 = (-thrust * r23 + fy - dr * ve) * im
        ad1 = (-thrust * r33 + fz - dr * vd) * im + g
        dw1 = 0.5 * (-qx * pr - qy * qr - qz * rr)
        dx1 = 0.5 * (qw * pr + qy * rr - qz * qr)
        dy1 = 0.5 * (qw * qr + qz * pr - qx * rr)
        dz1 = 0.5 * (qw * rr + qx * qr - qy * pr)
        dp1 = (iyy_izz * qr * rr + (rk0 * s1 + rk1 * s2 + rk2 * s3 + rk3 * s4) - ir * qr * om) * inv_ixx
        dq1 = (izz_ixx * pr * rr + (pk0 * s1 + pk1 * s2 + pk2 * s3 + pk3 * s4) + ir * pr * om) * inv_iyy
        dr1 = (ixx_iyy * pr * qr + (yk0 * s1 + yk1 * s2 + yk2 * s3 + yk3 * s4)) * inv_izz
        m11, m21 = (c0 - w1) * it, (c1 - w2) * it
        m31, m41 = (c2 - w3) * it, (c3 - w4) * it
        # stage 2: the state at t + h/2 along k1
        vn2, ve2, vd2 = vn + hh * an1, ve + hh * ae1, vd + hh * ad1
        qw2, qx2 = qw + hh * dw1, qx + hh * dx1
        qy2, qz2 = qy + hh * dy1, qz + hh * dz1
        pr2, qr2, rr2 = pr + hh * dp1, qr + hh * dq1, rr + hh * dr1
        w12, w22 = w1 + hh * m11, w2 + hh * m21
        w32, w42 = w3 + hh * m31, w4 + hh * m41
        s1, s2, s3, s4 = w12 * w12, w22 * w22, w32 * w32, w42 * w42
        thrust = b0 * s1 + b1 * s2 + b2 * s3 + b3 * s4
        om = gs0 * w12 + gs1 * w22 + gs2 * w32 + gs3 * w42
        r13 = 2.0 * (qx2 * qz2 + qw2 * qy2)
        r23 = 2.0 * (qy2 * qz2 - qw2 * qx2)
        r33 = 1.0 - 2.0 * (qx2 * qx2 + qy2 * qy2)
        an2 = (-thrust * r13 + fx - dr * vn2) * im
        ae2 = (-thrust * r23 + fy - dr * ve2) * im
        ad2 = (-thrust * r33 + fz - dr * vd2) * im + g
        dw2 = 0.5 * (-qx2 * pr2 - qy2 * qr2 - qz2 * rr2)
        dx2 = 0.5 * (qw2 * pr2 + qy2 * rr2 - qz2 * qr2)
        dy2 = 0.5 * (qw2 * qr2 + qz2 * pr2 - qx2 * rr2)
        dz2 = 0.5 * (qw2 * rr2 + qx2 * qr2 - qy2 * pr2)
        dp2 = (iyy_izz * qr2 * rr2 + (rk0 * s1 + rk1 * s2 + rk2 * s3 + rk3 * s4) - ir * qr2 * om) * inv_ixx
        dq2 = (izz_ixx * pr2 * rr2 + (pk0 * s1 + pk1 * s2 + pk2 * s3 + pk3 * s4) + ir * pr2 * om) * inv_iyy
        dr2 = (ixx_iyy * pr2 * qr2 + (yk0 * s1 + yk1 * s2 + yk2 * s3 + yk3 * s4)) * inv_izz
        m12, m22 = (c0 - w12) * it, (c1 - w22) * it
        m32, m42 = (c2 - w32) * it, (c3 - w42) * it
        # stage 3: the state at t + h/2 along k2
        vn3, ve3, vd3 = vn + hh * an2, ve + hh * ae2, vd + hh * ad2
        qw3, qx3 = qw + hh * dw2, qx + hh * dx2
        qy3, qz3 = qy + hh * dy2, qz + hh * dz2
        pr3, qr3, rr3 = pr + hh * dp2, qr + hh * dq2, rr + hh * dr2
        w13, w23 = w1 + hh * m12, w2 + hh * m22
        w33, w43 = w3 + hh * m32, w4 + hh * m42
        s1, s2, s3, s4 = w13 * w13, w23 * w23, w33 * w33, w43 * w43
        thrust = b0 * s1 + b1 * s2 + b2 * s3 + b3 * s4
        om = gs0 * w13 + gs1 * w23 + gs2 * w33 + gs3 * w43
        r13 = 2.0 * (qx3 * qz3 + qw3 * qy3)
        r23 = 2.0 * (qy3 * qz3 - qw3 * qx3)
        r33 = 1.0 - 2.0 * (qx3 * qx3 + qy3 * qy3)
        an3 = (-thrust * r13 + fx - dr * vn3) * im
        ae3 = (-thrust * r23 + fy - dr * ve3) * im
        ad3 = (-thrust * r33 + fz - dr * vd3) * im + g
        dw3 = 0.5 * (-qx3 * pr3 - qy3 * qr3 - qz3 * rr3)
        dx3 = 0.5 * (qw3 * pr3 + qy3 * rr3 - qz3 * qr3)
        dy3 = 0.5 * (qw3 * qr3 + qz3 * pr3 - qx3 * rr3)
        dz3 = 0.5 * (qw3 * rr3 + qx3 * qr3 - qy3 * pr3)
        dp3 = (iyy_izz * qr3 * rr3 + (rk0 * s1 + rk1 * s2 + rk2 * s3 + rk3 * s4) - ir * qr3 * om) * inv_ixx
        dq3 = (izz_ixx * pr3 * rr3 + (pk0 * s1 + pk1 * s2 + pk2 * s3 + pk3 * s4) + ir * pr3 * om) * inv_iyy
        dr3 = (ixx_iyy * pr3 * qr3 + (yk0 * s1 + yk1 * s2 + yk2 * s3 + yk3 * s4)) * inv_izz
        m13, m23 = (c0 - w13) * it, (c1 - w23) * it
        m33, m43 = (c2 - w33) * it, (c3 - w43) * it
        # stage 4: the state at t + h along k3
        vn4, ve4, vd4 = vn + h * an3, ve + h * ae3, vd + h * ad3
        qw4, qx4 = qw + h * dw3, qx + h * dx3
        qy4, qz4 = qy + h * dy3, qz + h * dz3
        pr4, qr4, rr4 = pr + h * dp3, qr + h * dq3, rr + h * dr3
        w14, w24 = w1 + h * m13, w2 + h * m23
        w34, w44 = w3 + h * m33, w4 + h * m43
        s1, s2, s3, s4 = w14 * w14, w24 * w24, w34 * w34, w44 * w44
        thrust = b0 * s1 + b1 * s2 + b2 * s3 + b3 * s4
        om = gs0 * w14 + gs1 * w24 + gs2 * w34 + gs3 * w44
        r13 = 2.0 * (qx4 * qz4 + qw4 * qy4)
        r23 = 2.0 * (qy4 * qz4 - qw4 * qx4)
        r33 = 1.0 - 2.0 * (qx4 * qx4 + qy4 * qy4)
        an4 = (-thrust * r13 + fx - dr * vn4) * im
        ae4 = (-thrust * r23 + fy - dr * ve4) * im
        ad4 = (-thrust * r33 + fz - dr * vd4) * im + g
        dw4 = 0.5 * (-qx4 * pr4 - qy4 * qr4 - qz4 * rr4)
        dx4 = 0.5 * (qw4 * pr4 + qy4 * rr4 - qz4 * qr4)
        dy4 = 0.5 * (qw4 * qr4 + qz4 * pr4 - qx4 * rr4)
        dz4 = 0.5 * (qw4 * rr4 + qx4 * qr4 - qy4 * pr4)
        dp4 = (iyy_izz * qr4 * rr4 + (rk0 * s1 + rk1 * s2 + rk2 * s3 + rk3 * s4) - ir * qr4 * om) * inv_ixx
        dq4 = (izz_ixx * pr4 * rr4 + (pk0 * s1 + pk1 * s2 + pk2 * s3 + pk3 * s4) + ir * pr4 * om) * inv_iyy
        dr4 = (ixx_iyy * pr4 * qr4 + (yk0 * s1 + yk1 * s2 + yk2 * s3 + yk3 * s4)) * inv_izz
        m14, m24 = (c0 - w14) * it, (c1 - w24) * it
        m34, m44 = (c2 - w34) * it, (c3 - w44) * it
        h6 = h / 6.0
        qw = qw + h6 * (dw1 + 2.0 * (dw2 + dw3) + dw4)
        qx = qx + h6 * (dx1 + 2.0 * (dx2 + dx3) + dx4)
        qy = qy + h6 * (dy1 + 2.0 * (dy2 + dy3) + dy4)
        qz = qz + h6 * (dz1 + 2.0 * (dz2 + dz3) + dz4)
        nq = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        x[:] = (pn + h6 * (vn + 2.0 * (vn2 + vn3) + vn4),
                pe + h6 * (ve + 2.0 * (ve2 + ve3) + ve4),
                pd + h6 * (vd + 2.0 * (vd2 + vd3) + vd4),
                vn + h6 * (an1 + 2.0 * (an2 + an3) + an4),
                ve + h6 * (ae1 + 2.0 * (ae2 + ae3) + ae4),
                vd + h6 * (ad1 + 2.0 * (ad2 + ad3) + ad4),
                qw * nq, qx * nq, qy * nq, qz * nq,
                pr + h6 * (dp1 + 2.0 * (dp2 + dp3) + dp4),
                qr + h6 * (dq1 + 2.0 * (dq2 + dq3) + dq4),
                rr + h6 * (dr1 + 2.0 * (dr2 + dr3) + dr4),
                w1 + h6 * (m11 + 2.0 * (m12 + m13) + m14),
                w2 + h6 * (m21 + 2.0 * (m22 + m23) + m24),
                w3 + h6 * (m31 + 2.0 * (m32 + m33) + m34),
                w4 + h6 * (m41 + 2.0 * (m42 + m43) + m44))
        self._accel = (an1, ae1, ad1)

    def _update_gust(self) -> None:
        gp = self.gust
        if gp is None:
            return
        a = math.exp(-self.h_s / gp.tau_s)
        s = math.sqrt(1.0 - a * a)
        for i in range(3):
            self._gust_n[i] = a * self._gust_n[i] + s * gp.sigma_n[i] * self._rng.gauss(0.0, 1.0)
        self._update_ext()

    def _thrust_now(self) -> float:
        x = self._xt if self.model == "thesis" else self._x
        off = 12 if self.model == "thesis" else 13
        return sum(self._thrust_k[i] * x[off + i] * x[off + i] for i in range(4))

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps."""
        h = self.h_s
        if self._nk is not None:
            if self.gust is None:
                self._step_native(n)
                return
            for _ in range(n):  # the gust changes the external force every step
                self._update_gust()
                self._step_native(1)
            return
        thesis = self.model == "thesis"
        gust = self.gust is not None
        for _ in range(n):
            if gust:
                self._update_gust()
            self._substep(h, thesis)

    def _step_native(self, n: int) -> None:
        """``n`` steps of the rigid model (the gust, if any, held): airborne in the C kernel
        (bit-identical to :meth:`_rk4_rigid`), resting on the ground in :meth:`_substep`."""
        h = self.h_s
        x = self._x
        i = 0
        while i < n:
            if self.on_ground:
                self._substep(h, False)
                i += 1
                continue
            if self._k is not self._c_k_src:
                self._c_k[:] = self._k
                self._c_k_src = self._k
            if self._ext_n is not self._c_ext_src:
                self._c_ext[:] = self._ext_n
                self._c_ext_src = self._ext_n
            cx, ca = self._c_x, self._c_acc
            cx[:] = x
            self._c_cmd[:] = self._cmd
            done = self._nk(cx, self._c_k, self._c_ext, self._c_cmd, self._c_h, n - i, ca)
            x[:] = cx[:]
            self._accel = (ca[0], ca[1], ca[2])
            for _ in range(done):
                self.time_s += h  # as the per-step sum of the Python path
            self.step_count += done
            i += done
            if x[2] >= 0.0:
                self._ground_rigid()

    def _substep(self, h: float, thesis: bool) -> None:
        """One physics step (the gust, if any, already updated)."""
        p = self.params
        if self.on_ground:
            # resting: only the rotors spin up; lift off once thrust beats weight + wind
            lift = self._thrust_now() - (p.mass_kg * p.g_m_s2 + self.wind_n[2] + self._gust_n[2])
            if lift <= 0.0:
                rot = self._xt if thesis else self._x
                off = 12 if thesis else 13
                if self._inv_tau > 0.0:
                    a = math.exp(-h * self._inv_tau)
                    for i in range(4):
                        rot[off + i] = self._cmd[i] + (rot[off + i] - self._cmd[i]) * a
                self._accel = (0.0, 0.0, 0.0)
                self.time_s += h
                self.step_count += 1
                return
            self.on_ground = False
        if thesis:
            self._xt, k1 = self._rk4(self._xt, self._deriv_thesis, h)
            self._accel = (k1[9], k1[11], k1[7])
            self._ground_thesis()
        else:
            self._rk4_rigid(h)
            if self._x[2] >= 0.0:  # touching the ground (the check of _ground_rigid, inlined)
                self._ground_rigid()
        self.time_s += h
        self.step_count += 1

    def _ground_rigid(self) -> None:
        x = self._x
        if x[2] < 0.0:
            return
        self.touchdown_speed_m_s = max(self.touchdown_speed_m_s, x[5]) if not self.on_ground else 0.0
        _, _, yaw = euler_from_quat(x[6], x[7], x[8], x[9])
        x[2] = 0.0
        x[3] = x[4] = x[5] = 0.0
        x[6], x[7], x[8], x[9] = quat_from_euler(0.0, 0.0, yaw)
        x[10] = x[11] = x[12] = 0.0
        self.on_ground = True

    def _ground_thesis(self) -> None:
        x = self._xt
        if x[6] < 0.0:
            return
        self.touchdown_speed_m_s = max(self.touchdown_speed_m_s, x[7]) if not self.on_ground else 0.0
        x[6] = 0.0
        x[7] = x[9] = x[11] = 0.0
        x[0] = x[1] = x[2] = x[3] = x[5] = 0.0
        self.on_ground = True

    # ---------------------------------------------------------------- outputs
    def state(self) -> PlantState:
        if self.model == "thesis":
            x = self._xt
            eul = (x[0], x[2], x[4])
            deul = (x[1], x[3], x[5])
            # what a gyro would read: the body rates whose Euler-angle rates are deul (the
            # model's own dynamics use deul as if they were body rates, eq. 3.46 as written)
            sph, cph = math.sin(x[0]), math.cos(x[0])
            sth, cth = math.sin(x[2]), math.cos(x[2])
            body = (deul[0] - sth * deul[2], cph * deul[1] + sph * cth * deul[2],
                    -sph * deul[1] + cph * cth * deul[2])
            return PlantState(
                time_s=self.time_s,
                pos_ned_m=(x[8], x[10], x[6]),
                vel_ned_m_s=(x[9], x[11], x[7]),
                quat_wxyz=quat_from_euler(*eul),
                euler_rad=eul,
                euler_rate_rad_s=deul,
                rates_body_rad_s=body,
                omega_rad_s=(x[12], x[13], x[14], x[15]),
                accel_ned_m_s2=self._accel,
                on_ground=self.on_ground,
            )
        (pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, pr, qr, rr, w1, w2, w3, w4) = self._x
        q = (qw, qx, qy, qz)
        eul = quat_to_euler_zyx(q)
        # PlantState(...) positionally, without the namedtuple's Python-level __new__ (every step)
        return _tuple_new(PlantState, (self.time_s, (pn, pe, pd), (vn, ve, vd), q, eul,
                                       euler_rates_from_body(eul[0], eul[1], pr, qr, rr), (pr, qr, rr),
                                       (w1, w2, w3, w4), self._accel, self.on_ground))

    def specific_force_body_m_s2(self) -> tuple[float, float, float]:
        """Accelerometer reading (specific force, FRD body frame), m/s^2."""
        st = self.state()
        a = st.accel_ned_m_s2
        g = self.params.g_m_s2
        if self.on_ground:
            a = (0.0, 0.0, 0.0)
        return rotate_ned_to_body(st.quat_wxyz, (a[0], a[1], a[2] - g))  # specific force, body
