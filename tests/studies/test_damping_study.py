"""The damping study end to end on one rpm: its output contract and bad input."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from studies import damping

ROOT = Path(__file__).resolve().parents[2]


# 1800 rpm: the paper's top speed, the shortest lowering to simulate, and a run without the design rpm (its
# figures from its own design); 1400 rpm, the design rpm itself, is slow
@pytest.mark.parametrize("rpm", ["1800", pytest.param("1400", marks=pytest.mark.slow)])
def test_study_writes_the_contract(tmp_path, rpm):
    out = tmp_path / "damping"
    assert damping.main(["--rpm", rpm, "--no-robustness", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    keys = {"rpm", "actuator", "controller", "decay_time_s", "lowering_time_s", "peak_tension_N", "min_tension_N",
            "tension_swing_15s_N", "slack"}
    assert summary["cases"] and all(keys <= set(c) for c in summary["cases"])
    assert {c["controller"] for c in summary["cases"]} == {"none", "zvd", "feedback", "zvd+feedback"}
    assert {m["mode"] for m in summary["modes"]} >= {"span/cable", "chassis pitch", "front axle", "rear outrigger"}
    mode_keys = {"omega_rad", "mode", "frequency_hz", "damping_ratio", "energy_share"}
    assert all(set(m) == mode_keys for m in summary["modes"])
    assert summary["designs"] and all(set(d["open_loop_span"]) == mode_keys for d in summary["designs"])
    assert min(d["omega_rad"] for d in summary["designs"]) == 0.19  # the default bridge's lowest design angle
    assert summary["robustness"] == []
    report = (out / "report.md").read_text()
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 3
    for png in pngs:
        assert f"]({png.name})" in report


def test_bad_rpm_exits_nonzero_and_writes_nothing(tmp_path):
    """Run as a script (no sys.path set up by the caller): a bad --rpm is refused with exit code 2."""
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, str(ROOT / "studies" / "damping.py"), "--rpm", "2500", "--out", str(out)],
                            capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 2 and "(0, 2100]" in result.stderr
    assert not out.exists()


def test_robustness_needs_the_design_rpm(tmp_path):
    out = tmp_path / "out"
    try:
        damping.parse(["--rpm", "900", "--out", str(out)])
    except SystemExit as exc:
        assert exc.code == 2
    else:
        raise AssertionError("parse accepted robustness cases without the 1400-rpm design")
    assert damping.parse(["--rpm", "900", "--no-robustness", "--out", str(out)]).robustness is False
    assert not out.exists()


def test_bad_parameter_file_exits_2_with_its_message(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters]\nk_c = -1.0\n")
    out = tmp_path / "out"
    assert damping.main(["--params", str(bad), "--rpm", "1400", "--no-robustness", "--out", str(out)]) == 2
    assert "k_c" in capsys.readouterr().err
    assert not out.exists()
