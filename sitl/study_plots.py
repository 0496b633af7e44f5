"""Figures of the thesis study (one PNG per thesis figure group). Altitude is plotted positive up
(as the thesis does); x north, y east, in metres; time from the start of the reference."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sitl.plant import Plant, VehicleParams  # noqa: E402

AXES = ("x (north) [m]", "y (east) [m]", "altitude [m]")


def _pick(results, **kw):
    out = []
    for r in results:
        c = r.config
        if all(getattr(c, k) == v for k, v in kw.items()):
            out.append(r)
    return out


def _series(r, i):
    """(t, actual, reference) of axis i in plotting convention (altitude up)."""
    t0 = r.ref_start_s
    t = [tt - t0 for tt in r.t_s]
    s = -1.0 if i == 2 else 1.0
    return t, [s * p[i] for p in r.pos_ned_m], [s * q[i] for q in r.ref_ned_m]


def open_loop(out: Path) -> Path:
    """Figs 3.5-3.12: thesis model, rotor speeds as in §3.10, from hover in the air."""
    cases = [
        ("throttle: all 203 rad/s", (203.0, 203.0, 203.0, 203.0)),
        ("roll input: w2=202.9, w4=203.1", (203.0, 202.9, 203.0, 203.1)),
        ("pitch input: w1=202.9, w3=203.1", (202.9, 203.0, 203.1, 203.0)),
        ("yaw input: w2=w4=204", (203.0, 204.0, 203.0, 204.0)),
    ]
    fig, axs = plt.subplots(3, 4, figsize=(16, 9), constrained_layout=True)
    for j, (title, w) in enumerate(cases):
        pl = Plant(VehicleParams(motor_tau_s=0.0), model="thesis", pos_ned_m=(0.0, 0.0, -100.0))
        pl.set_motor_commands(w)
        ts, z, x, y, ang = [], [], [], [], []
        for _ in range(300):
            st = pl.state()
            ts.append(st.time_s)
            z.append(-st.pos_ned_m[2] - 100.0)
            x.append(st.pos_ned_m[0])
            y.append(st.pos_ned_m[1])
            ang.append(st.euler_rad)
            pl.step(12)
        axs[0, j].plot(ts, z, "b-")
        axs[0, j].set_ylabel("altitude change [m]")
        axs[0, j].set_title(title, fontsize=10)
        for k, (lab, sty) in enumerate((("roll", "r-"), ("pitch", "g--"), ("yaw", "b:"))):
            axs[1, j].plot(ts, [a[k] for a in ang], sty, label=lab)
        axs[1, j].set_ylabel("angle [rad]")
        axs[1, j].legend(fontsize=8)
        axs[2, j].plot(ts, x, "r-", label="x")
        axs[2, j].plot(ts, y, "g--", label="y")
        axs[2, j].set_ylabel("position [m]")
        axs[2, j].set_xlabel("time [s]")
        axs[2, j].legend(fontsize=8)
    fig.suptitle("Open loop, thesis model (figs 3.5-3.12), m = 0.5 kg")
    p = out / "open_loop.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p


def tracking(r, out: Path, name: str, title: str) -> Path:
    fig = plt.figure(figsize=(15, 10), constrained_layout=True)
    gs = fig.add_gridspec(3, 3)
    for i in range(3):
        t, a, ref = _series(r, i)
        ax = fig.add_subplot(gs[i, 0])
        ax.plot(t, ref, "k--", label="reference (min-jerk)")
        ax.plot(t, a, "b-", alpha=0.8, label="actual")
        ax.set_ylabel(AXES[i])
        ax.legend(fontsize=8)
        ax2 = fig.add_subplot(gs[i, 1])
        ax2.plot(t, [(u - v) * 1000.0 for u, v in zip(a, ref)], "r-")
        ax2.set_ylabel(f"error {AXES[i].split()[0]} [mm]")
        if i == 2:
            ax.set_xlabel("time since reference start [s]")
            ax2.set_xlabel("time since reference start [s]")
    ax3 = fig.add_subplot(gs[:, 2], projection="3d")
    ax3.plot([q[0] for q in r.ref_ned_m], [q[1] for q in r.ref_ned_m], [-q[2] for q in r.ref_ned_m],
             "k--", label="reference")
    ax3.plot([p[0] for p in r.pos_ned_m], [p[1] for p in r.pos_ned_m], [-p[2] for p in r.pos_ned_m],
             "b-", alpha=0.8, label="actual")
    ax3.set_xlabel("x north [m]")
    ax3.set_ylabel("y east [m]")
    ax3.set_zlabel("altitude [m]")
    ax3.legend(fontsize=8)
    fig.suptitle(title)
    p = out / name
    fig.savefig(p, dpi=80)
    plt.close(fig)
    return p


def control_signals(asmc, smc, out: Path) -> Path:
    fig, axs = plt.subplots(4, 2, figsize=(14, 10), constrained_layout=True, sharex="col")
    labels = ("U1 thrust [N]", "U2 roll torque [N m]", "U3 pitch torque [N m]", "U4 yaw torque [N m]")
    for j, (r, name) in enumerate(((asmc, "project ASMC"), (smc, "thesis SMC"))):
        if r is None:
            continue
        t = [tt - r.ref_start_s for tt in r.t_s]
        for i in range(4):
            axs[i, j].plot(t, [u[i] for u in r.u], "b-" if j == 0 else "r-", lw=0.7)
            axs[i, j].set_ylabel(labels[i])
        axs[0, j].set_title(f"{name}, m = {r.config.mass_kg} kg (figs 5.13-5.16)")
        axs[3, j].set_xlabel("time since reference start [s]")
    p = out / "control_signals.png"
    fig.savefig(p, dpi=80)
    plt.close(fig)
    return p


def error_sweep(runs, out: Path, name: str, title: str) -> Path:
    fig, axs = plt.subplots(4, 1, figsize=(12, 12), constrained_layout=True, sharex=True)
    styles = ("-", "--", "-.", ":", (0, (5, 1)))
    for k, r in enumerate(runs):
        lab = f"m = {r.config.mass_kg} kg, wind {r.config.wind_n} N"
        for i in range(3):
            t, a, ref = _series(r, i)
            axs[i].plot(t, [(u - v) * 1000.0 for u, v in zip(a, ref)], linestyle=styles[k % 5], label=lab)
        if r.internals:
            axs[3].plot(t, [d["mass_hat_kg"] / r.config.mass_kg for d in r.internals],
                        linestyle=styles[k % 5], label=lab)
    for i in range(3):
        axs[i].set_ylabel(f"error {AXES[i].split()[0]} [mm]")
        axs[i].legend(fontsize=7, ncol=2)
    axs[3].set_ylabel("mass estimate / true mass [-]")
    axs[3].set_xlabel("time since reference start [s]")
    axs[3].legend(fontsize=7, ncol=2)
    fig.suptitle(title)
    p = out / name
    fig.savefig(p, dpi=80)
    plt.close(fig)
    return p


def tracking_sweep(runs, out: Path, name: str, title: str) -> Path:
    fig, axs = plt.subplots(3, 1, figsize=(12, 10), constrained_layout=True, sharex=True)
    for i in range(3):
        for k, r in enumerate(runs):
            t, a, ref = _series(r, i)
            if k == 0:
                axs[i].plot(t, ref, "k--", lw=2, label="reference")
            axs[i].plot(t, a, label=f"actual, m = {r.config.mass_kg} kg")
        axs[i].set_ylabel(AXES[i])
        axs[i].legend(fontsize=7, ncol=3)
    axs[2].set_xlabel("time since reference start [s]")
    fig.suptitle(title)
    p = out / name
    fig.savefig(p, dpi=80)
    plt.close(fig)
    return p


def write_all(results, out: Path) -> list[Path]:
    out = Path(out)
    paths = [open_loop(out)]
    nom = _pick(results, controller="asmc", trajectory="thesis", mass_kg=0.5, wind_n=(0.0, 0.0, 0.0),
                model="rigid")
    if nom:
        paths.append(tracking(nom[0], out, "asmc_tracking.png",
                              "Project ASMC, thesis trajectory, m = 0.5 kg (figs 5.1-5.12)"))
    smc01 = _pick(results, controller="smc", trajectory="thesis", mass_kg=0.1, wind_n=(0.0, 0.0, 0.0),
                  model="rigid")
    paths.append(control_signals(nom[0] if nom else None, smc01[0] if smc01 else None, out))
    sweep = sorted(_pick(results, controller="asmc", trajectory="thesis", wind_n=(0.0, 0.0, 0.0),
                         model="rigid"), key=lambda r: r.config.mass_kg)
    if sweep:
        paths.append(error_sweep(sweep, out, "mass_sweep.png",
                                 "Project ASMC, mass 0.1-6 kg, controller mass 0.5 kg (figs 5.17-5.22)"))
    windy = sorted([r for r in _pick(results, controller="asmc", trajectory="thesis", model="rigid")
                    if any(r.config.wind_n)], key=lambda r: (r.config.mass_kg, r.config.wind_n))
    if windy:
        paths.append(error_sweep(windy, out, "wind.png",
                                 "Project ASMC with constant wind +-0.1 N per axis (figs 5.23-5.26)"))
    smc = sorted(_pick(results, controller="smc", trajectory="thesis", wind_n=(0.0, 0.0, 0.0), model="rigid"),
                 key=lambda r: r.config.mass_kg)
    if smc:
        paths.append(tracking_sweep(smc, out, "smc_mass_mismatch.png",
                                    "Thesis SMC designed at 0.1 kg, flown at 0.1-6 kg (figs 5.27-5.32)"))
    ath = sorted(_pick(results, controller="asmc_thesis", trajectory="thesis", wind_n=(0.0, 0.0, 0.0)),
                 key=lambda r: r.config.mass_kg)
    if ath:
        paths.append(tracking_sweep(ath, out, "asmc_thesis_mass_sweep.png",
                                    "Thesis ASMC as written (appendix A), designed at 0.1 kg"))
    for traj, fname, title in (("square", "square.png", "Project ASMC, 3D square (fig 5.12), m = 6 kg"),
                               ("aggressive", "aggressive.png",
                                "Project ASMC, thesis waypoints at 5 s a segment, m = 6 kg")):
        sel = _pick(results, controller="asmc", trajectory=traj, mass_kg=6.0)
        if sel:
            paths.append(tracking(sel[0], out, fname, title))
    p = ab_figure(results, out)
    if p is not None:
        paths.append(p)
    return paths


AB_STYLE = {"smc": ("s", "--", "C0", "thesis SMC"),
            "asmc_thesis": ("^", "-.", "C1", "thesis ASMC (appendix A)"),
            "asmc": ("o", "-", "C2", "project ASMC")}
DIVERGED_M = 1.0


def ab_figure(results, out: Path) -> Path | None:
    """Thesis SMC, thesis ASMC and project ASMC on the same flights (thesis trajectory, no wind):
    peak error per axis and 3-D against mass, one row per plant; a diverged flight is drawn at the
    1 m line."""
    plants = (("rigid plant, 400/100 Hz, rotor lag 20 ms (thesis ASMC not flown: unstable here)",
               "rigid", 400),
              ("thesis plant, instant rotors, every loop 1 kHz", "thesis", 1000))
    cols = (("x", "peak error x [m]"), ("y", "peak error y [m]"), ("z", "peak error altitude [m]"),
            ("3d", "3-D peak error [m]"))
    fig, axs = plt.subplots(2, 4, figsize=(16, 8), constrained_layout=True, sharex=True)
    drawn = False
    for row, (label, model, inner) in enumerate(plants):
        for c, (marker, ls, color, name) in AB_STYLE.items():
            sel = sorted((r for r in _pick(results, controller=c, trajectory="thesis", model=model,
                                           wind_n=(0.0, 0.0, 0.0)) if r.config.inner_hz == inner),
                         key=lambda r: r.config.mass_kg)
            if not sel:
                continue
            drawn = True
            ms = [r.config.mass_kg for r in sel]
            for j, (key, _) in enumerate(cols):
                vals = [r.metrics["peak_error_3d_m"] if key == "3d" else r.metrics["peak_error_m"][key]
                        for r in sel]
                vals = [min(max(v, 1e-7), DIVERGED_M) for v in vals]
                axs[row][j].plot(ms, vals, marker=marker, linestyle=ls, color=color, label=name)
        for j, (_, ylab) in enumerate(cols):
            ax = axs[row][j]
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.axhline(DIVERGED_M, color="r", ls=":", lw=0.8)
            ax.axhline(0.02, color="g", ls=":", lw=0.8)
            ax.set_ylabel(ylab)
            if j == 0:
                ax.set_title(label, fontsize=9, loc="left")
            ax.grid(True, which="both", alpha=0.3)
            if row == 1:
                ax.set_xlabel("vehicle mass [kg]")
        axs[row][0].legend(fontsize=8, loc="best")
    if not drawn:
        plt.close(fig)
        return None
    fig.suptitle("A/B on the same flights: thesis trajectory, no wind (red dotted: diverged, drawn at "
                 "1 m; green dotted: the 0.02 m floor)")
    p = out / "ab.png"
    fig.savefig(p, dpi=80)
    plt.close(fig)
    return p
