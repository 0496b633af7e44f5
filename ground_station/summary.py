"""The report's summary: plain-text lines (what `fly` prints), summary.md and JSON cleaning."""

from __future__ import annotations

import math
from typing import Any

from ground_station.report_estimator import estimator_lines


def clean_json(v: Any) -> Any:
    """Recursively replace non-finite floats by None (JSON has no NaN) and tuples by lists."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): clean_json(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [clean_json(x) for x in v]
    return v


def _f(v: Any, unit: str = "", nd: int = 3) -> str:
    return "–" if v is None else f"{v:.{nd}f}{(' ' + unit) if unit else ''}"


AXES = ("north", "east", "up")


def _mm(v_m: Any, nd: int = 1) -> str:
    """A length given in metres, printed in millimetres ("–" when unknown)."""
    return "–" if v_m is None else f"{v_m * 1e3:.{nd}f} mm"


def _m(v_m: Any) -> str:
    return "–" if v_m is None else f"{v_m:.2f} m"


def summary_lines(s: dict[str, Any]) -> list[str]:
    """Short plain-text summary (what `fly` prints). Lengths in mm against the project's planner
    (mm to cm errors), in m against straight legs (another autopilot: metres)."""
    result = "COMPLETED" if s["completed"] else "NOT completed"
    who = s.get("autopilot", "vehicle")
    if "cross_track_error" in s:
        xt = s["cross_track_error"]
        head = (
            f"{who}: mission {result}: duration {_f(s['duration_s'], 's', 1)} (vehicle time), "
            f"max cross-track error from the straight legs {_m(xt.get('max_m'))} "
            f"(horizontal {_m(xt.get('max_horizontal_m'))})"
        )
        dist = _m
    else:
        te = s.get("tracking_error", {})
        head = (
            f"{who}: mission {result}: duration {_f(s['duration_s'], 's', 1)} (vehicle time), "
            f"max tracking error {_mm(te.get('max_m'))}, rms {_mm(te.get('rms_m'))}"
        )
        dist = _mm
    lines = [head, *estimator_lines(s), *vibration_lines(s)]
    for w in s["waypoints"]:
        radius = w.get("acceptance_radius_m")
        within = w.get("within_acceptance_radius")
        lines.append(
            f"  item {w['seq']:>3} {w['command']:<14} miss {dist(w['miss_distance_m']):>9}"
            + (
                f" (radius {radius:g} m{', within' if within else ', outside' if within is False else ''})"
                if radius is not None
                else ""
            )
            + f"  {'reached' if w['reached'] else 'not reached'}"
        )
    return lines


def _legs_markdown(s: dict[str, Any]) -> list[str]:
    xt = s["cross_track_error"]
    ref = s["reference"]
    radius = ref.get("acceptance_radius_m")
    md = [
        f"- Reference: {ref['kind']}; acceptance radius "
        + (f"{radius:g} m (from {ref['acceptance_radius_param']})" if radius is not None
           else "unknown"),
        f"- Cross-track error from the leg being flown, {xt.get('samples', 0)} samples: "
        f"max {_m(xt.get('max_m'))}, "
        f"RMS {_m(xt.get('rms_m'))}; horizontal max {_m(xt.get('max_horizontal_m'))}, "
        f"RMS {_m(xt.get('rms_horizontal_m'))}",
        "",
        "## Waypoints",
        "",
        "| item | command | target N, E, up [m] | acceptance radius [m] | miss distance [m] | within radius "
        "| reached |",
        "|---:|---|---|---:|---:|---|---|",
    ]
    for w in s["waypoints"]:
        tgt = ", ".join(f"{v:.2f}" for v in w["target_north_east_up_m"])
        r = w.get("acceptance_radius_m")
        within = w.get("within_acceptance_radius")
        md.append(
            f"| {w['seq']} | {w['command']} | {tgt} | {'–' if r is None else f'{r:g}'} | "
            f"{_m(w['miss_distance_m']).removesuffix(' m')} | "
            f"{'–' if within is None else 'yes' if within else 'no'} "
            f"| {'yes' if w['reached'] else 'no'} |"
        )
    return md


def vibration_lines(s: dict[str, Any]) -> list[str]:
    """The VIBRATION summary (largest and median level per axis, clipping), if the log had it."""
    vib = s.get("vibration")
    if not vib:
        return []
    mx, md, clip = vib["max_m_s2"], vib["median_m_s2"], vib["clipping"]
    return [f"  vibration max x/y/z {mx['x']:.2f}/{mx['y']:.2f}/{mx['z']:.2f} m/s^2 (median "
            f"{md['x']:.2f}/{md['y']:.2f}/{md['z']:.2f}), clipping {'/'.join(str(c) for c in clip)} "
            "(IMU 1/2/3)"]


def _tail_markdown(s: dict[str, Any]) -> list[str]:
    md = [""] + [f"- {ln}" for ln in estimator_lines(s)] + [f"- {ln.strip()}" for ln in vibration_lines(s)]
    md += ["", "## Figures", ""]
    md += [f"![{name}]({name})" for name in s.get("figures", [])]
    if s.get("figures_skipped"):
        md += ["", "Skipped: " + "; ".join(s["figures_skipped"])]
    if s.get("notes"):
        md += ["", "## Notes", ""] + [f"- {n}" for n in s["notes"]]
    return md


def _head_markdown(s: dict[str, Any]) -> list[str]:
    lat, lon, alt = s["home_lat_lon_alt"]
    result = "completed" if s["completed"] else "not completed"
    wall = s.get("log_wall_span_s")
    return [
        "# Flight report",
        "",
        f"- Autopilot: **{s.get('autopilot', 'unknown')}**",
        f"- Source: `{s['source']}`, {s['messages']} messages, vehicle system id {s['vehicle_sysid']}",
        f"- Mission: {s['mission_items']} items ({s['mission_from']}), home "
        f"{lat:.7f}, {lon:.7f}, {alt:.1f} m AMSL (from {s.get('home_from', 'mission item 0')})",
        f"- Result: **{result}**, duration {_f(s['duration_s'], 's', 1)} of vehicle time, AUTO to disarm"
        + (f" (the log spans {wall:.1f} s of wall time)" if wall is not None else ""),
    ]


def summary_markdown(s: dict[str, Any]) -> str:
    if "cross_track_error" in s:
        return "\n".join(_head_markdown(s) + _legs_markdown(s) + _tail_markdown(s)) + "\n"
    te = s.get("tracking_error", {})
    gap = s.get("reference_vs_vehicle_reference", {})
    vs = s.get("tracking_error_vs_vehicle_reference", {})
    ref = s["reference"]
    lat, lon, alt = s["home_lat_lon_alt"]
    result = "completed" if s["completed"] else "not completed"
    if s["completed"] is None:  # no mission (analysis._analyse_vehicle_reference)
        result = "a trajectory flight, no mission"
    wall = s.get("log_wall_span_s")
    win = te.get("window_t_s")
    md = [
        "# Flight report",
        "",
        f"- Source: `{s['source']}`, {s['messages']} messages, vehicle system id {s['vehicle_sysid']}",
        f"- Mission: {s['mission_items']} items ({s['mission_from']}), home "
        f"{lat:.7f}, {lon:.7f}, {alt:.1f} m AMSL (from {s.get('home_from', 'mission item 0')})",
        f"- Result: **{result}**, duration {_f(s['duration_s'], 's', 1)} of vehicle time, AUTO to disarm"
        + (f" (the log spans {wall:.1f} s of wall time)" if wall is not None else ""),
        (f"- Reference: {ref['kind']}" if "kind" in ref else f"- Reference: minimum-jerk segments, speed "
         f"{ref['speed_m_s']} m/s, acceleration {ref['acc_m_s2']} m/s² ({ref['params_from']})")
        + f"; position from {s['position_source']}",
        ("- Tracking error, actual - the vehicle's own reference, armed " if "kind" in ref
         else "- Tracking error, actual - planned reference, lift-off to touchdown ")
        + (f"(t = {win[0]:.2f} .. {win[1]:.2f} s)" if win else "no window")
        + f", {te.get('samples', 0)} samples:",
        "",
        "| | 3-D | north | east | up |",
        "|---|---:|---:|---:|---:|",
        "| max | " + " | ".join(_mm(te.get(k)) for k in ("max_m", *(f"max_abs_{a}_m" for a in AXES))) + " |",
        "| RMS | " + " | ".join(_mm(te.get(k)) for k in ("rms_m", *(f"rms_{a}_m" for a in AXES))) + " |",
        "",
        f"- Check of the rebuild: planned reference vs the vehicle's own (ASMC_STATUS.pos_ref_ned) max "
        f"{_mm(gap.get('max_m'), 2)}, RMS {_mm(gap.get('rms_m'), 2)}; actual vs the vehicle's own reference "
        f"max {_mm(vs.get('max_m'))}",
        "",
        "## Waypoints",
        "",
        "| item | command | target N, E, up [m] | acceptance radius [m] | miss distance [mm] | reached "
        "| distance at reached [mm] |",
        "|---:|---|---|---:|---:|---|---:|",
    ]
    for w in s["waypoints"]:
        tgt = ", ".join(f"{v:.2f}" for v in w["target_north_east_up_m"])
        radius = w.get("acceptance_radius_m")
        md.append(
            f"| {w['seq']} | {w['command']} | {tgt} | {'–' if radius is None else f'{radius:g}'} | "
            f"{_mm(w['miss_distance_m']).removesuffix(' mm')} | {'yes' if w['reached'] else 'no'} | "
            f"{_mm(w['distance_at_reached_m']).removesuffix(' mm')} |"
        )
    return "\n".join(md + _tail_markdown(s)) + "\n"
