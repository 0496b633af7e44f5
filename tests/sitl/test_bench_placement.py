"""The lockstep pair's CPU placement (``python -m sitl --cpu``) and the benchmark's round
statistics (``sitl.bench``): the parts that need no flight (cheap, no timing asserted)."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import pytest

from sitl import bench
from sitl.__main__ import _option_problem, _pin, build_arg_parser, idlest_cpu


def _args(*argv: str) -> argparse.Namespace:
    return build_arg_parser().parse_args(list(argv))


def test_option_problem_accepts_the_placements_and_refuses_others():
    for cpu in ("auto", "split", "none"):
        assert _option_problem(_args("--cpu", cpu)) is None
    assert "expected auto, split, none" in _option_problem(_args("--cpu", "both"))


def test_split_puts_firmware_and_plant_on_different_cpus_and_auto_on_one():
    cpus = sorted(os.sched_getaffinity(0))  # Linux, 2+ CPUs (the project's machines)
    assert len(cpus) >= 2
    kids = [subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"]) for _ in range(2)]
    try:
        pids = [k.pid for k in kids]
        where = _pin(_args("--speedup", "max", "--cpu", "split"), pids)
        assert where == f"firmware on CPU {cpus[0]}, plant on CPU {cpus[-1]}"
        assert [os.sched_getaffinity(p) for p in pids] == [{cpus[0]}, {cpus[-1]}]
        where = _pin(_args("--speedup", "max", "--cpu", "auto"), pids)
        got = [os.sched_getaffinity(p) for p in pids]
        assert got[0] == got[1] and len(got[0]) == 1 and where == f"both on CPU {min(got[0])}"
        assert _pin(_args("--speedup", "1", "--cpu", "split"), pids) is None  # paced: left alone
    finally:
        for k in kids:
            k.kill()
            k.wait()


def test_bench_placements_match_the_launcher():
    cpus = sorted(os.sched_getaffinity(0))
    fw, pl = bench._placement("auto")
    assert fw == pl and fw in cpus
    assert bench._placement("split") == (cpus[0], cpus[-1])
    assert bench._placement("none") == (None, None)
    assert bench._placements("auto, split,none") == ["auto", "split", "none"]
    assert bench._placements("auto,sideways") is None
    assert bench._placements("") is None


def test_round_statistics_are_medians_and_quartiles_per_key():
    rounds = [{"raw_rtf": v, "cpu_ratio": 1.0 / v, "reached": [1]} for v in (4.0, 1.0, 3.0, 2.0, 5.0)]
    q1, med, q3 = bench._quartiles(rounds, "raw_rtf")
    assert (q1, med, q3) == (2.0, 3.0, 4.0)
    out = bench._summary(rounds)
    assert out["raw_rtf"] == 3.0 and out["cpu_ratio"] == pytest.approx(1.0 / 3.0)
    assert out["iqr"]["raw_rtf"] == [2.0, 4.0]
    assert out["reached"] == [1]  # not a number: the last round's
    assert bench._quartiles([{"raw_rtf": None}], "raw_rtf") is None
    assert bench._quartiles([{"raw_rtf": 7.0}], "raw_rtf") == (7.0, 7.0, 7.0)
    # a last round without /proc figures keeps the median of the rounds that have them
    gap = [{"cpu_ratio": 0.5}, {"cpu_ratio": 0.7}, {"cpu_ratio": None}]
    assert bench._summary(gap)["cpu_ratio"] == pytest.approx(0.6)


def test_bench_refuses_a_bad_placement_and_repeat(capsys):
    assert bench.main(["--cpu", "sideways"]) == 2
    assert "--cpu 'sideways'" in capsys.readouterr().err
    assert bench.main(["--repeat", "0"]) == 2


def test_stage_table_per_step_and_per_call_largest_first():
    from sitl.bench_stages import _HOOK, stage_table

    compile(_HOOK, "sitecustomize.py", "exec")  # the hook the children import is valid Python
    acc = {"stack.step": [400, 0.04], "tm.due": [50, 0.001], "never": [0, 0.0]}
    rows = stage_table(acc, "stack.step")
    assert [r[0] for r in rows] == ["stack.step", "tm.due"]
    assert rows[0][2] == pytest.approx(100.0) and rows[1][2] == pytest.approx(2.5)  # us per step
    assert rows[1][3] == pytest.approx(20.0)  # us per call
    assert stage_table({}, "stack.step") == []


def test_idlest_cpu_takes_the_idler_and_the_last_on_a_tie_or_without_data():
    def reads(*samples):
        it = iter(samples)
        return lambda: next(it)

    nap = lambda _s: None  # noqa: E731
    assert idlest_cpu([0, 1], read=reads({0: 100, 1: 100}, {0: 115, 1: 103}), sleep=nap) == 0
    assert idlest_cpu([0, 1], read=reads({0: 100, 1: 100}, {0: 103, 1: 115}), sleep=nap) == 1
    assert idlest_cpu([0, 1], read=reads({0: 0, 1: 0}, {0: 9, 1: 9}), sleep=nap) == 1  # tie: the last
    assert idlest_cpu([0, 1], read=reads({}, {}), sleep=nap) == 1  # no /proc/stat
    assert idlest_cpu([0, 1, 2], read=reads({0: 0, 1: 0, 2: 0}, {0: 2, 1: 8, 2: 8}), sleep=nap) == 2
