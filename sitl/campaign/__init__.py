"""Campaigns: many independent study flights (Monte Carlo, grids, A/B), executed on Dask.

A *case* is a flat, JSON-able dict of flight parameters (:data:`CASE_DEFAULTS` lists every key
and its default); :func:`config_from_case` turns it into a :class:`~sitl.sim.SimConfig` and
:func:`fly_case` flies it through the firmware in-process (``sitl.sim.run``, the one pipeline)
and returns a *row*: the case, its stable id (:func:`case_id`, a hash of the normalised case),
and the flight's metrics. A flight that raises is an error row with the exception text.

A *spec* (TOML, ``docs/campaigns.md``) names the dimensions with grid values and/or random
distributions; :func:`expand_spec` turns it into a deterministic list of cases. The executor
(``sitl.campaign.executor``), the report and the A/B comparison (``sitl.campaign.report``) and
the command line (``python -m sitl.campaign``) are in the submodules.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import random
import time
import tomllib
from pathlib import Path

#: every case key and its default (a key a spec does not give takes this value)
CASE_DEFAULTS: dict = {
    "controller": "asmc",
    "trajectory": "thesis",  # thesis | aggressive | square | a mission file (sitl.sim.run_mission)
    "segment_s": None,  # None: the trajectory's default
    "model": "rigid",  # plant model: rigid (the project's) | thesis (eq. 3.50 as written, instant rotors)
    "rates_hz": [1200, 400, 100],  # physics, attitude (lockstep), position loop rates
    "mass_kg": 0.5,
    "inertia_rule": "linear",  # linear | fixed (Table 5.1 inertia at any mass)
    "inertia_kg_m2": None,  # [Ixx, Iyy, Izz] explicit plant inertia (over inertia_rule)
    "wind_n": [0.0, 0.0, 0.0],  # constant wind force NED
    "gust_sigma_n": None,  # Gauss-Markov gust 1-sigma force: a number (every axis) or [N, E, D]; None: none
    "gust_tau_s": 2.0,
    "payload_step_s": None,  # time after the reference starts at which the mass changes
    "payload_kg": None,  # the new mass, or
    "payload_ratio": None,  # the new mass as a multiple of mass_kg (e.g. 0.5: half the payload dropped)
    "rotor_efficiency": [1.0, 1.0, 1.0, 1.0],
    "sensors": "ideal",  # ideal | mocap | gps | rtk
    "latency_ms": None,  # position-sensor latency over the profile's (not with ideal)
    "vibration_m_s2": None,  # rotor vibration at full rotor speed [m/s^2] (not with ideal); None: none
    "takeoff_m": None,  # trajectory: vertical climb first, trajectory raised by it; None: the profile's
    "controller_mass_kg": None,  # None: the controller's design value
    "params": {},  # firmware parameter overrides NAME -> value
    "seed": 0,  # plant gusts and sensor noise
}
# keys a case may carry that describe it without changing the flight (not part of its id): the group
# it was drawn in, and the group's floor -- the peak error [m] each of its flights must stay inside
# (counted per axis and in 3-D by ``sitl.campaign floors``) and which of the two counts judges it
# (``floor_on``: "3d", the default, or "axis": the largest per-axis peak)
CASE_META = ("group", "floor_m", "floor_on")
# case keys added after campaigns were flown: at their default (None) they are not part of the id,
# so earlier results.jsonl files resume and `--case DIR ID` finds their flights
ID_NEUTRAL_DEFAULTS = ("takeoff_m", "vibration_m_s2")
DIVERGED_M = 1.0  # a flight whose 3-D peak error exceeds this (or is not finite) diverged
# ... except on a sensor profile whose own error is of that size: the error measured is of the true
# position, and a gps flight flies its estimate, which wanders with the receiver's correlated error
# (0.7 m 1-sigma per horizontal axis, docs/sensors.md): 3 sigma of the horizontal error's length.
DIVERGED_M_BY_SENSORS = {"gps": 3.0}


def diverged_m(sensors: str) -> float:
    """The 3-D peak error [m] above which a flight on ``sensors`` counts as diverged."""
    return DIVERGED_M_BY_SENSORS.get(sensors, DIVERGED_M)


def normalise_case(case: dict) -> dict:
    """The case with every key of :data:`CASE_DEFAULTS` (unknown keys refused), in canonical form."""
    unknown = set(case) - set(CASE_DEFAULTS) - set(CASE_META)
    if unknown:
        raise ValueError(f"unknown case key(s) {sorted(unknown)}; known: {sorted(CASE_DEFAULTS)}")
    out = {k: case.get(k, v) for k, v in CASE_DEFAULTS.items()}
    out["params"] = {str(k).upper(): float(v) for k, v in sorted(dict(out["params"] or {}).items())}
    for k in ("mass_kg", "gust_tau_s"):
        out[k] = float(out[k])
    for k in ("segment_s", "payload_step_s", "payload_kg", "payload_ratio", "latency_ms",
              "controller_mass_kg", "takeoff_m", "vibration_m_s2"):
        out[k] = None if out[k] is None else float(out[k])
    out["rates_hz"] = [int(x) for x in out["rates_hz"]]
    if len(out["rates_hz"]) != 3:
        raise ValueError(f"rates_hz needs three integers (physics, attitude, position): {out['rates_hz']!r}")
    for k, n in (("wind_n", 3), ("rotor_efficiency", 4), ("inertia_kg_m2", 3)):
        if out[k] is not None:
            v = [float(x) for x in out[k]]
            if len(v) != n:
                raise ValueError(f"{k} needs {n} numbers, got {out[k]!r}")
            out[k] = v
    g = out["gust_sigma_n"]
    if g is not None:
        g = [float(g)] * 3 if isinstance(g, int | float) else [float(x) for x in g]
        if len(g) != 3:
            raise ValueError(f"gust_sigma_n needs one or three numbers, got {out['gust_sigma_n']!r}")
        out["gust_sigma_n"] = None if not any(g) else g
    if out["payload_kg"] is not None and out["payload_ratio"] is not None:
        raise ValueError("give payload_kg or payload_ratio, not both")
    if (out["payload_step_s"] is None) != (out["payload_kg"] is None and out["payload_ratio"] is None):
        raise ValueError("a payload step needs payload_step_s and payload_kg (or payload_ratio)")
    out["seed"] = int(out["seed"])
    out["trajectory"] = str(out["trajectory"])
    if out["trajectory"] not in ("thesis", "aggressive", "square") and out["segment_s"] is not None:
        raise ValueError(f"segment_s applies to a trajectory, not to the mission file {out['trajectory']!r}")
    if "group" in case:
        out["group"] = str(case["group"])
    if case.get("floor_m") is not None:
        f = case["floor_m"]
        if isinstance(f, bool) or not isinstance(f, int | float) or not (math.isfinite(f) and f > 0.0):
            raise ValueError(f"floor_m must be a positive number of metres, got {case['floor_m']!r}")
        out["floor_m"] = float(f)
    if case.get("floor_on") is not None:
        if case["floor_on"] not in ("axis", "3d"):
            raise ValueError(f"floor_on must be \"axis\" or \"3d\", got {case['floor_on']!r}")
        out["floor_on"] = case["floor_on"]
    return out


def case_id(case: dict) -> str:
    """Stable id of a case: a hash of its normalised parameters (not of :data:`CASE_META`: group, floor)."""
    c = {k: v for k, v in normalise_case(case).items() if k not in CASE_META}
    for k in ID_NEUTRAL_DEFAULTS:  # keys added later leave the ids of cases that do not set them
        if c.get(k) is None:
            c.pop(k, None)
    return hashlib.sha256(json.dumps(c, sort_keys=True).encode()).hexdigest()[:12]


def config_from_case(case: dict):
    """The :class:`~sitl.sim.SimConfig` of a case."""
    from sitl.plant import GustParams
    from sitl.sim import SimConfig

    c = normalise_case(case)
    payload = None
    if c["payload_step_s"] is not None:
        new_kg = c["payload_kg"] if c["payload_kg"] is not None else c["payload_ratio"] * c["mass_kg"]
        payload = (c["payload_step_s"], new_kg)
    gust = None
    if c["gust_sigma_n"] is not None:
        gust = GustParams(sigma_n=tuple(c["gust_sigma_n"]), tau_s=c["gust_tau_s"])
    physics_hz, inner_hz, outer_hz = c["rates_hz"]
    return SimConfig(controller=c["controller"], trajectory=c["trajectory"], segment_s=c["segment_s"],
                     model=c["model"], physics_hz=physics_hz, inner_hz=inner_hz, outer_hz=outer_hz,
                     mass_kg=c["mass_kg"], inertia_rule=c["inertia_rule"],
                     inertia_kg_m2=tuple(c["inertia_kg_m2"]) if c["inertia_kg_m2"] else None,
                     wind_n=tuple(c["wind_n"]), gust=gust, payload_step=payload,
                     rotor_efficiency=tuple(c["rotor_efficiency"]), sensors=c["sensors"],
                     latency_ms=c["latency_ms"], vibration_m_s2=c["vibration_m_s2"] or 0.0,
                     controller_mass_kg=c["controller_mass_kg"],
                     params=tuple(c["params"].items()), seed=c["seed"], takeoff_m=c["takeoff_m"])


def _finite(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


def row_from_result(case: dict, res, wall_s: float) -> dict:
    """A campaign row from a flight's :class:`~sitl.sim.SimResult`."""
    from sitl.sim import flight_trajectory

    m = res.metrics
    pk, rms = m["peak_error_m"], m["rms_error_m"]
    rms3 = math.sqrt(rms["x"] ** 2 + rms["y"] ** 2 + rms["z"] ** 2)  # RMS of the 3-D error's length
    cfg = res.config
    if "completed" in m:  # a mission: landed and disarmed, its last item reached
        completed = bool(m["completed"])
    else:
        dur_s = flight_trajectory(cfg).duration_s
        completed = bool(m["lifted_off"]) and m["sim_time_s"] >= m["ref_start_s"] + dur_s
    nums = [*pk.values(), m["peak_error_3d_m"], *rms.values(), m["peak_attitude_error_rad"]]
    diverged = not all(_finite(v) for v in nums) or m["peak_error_3d_m"] > diverged_m(cfg.sensors)
    return {
        "id": case_id(case), "group": case.get("group"), "status": "ok", "error": None,
        "case": {k: v for k, v in normalise_case(case).items() if k != "group"},
        "peak_error_m": {**pk, "3d": m["peak_error_3d_m"]},
        "rms_error_m": {**rms, "3d": rms3},
        "peak_attitude_error_rad": m["peak_attitude_error_rad"],
        "peak_rotor_speed_rad_s": m["peak_rotor_speed_rad_s"],
        "rotor_speed_limit_rad_s": m["rotor_speed_limit_rad_s"],
        "saturated": bool(m["saturated"]),
        "saturated_s": m.get("saturated_s"),
        "control_tv_per_s": m["control_tv_per_s"],
        "lifted_off": bool(m["lifted_off"]),
        "true_liftoff_s": m["true_liftoff_s"],
        "ref_start_s": m["ref_start_s"] if _finite(m["ref_start_s"]) else None,
        "mass_hat_at_liftoff_kg": m["mass_hat_at_liftoff_kg"],
        "mass_hat_end_kg": m["mass_hat_end_kg"],
        "completed": completed, "diverged": diverged,
        "sim_s": m["sim_time_s"], "wall_s": wall_s,
        **({"mission_items": m["mission_items"], "items_reached": m["items_reached"]}
           if "items_reached" in m else {}),
    }


