"""Campaigns (``python -m sitl.campaign``): specs expand deterministically, flights run on Dask
(embedded LocalCluster and a real scheduler + worker processes on loopback) and give the same
rows, a killed campaign resumes without duplicate or missing rows, a failing flight is an error
row, the report and the A/B comparison are written, a listed flight re-flies alone."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from sitl.campaign import case_id, config_from_case, expand_spec, load_spec, normalise_case
from sitl.campaign.executor import ALLOWED_FAILURES, read_rows

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "campaigns" / "smoke.toml"
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=ENV)


def _rows_by_id(out: Path) -> dict[str, dict]:
    rows = read_rows(out / "results.jsonl")
    by_id = {r["id"]: r for r in rows}
    assert len(by_id) == len(rows), "duplicate rows"
    return by_id


def _without_wall(row: dict) -> dict:
    return {k: v for k, v in row.items() if k != "wall_s"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _dask_cluster(tmp_path: Path, n_workers: int, nanny: bool = True):
    """A real ``dask scheduler`` and ``n_workers`` ``dask worker`` processes on loopback (every
    one stopped at the end); yields the scheduler's address."""
    from distributed import Client

    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**ENV, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": str(ALLOWED_FAILURES)}
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], cwd=tmp_path, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for i in range(n_workers):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "dask", "worker", addr, "--nthreads", "1", "--host", "127.0.0.1",
                 "--no-dashboard", "--name", f"w{i}", "--local-directory", str(tmp_path / f"w{i}"),
                 "--nanny" if nanny else "--no-nanny"],
                cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(addr, timeout="30s") as c:
            c.wait_for_workers(n_workers, timeout=60)
            assert len(c.scheduler_info()["workers"]) == n_workers
        yield addr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


# ---------------------------------------------------------------------------- specs (fast)
def test_spec_expansion_is_deterministic_and_groups_are_independent():
    spec = load_spec(SMOKE)
    a, b = expand_spec(spec), expand_spec(load_spec(SMOKE))
    assert a == b and len(a) == 4
    ids = [case_id(c) for c in a]
    assert len(set(ids)) == len(ids)
    gust = [c for c in a if c["group"] == "gust"]
    assert len(gust) == 2 and all(0.05 <= c["gust_sigma_n"][0] <= 0.3 for c in gust)
    assert gust[0]["seed"] != gust[1]["seed"]
    # another sampling seed draws other gusts; adding a group leaves the others' draws alone
    other = expand_spec({**spec, "seed": spec["seed"] + 1})
    assert [c["gust_sigma_n"] for c in other if c["group"] == "gust"] != [c["gust_sigma_n"] for c in gust]
    more = expand_spec({**spec, "group": [{"name": "extra", "samples": 3,
                                           "random": {"mass_kg": {"uniform": [1, 2]}}}, *spec["group"]]})
    assert [c for c in more if c["group"] != "extra"] == a
    # the id is of the parameters: defaults written out or left out give the same flight
    assert case_id({"mass_kg": 0.5}) == case_id({}) != case_id({"mass_kg": 0.6})
    # golden: a key added later (takeoff_m) at its default leaves the ids of earlier campaigns
    assert case_id({}) == "e9a04f5492e8" and case_id({"takeoff_m": None}) == case_id({})
    assert case_id({"takeoff_m": 0.5}) != case_id({})


def test_spec_errors_are_reported():
    with pytest.raises(ValueError, match="unknown case key"):
        normalise_case({"mass": 1.0})
    with pytest.raises(ValueError, match="payload"):
        normalise_case({"payload_step_s": 3.0})
    with pytest.raises(ValueError, match="expected"):
        expand_spec({"group": [{"name": "g", "random": {"mass_kg": {"gauss": [1, 2]}}}]})
    with pytest.raises(ValueError, match="non-empty list"):
        expand_spec({"group": [{"name": "g", "grid": {"mass_kg": 1.0}}]})


