"""The study on shortened trajectories writes valid results.json, results.md and figures."""

import json

import pytest

from sitl import study

pytestmark = pytest.mark.slow  # starts processes / flies whole missions (make test-fast skips it)


@pytest.mark.heavy(150)  # CPU s, on two processes; started first under xdist (tests/conftest.py)
def test_quick_study_writes_results(tmp_path):
    assert study.main(["--out", str(tmp_path), "--quick"]) == 0
    doc = json.loads((tmp_path / "results.json").read_text())
    cases = doc["cases"]
    assert len(cases) >= 30
    need = {"controller", "trajectory", "mass_kg", "wind_n", "peak_error_m", "rms_error_m",
            "peak_attitude_error_rad", "peak_rotor_speed_rad_s", "saturated", "control_tv_per_s",
            "thesis_claim", "verdict"}
    for c in cases:
        assert need <= set(c), need - set(c)
        assert set(c["peak_error_m"]) == {"x", "y", "z"}
        assert set(c["control_tv_per_s"]) == {"U1", "U2", "U3", "U4"}
        assert c["controller"] in ("smc", "asmc_thesis", "asmc", "asmc_fixed")
        assert c["trajectory"] in ("thesis", "aggressive", "square")
        assert c["peak_rotor_speed_rad_s"] <= c["rotor_speed_limit_rad_s"] + 1e-9
    assert {c["mass_kg"] for c in cases} >= {0.1, 0.5, 1.0, 3.0, 6.0}
    for png in ("open_loop.png", "asmc_tracking.png", "control_signals.png", "mass_sweep.png",
                "wind.png", "smc_mass_mismatch.png", "square.png", "aggressive.png"):
        assert (tmp_path / png).stat().st_size > 10_000, png
    assert "Thesis study results" in (tmp_path / "results.md").read_text()
    # the issues' floors, judged by the study itself (shortened trajectories here)
    asmc = [c for c in cases if c["controller"] == "asmc" and c["trajectory"] == "thesis"
            and c["model"] == "rigid"]
    assert {(c["mass_kg"], tuple(c["wind_n"])) for c in asmc} == {
        (m, w) for m in study.MASSES_KG for w in study.WINDS_N}
    fixed = [c for c in cases if c["controller"] == "asmc_fixed"]
    assert {(c["mass_kg"], tuple(c["wind_n"])) for c in fixed} == {
        (m, w) for m in study.MASSES_KG for w in study.WINDS_N if any(w)}
    floors = doc["summary"]["floors_met"]
    assert floors == {"asmc_peak": True, "asmc_fixed": True, "tv_ratio": True, "rotor_limit": True}, \
        doc["summary"]["lines"]
    assert all(max(c["peak_error_m"].values()) <= 0.02 for c in asmc)
    assert all(c["verdict"].startswith("meets") for c in asmc + fixed)
    # A/B: the three controllers on the same flights (the thesis ASMC's own: thesis plant, 1 kHz)
    assert (tmp_path / "ab.png").stat().st_size > 10_000
    assert "## A/B" in (tmp_path / "results.md").read_text()
    thesis_plant = [e for e in doc["ab"] if e["plant"].startswith("thesis plant")]
    assert [e["mass_kg"] for e in thesis_plant] == list(study.MASSES_KG)
    for e in thesis_plant:
        assert all(e[c] is not None for c in study.AB_CONTROLLERS), e
        assert e["asmc"]["3d"] < 0.02, e
        if e["mass_kg"] > 0.1:  # away from the thesis laws' design mass the project ASMC beats both
            assert e["asmc"]["3d"] < min(e["smc"]["3d"], e["asmc_thesis"]["3d"]), e
    rigid = [e for e in doc["ab"] if e["plant"].startswith("rigid plant")]
    assert all(e["smc"] is not None and e["asmc"] is not None and e["asmc_thesis"] is None for e in rigid)
