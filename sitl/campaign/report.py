"""Campaign report (``report DIR``) and A/B comparison (``compare``): markdown + PNGs.

``write_report(DIR)`` reads ``DIR/results.jsonl`` and writes ``DIR/report.md`` with the success
rate (overall and per group), the worst flight of every group, the ten worst flights with the
command that re-flies each one alone, and PNGs: the distribution of the 3-D peak error per group
and per varying categorical dimension (box plots), and the error against gust intensity, mass
and payload step (scatter). ``write_compare(DIR)`` pairs the A and B rows of a ``compare`` run
(``DIR/compare.json``) and writes ``DIR/compare.md`` and ``DIR/compare.png``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from sitl.campaign import CASE_DEFAULTS, DIVERGED_M, DIVERGED_M_BY_SENSORS, case_id, succeeded
from sitl.campaign.executor import RESULTS, read_rows

CATEGORICAL = ("controller", "trajectory", "sensors", "inertia_rule", "rotor_efficiency", "latency_ms",
               "vibration_m_s2", "segment_s")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def metric(row: dict, path: str = "peak_error_m.3d") -> float:
    """A row's metric by dotted path (NaN for an error row or a missing value)."""
    v = row
    for k in path.split("."):
        if not isinstance(v, dict) or k not in v:
            return float("nan")
        v = v[k]
    return float(v) if isinstance(v, int | float) and v is not None else float("nan")


def _badness(row: dict) -> float:
    """Sort key of the worst flights: error rows first, then non-finite, then by 3-D peak error."""
    if row.get("status") != "ok":
        return math.inf
    e = metric(row)
    return 1e300 if not math.isfinite(e) else e


def case_summary(case: dict) -> str:
    """The parameters of a case that differ from the defaults, compactly."""
    parts = []
    for k, dflt in CASE_DEFAULTS.items():
        v = case.get(k, dflt)
        if v == dflt or (k == "params" and not v):
            continue
        if k == "gust_sigma_n" and v and len(set(v)) == 1:
            v = v[0]
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, list):
            v = "[" + ",".join(f"{x:.3g}" if isinstance(x, float) else str(x) for x in v) + "]"
        elif isinstance(v, dict):
            v = ",".join(f"{a}={b:g}" for a, b in v.items())
        parts.append(f"{k}={v}")
    return " ".join(parts) or "(defaults)"


def refly_command(out_dir: Path, row: dict) -> str:
    return (f"python -m sitl.sim --case {out_dir} {row['id']} --out {out_dir}/replay/{row['id']}")


def _cat_value(case: dict, key: str) -> str:
    v = case.get(key)
    if key == "rotor_efficiency" and v:
        return f"min {min(v):.2f}"
    if v is None:
        return "default"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _gust_sigma(case: dict) -> float:
    g = case.get("gust_sigma_n")
    return max(g) if g else 0.0


def _payload_ratio(case: dict) -> float | None:
    if case.get("payload_step_s") is None:
        return None
    if case.get("payload_ratio") is not None:
        return case["payload_ratio"]
    return case["payload_kg"] / case["mass_kg"]