def _row(case: dict, xyz: tuple[float, float, float], d3: float, ok: bool = True) -> dict:
    case = normalise_case(case)
    return {"id": case_id(case), "group": case["group"], "case": case, "status": "ok", "completed": ok,
            "diverged": False, "peak_error_m": {"x": xyz[0], "y": xyz[1], "z": xyz[2], "3d": d3}}


def test_group_floor_is_carried_not_hashed_validated_and_counted_per_axis_and_in_3d(tmp_path):
    from sitl.campaign.report import axis_peak, floors

    spec_text = """
seed = 1
[[group]]
name = "g"
floor_m = 0.05
samples = 4
[group.random]
seed = { randint = [0, 999999] }
[[group]]
name = "a"
floor_m = 0.05
floor_on = "axis"
samples = 1
[group.set]
mass_kg = 1.0
[[group]]
name = "h"
samples = 1
[group.set]
mass_kg = 2.0
"""
    cases = expand_spec(tomllib.loads(spec_text))
    g = [c for c in cases if c["group"] == "g"]
    assert [c.get("floor_m") for c in g] == [0.05] * 4 and "floor_on" not in g[0]
    assert [c.get("floor_on") for c in cases if c["group"] == "a"] == ["axis"]
    assert "floor_m" not in [c for c in cases if c["group"] == "h"][0]
    # the floor describes a group, it does not change the flight: same id, resumable campaigns
    assert case_id({"floor_m": 0.02, "floor_on": "axis"}) == case_id({}) == "e9a04f5492e8"
    for bad in (0.0, -1.0, float("nan"), "5 cm", True):
        with pytest.raises(ValueError, match="floor_m"):
            normalise_case({"floor_m": bad})
    with pytest.raises(ValueError, match="group g: floor_on"):
        expand_spec({"group": [{"name": "g", "floor_m": 0.1, "floor_on": "xyz"}]})
    a, h = [c for c in cases if c["group"] == "a"][0], [c for c in cases if c["group"] == "h"][0]
    rows = [_row(g[0], (0.01, 0.04, 0.01), 0.045),  # inside on both counts
            _row(g[1], (0.04, 0.035, 0.01), 0.053),  # inside per axis, outside in 3-D
            _row(g[2], (0.01, 0.01, 0.01), 0.02, ok=False),  # small error but not completed
            _row(a, (0.04, 0.035, 0.01), 0.053),  # judged per axis: inside
            _row(h, (0.3, 0.3, 0.3), 0.5)]  # no floor: only its success counts
    # g[3] was never flown: the rows alone do not know it, the spec does
    assert math.isnan(axis_peak({**rows[0], "peak_error_m": {"x": 0.01, "y": float("nan"), "z": 0.0}}))
    fr = {f["group"]: f for f in floors(rows)}
    fg = fr["g"]
    assert (fg["flights"], fg["succeeded"], fg["inside_axis"], fg["inside_3d"]) == (3, 2, 2, 1)
    assert fr["g"]["worst_axis_m"] == 0.04 and fr["g"]["worst_3d_m"] == 0.053 and fr["a"]["on"] == "axis"
    fe = {f["group"]: f for f in floors(rows, cases)}
    assert (fe["g"]["flights"], fe["g"]["missing"], fe["g"]["inside_3d"]) == (4, 1, 1)
    # the command: the spec's cases (spec.toml) judged on each group's count; exit 1 naming the misses
    out = tmp_path / "c"
    out.mkdir()
    (out / "spec.toml").write_text(spec_text)
    (out / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    p = _run("sitl.campaign", "floors", str(out))
    assert p.returncode == 1, p.stdout + p.stderr
    assert "g: 2/4 succeeded (1 not flown)" in p.stdout and "g: 1/4 inside 0.05 m in 3-D" in p.stdout
    assert "a:" not in p.stdout.split("MISSED")[1], p.stdout
    ok = [rows[0], rows[3], rows[4]] + [_row(c, (0.01, 0.01, 0.01), 0.02) for c in g[1:]]
    (out / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in ok))
    p = _run("sitl.campaign", "floors", str(out))
    assert p.returncode == 0 and "every floor met" in p.stdout, p.stdout + p.stderr
    (out / "spec.toml").unlink()  # rows only: said so, and what they hold is counted
    p = _run("sitl.campaign", "floors", str(out))
    assert p.returncode == 0 and "no " in p.stdout.splitlines()[0], p.stdout
    assert _run("sitl.campaign", "floors", str(tmp_path / "none")).returncode == 2


