"""Control glue: the controller and the mixer between the navigator's reference and the rotors.

:class:`FlightControl` owns the control law (any :class:`~firmware_py.lib.control.interface.
Controller`), the mixer (float, or integer for the fixed-point controller) and their outputs:
``omega_cmd`` (rotor speed commands [rad/s]), ``control_signals`` (U1 [N], U2..U4 [N m]),
``sat_bits`` (mixer saturation: 1 thrust upper, 2 thrust lower, 4 roll/pitch, 8 yaw) and
``reference`` (the last PositionReference flown). It reads parameters, never writes any.

Parameter path: a changed ``ASMC_*``/``ATT_TILT_MAX``/``MOT_SPIN_ARM``/``MOT_THST_COEF`` becomes
one typed :class:`~firmware_py.lib.control.asmc.AsmcTuning` update (:func:`tuning_from_params`);
a changed mixer constant rebuilds the mixer (``MOT_OMEGA_MAX`` is reboot-required: it is also
the HIL actuator scale).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from firmware_py.lib.airframe import GEOMETRY_NAMES
from firmware_py.lib.control import make_controller
from firmware_py.lib.control.asmc import DEFAULT_TUNING, AsmcTuning
from firmware_py.lib.control.interface import Controller
from firmware_py.lib.mixer import Mixer, MixerConfig, saturation_bits
from firmware_py.lib.mixer_fixed import FixedMixer
from firmware_py.lib.mixer_lag import FixedRotorLagCompensator, RotorLagCompensator
from firmware_py.lib.physics import G_M_S2
from firmware_py.params import ParamStore
from firmware_py.params.table import TUNING_FIELDS, TUNING_PARAMS
from firmware_py.topics import PositionReference, SaturationFlags, VehicleState

MIXER_PARAMS = frozenset({"MOT_THST_COEF", "MOT_DRAG_COEF", "MOT_ARM_M", "MOT_OMEGA_MIN"})
ZERO4 = (0.0, 0.0, 0.0, 0.0)
#: controllers whose U1 gets the rotor-lag thrust loss added (the project laws; the thesis laws as written)
LAG_COMPENSATED = frozenset({"asmc", "asmc_fixed"})
#: sat_bits -> SaturationFlags (built once: the hot path does not allocate them)
_FLAGS = tuple(SaturationFlags(thrust_upper=bool(b & 1), thrust_lower=bool(b & 2), roll_pitch=bool(b & 4),
                               yaw=bool(b & 8)) for b in range(16))


def _speeds_of(mixer: Mixer | FixedMixer):
    """``f(U1..U4) -> (rotor speeds, saturation bits)`` of ``mixer`` (the float mixer's fast path;
    the integer mixer through its MixerOutput)."""
    if isinstance(mixer, Mixer):
        return mixer.mix_speeds

    def speeds(u1_n: float, u2_nm: float, u3_nm: float, u4_nm: float):
        mo = mixer.mix(u1_n, u2_nm, u3_nm, u4_nm)
        return mo.omega_rad_s, saturation_bits(mo)

    return speeds


def tuning_from_params(get: Callable[[str], float]) -> AsmcTuning:
    """The controller's typed tuning update from the parameter values (``get(name)``)."""
    spin = get("MOT_SPIN_ARM")
    return AsmcTuning(**{field: get(name) for name, field in TUNING_FIELDS.items()},
                      tilt_max_rad=math.radians(get("ATT_TILT_MAX")),
                      spool_thrust_start_n=max(DEFAULT_TUNING.spool_thrust_start_n,
                                               4.0 * get("MOT_THST_COEF") * spin * spin))


