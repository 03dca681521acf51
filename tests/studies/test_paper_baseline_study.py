"""The baseline study end to end: its output contract, and bad input that writes nothing."""
import json
import subprocess
import sys
from pathlib import Path

from studies import paper_baseline

ROOT = Path(__file__).resolve().parents[2]


def test_study_writes_the_contract(tmp_path):
    out = tmp_path / "paper_baseline"
    assert paper_baseline.main(["--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= {"transmission_ratio", "cases", "fit"}
    assert [c["rpm"] for c in summary["cases"]] == [float(n) for n in range(900, 1801, 100)]
    for case in summary["cases"]:
        assert set(case) >= {"rpm", "lowering_time_s", "peak_tension_N", "min_tension_N", "end_tension_N"}
    assert set(summary["fit"]) == {"coefficient", "exponent"}
    assert set(summary["variants"]) == {"paper", "consistent", "consistent_unilateral"}
    report = (out / "report.md").read_text()
    for png in sorted(out.glob("*.png")):
        assert f"]({png.name})" in report
    assert len(list(out.glob("fig*.png"))) == 6


def test_bad_parameter_file_exits_nonzero_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters]\nm_b = -3\n")
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, str(ROOT / "studies" / "paper_baseline.py"), "--params", str(bad),
                             "--out", str(out)], capture_output=True, text=True)
    assert result.returncode != 0
    assert "m_b [kg]" in result.stderr
    assert not out.exists() and not list(tmp_path.glob(".out-*"))