def test_case_to_config_and_thesis_spec_is_the_study():
    from sitl.study import case_list

    cfg = config_from_case({"mass_kg": 2.0, "payload_step_s": 4.0, "payload_ratio": 0.5, "gust_sigma_n": 0.2,
                            "rotor_efficiency": [0.8, 1, 1, 1], "params": {"asmc_k_z": 3}})
    assert cfg.payload_step == (4.0, 1.0) and cfg.gust.sigma_n == (0.2, 0.2, 0.2)
    assert cfg.rotor_efficiency == (0.8, 1.0, 1.0, 1.0) and cfg.params == (("ASMC_K_Z", 3.0),)
    thesis = expand_spec(load_spec(ROOT / "campaigns" / "thesis.toml"))
    spec_cfgs = sorted(repr(config_from_case(c)) for c in thesis)
    # the study's result cases
    assert spec_cfgs == sorted(repr(c) for c in case_list(False))
    rob = expand_spec(load_spec(ROOT / "campaigns" / "robustness.toml"))
    assert len(rob) >= 200 and len({case_id(c) for c in rob}) == len(rob)
    assert {c["group"]: c.get("floor_m") for c in rob}["gust_0.1kg"] == 0.05
    i10 = expand_spec(load_spec(ROOT / "campaigns" / "issue10.toml"))
    mocap = [c for c in i10 if c["group"].startswith("mocap")]
    assert len(mocap) == 25 and all(c["floor_m"] == 0.02 and c["sensors"] == "mocap" for c in mocap)
    assert sum(c["sensors"] == "gps" for c in i10) == 70


def test_compare_stats():
    from scipy.stats import wilcoxon

    from sitl.campaign.report import compare_stats

    d = [-0.3, -0.2, -0.1, 0.05, -0.4, -0.25]
    s = compare_stats(d)
    assert s["pairs"] == 6 and s["b_wins"] == 5 and s["win_rate_b"] == pytest.approx(5 / 6)
    assert s["worst_delta"] == 0.05 and s["best_delta"] == -0.4
    assert s["median_delta"] == pytest.approx(-0.225)
    assert s["wilcoxon_p"] == pytest.approx(wilcoxon(d).pvalue)


# ---------------------------------------------------------------------------- flights (slow)
@pytest.mark.heavy(90)  # CPU s; started first under xdist (tests/conftest.py)
@pytest.mark.slow
def test_smoke_same_rows_on_embedded_and_tcp_cluster_report_and_refly(tmp_path):
    emb, tcp = tmp_path / "embedded", tmp_path / "tcp"
    r = _run("sitl.campaign", str(SMOKE), "--out", str(emb), "--workers", "2")
    assert r.returncode == 0, r.stderr
    assert "4/4 flights done" in r.stderr
    rows = _rows_by_id(emb)
    want = {case_id(c) for c in expand_spec(load_spec(SMOKE))}
    assert set(rows) == want
    assert all(r["status"] == "ok" and r["completed"] and not r["diverged"] for r in rows.values())
    for r_ in rows.values():
        assert set(r_["peak_error_m"]) == {"x", "y", "z", "3d"} and 0 < r_["rms_error_m"]["3d"] < 0.1
    # a real scheduler and two worker processes on loopback
    with _dask_cluster(tmp_path, 2) as addr:
        r = _run("sitl.campaign", str(SMOKE), "--out", str(tcp), "--scheduler", addr)
        assert r.returncode == 0, r.stderr
    other = _rows_by_id(tcp)
    assert set(other) == set(rows)
    for k in rows:
        assert _without_wall(other[k]) == _without_wall(rows[k])
    # report: success rate, figures, the worst flights with their re-fly commands
    r = _run("sitl.campaign", "report", str(emb))
    assert r.returncode == 0, r.stderr
    md = (emb / "report.md").read_text()
    assert "4 succeeded (100.0 %)" in md
    assert all(f"--case {emb} {k}" in md for k in rows)
    for png in ("error_by_group.png", "error_vs_gust_sigma.png", "error_vs_mass.png"):
        assert (emb / png).stat().st_size > 5_000
    # re-fly the worst flight alone: the same row
    worst = max(rows.values(), key=lambda r_: r_["peak_error_m"]["3d"])
    r = _run("sitl.sim", "--case", str(emb), worst["id"], "--out", str(tmp_path / "refly"), "--json")
    assert r.returncode == 0, r.stderr
    assert _without_wall(json.loads(r.stdout.strip().splitlines()[-1])) == _without_wall(worst)
    assert (tmp_path / "refly" / "flight.csv").stat().st_size > 10_000
    # its .tlog: the report takes a trajectory flight (no mission) against the vehicle's own reference
    r = _run("ground_station", "report", str(tmp_path / "refly" / "flight.tlog"), "--out",
             str(tmp_path / "rep"))
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert s["completed"] is None and s["mission_items"] == 0
    assert abs(s["tracking_error"]["max_m"] - worst["peak_error_m"]["3d"]) < 0.01


