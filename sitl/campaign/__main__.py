"""``python -m sitl.campaign``: campaigns of study flights on Dask (``docs/campaigns.md``).

    python -m sitl.campaign SPEC --out DIR [--workers N] [--scheduler tcp://HOST:PORT] [--resume]
    python -m sitl.campaign report DIR
    python -m sitl.campaign floors DIR         # per group: inside floor_m per axis / in 3-D; exit 1 if missed
    python -m sitl.campaign compare SPEC --out DIR (--a NAME=V,... | --a-controller C)
                                               (--b NAME=V,... | --b-controller C) [--workers N] ...
    python -m sitl.campaign bench [--flights N] [--workers-max 2]
    python -m sitl.campaign list SPEC          # the expanded cases, one JSON line each
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sitl.campaign import case_id, expand_spec, load_spec, normalise_case
from sitl.sim import parse_param_assignment


def _cluster_args(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--workers", type=int, default=None,
                    help="embedded LocalCluster: worker processes (default: one per core)")
    ap.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                    help="run on an existing Dask cluster instead of an embedded one")
    ap.add_argument("--resume", action="store_true", help="fly only the cases not yet in DIR/results.jsonl")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")


def _load_cases(spec_path: Path) -> list[dict]:
    if not spec_path.is_file():
        raise ValueError(f"{spec_path}: no such spec file")
    return expand_spec(load_spec(spec_path))


def _parse_params(text: str) -> dict[str, float]:
    """``NAME=VALUE,NAME=VALUE`` -> {NAME: value} (finite numbers)."""
    out: dict[str, float] = {}
    for kv in filter(None, (s.strip() for s in text.split(","))):
        out.update(parse_param_assignment(kv))
    return out


def _side(case: dict, params: dict[str, float], controller: str | None, tag: str) -> dict:
    c = {**case, "params": {**case["params"], **params}, "group": f"{case.get('group')}|{tag}"}
    if controller:
        c["controller"] = controller
    return normalise_case(c)


def cmd_run(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m sitl.campaign", description="fly a campaign spec on Dask",
        epilog="other commands: python -m sitl.campaign report DIR | floors DIR | "
               "compare SPEC --a ... --b ... | list SPEC | bench (each with --help); docs/campaigns.md")
    ap.add_argument("spec", type=Path, help="TOML spec (docs/campaigns.md)")
    ap.add_argument("--out", type=Path, required=True, help="output directory (results.jsonl)")
    _cluster_args(ap)
    a = ap.parse_args(argv)
    from sitl.campaign.executor import run_cases

    cases = _load_cases(a.spec)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "spec.toml").write_text(a.spec.read_text())
    print(f"campaign: {len(cases)} flights from {a.spec} -> {a.out}/results.jsonl "
          f"({'scheduler ' + a.scheduler if a.scheduler else 'embedded cluster'})",
          file=sys.stderr, flush=True)
    st = run_cases(cases, a.out, workers=a.workers, scheduler=a.scheduler, resume=a.resume,
                   progress=not a.quiet)
    print(f"campaign: {st['flown']} flown ({st['failed']} error rows), {st['skipped']} already done, "
          f"{st['wall_s']:.1f} s wall; report: python -m sitl.campaign report {a.out}", file=sys.stderr)
    return 0


def cmd_report(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.campaign report",
                                 description="success rate, distributions, worst flights of a campaign")
    ap.add_argument("dir", type=Path)
    a = ap.parse_args(argv)
    from sitl.campaign.report import write_report

    path = write_report(a.dir)
    print(f"campaign: report {path}")
    return 0


def cmd_floors(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m sitl.campaign floors",
        description="per group: flights that succeeded, and inside the group's floor_m per axis and in 3-D "
                    "(judged on its floor_on); the spec's cases from DIR/spec.toml, a case without a row "
                    "counted as missing; exit 1 when a flight is missing or failed or a floor is missed")
    ap.add_argument("dir", type=Path)
    a = ap.parse_args(argv)
    from sitl.campaign import succeeded
    from sitl.campaign.executor import RESULTS, read_rows
    from sitl.campaign.report import floor_lines, floors

    rows = read_rows(a.dir / RESULTS) if (a.dir / RESULTS).is_file() else []
    spec = a.dir / "spec.toml"
    expected = expand_spec(load_spec(spec)) if spec.is_file() else None
    if not rows and expected is None:
        raise ValueError(f"{a.dir / RESULTS}: no rows (and no spec.toml)")
    if expected is None:
        print(f"(no {spec}: the flights and floors are the rows' own; a flight never flown is not counted)")
    by_id = {r["id"]: r for r in rows}
    cases = expected if expected is not None else [r.get("case") or {} for r in rows]
    groups: dict[str, list[dict | None]] = {}
    for c, r in zip(cases, [by_id.get(case_id(c)) for c in expected] if expected is not None else rows):
        groups.setdefault(str(c.get("group") if r is None else r.get("group")), []).append(r)
    print("\n".join(floor_lines(rows, expected) or ["(no group of this campaign has a floor_m)"]))
    missed = [f"{g}: {sum(r is not None and succeeded(r) for r in rs)}/{len(rs)} succeeded"
              + (f" ({sum(r is None for r in rs)} not flown)" if any(r is None for r in rs) else "")
              for g, rs in groups.items() if not all(r is not None and succeeded(r) for r in rs)]
    for f in floors(rows, expected):
        n_in = f["inside_axis"] if f["on"] == "axis" else f["inside_3d"]
        if n_in < f["flights"]:
            missed.append(f"{f['group']}: {n_in}/{f['flights']} inside {f['floor_m']:g} m "
                          f"{'per axis' if f['on'] == 'axis' else 'in 3-D'}")
    n = sum(len(rs) for rs in groups.values())
    print(f"campaign: {sum(r is not None and succeeded(r) for rs in groups.values() for r in rs)}/{n} "
          "flights succeeded; " + ("every floor met" if not missed else "MISSED: " + "; ".join(missed)))
    return 1 if missed else 0


def cmd_compare(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.campaign compare",
                                 description="A/B: two parameter sets or controllers, same seeded flights")
    ap.add_argument("spec", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--a", default="", metavar="NAME=V,...", help="side A parameter overrides")
    ap.add_argument("--b", default="", metavar="NAME=V,...", help="side B parameter overrides")
    ap.add_argument("--a-controller", default=None, help="side A controller (default: the spec's)")
    ap.add_argument("--b-controller", default=None, help="side B controller (default: the spec's)")
    ap.add_argument("--metric", default="peak_error_m.3d",
                    help="row metric compared (dotted path, default peak_error_m.3d)")
    _cluster_args(ap)
    a = ap.parse_args(argv)
    from sitl.campaign.executor import run_cases
    from sitl.campaign.report import write_compare

    pa, pb = _parse_params(a.a), _parse_params(a.b)
    if pa == pb and a.a_controller == a.b_controller:
        raise ValueError("sides A and B are the same: give different --a/--b or --a-/--b-controller")
    base = _load_cases(a.spec)
    pairs, cases = [], []
    for c in base:
        ca, cb = _side(c, pa, a.a_controller, "A"), _side(c, pb, a.b_controller, "B")
        pairs.append([case_id(c), case_id(ca), case_id(cb)])
        cases += [ca, cb]
    a.out.mkdir(parents=True, exist_ok=True)
    meta = {"spec": str(a.spec), "a": {"params": pa, "controller": a.a_controller},
            "b": {"params": pb, "controller": a.b_controller}, "metric": a.metric, "pairs": pairs}
    (a.out / "compare.json").write_text(json.dumps(meta, indent=1))
    print(f"compare: {len(base)} paired flights x 2 -> {a.out}", file=sys.stderr, flush=True)
    run_cases(cases, a.out, workers=a.workers, scheduler=a.scheduler, resume=a.resume, progress=not a.quiet)
    s = write_compare(a.out)
    print(s["text"])
    return 0


def cmd_list(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.campaign list", description="print a spec's cases")
    ap.add_argument("spec", type=Path)
    a = ap.parse_args(argv)
    for c in _load_cases(a.spec):
        print(json.dumps({"id": case_id(c), **c}))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    cmds = {"report": cmd_report, "floors": cmd_floors, "compare": cmd_compare, "list": cmd_list}
    try:
        if argv and argv[0] == "bench":
            from sitl.campaign.bench import main as bench_main

            return bench_main(argv[1:])
        if argv and argv[0] in cmds:
            return cmds[argv[0]](argv[1:])
        return cmd_run(argv)
    except (ValueError, FileExistsError, FileNotFoundError, OSError) as e:
        print(f"campaign: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