class FlightControl:
    """See the module docstring. ``started``: the law's lift-off phase has begun (armed and a
    procedure asked for it); before that the rotors idle at ``MOT_SPIN_ARM``."""

    def __init__(self, params: ParamStore, controller_name: str, design_mass_kg: float) -> None:
        self.params = params
        self.controller_name = controller_name
        self.controller: Controller = make_controller(controller_name, design_mass_kg)
        self.mixer = self._make_mixer()
        self._mix_speeds = _speeds_of(self.mixer)
        self.apply_tuning()
        self._lag = self._make_lag()
        self.reference = PositionReference(pos_ned_m=(0.0, 0.0, 0.0))
        self.omega_cmd: tuple[float, ...] = ZERO4
        self.control_signals: tuple[float, float, float, float] = ZERO4
        self.sat_bits = 0
        self.started = False

    def _make_mixer(self) -> Mixer | FixedMixer:
        p = self.params
        geo = GEOMETRY_NAMES[min(p.get_int("MOT_GEOMETRY"), len(GEOMETRY_NAMES) - 1)]
        lo, hi = p.get("MOT_OMEGA_MIN"), p.get("MOT_OMEGA_MAX")
        # the fixed-point controller flies with the integer mixer (same flags and priority)
        mixer_cls = FixedMixer if self.controller_name == "asmc_fixed" else Mixer
        return mixer_cls(MixerConfig(b_n_s2=p.get("MOT_THST_COEF"), d_n_m_s2=p.get("MOT_DRAG_COEF"),
                                     arm_m=p.get("MOT_ARM_M"), geometry=geo, omega_min_rad_s=min(lo, hi),
                                     omega_max_rad_s=hi))

    def _make_lag(self) -> RotorLagCompensator | FixedRotorLagCompensator | None:
        """The project controllers' rotor-lag thrust compensation (``firmware_py.lib.mixer_lag``),
        with their rotor time constant, integer for the fixed-point controller (its loss is a Q16
        value added to the law's Q16 ``U1``: exact in floats, so the integer mixer gets their integer
        sum); None for the thesis laws (flown as the thesis has them)."""
        tau = getattr(getattr(self.controller, "p", None), "motor_tau_s", 0.0)
        if self.controller_name not in LAG_COMPENSATED or not tau > 0.0:
            return None
        cls = FixedRotorLagCompensator if self.controller_name == "asmc_fixed" else RotorLagCompensator
        return cls(tau, self.params.get("MOT_THST_COEF"))

    def apply_tuning(self) -> None:
        """The one parameter -> controller path (re-quantised by the fixed-point law)."""
        self.controller.apply_tuning(tuning_from_params(self.params.get))

    def on_param(self, name: str) -> None:
        if name in TUNING_PARAMS:
            self.apply_tuning()
        if name in MIXER_PARAMS:
            self.mixer = self._make_mixer()
            self._mix_speeds = _speeds_of(self.mixer)
            lag = self._make_lag()
            if lag is not None and self._lag is not None and lag.tau_s == self._lag.tau_s:
                self._lag.b_n_s2 = lag.b_n_s2  # keep the rotors' lag state through a change in flight
            else:
                self._lag = lag

    # ------------------------------------------------------------------ state
    @property
    def airborne(self) -> bool:
        """The law is flying (lift-off seen); meaningful only while armed."""
        return self.started and self.controller.airborne

    @property
    def hover_thrust_n(self) -> float:
        return self.controller.mass_estimate_kg * G_M_S2

    def start(self) -> None:
        if not self.started:
            self.controller.start()
            self.started = True

    def reset(self) -> None:
        """Disarm or arm: forget the flight, re-apply the current tuning."""
        self.controller.reset()
        self.apply_tuning()
        self.started = False
        self.omega_cmd = ZERO4
        self.control_signals = ZERO4
        if self._lag is not None:
            self._lag.reset()

    def cut(self) -> None:
        self.omega_cmd = ZERO4

    # ------------------------------------------------------------------ the two loops
    def attitude(self, state: VehicleState, dt_s: float, armed: bool) -> tuple[float, ...]:
        """Inner loop + mixer -> rotor speed commands [rad/s]."""
        if not armed:
            self.omega_cmd = ZERO4
            return ZERO4
        if not self.started:
            spin = self.params.get("MOT_SPIN_ARM")
            self.omega_cmd = (spin, spin, spin, spin)
            self.control_signals = (4.0 * self.params.get("MOT_THST_COEF") * spin * spin, 0.0, 0.0, 0.0)
            return self.omega_cmd
        ctl = self.controller
        u = ctl.update_attitude(state, dt_s)
        u1, u2, u3, u4 = u.u1_n, u.u2_nm, u.u3_nm, u.u4_nm
        lag = self._lag
        u1_mix = u1 + lag.loss_n() if lag is not None and ctl.airborne else u1  # what the swing loses
        w, bits = self._mix_speeds(u1_mix, u2, u3, u4)  # floats (the integer mixer converts at its boundary)
        ctl.notify_saturation(_FLAGS[bits])
        self.sat_bits = bits
        if not ctl.airborne:
            spin = self.params.get("MOT_SPIN_ARM")  # spool-up never below the armed idle speed
            w = tuple(max(x, spin) for x in w)
        if lag is not None:
            lag.update(w, dt_s)
        self.omega_cmd = w
        self.control_signals = (u1, u2, u3, u4)
        return w

    def position(self, state: VehicleState, ref: PositionReference, dt_s: float) -> None:
        """Outer loop on ``ref``."""
        self.reference = ref
        self.controller.update_position(state, ref, dt_s)

    def hold_level(self, yaw_rad: float, now_s: float) -> None:
        """Level attitude at the hover thrust, heading held (STABILIZE: no pilot input exists)."""
        self.controller.hold_level(yaw_rad, self.hover_thrust_n, now_s)