@pytest.mark.slow
def test_resume_after_kill_no_duplicate_no_missing_and_error_rows(tmp_path):
    spec = tmp_path / "six.toml"
    spec.write_text('seed = 3\n[base]\ntrajectory = "square"\nsegment_s = 2.0\n'
                    '[[group]]\nname = "m"\n[group.grid]\nmass_kg = [0.3, 0.6, 1.0, 1.5, 2.0]\n'
                    '[[group]]\nname = "bad"\n[group.set]\nparams = { NO_SUCH_PARAM = 1.0 }\n')
    want = {case_id(c) for c in expand_spec(load_spec(spec))}
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "sitl.campaign", str(spec), "--out", str(out), "--workers", "1"]
    p = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    try:
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end and len(read_rows(out / "results.jsonl")) < 2:
            assert p.poll() is None, "the campaign ended before it could be killed"
            time.sleep(0.05)
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # the campaign and its cluster's processes
        p.wait()
    n_before = len(read_rows(out / "results.jsonl"))
    assert 2 <= n_before < len(want), n_before
    r = _run("sitl.campaign", str(spec), "--out", str(out), "--workers", "1")
    assert r.returncode == 2 and "--resume" in r.stderr  # never mixes two campaigns by accident
    r = _run("sitl.campaign", str(spec), "--out", str(out), "--workers", "1", "--resume")
    assert r.returncode == 0, r.stderr
    assert f"{n_before} already done" in r.stderr
    rows = _rows_by_id(out)
    assert set(rows) == want
    bad = [r_ for r_ in rows.values() if r_["group"] == "bad"]
    assert len(bad) == 1 and bad[0]["status"] == "error" and "NO_SUCH_PARAM" in bad[0]["error"]
    assert all(r_["status"] == "ok" and r_["completed"] for r_ in rows.values() if r_["group"] == "m")


@pytest.mark.heavy  # started first under xdist (tests/conftest.py)
@pytest.mark.slow
def test_compare_two_controllers_paired(tmp_path):
    out = tmp_path / "ab"
    r = _run("sitl.campaign", "compare", str(SMOKE), "--out", str(out), "--workers", "2",
             "--a-controller", "asmc", "--b-controller", "asmc_fixed")
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "compare.json").read_text())
    rows = _rows_by_id(out)
    assert len(meta["pairs"]) == 4 and len(rows) == 8
    s = json.loads((out / "compare_summary.json").read_text())
    deltas = [rows[b]["peak_error_m"]["3d"] - rows[a]["peak_error_m"]["3d"] for _, a, b in meta["pairs"]]
    assert s["pairs"] == 4 and s["b_wins"] == sum(d < 0 for d in deltas)
    assert s["worst_delta"] == pytest.approx(max(deltas))
    for _, a, b in meta["pairs"]:  # the same conditions on both sides, only the controller differs
        ca, cb = rows[a]["case"], rows[b]["case"]
        assert ca["controller"] == "asmc" and cb["controller"] == "asmc_fixed"
        assert {**ca, "controller": None} == {**cb, "controller": None}
    assert (out / "compare.png").stat().st_size > 5_000 and "Wilcoxon" in (out / "compare.md").read_text()


