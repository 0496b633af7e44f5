"""The report's figures (matplotlib Agg, constrained layout, labelled axes with units)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from ground_station.analysis import Analysis, analyse, estimate_vs_truth, truth_pairing, vehicle_reference_at
from ground_station.record import FlightRecord
from ground_station.report_estimator import estimator_summary, innovations_figure
from ground_station.summary import clean_json, summary_markdown


def _fig(plt: Any, nrows: int, title: str, height: float = 2.6):
    fig, axes = plt.subplots(
        nrows, 1, figsize=(10, max(3.5, height * nrows)), sharex=True, layout="constrained", squeeze=False
    )
    fig.suptitle(title)
    return fig, [a[0] for a in axes]


def _mark_events(ax: Any, rec: FlightRecord, t0: float) -> None:
    for t, _s in rec.reached:
        ax.axvline(t - t0, color="tab:green", lw=0.6, alpha=0.5)


def _mark_window(ax: Any, window: tuple[float, float] | None, t0: float) -> None:
    if window is not None:
        for t in window:
            ax.axvline(t - t0, color="0.4", ls="--", lw=0.8)


def _finish_axes(axes: list, rec: FlightRecord, t0: float, xlabel: str) -> None:
    """MISSION_ITEM_REACHED lines, grid and legend on every axis; the time label under the last."""
    for a in axes:
        _mark_events(a, rec, t0)
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel(xlabel)


def _cross_track_figure(plt: Any, an: Analysis, rec: FlightRecord, t0: float) -> Any:
    fig, axes = _fig(plt, 2, f"{an.autopilot}: distance from the straight leg being flown")
    tx = [t - t0 for t, _e, _h in an.cross_track]
    axes[0].plot(tx, [e for _t, e, _h in an.cross_track], color="tab:red", lw=1.2, label="3-D")
    axes[0].set_ylabel("cross-track 3-D [m]")
    axes[1].plot(tx, [h for _t, _e, h in an.cross_track], color="tab:blue", lw=1.2, label="horizontal")
    axes[1].set_ylabel("cross-track horizontal [m]")
    _finish_axes(axes, rec, t0,
                 "time since mission start [s] (green lines: MISSION_ITEM_REACHED; RTL legs left out)")
    return fig



def write_report(
    rec: FlightRecord, out_dir: str | os.PathLike[str], *, source: str = "log"
) -> dict[str, Any]:
    """Analyse `rec`, write PNGs + summary.json + summary.md into out_dir; returns the summary."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    an = analyse(rec, source=source)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures: list[str] = []
    skipped: list[str] = []
    t0 = an.window[0] if an.window else (an.t_s[0] if an.t_s else 0.0)

    def save(fig: Any, name: str) -> None:
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        figures.append(name)

    if an.pos:
        ref_ok = [(t - t0, r) for t, r in zip(an.t_s, an.ref) if r is not None]
        save(_path_3d_figure(plt, an, ref_ok, t0), "path_3d.png")
        save(_position_figure(plt, an, rec, ref_ok, t0), "position.png")
        fig = _tracking_error_figure(plt, an, rec, t0)
        if fig is not None:
            save(fig, "tracking_error.png")
        else:
            skipped.append(
                "tracking_error.png (no minimum-jerk reference: another autopilot, or the mission "
                "did not start in the log)"
            )
    else:
        skipped.append("path_3d.png, position.png, tracking_error.png (no position messages)")

    if an.cross_track:
        save(_cross_track_figure(plt, an, rec, t0), "cross_track.png")
    for name, data, make, missing in (
        ("attitude.png", rec.att, _attitude_figure, "no ATTITUDE"),
        ("rotors.png", rec.rotor, _rotors_figure, "no ROTOR_STATUS"),
        ("controller.png", rec.asmc, _controller_figure, "no ASMC_STATUS"),
    ):
        if data:
            save(make(plt, rec, t0), name)
        else:
            skipped.append(f"{name} ({missing})")
    home = an.summary.get("home_lat_lon_alt")
    evt = estimate_vs_truth(rec, tuple(home) if home else None)
    if evt is not None:  # a simulator's truth (SIM_STATE) is in the log
        save(_estimate_vs_truth_figure(plt, evt, rec, t0), "estimate_vs_truth.png")
        an.summary["estimate_vs_truth_rms"] = _rms_entry(evt)
        an.summary["truth_source"] = rec.truth_source
        pairing = truth_pairing(rec)
        old = estimate_vs_truth(rec, tuple(home), old_pairing=True)
        pairing["rms_with_the_old_pairing"] = None if old is None else _rms_entry(old)
        an.summary["estimate_vs_truth_pairing"] = pairing
    est = estimator_summary(rec)
    if est is not None:
        an.summary["estimator"] = est
        save(innovations_figure(plt, rec, t0), "innovations.png")
    if rec.vibration:
        an.summary["vibration"] = vibration_summary(rec)
        save(_vibration_figure(plt, rec, t0), "vibration.png")
    return _write_summary(an, out, figures, skipped)


