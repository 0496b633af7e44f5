"""Flight procedures that produce the position reference: hold, go to, take off, land, return.

Design
------
The navigator owns the reference the position controller tracks. Every move is one
minimum-jerk segment (:class:`Segment`, per-axis quintics from ``firmware_py.lib.trajectory``)
planned from the reference's own current position, velocity and acceleration, so the reference
is continuous in p, v and a whatever interrupts it (a mode change in mid-leg brakes smoothly).
A rest-to-rest segment is a straight line and its duration comes from ``min_duration_s`` on the
3-D distance (speed limit ``MIS_SPEED_M_S``, acceleration ``MIS_ACC_M_S2``) and on the vertical
distance (vertical limit ``MIS_VZ_M_S``); a segment that starts moving (a brake) takes the largest
per-axis duration, so each component respects the limits.

Procedures (``proc``), advanced by :meth:`Navigator.update` in simulated time:

- ``hold``: stay at a point (after braking to it).
- ``goto``: one segment to a target; ``arrived`` when the segment has ended.
- ``takeoff``: wait for the controller's lift-off (``airborne``) holding the ground point (its
  horizontal position the estimate's at every position step, :meth:`Navigator.anchor_on_ground`),
  then a climb segment to the target altitude from where the lift-off step was; ``arrived`` at its
  end.
- ``land``: (optional horizontal segment at the current altitude), a descent segment to
  ``LAND_ALT_SLOW`` above the ground, then a constant-speed descent at ``LAND_SPEED`` whose
  reference is never more than ``LAND_UNDERSHOOT`` m below the *estimated* position (so the
  thrust falls off after touchdown wherever the estimate puts the ground); the vehicle's landed
  detector ends it. Not a floor at the ground altitude taken at lift-off: with ``gps`` the
  altitude estimate at touchdown differs from that one by ~1 m, and a reference stopped there
  held the vehicle at hover thrust on the ground (issue 10: 24 s to disarm) -- PX4 likewise lands
  on a descent-velocity setpoint and leaves the end to its land detector.
- ``rtl``: climb (or stay) to ``max(RTL_ALT, current)`` above home, go to home at that altitude,
  then ``land``.
- ``follow``: fly a planned trajectory (:class:`TrajectoryFollower`, e.g. the thesis's
  multi-segment minimum-jerk reference): stage ``liftoff`` holds its first point until the
  controller reports lift-off (at once for controllers without a lift-off phase), stage
  ``track`` plays it with its clock started at that instant (``follow_t0_s``) and its start moved
  horizontally to the estimated position at the controller's lift-off step (as ``takeoff`` climbs
  from where it lifted off: no step in the reference from the estimate's wander on the ground), and
  after its end the last point is held (``arrived``). This is how the thesis study enters the
  firmware.

Lift-off anchoring: the controller declares lift-off inside a position step and runs its law in
that step, before the mission-rate :meth:`Navigator.update` sees ``airborne``. So while a
procedure waits for lift-off, :meth:`Navigator.reference` given the estimate (the vehicle's
position task passes it) puts the reference's horizontal position there (the height stays the
procedure's): the lift-off step has no horizontal position error, whatever the estimate wandered
on the ground (with GPS decimetres over a heavy vehicle's seconds of spool-up; the one-step kick
lost gps flights, docs/estimation.md). PX4's and ArduCopter's take-off setpoints likewise start at
the current position.

Frames: NED about home, z down; "altitude" in this module is height above home (``-z``). The
ground is at home altitude (the SITL ground plane); ``ground_alt_m`` is taken from the
controller's lift-off height when known.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from firmware_py.lib.trajectory import MinJerkTrajectory, eval_quintic, min_duration_s, quintic_coeffs
from firmware_py.topics import PositionReference, Vec3

ZERO3: Vec3 = (0.0, 0.0, 0.0)
SEGMENT_T_MIN_S = 0.2  # shortest minimum-jerk segment
LAND_REPOSITION_M = 0.5  # land: move horizontally first when farther than this from the spot
LAND_RAMP_S = 0.5  # land: the final descent's sink rate ramps in over this time


@dataclass(frozen=True)
class Segment:
    """Per-axis quintics from ``t0_s`` for ``duration_s``; holds the end state afterwards.

    With ``fixed`` (the fixed-point controller is flying) the quintics are evaluated in integer
    arithmetic (:class:`firmware_py.lib.trajectory_fixed.FixedQuintic`, Q16 outputs, normalised time
    in Q30 from a microsecond offset); the float coefficients are the planning-time reference.
    """

    t0_s: float
    duration_s: float
    coeffs: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]
    end_ned_m: Vec3
    fixed: tuple | None = None  # (FixedQuintic x3, (tau mantissa, shift)) when evaluated in ints

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.duration_s

    def sample(self, t_s: float) -> tuple[Vec3, Vec3, Vec3]:
        """(position [m], velocity [m/s], acceleration [m/s^2]) at ``t_s``."""
        t = t_s - self.t0_s
        if t >= self.duration_s:
            return self.end_ned_m, ZERO3, ZERO3
        if self.fixed is not None:
            return self._sample_fixed(t)
        p, v, a = [], [], []
        for c in self.coeffs:
            pk, vk, ak, _ = eval_quintic(c, t, self.duration_s)
            p.append(pk)
            v.append(vk)
            a.append(ak)
        return (p[0], p[1], p[2]), (v[0], v[1], v[2]), (a[0], a[1], a[2])

    def _sample_fixed(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        from firmware_py.lib.control.fixed import Q_KIN, rshift

        *axes, (m, sh) = self.fixed
        tau = rshift(int(round(t * 1e6)) * m, sh)  # time enters as the integer us clock
        out = [ax.eval_q(tau) for ax in axes]
        f = 1.0 / (1 << Q_KIN)  # Q16 -> SI at the boundary to the (fixed-point) controller
        return (tuple(o[0] * f for o in out), tuple(o[1] * f for o in out),  # type: ignore[return-value]
                tuple(o[2] * f for o in out))


def plan_segment(
    t0_s: float,
    start: tuple[Vec3, Vec3, Vec3],
    end_ned_m: Vec3,
    *,
    v_max_m_s: float,
    a_max_m_s2: float,
    vz_max_m_s: float,
    t_min_s: float = SEGMENT_T_MIN_S,
    fixed: bool = False,
) -> Segment:
    """Minimum-jerk segment from ``start`` = (p, v, a) to rest at ``end_ned_m``."""
    p0, v0, a0 = start
    rest = all(abs(x) < 1e-9 for x in v0 + a0)
    if rest:
        dz = abs(end_ned_m[2] - p0[2])
        dur = max(min_duration_s(math.dist(p0, end_ned_m), v_max_m_s, a_max_m_s2, t_min_s=t_min_s),
                  min_duration_s(dz, vz_max_m_s, a_max_m_s2, t_min_s=t_min_s))
    else:
        dur = t_min_s
        for k in range(3):
            vmax = vz_max_m_s if k == 2 else v_max_m_s
            # a boundary value above a limit (e.g. after a speed change) widens that limit
            vmax = max(vmax, abs(v0[k]) * 1.05)
            amax = max(a_max_m_s2, abs(a0[k]) * 1.05)
            try:
                tk = min_duration_s(end_ned_m[k] - p0[k], vmax, amax, v0=v0[k], a0=a0[k], t_min_s=t_min_s)
            except ValueError:
                tk = 4.0 * (abs(v0[k]) / amax + abs(end_ned_m[k] - p0[k]) / vmax) + t_min_s
            dur = max(dur, tk)
    coeffs = tuple(quintic_coeffs(p0[k], v0[k], a0[k], end_ned_m[k], 0.0, 0.0, dur) for k in range(3))
    fx = None
    if fixed:
        from firmware_py.lib.trajectory_fixed import FixedQuintic, _mant

        fx = (*(FixedQuintic.from_coeffs(c, dur) for c in coeffs), _mant((1 << 30) / (dur * 1e6)))
    return Segment(t0_s=t0_s, duration_s=dur, coeffs=coeffs, end_ned_m=tuple(end_ned_m),  # type: ignore[arg-type]
                   fixed=fx)


def final_descent(t_s: float, speed_m_s: float, ramp_s: float = LAND_RAMP_S) -> tuple[float, float, float]:
    """Land's final descent ``t_s`` after it began: (sunk [m], sink rate [m/s], its rate [m/s^2]).
    Constant ``speed_m_s``, ramped in linearly over ``ramp_s`` to keep the reference smooth-ish;
    the caller stops it at the floor (``LAND_UNDERSHOOT`` below the ground)."""
    if t_s < ramp_s:
        return 0.5 * speed_m_s * t_s * t_s / ramp_s, speed_m_s * t_s / ramp_s, speed_m_s / ramp_s
    return speed_m_s * (t_s - 0.5 * ramp_s), speed_m_s, 0.0


def final_descent_time_s(drop_m: float, speed_m_s: float, ramp_s: float = LAND_RAMP_S) -> float:
    """Time [s] the final descent (:func:`final_descent`) takes to sink ``drop_m``."""
    if drop_m <= 0.0:
        return 0.0
    if drop_m <= 0.5 * speed_m_s * ramp_s:
        return math.sqrt(2.0 * drop_m * ramp_s / speed_m_s)
    return drop_m / speed_m_s + 0.5 * ramp_s


class TrajectoryFollower:
    """A planned trajectory as a reference source, sampled in NED at a time since its start.

    ``traj``: a :class:`~firmware_py.lib.trajectory.MinJerkTrajectory` in the planning frame of
    ``firmware_py.lib.trajectory`` (x, y horizontal, z = altitude up); NED is (x, y, -z). With
    ``fixed`` the samples come from the integer evaluation
    (:class:`~firmware_py.lib.trajectory_fixed.FixedTrajectory`), as the fixed-point controller flies.
    """

    def __init__(self, traj: MinJerkTrajectory, *, fixed: bool = False,
                 offset_ned_m: Vec3 = (0.0, 0.0, 0.0)) -> None:
        self.traj = traj
        self.offset_ned_m = offset_ned_m  # added to every position sample (a trajectory relative to a start)
        self.duration_s = traj.duration_s
        self._t0 = traj.t0_s
        self._fixed = None
        if fixed:
            from firmware_py.lib.trajectory_fixed import FixedTrajectory

            self._fixed = FixedTrajectory(traj)

    def sample(self, t_rel_s: float) -> tuple[Vec3, Vec3, Vec3, float, float]:
        """(position [m], velocity [m/s], acceleration [m/s^2]) NED, yaw [rad], yaw rate [rad/s]."""
        t = self._t0 + t_rel_s
        if self._fixed is not None:
            p, v, a, yaw, yaw_rate = self._fixed.sample(t)
        else:
            s = self.traj.sample(t)
            p, v, a, yaw, yaw_rate = s.pos_m, s.vel_m_s, s.acc_m_s2, s.yaw_rad, s.yaw_rate_rad_s
        o = self.offset_ned_m
        return ((p[0] + o[0], p[1] + o[1], o[2] - p[2]), (v[0], v[1], -v[2]), (a[0], a[1], -a[2]), yaw,
                yaw_rate)

    def anchor_xy(self, pos_ned_m: Vec3) -> None:
        """Shift the trajectory horizontally so that it starts at ``pos_ned_m`` (north, east; the
        height is kept): at lift-off the vehicle is where the estimate says, not where it was
        estimated at arming (with GPS the two differ by the receiver's wander, decimetres)."""
        p0 = self.sample(0.0)[0]
        o = self.offset_ned_m
        self.offset_ned_m = (o[0] + pos_ned_m[0] - p0[0], o[1] + pos_ned_m[1] - p0[1], o[2])


@dataclass(frozen=True)
class NavLimits:
    """Limits read from the parameters at each plan (units in the names)."""

    speed_m_s: float
    acc_m_s2: float
    vz_m_s: float
    land_speed_m_s: float
    land_alt_slow_m: float
    land_undershoot_m: float
    rtl_alt_m: float

    @classmethod
    def from_params(cls, get: Callable[[str], float]) -> NavLimits:
        """The limits from the parameters (``get(name)``: ParamStore.get)."""
        return cls(speed_m_s=get("MIS_SPEED_M_S"), acc_m_s2=get("MIS_ACC_M_S2"), vz_m_s=get("MIS_VZ_M_S"),
                   land_speed_m_s=get("LAND_SPEED"), land_alt_slow_m=get("LAND_ALT_SLOW"),
                   land_undershoot_m=get("LAND_UNDERSHOOT"), rtl_alt_m=get("RTL_ALT"))


class Navigator:
    """Reference generator; see the module docstring. ``limits()`` gives current NavLimits."""

    def __init__(self, limits: Callable[[], NavLimits]) -> None:
        self._limits = limits
        self.speed_override_m_s: float | None = None  # DO_CHANGE_SPEED
        self.fixed_point = False  # evaluate segments in integer arithmetic (CTL_TYPE 3)
        self.yaw_rad = 0.0
        self.ground_alt_m = 0.0
        self.pos_z_m = 0.0  # the estimated z at the last update (the final descent's leash)
        self.reset()

    def reset(self) -> None:
        self.proc = "idle"  # idle | hold | goto | takeoff | land | rtl | follow
        self.stage = ""
        self.arrived = False
        self.segment: Segment | None = None
        self.target_ned_m: Vec3 = ZERO3
        self._hold: Vec3 = ZERO3
        self._land_start_s = 0.0
        self._land_z0 = 0.0
        self._takeoff_alt_m = 0.0
        self._rtl_alt_m = 0.0
        self._last: tuple[Vec3, Vec3, Vec3] | None = None
        self.follower: TrajectoryFollower | None = None
        self.follow_t0_s: float | None = None  # when the followed trajectory's clock started
        self._ground_anchored = False  # the ground reference follows the estimate (anchor_on_ground)
        self._follow_yaw = (0.0, 0.0)

    # ------------------------------------------------------------------ helpers
    def limits(self) -> NavLimits:
        lim = self._limits()
        if self.speed_override_m_s is not None:
            lim = NavLimits(**{**lim.__dict__, "speed_m_s": self.speed_override_m_s})
        return lim

    def _start_state(self, now_s: float, pos_ned_m: Vec3) -> tuple[Vec3, Vec3, Vec3]:
        if self._last is None or self.proc == "idle":
            return tuple(pos_ned_m), ZERO3, ZERO3  # type: ignore[return-value]
        return self.sample(now_s)

    def _plan(self, now_s: float, pos_ned_m: Vec3, target: Vec3) -> None:
        lim = self.limits()
        self.segment = plan_segment(now_s, self._start_state(now_s, pos_ned_m), target,
                                    v_max_m_s=lim.speed_m_s, a_max_m_s2=lim.acc_m_s2, vz_max_m_s=lim.vz_m_s,
                                    fixed=self.fixed_point)
        self.target_ned_m = tuple(target)  # type: ignore[assignment]

    def segment_done(self, now_s: float) -> bool:
        return self.segment is None or now_s >= self.segment.t_end_s

    # ------------------------------------------------------------------ procedures
    def hold(self, now_s: float, pos_ned_m: Vec3, point: Vec3 | None = None) -> None:
        """Brake and hold at ``point`` (default: where a smooth stop from the reference ends)."""
        start = self._start_state(now_s, pos_ned_m)
        if point is None:
            p, v, _ = start
            lim = self.limits()
            # stopping distance of a rest-ending quintic at about the acceleration limit
            point = tuple(p[k] + v[k] * abs(v[k]) / (2.0 * lim.acc_m_s2) * 1.5 for k in range(3))
        self._plan(now_s, pos_ned_m, point)  # type: ignore[arg-type]
        self.proc, self.stage, self.arrived = "hold", "", False

    def goto(self, now_s: float, pos_ned_m: Vec3, target: Vec3) -> None:
        self._plan(now_s, pos_ned_m, target)
        self.proc, self.stage, self.arrived = "goto", "", False

    def takeoff(self, now_s: float, pos_ned_m: Vec3, alt_m: float, airborne: bool) -> None:
        """Climb to ``alt_m`` above home (after lift-off if still on the ground)."""
        self._takeoff_alt_m = alt_m
        self._ground_anchored = False
        if airborne:
            p = self._start_state(now_s, pos_ned_m)[0]
            self._plan(now_s, pos_ned_m, (p[0], p[1], -alt_m))
            self.stage = "climb"
        else:
            self._hold = (pos_ned_m[0], pos_ned_m[1], pos_ned_m[2])
            self.segment = None
            self._last = (self._hold, ZERO3, ZERO3)
            self.stage = "liftoff"
        self.proc, self.arrived = "takeoff", False

    def land(self, now_s: float, pos_ned_m: Vec3, xy_ned_m: tuple[float, float] | None = None) -> None:
        p = self._start_state(now_s, pos_ned_m)[0]
        if xy_ned_m is not None and math.hypot(xy_ned_m[0] - p[0], xy_ned_m[1] - p[1]) > LAND_REPOSITION_M:
            self._plan(now_s, pos_ned_m, (xy_ned_m[0], xy_ned_m[1], p[2]))
            self.stage = "reposition"
        else:
            self._begin_descent(now_s, pos_ned_m)
        self.proc, self.arrived = "land", False

    def rtl(self, now_s: float, pos_ned_m: Vec3) -> None:
        lim = self.limits()
        p = self._start_state(now_s, pos_ned_m)[0]
        self._rtl_alt_m = max(lim.rtl_alt_m, -p[2], -pos_ned_m[2])
        self._plan(now_s, pos_ned_m, (p[0], p[1], -self._rtl_alt_m))
        self.proc, self.stage, self.arrived = "rtl", "climb", False

    def follow(self, now_s: float, follower: TrajectoryFollower, airborne: bool) -> None:
        """Fly ``follower``'s trajectory (see the module docstring, procedure ``follow``)."""
        self.follower = follower
        self._ground_anchored = False
        self.segment = None
        self.target_ned_m = follower.sample(follower.duration_s)[0]
        if airborne:
            self.follow_t0_s, self.stage = now_s, "track"
        else:
            self.follow_t0_s, self.stage = None, "liftoff"
        self.proc, self.arrived = "follow", False

    @property
    def wants_liftoff(self) -> bool:
        """A procedure waits on the ground for the controller's lift-off phase."""
        return self.stage == "liftoff" and self.proc in ("takeoff", "follow")

    def _begin_descent(self, now_s: float, pos_ned_m: Vec3) -> None:
        lim = self.limits()
        p = self._start_state(now_s, pos_ned_m)[0]
        slow_z = -(self.ground_alt_m + lim.land_alt_slow_m)
        if p[2] < slow_z - 0.05:  # above the slow-descent height: one segment down to it
            self._plan(now_s, pos_ned_m, (p[0], p[1], slow_z))
            self.stage = "descend"
        else:
            self._start_final(now_s, p)

    def _start_final(self, now_s: float, p: Vec3) -> None:
        self.segment = None
        self._hold = (p[0], p[1], p[2])
        self._land_start_s = now_s
        self._land_z0 = p[2]
        self.stage = "final"

    # ------------------------------------------------------------------ stepping
    def update(self, now_s: float, pos_ned_m: Vec3, airborne: bool) -> None:
        """Advance the procedure's stages (call at the mission rate)."""
        self.pos_z_m = pos_ned_m[2]
        if self.proc == "takeoff":
            if self.stage == "liftoff" and airborne:
                self._last = None
                self.proc = "idle"  # plan from the actual position at lift-off
                start = self._liftoff_xy(pos_ned_m)
                self._plan(now_s, start, (start[0], start[1], -self._takeoff_alt_m))
                self.proc, self.stage = "takeoff", "climb"
            elif self.stage == "climb" and self.segment_done(now_s):
                self.arrived = True
        elif self.proc in ("goto", "hold"):
            if self.segment_done(now_s):
                self.arrived = True
        elif self.proc == "follow":
            if self.stage == "liftoff" and airborne:
                # as a takeoff climbs from where it lifted off: no step in the horizontal reference
                if not self._ground_anchored:  # else it is already where the lift-off step saw it
                    self.follower.anchor_xy(pos_ned_m)
                self.target_ned_m = self.follower.sample(self.follower.duration_s)[0]
                self.follow_t0_s, self.stage = now_s, "track"
            elif self.stage == "track" and now_s - self.follow_t0_s >= self.follower.duration_s:
                self.arrived = True
        elif self.proc == "rtl":
            if self.stage == "climb" and self.segment_done(now_s):
                self._plan(now_s, pos_ned_m, (0.0, 0.0, -self._rtl_alt_m))
                self.stage = "return"
            elif self.stage == "return" and self.segment_done(now_s):
                self._begin_descent(now_s, pos_ned_m)
            elif self.stage in ("descend", "final"):
                self._land_stages(now_s, pos_ned_m)
        elif self.proc == "land":
            self._land_stages(now_s, pos_ned_m)

    def _liftoff_xy(self, pos_ned_m: Vec3) -> Vec3:
        """Where the climb starts: the estimate, horizontally the point the controller's lift-off
        step flew to when the reference was anchored on the ground (no second step)."""
        if self._ground_anchored:
            return (self._hold[0], self._hold[1], pos_ned_m[2])
        return tuple(pos_ned_m)  # type: ignore[return-value]

    def _land_stages(self, now_s: float, pos_ned_m: Vec3) -> None:
        if self.stage == "reposition" and self.segment_done(now_s):
            self._begin_descent(now_s, pos_ned_m)
        elif self.stage == "descend" and self.segment_done(now_s):
            self._start_final(now_s, self.segment.end_ned_m if self.segment else tuple(pos_ned_m))

    @property
    def descending_final(self) -> bool:
        """In the final constant-speed descent (the landed detector is armed)."""
        return self.stage == "final" and self.proc in ("land", "rtl")

    def sample(self, now_s: float) -> tuple[Vec3, Vec3, Vec3]:
        """Current reference (p, v, a) in NED."""
        if self.stage == "final" and self.proc in ("land", "rtl"):
            lim = self.limits()
            z_floor = self.pos_z_m + lim.land_undershoot_m  # the leash below the estimate
            dz, vz, az = final_descent(now_s - self._land_start_s, lim.land_speed_m_s)
            z = self._land_z0 + dz
            if z >= z_floor:
                z, vz, az = z_floor, 0.0, 0.0
            out = ((self._hold[0], self._hold[1], z), (0.0, 0.0, vz), (0.0, 0.0, az))
        elif self.proc == "follow":
            t0 = self.follow_t0_s
            p, v, a, yaw, yaw_rate = self.follower.sample(0.0 if t0 is None else now_s - t0)
            self._follow_yaw = (yaw, yaw_rate)
            out = (p, v, a)
        elif self.segment is not None:
            out = self.segment.sample(now_s)
        elif self._last is not None:
            out = (self._last[0], ZERO3, ZERO3)
        else:
            out = (self._hold, ZERO3, ZERO3)
        self._last = out
        return out

    def anchor_on_ground(self, pos_ned_m: Vec3) -> None:
        """While a procedure waits for lift-off, its horizontal reference is the estimated position
        (the height stays the procedure's). The controller declares lift-off inside a position step
        and runs its law in that step, before :meth:`update` sees ``airborne``: a reference held
        from arming would make the estimate's wander on the ground (GPS: decimetres over a heavy
        vehicle's seconds of spool-up) that step's position error, a kick at lift-off. As PX4's and
        ArduCopter's take-off setpoints, it starts where the vehicle is."""
        if not self.wants_liftoff:
            return
        if self.proc == "follow":
            self.follower.anchor_xy(pos_ned_m)
        else:
            self._hold = (pos_ned_m[0], pos_ned_m[1], self._hold[2])
            self._last = (self._hold, ZERO3, ZERO3)
        self._ground_anchored = True

    def reference(self, now_s: float, pos_ned_m: Vec3 | None = None) -> PositionReference:
        """The reference at ``now_s``; ``pos_ned_m`` (the estimate the controller flies on, at the
        position rate) anchors it on the ground (:meth:`anchor_on_ground`)."""
        if pos_ned_m is not None:
            self.anchor_on_ground(pos_ned_m)
        p, v, a = self.sample(now_s)
        if self.proc == "follow":
            yaw, yaw_rate = self._follow_yaw
            return PositionReference(pos_ned_m=p, vel_ned_m_s=v, acc_ned_m_s2=a, yaw_rad=yaw,
                                     yaw_rate_rad_s=yaw_rate)
        return PositionReference(pos_ned_m=p, vel_ned_m_s=v, acc_ned_m_s2=a, yaw_rad=self.yaw_rad)
