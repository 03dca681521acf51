"""The baseline study end to end: its output contract, the model variants it runs, and bad input or a failed
computation that writes nothing and ends with its exit code."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from dynamics import DEFAULT_VARIANT, PAPER_VARIANT, ComputationError, ModelVariant, ParameterError
from studies import paper_baseline

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "paper_baseline"
    assert paper_baseline.main(["--out", str(out)]) == 0
    return out


def test_study_writes_the_contract(written):
    summary = json.loads((written / "summary.json").read_text())
    assert set(summary) >= {"transmission_ratio", "cases", "fit"}
    assert [c["rpm"] for c in summary["cases"]] == [float(n) for n in range(900, 1801, 100)]
    for case in summary["cases"]:
        assert set(case) >= {"rpm", "lowering_time_s", "peak_tension_N", "min_tension_N", "end_tension_N"}
    assert set(summary["fit"]) == {"coefficient", "exponent"}
    assert set(summary["variants"]) == {"paper", "consistent", "consistent_unilateral"}
    report = (written / "report.md").read_text()
    for png in sorted(written.glob("*.png")):
        assert f"]({png.name})" in report
    assert len(list(written.glob("fig*.png"))) == 6


def test_each_variant_is_the_model_variant_it_names(written):
    variants = json.loads((written / "summary.json").read_text())["variants"]
    expected = {"paper": PAPER_VARIANT, "consistent": ModelVariant("consistent", unilateral=False),
                "consistent_unilateral": DEFAULT_VARIANT}
    for name, variant in expected.items():
        assert ModelVariant.from_dict({k: variants[name][k] for k in ("cable", "unilateral")}) == variant, name
    assert variants["paper"]["cases"] == json.loads((written / "summary.json").read_text())["cases"]


def test_bad_parameter_file_exits_with_code_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters]\nm_b = -3\n")
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, str(ROOT / "studies" / "paper_baseline.py"), "--params", str(bad),
                             "--out", str(out)], capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.startswith("error: ") and "m_b [kg]" in result.stderr and "Traceback" not in result.stderr
    assert not out.exists() and not list(tmp_path.glob(".out-*"))


def test_parse_raises_the_parameter_error_instead_of_exiting(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[parameters]\nm_b = -3\n")
    with pytest.raises(ParameterError, match=r"m_b \[kg\]"):
        paper_baseline.parse(["--params", str(bad)])


def test_a_failed_computation_exits_with_code_3_and_writes_nothing(tmp_path, monkeypatch, capsys):
    def fail(config):
        raise ComputationError("integrator failed (status -3)")

    monkeypatch.setattr(paper_baseline, "run", fail)
    out = tmp_path / "out"
    assert paper_baseline.main(["--out", str(out)]) == 3
    assert "error: integrator failed" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".out-*"))


@pytest.mark.parametrize("path", ["studies/paper_baseline.py", "studies/reports/paper_baseline.py"])
def test_study_files_stay_thin(path):
    text = (ROOT / path).read_text()
    assert len(text.splitlines()) <= 200 and "sys.path" not in text