def error_row(case: dict, exc: BaseException | str, wall_s: float = 0.0) -> dict:
    """The row of a flight that raised (or could not be run)."""
    text = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
    try:
        cid, c = case_id(case), {k: v for k, v in normalise_case(case).items() if k != "group"}
    except ValueError:
        cid = hashlib.sha256(json.dumps(case, sort_keys=True, default=str).encode()).hexdigest()[:12]
        c = case
    return {"id": cid, "group": case.get("group"), "status": "error", "error": text, "case": c,
            "completed": False, "diverged": False, "sim_s": 0.0, "wall_s": wall_s}


def fly_case(case: dict, keep_result: bool = False, out_dir: Path | None = None):
    """Fly one case (in this process) and return its row; an exception becomes an error row.
    With ``keep_result``: ``(row, SimResult or None)``; ``out_dir``: the flight's ``flight.tlog``
    (and a mission's ``plant.csv``) are written there (``sitl.sim.run_mission`` / ``run``)."""
    from sitl.sim import run

    t0 = time.perf_counter()
    res = None
    try:
        res = run(config_from_case(case), out_dir=out_dir)
        row = row_from_result(case, res, time.perf_counter() - t0)
    except Exception as e:  # noqa: BLE001 - any failure of one flight is that flight's row
        row = error_row(case, e, time.perf_counter() - t0)
    return (row, res) if keep_result else row