def _box(ax, groups: dict[str, list[float]], title: str) -> None:
    labels = list(groups)
    data = [[max(v, 1e-6) for v in groups[k] if math.isfinite(v)] or [float("nan")] for k in labels]
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(range(1, len(labels) + 1))
    ax.set_xticklabels([f"{k}\n(n={len(groups[k])})" for k in labels], rotation=30, ha="right", fontsize=8)
    ax.set_yscale("log")
    ax.axhline(DIVERGED_M, color="r", ls=":", lw=0.8)
    ax.set_ylabel("3-D peak tracking error [m]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, axis="y", which="both", alpha=0.3)


def _plots(rows: list[dict], out: Path) -> list[tuple[str, str]]:
    """The report's PNGs; returns (file name, caption) of each one written."""
    plt = _plt()
    ok = [r for r in rows if r.get("status") == "ok"]
    written = []
    if not ok:
        return written
    by_group: dict[str, list[float]] = {}
    for r in ok:
        by_group.setdefault(str(r.get("group")), []).append(metric(r))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(by_group) + 2), 4.8))
    _box(ax, by_group, "3-D peak error per group (red dotted: divergence threshold)")
    fig.tight_layout()
    fig.savefig(out / "error_by_group.png", dpi=100)
    plt.close(fig)
    written.append(("error_by_group.png", "3-D peak error per group"))
    varying = [k for k in CATEGORICAL if len({_cat_value(r["case"], k) for r in ok}) > 1]
    if varying:
        fig, axs = plt.subplots(1, len(varying), figsize=(4.2 * len(varying) + 1, 4.8), squeeze=False)
        for ax, k in zip(axs[0], varying):
            groups: dict[str, list[float]] = {}
            for r in sorted(ok, key=lambda r: _cat_value(r["case"], k)):
                groups.setdefault(_cat_value(r["case"], k), []).append(metric(r))
            _box(ax, groups, f"by {k}")
        fig.tight_layout()
        fig.savefig(out / "error_by_dimension.png", dpi=100)
        plt.close(fig)
        written.append(("error_by_dimension.png", "3-D peak error per value of each varying dimension: "
                        + ", ".join(varying)))
    scatters = [("gust_sigma", "gust intensity sigma (largest axis) [N]", _gust_sigma, False),
                ("mass", "vehicle mass at start [kg]", lambda c: c["mass_kg"], True),
                ("payload_step", "payload step: new mass / mass before the step [-]", _payload_ratio, False)]
    for name, xlabel, fx, logx in scatters:
        pts = [(fx(r["case"]), metric(r), str(r.get("group"))) for r in ok]
        pts = [p for p in pts if p[0] is not None]
        if len({p[0] for p in pts}) < 2:
            continue
        fig, ax = plt.subplots(figsize=(7.5, 4.8))
        for g in sorted({p[2] for p in pts}):
            sel = [p for p in pts if p[2] == g]
            ax.scatter([p[0] for p in sel], [max(p[1], 1e-6) if math.isfinite(p[1]) else 1e3 for p in sel],
                       s=14, label=g, alpha=0.75)
        ax.set_yscale("log")
        if logx and min(p[0] for p in pts) > 0:
            ax.set_xscale("log")
        ax.axhline(DIVERGED_M, color="r", ls=":", lw=0.8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("3-D peak tracking error [m]")
        ax.set_title(f"error vs {name.replace('_', ' ')} (red dotted: divergence threshold)", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        fig.savefig(out / f"error_vs_{name}.png", dpi=100)
        plt.close(fig)
        written.append((f"error_vs_{name}.png", f"3-D peak error vs {xlabel}"))
    return written


def summarise(rows: list[dict]) -> dict:
    """Success rate overall and per group, and each group's worst flight."""
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(str(r.get("group")), []).append(r)
    per = {}
    for g, rs in groups.items():
        worst = max(rs, key=_badness)
        per[g] = {"flights": len(rs), "succeeded": sum(succeeded(r) for r in rs),
                  "errors": sum(r.get("status") != "ok" for r in rs),
                  "diverged": sum(bool(r.get("diverged")) for r in rs),
                  "saturated": sum(bool(r.get("saturated")) for r in rs),
                  "median_peak_3d_m": _median([metric(r) for r in rs if r.get("status") == "ok"]),
                  "worst_id": worst["id"], "worst_peak_3d_m": metric(worst)}
    n = len(rows)
    return {"flights": n, "succeeded": sum(succeeded(r) for r in rows),
            "success_rate": sum(succeeded(r) for r in rows) / n if n else float("nan"),
            "errors": sum(r.get("status") != "ok" for r in rows), "groups": per,
            "sim_s": sum(r.get("sim_s") or 0.0 for r in rows),
            "wall_s": sum(r.get("wall_s") or 0.0 for r in rows)}


def axis_peak(row: dict) -> float:
    """A row's largest per-axis peak error [m] (the max of x, y, z; NaN for an error row or when any
    axis is missing or not a number)."""
    v = [metric(row, f"peak_error_m.{k}") for k in "xyz"]
    return float("nan") if any(math.isnan(x) for x in v) else max(v)


def floors(rows: list[dict], expected: list[dict] | None = None) -> list[dict]:
    """Per group with a ``floor_m``: its flights, those that succeeded, those that succeeded *and*
    stayed inside the floor on the largest per-axis peak and on the 3-D peak, the worst of each, and
    ``on``: the count the group's floor is judged on (its ``floor_on``, "axis" or "3d"). With
    ``expected`` (the spec's cases) the floors and the flights are the spec's, and a case without a
    row counts as ``missing`` (and outside); without it they are the rows' own."""
    by_id = {r["id"]: r for r in rows}
    items: dict[str, list[tuple[dict, dict | None]]] = {}
    for c, r in ([(c, by_id.get(case_id(c))) for c in expected] if expected is not None
                 else [(r.get("case") or {}, r) for r in rows]):
        if c.get("floor_m") is not None:
            items.setdefault(str(c.get("group") if r is None else r.get("group")), []).append((c, r))
    out = []
    for g, cr in items.items():
        floor = min(float(c["floor_m"]) for c, _ in cr)
        on = "axis" if all(c.get("floor_on") == "axis" for c, _ in cr) else "3d"
        rs = [r for _, r in cr if r is not None]

        def inside(r, value, floor=floor):
            return succeeded(r) and math.isfinite(value) and value <= floor

        ax = [axis_peak(r) for r in rs]
        d3 = [metric(r) for r in rs]
        out.append({"group": g, "floor_m": floor, "on": on, "flights": len(cr), "missing": len(cr) - len(rs),
                    "succeeded": sum(succeeded(r) for r in rs),
                    "inside_axis": sum(inside(r, v) for r, v in zip(rs, ax)),
                    "inside_3d": sum(inside(r, v) for r, v in zip(rs, d3)),
                    "worst_axis_m": max((v if math.isfinite(v) else math.inf for v in ax), default=math.nan),
                    "worst_3d_m": max((v if math.isfinite(v) else math.inf for v in d3), default=math.nan)})
    return out


def floor_lines(rows: list[dict], expected: list[dict] | None = None) -> list[str]:
    """The floors as a markdown table (empty when no group has a floor)."""
    fl = floors(rows, expected)
    if not fl:
        return []
    md = ["| group | floor m | judged on | flights (missing) | succeeded | inside per axis "
          "| worst per axis m | inside 3-D | worst 3-D m |", "|---|---|---|---|---|---|---|---|---|"]
    for f in fl:
        n = f["flights"]
        md.append(f"| {f['group']} | {f['floor_m']:g} | {'per axis' if f['on'] == 'axis' else '3-D'} | "
                  f"{n} ({f['missing']}) | {f['succeeded']}/{n} | {f['inside_axis']}/{n} | "
                  f"{f['worst_axis_m']:.4f} | {f['inside_3d']}/{n} | {f['worst_3d_m']:.4f} |")
    return md


def _median(xs: list[float]) -> float:
    xs = sorted(x for x in xs if math.isfinite(x))
    if not xs:
        return float("nan")
    m = len(xs) // 2
    return xs[m] if len(xs) % 2 else 0.5 * (xs[m - 1] + xs[m])


def _sat(r: dict) -> str:
    if not r.get("saturated"):
        return "no"
    return f"{r['saturated_s']:.2f} s" if r.get("saturated_s") is not None else "yes"


def _status(r: dict) -> str:
    if r.get("status") != "ok":
        return "error"
    return "diverged" if r.get("diverged") else ("ok" if r.get("completed") else "not completed")


def write_report(out_dir: Path) -> Path:
    """Write ``report.md`` and the PNGs into ``out_dir`` (see the module docstring); returns the .md."""
    out_dir = Path(out_dir)
    rows = read_rows(out_dir / RESULTS)
    if not rows:
        raise ValueError(f"{out_dir / RESULTS}: no rows")
    s = summarise(rows)
    pngs = _plots(rows, out_dir)
    md = [f"# Campaign report: {out_dir.name}", "",
          f"{s['flights']} flights: **{s['succeeded']} succeeded ({100 * s['success_rate']:.1f} %)** "
          f"(completed the trajectory, 3-D peak error <= {DIVERGED_M} m; gps "
          f"{DIVERGED_M_BY_SENSORS['gps']} m), {s['errors']} error rows; "
          f"{s['sim_s']:.0f} s simulated, {s['wall_s']:.0f} s of worker time.", "",
          "## Per group", "",
          "| group | flights | succeeded | diverged | errors | saturated | median 3-D peak m "
          "| worst 3-D peak m | worst flight |", "|---|---|---|---|---|---|---|---|---|"]
    for g, p in s["groups"].items():
        md.append(f"| {g} | {p['flights']} | {p['succeeded']} | {p['diverged']} | {p['errors']} | "
                  f"{p['saturated']} | {p['median_peak_3d_m']:.4g} | {p['worst_peak_3d_m']:.4g} | "
                  f"`{p['worst_id']}` |")
    fl = floor_lines(rows)
    if fl:
        md += ["", "## Floors", "", "Flights that succeeded with the peak error inside the group's "
               "`floor_m`, on the largest per-axis peak and on the 3-D peak (the group's `floor_on` says "
               "which one its floor is judged on; `python -m sitl.campaign floors DIR` also counts the "
               "spec's cases without a row).", ""] + fl
    md += ["", "## The ten worst flights", "",
           "| # | id | group | status | 3-D peak m | peak x / y / z m | saturated | parameters | re-fly |",
           "|---|---|---|---|---|---|---|---|---|"]
    for i, r in enumerate(sorted(rows, key=_badness, reverse=True)[:10], 1):
        pk = r.get("peak_error_m") or {}
        xyz = (" / ".join(f"{pk.get(k, float('nan')):.3g}" for k in "xyz") if pk
               else (r.get("error") or "")[:80])
        md.append(f"| {i} | `{r['id']}` | {r.get('group')} | {_status(r)} | {metric(r):.4g} | {xyz} | "
                  f"{_sat(r)} | {case_summary(r['case'])} | "
                  f"`{refly_command(out_dir, r)}` |")
    errs = [r for r in rows if r.get("status") != "ok"]
    if errs:
        md += ["", "## Error rows", ""]
        md += [f"- `{r['id']}` ({r.get('group')}): {r.get('error')}" for r in errs[:20]]
    md += ["", "## Figures", ""] + [f"![{cap}]({name})\n\n{cap}\n" for name, cap in pngs]
    path = out_dir / "report.md"
    path.write_text("\n".join(md) + "\n")
    (out_dir / "summary.json").write_text(json.dumps(s, indent=1))
    return path


# ---------------------------------------------------------------------------- A/B
def paired(out_dir: Path) -> tuple[dict, list[tuple[str, dict | None, dict | None]]]:
    """The compare.json of a compare run and its (base id, row A, row B) triples."""
    meta = json.loads((Path(out_dir) / "compare.json").read_text())
    rows = {r["id"]: r for r in read_rows(Path(out_dir) / RESULTS)}
    return meta, [(b, rows.get(ia), rows.get(ib)) for b, ia, ib in meta["pairs"]]


def compare_stats(deltas: list[float]) -> dict:
    """Paired statistics of B - A deltas (negative: B better): win rate of B, median, worst and best
    change, and the Wilcoxon signed-rank test (two-sided) when scipy can compute it."""
    n = len(deltas)
    out = {"pairs": n, "b_wins": sum(d < 0 for d in deltas), "ties": sum(d == 0 for d in deltas),
           "win_rate_b": (sum(d < 0 for d in deltas) / n) if n else float("nan"),
           "median_delta": _median(deltas), "worst_delta": max(deltas, default=float("nan")),
           "best_delta": min(deltas, default=float("nan")), "wilcoxon_p": None, "wilcoxon_stat": None}
    if n >= 2 and any(deltas):
        from scipy.stats import wilcoxon

        w = wilcoxon(deltas, zero_method="wilcox", alternative="two-sided")
        out["wilcoxon_stat"], out["wilcoxon_p"] = float(w.statistic), float(w.pvalue)
    return out


def write_compare(out_dir: Path) -> dict:
    """``compare.md`` and ``compare.png`` of a compare run; returns the statistics (+ ``text``)."""
    out_dir = Path(out_dir)
    meta, triples = paired(out_dir)
    key = meta.get("metric", "peak_error_m.3d")
    good = [(b, ra, rb) for b, ra, rb in triples if ra and rb and ra.get("status") == "ok"
            and rb.get("status") == "ok" and math.isfinite(metric(ra, key))
            and math.isfinite(metric(rb, key))]
    deltas = [metric(rb, key) - metric(ra, key) for _, ra, rb in good]
    st = compare_stats(deltas)
    st.update(metric=key, missing_or_error=len(triples) - len(good),
              a_success=sum(succeeded(ra) for _, ra, _ in triples if ra),
              b_success=sum(succeeded(rb) for _, _, rb in triples if rb))

    def side(s):
        words = [f"controller {s['controller']}"] if s["controller"] else []
        words += [",".join(f"{k}={v:g}" for k, v in s["params"].items())] if s["params"] else []
        return " ".join(words) or "spec defaults"

    a_txt, b_txt = side(meta["a"]), side(meta["b"])
    p_txt = f"{st['wilcoxon_p']:.3g}" if st["wilcoxon_p"] is not None else "n/a"
    text = (f"compare {key}: A = {a_txt}; B = {b_txt}; {st['pairs']} pairs ({st['missing_or_error']} missing "
            f"or error); B better in {st['b_wins']} ({100 * st['win_rate_b']:.0f} %), ties {st['ties']}; "
            f"median B-A {st['median_delta']:+.4g}, worst {st['worst_delta']:+.4g}, "
            f"best {st['best_delta']:+.4g}; "
            f"Wilcoxon signed-rank p = {p_txt}; success A {st['a_success']}, B {st['b_success']} "
            f"of {len(triples)}")
    st["text"] = text
    if good:
        plt = _plt()
        fig, axs = plt.subplots(1, 2, figsize=(11, 4.6))
        a_v = [metric(ra, key) for _, ra, _ in good]
        b_v = [metric(rb, key) for _, _, rb in good]
        lo, hi = min(a_v + b_v), max(a_v + b_v)
        axs[0].scatter(a_v, b_v, s=14)
        axs[0].plot([lo, hi], [lo, hi], "k--", lw=0.8, label="B = A")
        if lo > 0:
            axs[0].set_xscale("log")
            axs[0].set_yscale("log")
        unit = " [m]" if "_m." in key or key.endswith("_m") else ""
        axs[0].set_xlabel(f"A: {key}{unit}")
        axs[0].set_ylabel(f"B: {key}{unit}")
        axs[0].set_title("paired flights (below the line: B better)", fontsize=10)
        axs[0].legend(fontsize=8)
        axs[0].grid(True, which="both", alpha=0.3)
        rel = [(vb - va) / va * 100.0 if va > 0 else 0.0 for va, vb in zip(a_v, b_v)]
        axs[1].hist(rel, bins=min(30, max(5, len(rel) // 3)))
        axs[1].axvline(0.0, color="k", lw=0.8)
        from matplotlib.ticker import MaxNLocator

        axs[1].xaxis.set_major_locator(MaxNLocator(6))
        axs[1].yaxis.set_major_locator(MaxNLocator(integer=True))
        axs[1].tick_params(axis="x", labelrotation=20)
        axs[1].set_xlabel(f"change B vs A of {key} [%]")
        axs[1].set_ylabel("flights [-]")
        axs[1].set_title(f"win rate B {100 * st['win_rate_b']:.0f} %, Wilcoxon p = {p_txt}", fontsize=10)
        fig.tight_layout()
        fig.savefig(out_dir / "compare.png", dpi=100)
        plt.close(fig)
    md = ["# A/B comparison", "", text, "",
          "| base id | group | A | B | B - A |", "|---|---|---|---|---|"]
    for b, ra, rb in sorted(good, key=lambda t: metric(t[2], key) - metric(t[1], key), reverse=True):
        md.append(f"| `{b}` | {str(ra.get('group')).rsplit('|', 1)[0]} | {metric(ra, key):.4g} | "
                  f"{metric(rb, key):.4g} | {metric(rb, key) - metric(ra, key):+.4g} |")
    md += ["", "![paired comparison](compare.png)", ""]
    (out_dir / "compare.md").write_text("\n".join(md) + "\n")
    (out_dir / "compare_summary.json").write_text(json.dumps(st, indent=1))
    return st