#: ArduPilot's guidance on its VIBRATION levels [m/s^2]: below 30 fine, above 60 a problem
VIBE_GOOD_M_S2, VIBE_BAD_M_S2 = 30.0, 60.0


def vibration_summary(rec: FlightRecord) -> dict[str, Any]:
    """Largest and median VIBRATION level per axis and the last clipping counts."""
    import statistics

    v = rec.vibration
    axes = {a: [row[k + 1] for row in v] for k, a in enumerate("xyz")}
    return {"samples": len(v), "max_m_s2": {a: max(xs) for a, xs in axes.items()},
            "median_m_s2": {a: statistics.median(xs) for a, xs in axes.items()},
            "clipping": list(v[-1][4:7])}


def _vibration_figure(plt: Any, rec: FlightRecord, t0: float) -> Any:
    """VIBRATION levels per axis with ArduPilot's guide lines, and the clipping counts."""
    fig, axes = _fig(plt, 2, "Vibration (VIBRATION)")
    tv = [row[0] - t0 for row in rec.vibration]
    for k, a in enumerate("xyz"):
        axes[0].plot(tv, [row[k + 1] for row in rec.vibration], lw=1.1, label=f"vibration {a}")
    top = max(max(row[1:4]) for row in rec.vibration)
    for level, name in ((VIBE_GOOD_M_S2, "30 m/s² (ArduPilot: fine below)"),
                        (VIBE_BAD_M_S2, "60 m/s² (ArduPilot: a problem above)")):
        if level <= 1.5 * top:
            axes[0].axhline(level, color="0.5", ls="--", lw=0.9, label=name)
    axes[0].set_ylabel("vibration level [m/s²]")
    for k in range(3):
        axes[1].plot(tv, [row[4 + k] for row in rec.vibration], lw=1.1, label=f"IMU {k + 1} clipping")
    axes[1].set_ylabel("clipped samples [count]")
    top_clip = max(1.0, max(max(row[4:7]) for row in rec.vibration))
    axes[1].set_ylim(-0.05 * top_clip, 1.1 * top_clip)  # a zero count stays visible above the axis
    axes[1].yaxis.get_major_locator().set_params(integer=True)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time since mission start [s]")
    return fig


def _rms_entry(evt: dict[str, Any]) -> dict[str, Any]:
    """RMS per component; None where the truth has no such component (SIMSTATE)."""

    def fin(xs: Any) -> list[float | None]:
        return [x if math.isfinite(x) else None for x in xs]

    return {
        "position_m": dict(zip(("n", "e", "up"), fin(evt["rms"]["pos"]))),
        "velocity_m_s": dict(zip(("n", "e", "d"), fin(evt["rms"]["vel"]))),
        "attitude_deg": dict(zip(("roll", "pitch", "yaw"), fin(math.degrees(x) for x in evt["rms"]["att"]))),
    }