def succeeded(row: dict) -> bool:
    """A flight succeeds when it ran, completed its trajectory and did not diverge."""
    return row.get("status") == "ok" and bool(row.get("completed")) and not row.get("diverged")


# ---------------------------------------------------------------------------- specs
_DISTRIBUTIONS = ("uniform", "loguniform", "normal", "randint", "choice")


def _draw(rng: random.Random, key: str, dist) -> object:
    if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in _DISTRIBUTIONS:
        raise ValueError(f"random.{key}: expected {{ {'|'.join(_DISTRIBUTIONS)} = [...] }}, got {dist!r}")
    kind, a = next(iter(dist.items()))
    if kind == "choice":
        return rng.choice(list(a))
    lo, hi = a
    if kind == "uniform":
        return rng.uniform(lo, hi)
    if kind == "loguniform":
        return math.exp(rng.uniform(math.log(lo), math.log(hi)))
    if kind == "normal":
        return rng.gauss(lo, hi)
    return rng.randint(int(lo), int(hi))


def _put(case: dict, key: str, value) -> None:
    """Set a case key; ``params.NAME`` sets one firmware parameter."""
    if key.startswith("params."):
        case["params"] = {**case.get("params", {}), key.split(".", 1)[1]: value}
    else:
        case[key] = value


