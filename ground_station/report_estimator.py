"""The report's estimator part: innovations and test ratios (``innovations.png``, summary.json's
``estimator``, a summary line).

Sources: ESTIMATOR_INNOVATIONS (the project's dialect, 10 Hz: the last innovation ``nu`` --
measurement minus the prediction at the measurement's time -- and its variance ``S`` per source
and NED axis, the gate in sigmas, the measurements processed per source) and ESTIMATOR_STATUS
(common; PX4 and the project's firmware, 5 Hz: the test ratios ``nu^2 / (S gate^2)`` of the last
fusion, > 1 = rejected). A row of ESTIMATOR_INNOVATIONS whose count of a source has not changed
since the row before repeats that source's last sample and is left out, so every sample drawn or
counted is a measurement of its own (GPS: every fix at 10 Hz; baro and vision, faster than the
stream, are sampled). Statistics per source and axis: the innovation's RMS and mean, the mean
normalised innovation squared ``nu^2 / S`` (NIS; about 1 for a consistent filter) and the share
of samples outside the gate; per test ratio of ESTIMATOR_STATUS its maximum, median and the
share over 1.
"""

from __future__ import annotations

import math
from typing import Any

from ground_station.record import FlightRecord

#: (key, label, unit, count field, axis names)
SOURCES = (
    ("gps_pos", "GPS position", "m", "gps_count", ("north", "east", "down")),
    ("gps_vel", "GPS velocity", "m/s", "gps_count", ("north", "east", "down")),
    ("ev_pos", "vision position", "m", "ev_count", ("north", "east", "down")),
    ("baro", "baro height", "m", "baro_count", ("down",)),
)
#: ESTIMATOR_STATUS test ratios and what each covers
RATIOS = (("pos_horiz_ratio", "horizontal position"), ("vel_ratio", "velocity"),
          ("pos_vert_ratio", "vertical position (baro)"))


def innovation_series(rec: FlightRecord) -> dict[str, list[tuple[float, tuple, tuple]]]:
    """Per source with data: (t [s], innovation per axis, variance per axis) of the rows that carry
    a new measurement of it (its count changed) with a finite value on some axis (an axis never
    fused -- GPS height with the baro as height reference -- stays NaN)."""
    out: dict[str, list[tuple[float, tuple, tuple]]] = {}
    for key, _label, _unit, count, _axes in SOURCES:
        last, rows = None, []
        for r in rec.innovations:
            c = r[count]
            if c == last:
                continue
            last = c
            if key == "baro":
                nu, var = (r["baro_innov"],), (r["baro_innov_var"],)
            else:
                nu, var = tuple(r[f"{key}_innov"]), tuple(r[f"{key}_innov_var"])
            if c and any(_ok(n, v) for n, v in zip(nu, var)):
                rows.append((r["t"], nu, var))
        if rows:
            out[key] = rows
    return out


def _ok(nu: float, var: float) -> bool:
    return math.isfinite(nu) and math.isfinite(var) and var > 0.0


def _axis(rows: list, k: int) -> list[tuple[float, float, float]]:
    """(t, innovation, variance) of axis ``k`` where it is finite."""
    return [(r[0], r[1][k], r[2][k]) for r in rows if _ok(r[1][k], r[2][k])]


def _gate(rec: FlightRecord) -> float:
    g = [r["gate_sigma"] for r in rec.innovations if math.isfinite(r["gate_sigma"]) and r["gate_sigma"] > 0]
    return g[-1] if g else 5.0