def _estimate_vs_truth_figure(plt: Any, evt: dict[str, Any], rec: FlightRecord, t0: float) -> Any:
    """The vehicle's estimate minus the simulator's truth (SIM_STATE): position, velocity, attitude."""
    fig, axes = _fig(plt, 3, f"Estimate minus truth ({rec.truth_source})")
    rows = (
        ("t_pos", "pos", ("north", "east", "up"), 1.0, "position error [m]", "rms {:.3f} m"),
        ("t_vel", "vel", ("north", "east", "down"), 1.0, "velocity error [m/s]", "rms {:.3f} m/s"),
        ("t_att", "att", ("roll", "pitch", "yaw"), 180.0 / math.pi, "attitude error [deg]", "rms {:.2f} deg"),
    )
    for ax, (tk, key, names, scale, ylabel, fmt) in zip(axes, rows):
        tx = [t - t0 for t in evt[tk]]
        for k, name in enumerate(names):
            if not math.isfinite(evt["rms"][key][k]):  # not in the truth (SIMSTATE: no altitude, velocity)
                continue
            ax.plot(tx, [r[k] * scale for r in evt[key]], lw=1.0,
                    label=f"{name} ({fmt.format(evt['rms'][key][k] * scale)})")
        if not evt[key]:
            ax.text(0.5, 0.5, f"not in {rec.truth_source}", transform=ax.transAxes, ha="center", va="center")
        ax.axhline(0.0, color="0.3", lw=0.6)
        ax.set_ylabel(ylabel)
    _finish_axes(axes, rec, t0, "time since mission start [s] (green lines: MISSION_ITEM_REACHED)")
    return fig


