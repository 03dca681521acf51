"""The damping study end to end on one rpm: its output contract and bad input."""
import json
import subprocess
import sys
from pathlib import Path

from studies import damping

ROOT = Path(__file__).resolve().parents[2]


def test_study_writes_the_contract(tmp_path):
    out = tmp_path / "damping"
    assert damping.main(["--rpm", "1400", "--no-robustness", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    keys = {"rpm", "actuator", "controller", "decay_time_s", "lowering_time_s", "peak_tension_N", "min_tension_N",
            "tension_swing_15s_N"}
    assert summary["cases"] and all(keys <= set(c) for c in summary["cases"])
    assert {c["controller"] for c in summary["cases"]} == {"none", "zvd", "feedback", "zvd+feedback"}
    assert {m["mode"] for m in summary["modes"]} >= {"span/cable", "chassis pitch", "front axle", "rear outrigger"}
    report = (out / "report.md").read_text()
    for png in out.glob("*.png"):
        assert f"]({png.name})" in report


def test_bad_rpm_exits_nonzero_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, str(ROOT / "studies" / "damping.py"), "--rpm", "2500", "--out", str(out)],
                            capture_output=True, text=True)
    assert result.returncode == 2 and "(0, 2100]" in result.stderr
    assert not out.exists()