def estimator_summary(rec: FlightRecord) -> dict[str, Any] | None:
    """summary.json's ``estimator`` entry; None without ESTIMATOR_INNOVATIONS and ESTIMATOR_STATUS."""
    if not rec.innovations and not rec.est_status:
        return None
    gate = _gate(rec)
    inn: dict[str, Any] = {}
    for key, rows in innovation_series(rec).items():
        src = next(s for s in SOURCES if s[0] == key)
        per_axis = {}
        for k, name in enumerate(src[4]):
            ax = _axis(rows, k)
            if not ax:
                continue  # never fused
            nu = [a[1] for a in ax]
            nis = [a[1] ** 2 / a[2] for a in ax]
            per_axis[name] = {
                "samples": len(nu),
                f"rms_{src[2].replace('/', '_')}": math.sqrt(sum(x * x for x in nu) / len(nu)),
                f"mean_{src[2].replace('/', '_')}": sum(nu) / len(nu),
                "nis_mean": sum(nis) / len(nis),
                "outside_gate_fraction": sum(x > gate * gate for x in nis) / len(nis),
            }
        inn[key] = per_axis
    ratios: dict[str, Any] = {}
    for name, _what in RATIOS:
        vals = sorted(r[name] for r in rec.est_status if math.isfinite(r[name]))
        if any(vals):  # all 0: the source is not used (vel_ratio without GPS)
            ratios[name] = {"samples": len(vals), "max": vals[-1], "median": vals[len(vals) // 2],
                            "over_1_fraction": sum(v > 1.0 for v in vals) / len(vals)}
    return {
        "from": "ESTIMATOR_INNOVATIONS (project dialect) and ESTIMATOR_STATUS (common)",
        "gate_sigma": gate if rec.innovations else None,
        "innovation_samples": "one per new measurement; baro and vision sampled at the stream rate",
        "innovations": inn,
        "test_ratios": ratios,
    }


def estimator_lines(s: dict[str, Any]) -> list[str]:
    """The summary text's estimator line (none without the ``estimator`` entry)."""
    out = _truth_lines(s)
    est = s.get("estimator")
    if not est:
        return out
    parts = []
    for key, label, unit, _c, axes in SOURCES:
        per = est["innovations"].get(key)
        if per:
            u = unit.replace("/", "_")
            rms = "/".join(f"{per[a][f'rms_{u}']:.3g}" if a in per else "–" for a in axes)
            parts.append(f"{label} {rms} {unit}")
    line = "Estimator: innovation RMS " + ("; ".join(parts) if parts else "not in the log")
    tr = est["test_ratios"]
    if tr:
        worst = max(tr.values(), key=lambda r: r["over_1_fraction"])
        line += (f"; test ratios > 1 in {100.0 * worst['over_1_fraction']:.1f} % of ESTIMATOR_STATUS samples "
                 f"at most (max {max(r['max'] for r in tr.values()):.2f})")
    return [*out, line]


def _truth_lines(s: dict[str, Any]) -> list[str]:
    ev = s.get("estimate_vs_truth_rms")
    if not ev:
        return []
    pos, att = ev["position_m"], ev["attitude_deg"]

    def f(x: float | None, spec: str) -> str:
        return "–" if x is None else format(x, spec)

    line = (f"Estimate - truth ({s.get('truth_source', 'SIM_STATE')}) RMS: position n/e/up "
            f"{f(pos['n'], '.3f')}/{f(pos['e'], '.3f')}/{f(pos['up'], '.3f')} m, "
            f"attitude roll/pitch/yaw {f(att['roll'], '.2f')}/{f(att['pitch'], '.2f')}/"
            f"{f(att['yaw'], '.2f')} deg")
    lag = (s.get("estimate_vs_truth_pairing") or {}).get("vehicle_stamp_lag_s")
    if lag:
        line += f" (truth stamped by its sender; the vehicle's last stamp was {1e3 * lag['mean']:.0f} ms off)"
    return [line]


def innovations_figure(plt: Any, rec: FlightRecord, t0: float) -> Any | None:
    """Innovation and its +-gate bound (gate_sigma * sqrt(S)) vs time per source, and the test
    ratios (log scale) with the rejection line at 1; None without either message."""
    series = innovation_series(rec)
    if not series and not rec.est_status:
        return None
    gate = _gate(rec)
    nrows = len(series) + 1
    fig, axes = plt.subplots(nrows, 1, figsize=(10, max(3.5, 2.4 * nrows)), sharex=True, layout="constrained",
                             squeeze=False)
    axes = [a[0] for a in axes]
    fig.suptitle(f"Estimator innovations (measurement - prediction) and ±{gate:g}σ gate; test ratios")
    colors = ("tab:blue", "tab:orange", "tab:green")
    for ax, (key, rows) in zip(axes, series.items()):
        _key, label, unit, _c, names = next(s for s in SOURCES if s[0] == key)
        for k, name in enumerate(names):
            axd = _axis(rows, k)
            if not axd:
                continue  # never fused (GPS height with the baro as height reference)
            tx = [a[0] - t0 for a in axd]
            nu = [a[1] for a in axd]
            bound = [gate * math.sqrt(a[2]) for a in axd]
            rms = math.sqrt(sum(x * x for x in nu) / len(nu))
            col = colors[k % 3] if len(names) > 1 else "tab:purple"
            ax.plot(tx, nu, color=col, lw=0.9, label=f"{name} (rms {rms:.3g} {unit})")
            ax.plot(tx, bound, color=col, lw=0.7, ls="--", alpha=0.8)
            ax.plot(tx, [-b for b in bound], color=col, lw=0.7, ls="--", alpha=0.8)
        ax.axhline(0.0, color="0.3", lw=0.6)
        ax.set_ylim(*_innovation_ylim(rows, gate))
        ax.set_ylabel(f"{label}\ninnovation [{unit}]")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, title=f"dashed: ±{gate:g}√S",
                  title_fontsize=8)  # outside: nothing of the data or the bounds covered
        ax.grid(alpha=0.3)
    _ratio_axis(axes[-1], rec, series, gate, t0)
    axes[-1].set_xlabel("time since mission start [s]")
    return fig