def load_spec(path: Path) -> dict:
    """Read a TOML spec."""
    try:
        return tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None


def expand_spec(spec: dict) -> list[dict]:
    """The deterministic list of normalised cases (each with its ``group``) of a spec.

    Each group is the cartesian product of its ``grid`` values, and for every grid point
    ``samples`` draws of its ``random`` distributions (a random generator seeded with the spec's
    ``seed`` and the group's name, so adding a group does not change the others' draws); ``base``
    (spec-wide) and ``set`` (per group) give fixed values. Duplicates (same parameters) fly once.
    """
    known = {"name", "seed", "description", "base", "group", "grid", "random", "set", "samples"}
    bad = set(spec) - known
    if bad:
        raise ValueError(f"unknown spec key(s) {sorted(bad)}")
    groups = spec.get("group") or [{"name": "main", **{k: spec[k] for k in ("grid", "random", "set",
                                                                             "samples") if k in spec}}]
    base = dict(spec.get("base", {}))
    seed = spec.get("seed", 0)
    cases, seen = [], set()
    for gi, g in enumerate(groups):
        name = str(g.get("name", f"group{gi}"))
        gbad = set(g) - {"name", "grid", "random", "set", "samples", "description", "floor_m", "floor_on"}
        if gbad:
            raise ValueError(f"group {name}: unknown key(s) {sorted(gbad)}")
        grid = dict(g.get("grid", {}))
        for k, v in grid.items():
            if not isinstance(v, list) or not v:
                raise ValueError(f"group {name}: grid.{k} must be a non-empty list of values")
        rnd = dict(g.get("random", {}))
        n = int(g.get("samples", 1))
        rng = random.Random(f"asmc-campaign/{seed}/{name}")
        keys = sorted(grid)
        for point in itertools.product(*(grid[k] for k in keys)):
            for _ in range(n):
                case = {**base, "params": dict(base.get("params", {}))}
                for k, v in dict(g.get("set", {})).items():
                    _put(case, k, v)
                for k, v in zip(keys, point):
                    _put(case, k, v)
                for k in sorted(rnd):
                    _put(case, k, _draw(rng, k, rnd[k]))
                case["group"] = name
                for k in ("floor_m", "floor_on"):
                    if g.get(k) is not None:
                        case[k] = g[k]
                try:
                    c = normalise_case(case)
                except ValueError as e:
                    raise ValueError(f"group {name}: {e}") from None
                cid = case_id(c)
                if cid not in seen:
                    seen.add(cid)
                    cases.append(c)
    return cases