@pytest.mark.heavy  # started first under xdist (tests/conftest.py)
@pytest.mark.slow
def test_worker_killed_mid_campaign_flight_retried_every_row_once_mission_case_report(tmp_path):
    """SIGKILL of a worker process (no nanny to restart it) while it flies: the scheduler re-runs
    its flight on the other worker (allowed-failures), the campaign completes, every row once.
    One of the flights is a mission file; re-flown alone with --case it gives the same row and a
    .tlog that ``ground_station report`` reads."""
    from distributed import Client

    spec = tmp_path / "six.toml"
    spec.write_text('seed = 5\n[[group]]\nname = "m"\n[group.set]\ntrajectory = "square"\nsegment_s = 1.0\n'
                    '[group.grid]\nmass_kg = [0.3, 0.6, 0.9, 1.2, 1.5]\n[[group]]\nname = "hop"\n'
                    '[group.set]\ntrajectory = "ground_station/missions/hop.waypoints"\n')
    want = {case_id(c) for c in expand_spec(load_spec(spec))}
    out = tmp_path / "out"
    with _dask_cluster(tmp_path, 2, nanny=False) as addr, Client(addr, timeout="30s") as c:
        pids = c.run(os.getpid)  # worker address -> its process id
        camp = subprocess.Popen([sys.executable, "-m", "sitl.campaign", str(spec), "--out", str(out),
                                 "--scheduler", addr, "--quiet"], cwd=ROOT, env=ENV,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            victim = None
            t_end = time.monotonic() + 120
            while victim is None and time.monotonic() < t_end and camp.poll() is None:
                snapshot = c.processing()  # one snapshot: the victim and the flight it is flying
                busy = [w for w, keys in snapshot.items() if keys]
                if len(read_rows(out / "results.jsonl")) >= 1 and busy:
                    victim = busy[0]
                    flight = snapshot[victim]
                    assert flight
                    os.kill(pids[victim], signal.SIGKILL)
                time.sleep(0.02)
            assert victim is not None, "no worker was flying while flights were left"
            _, err = camp.communicate(timeout=180)
        finally:
            if camp.poll() is None:
                camp.kill()
                camp.wait()
        assert camp.returncode == 0, err
        assert len(c.scheduler_info()["workers"]) == 1  # the killed worker stayed dead
    rows = read_rows(out / "results.jsonl")
    assert sorted(r["id"] for r in rows) == sorted(want)  # every flight, each exactly once
    assert all(r["status"] == "ok" and r["completed"] and not r["diverged"] for r in rows)
    assert {f"flight-{r['id']}" for r in rows} >= set(flight)  # the killed flight too, re-flown
    hop = next(r for r in rows if r["group"] == "hop")
    assert hop["items_reached"] == [1, 2, 3] and 0 < hop["peak_error_m"]["3d"] < 0.1
    r = _run("sitl.sim", "--case", str(out), hop["id"], "--out", str(tmp_path / "hop"), "--json")
    assert r.returncode == 0, r.stderr
    assert _without_wall(json.loads(r.stdout.strip().splitlines()[-1])) == _without_wall(hop)
    rep = _run("ground_station", "report", str(tmp_path / "hop" / "flight.tlog"), "--out",
               str(tmp_path / "rep"))
    assert rep.returncode == 0, rep.stderr
    s = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert s["completed"] is True and s["mission_items"] == 4
    assert abs(s["tracking_error"]["max_m"] - hop["peak_error_m"]["3d"]) < 0.01