def _innovation_ylim(rows: list, gate: float, settle_s: float = 2.0) -> tuple[float, float]:
    """Every innovation and the gate bound once settled (its first ``settle_s`` after the first
    fusion, while the filter's variance is still large, would flatten the rest)."""
    t_settled = rows[0][0] + settle_s
    top = max(abs(n) for r in rows for n, v in zip(r[1], r[2]) if _ok(n, v))
    bound = [gate * math.sqrt(v) for r in rows if r[0] >= t_settled for n, v in zip(r[1], r[2]) if _ok(n, v)]
    top = 1.15 * max([top, *bound]) or 1.0
    return -top, top


def _ratio_axis(ax: Any, rec: FlightRecord, series: dict, gate: float, t0: float) -> None:
    """ESTIMATOR_STATUS's test ratios (or, without it, each source's largest axis ratio from the
    innovations), clipped at 1e-4 below for the log scale; a ratio that is 0 throughout (its
    source is not used) is left out."""
    floor = 1e-4
    if rec.est_status:
        tx = [r["t"] - t0 for r in rec.est_status]
        for (name, what), col in zip(RATIOS, ("tab:blue", "tab:orange", "tab:green")):
            vals = [r[name] for r in rec.est_status]
            if not any(vals):
                continue  # the source is not used (vel_ratio without GPS)
            ax.plot(tx, [max(v, floor) for v in vals], color=col, lw=0.9, label=f"{name}\n({what})")
        src = "ESTIMATOR_STATUS"
    else:
        for key, rows in series.items():
            ax.plot([r[0] - t0 for r in rows],
                    [max(max(n * n / (v * gate * gate) for n, v in zip(r[1], r[2]) if _ok(n, v)), floor)
                     for r in rows],
                    lw=0.9, label=key)
        src = "from the innovations"
    ax.axhline(1.0, color="tab:red", lw=1.2, ls="--", label="rejection (1.0)")
    ax.set_yscale("log")
    top = max([1.0] + [max(ln.get_ydata()) for ln in ax.get_lines() if len(ln.get_ydata()) > 1])
    ax.set_ylim(floor * 0.8, 3.0 * top)
    ax.set_ylabel(f"test ratio [-]\n({src}, log)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.grid(alpha=0.3, which="both")