def _path_3d_figure(plt: Any, an: Analysis, ref_ok: list, t0: float) -> Any:
    """3D path: actual, the planned reference from lift-off to touchdown (or the straight legs),
    the mission targets. `ref_ok`: (time since t0 [s], reference) where there is one."""
    tw = an.track_window
    fig = plt.figure(figsize=(9, 7.5), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ax.plot(
        [p[1] for p in an.pos],
        [p[0] for p in an.pos],
        [p[2] for p in an.pos],
        color="tab:cyan",
        lw=3.5,
        alpha=0.7,
        label="actual path",
    )
    ref_air = [r for t, r in ref_ok if tw is None or tw[0] - t0 <= t <= tw[1] - t0]
    if ref_air:
        ax.plot(
            [r[1] for r in ref_air],
            [r[0] for r in ref_air],
            [r[2] for r in ref_air],
            color="k",
            ls=(0, (4, 3)),
            lw=1.2,
            label="planned min-jerk reference (lift-off to touchdown)",
        )
    for k, (a, b, _seq) in enumerate(an.legs):
        ax.plot(
            [a[1], b[1]],
            [a[0], b[0]],
            [a[2], b[2]],
            color="k",
            ls=(0, (4, 3)),
            lw=1.2,
            label="planned path: straight legs" if k == 0 else None,
        )
    if an.targets:
        ax.scatter(
            [tg.ne_up_m[1] for tg in an.targets],
            [tg.ne_up_m[0] for tg in an.targets],
            [tg.ne_up_m[2] for tg in an.targets],
            color="tab:red",
            marker="o",
            s=30,
            label="mission targets",
        )
        for tg in an.targets:
            ax.text(tg.ne_up_m[1], tg.ne_up_m[0], tg.ne_up_m[2], f" {tg.seq}", fontsize=8)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_zlabel("up [m]")
    ax.set_title("3D path: actual vs planned reference (from home)")
    spans = [max(p[k] for p in an.pos) - min(p[k] for p in an.pos) for k in (1, 0, 2)]
    ax.set_box_aspect([max(v, 0.2 * max(spans), 0.5) for v in spans])  # metres look like metres
    ax.legend(loc="upper left")
    return fig


def _position_figure(plt: Any, an: Analysis, rec: FlightRecord, ref_ok: list, t0: float) -> Any:
    """Position per axis: actual, planned reference, the vehicle's own reference."""
    tx = [t - t0 for t in an.t_s]
    tw = an.track_window
    fig, axes = _fig(plt, 3, "Position per axis (from home)")
    for k, (name, col) in enumerate((("north", "tab:blue"), ("east", "tab:orange"), ("up", "tab:green"))):
        axes[k].plot(tx, [p[k] for p in an.pos], color=col, lw=3.0, alpha=0.6, label=f"actual {name}")
        if ref_ok:
            axes[k].plot(
                [t for t, _r in ref_ok],
                [r[k] for _t, r in ref_ok],
                "k--",
                lw=1.1,
                label="planned reference",
            )
        if rec.asmc:
            sign = -1.0 if k == 2 else 1.0
            axes[k].plot(
                [row["t"] - t0 for row in rec.asmc],
                [sign * row["pos_ref_ned"][k] for row in rec.asmc],
                color="0.55",
                ls=":",
                lw=1.1,
                label="vehicle reference (ASMC_STATUS)",
            )
        _mark_events(axes[k], rec, t0)
        _mark_window(axes[k], tw, t0)
        axes[k].set_ylabel(f"{name} [m]")
        axes[k].grid(alpha=0.3)
        axes[k].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel(
        "time since mission start [s] (green: MISSION_ITEM_REACHED; grey dashed: lift-off, touchdown)"
    )
    return fig


def _tracking_error_figure(plt: Any, an: Analysis, rec: FlightRecord, t0: float) -> Any | None:
    """Tracking error where it is measured (lift-off to touchdown), in millimetres; None without
    a reference there."""
    tw = an.track_window
    er = [
        (t, p, r)
        for t, p, r in zip(an.t_s, an.pos, an.ref)
        if r is not None and tw is not None and tw[0] <= t <= tw[1]
    ]
    if not er:
        return None
    fig, axes = _fig(plt, 4, "Tracking error, lift-off to touchdown: actual - reference")
    te_t = [t - t0 for t, _p, _r in er]
    ev = _error_vs_vehicle_reference(er, an.vehicle_ref, t0)
    for k, name in enumerate(("north", "east", "up")):
        axes[k].plot(
            te_t,
            [1e3 * (p[k] - r[k]) for _t, p, r in er],
            lw=1.3,
            color="tab:blue",
            label="vs planned reference (rebuilt from the mission)",
        )
        if ev:
            axes[k].plot(
                [t for t, _e in ev],
                [1e3 * e[k] for _t, e in ev],
                color="tab:orange",
                ls=(0, (2, 2)),
                lw=1.1,
                label="vs vehicle reference (ASMC_STATUS)",
            )
        axes[k].axhline(0.0, color="k", lw=0.6)
        axes[k].set_ylabel(f"{name} error [mm]")
    axes[3].plot(
        te_t,
        [1e3 * math.dist(p, r) for _t, p, r in er],
        color="tab:red",
        lw=1.3,
        label="|actual - planned reference|",
    )
    axes[3].set_ylabel("|error| [mm]")
    _finish_axes(axes, rec, t0, "time since mission start [s] (green lines: MISSION_ITEM_REACHED)")
    return fig


def _error_vs_vehicle_reference(er: list, vehicle_ref: list, t0: float) -> list:
    """(time since t0 [s], actual - the vehicle's own reference, linearly interpolated) per sample."""
    vt = [t for t, _p in vehicle_ref]
    ev = []
    for t, p, _r in er:
        v = vehicle_reference_at(vehicle_ref, vt, t, max_gap_s=math.inf)
        if v is not None:
            ev.append((t - t0, tuple(p[j] - v[j] for j in range(3))))
    return ev


def _attitude_figure(plt: Any, rec: FlightRecord, t0: float) -> Any:
    """Attitude: actual and the controller's reference (ASMC_STATUS)."""
    fig, axes = _fig(plt, 3, "Attitude")
    ta = [a[0] - t0 for a in rec.att]
    for k, name in enumerate(("roll", "pitch", "yaw")):
        axes[k].plot(ta, [math.degrees(a[k + 1]) for a in rec.att], lw=1.2, label=f"actual {name}")
        if rec.asmc:
            axes[k].plot(
                [row["t"] - t0 for row in rec.asmc],
                [math.degrees(row["att_ref"][k]) for row in rec.asmc],
                "k--",
                lw=1.0,
                label="reference (ASMC_STATUS)",
            )
        axes[k].set_ylabel(f"{name} [deg]")
        axes[k].grid(alpha=0.3)
        axes[k].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time since mission start [s]")
    return fig


def _rotors_figure(plt: Any, rec: FlightRecord, t0: float) -> Any:
    """Rotor speeds (commanded, measured) and the control signals U1..U4 (ROTOR_STATUS)."""
    fig, axes = _fig(plt, 3, "Rotor speeds and control signals (ROTOR_STATUS)")
    tr = [r["t"] - t0 for r in rec.rotor]
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    for i in range(4):
        axes[0].plot(
            tr,
            [r["omega_cmd"][i] for r in rec.rotor],
            color=colors[i],
            lw=1.1,
            label=f"rotor {i + 1} cmd",
        )
        meas = [r["omega_meas"][i] for r in rec.rotor]
        if any(math.isfinite(v) for v in meas):
            axes[0].plot(tr, meas, color=colors[i], ls=":", lw=1.0, label=f"rotor {i + 1} measured")
    axes[0].set_ylabel("rotor speed [rad/s]")
    axes[0].legend(loc="best", fontsize=7, ncol=4)
    axes[1].plot(tr, [r["thrust_n"] for r in rec.rotor], color="k", lw=1.2, label="U1 thrust")
    axes[1].set_ylabel("U1 thrust [N]")
    for i, name in enumerate(("U2 roll", "U3 pitch", "U4 yaw")):
        axes[2].plot(tr, [r["torque_nm"][i] for r in rec.rotor], lw=1.1, label=f"{name} torque")
    axes[2].set_ylabel("torque [N m]")
    axes[2].legend(loc="best", fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)
    axes[-1].set_xlabel("time since mission start [s]")
    return fig


def _controller_figure(plt: Any, rec: FlightRecord, t0: float) -> Any:
    """Controller internals (ASMC_STATUS): sliding surfaces, disturbance and mass estimates."""
    fig, axes = _fig(plt, 5, "Controller internals (ASMC_STATUS)", height=2.3)
    tc = [r["t"] - t0 for r in rec.asmc]
    for name in ("sigma_x", "sigma_y", "sigma_z"):
        axes[0].plot(tc, [r[name] for r in rec.asmc], lw=1.1, label=name)
    axes[0].set_ylabel("sliding surface\nposition [m/s]")
    for name in ("sigma_roll", "sigma_pitch", "sigma_yaw"):
        axes[1].plot(tc, [r[name] for r in rec.asmc], lw=1.1, label=name)
    axes[1].set_ylabel("sliding surface\nattitude [rad/s]")
    for i, ax_name in enumerate("xyz"):
        axes[2].plot(tc, [r["dist_hat_lin"][i] for r in rec.asmc], lw=1.1, label=f"beta_hat {ax_name}")
    axes[2].set_ylabel("disturbance est.\nlinear [m/s²]")
    for i, ax_name in enumerate(("roll", "pitch", "yaw")):
        axes[3].plot(tc, [r["dist_hat_ang"][i] for r in rec.asmc], lw=1.1, label=f"beta_hat {ax_name}")
    axes[3].set_ylabel("disturbance est.\nangular [rad/s²]")
    axes[4].plot(
        tc, [r["mass_hat_kg"] for r in rec.asmc], color="tab:purple", lw=1.2, label="mass estimate"
    )
    axes[4].set_ylabel("mass estimate [kg]")
    ax2 = axes[4].twinx()
    ax2.plot(
        tc,
        [r["hover_thrust_n"] for r in rec.asmc],
        color="tab:brown",
        ls="--",
        lw=1.1,
        label="hover thrust estimate",
    )
    ax2.set_ylabel("hover thrust [N]")
    h1, l1 = axes[4].get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    axes[4].legend(h1 + h2, l1 + l2, loc="best", fontsize=8)
    for a in axes[:4]:
        a.legend(loc="best", fontsize=8, ncol=3)
    for a in axes:
        a.grid(alpha=0.3)
    axes[-1].set_xlabel("time since mission start [s]")
    return fig


def _write_summary(an: Analysis, out: Path, figures: list[str], skipped: list[str]) -> dict[str, Any]:
    """summary.json and summary.md with the figures written and skipped; returns the summary."""
    summary = dict(an.summary)
    summary["figures"] = figures
    summary["figures_skipped"] = skipped
    (out / "summary.json").write_text(
        json.dumps(clean_json(summary), indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    (out / "summary.md").write_text(summary_markdown(summary), encoding="utf-8")
    return summary
