"""The sensitivity study end to end (tiny samples, serial): its output contract, and resuming an
interrupted run from its checkpoint."""
import json

from robustness.cases import OUTPUTS
from studies import sensitivity

TINY = ["--serial", "--sobol-samples", "4", "--morris-trajectories", "2", "--mc-samples", "6", "--resolve-top", "1"]


def test_interrupted_study_resumes_and_writes_the_contract(tmp_path, monkeypatch):
    out = tmp_path / "sensitivity"
    checkpoint = tmp_path / "sensitivity.checkpoint"

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:  # interrupted after the baseline's local sweep
        patch.setattr(sensitivity, "global_and_monte_carlo", interrupt)
        assert sensitivity.main(TINY + ["--out", str(out)]) == 130  # Ctrl-C: nothing written, checkpoint kept
    assert not out.exists() and not list(tmp_path.glob(".sensitivity-*"))
    written = (checkpoint / "local_baseline_1400rpm.jsonl").read_text().splitlines()
    assert len(written) == 1 + 70  # header + 33 parameters × 2 + the step check's 4

    assert sensitivity.main(TINY + ["--out", str(out)]) == 0
    assert not checkpoint.exists()  # removed on success
    summary = json.loads((out / "summary.json").read_text())
    assert summary["timing"]["local_baseline_1400rpm"]["resumed"] == 70
    assert summary["seed"] == sensitivity.SEED
    assert set(summary["local"]) == {"baseline_1400rpm", "min_time_optimum"}
    for case in summary["local"].values():
        assert set(case) == set(OUTPUTS) and "k_c" in case["lowering_time_s"] and "phi0" not in case["peak_tension_N"]
    assert set(summary["sobol"]) == set(summary["monte_carlo"]) == {"baseline_1400rpm", "min_time_open_loop"}
    index = summary["sobol"]["baseline_1400rpm"]["min_tension_N"]["k_c"]
    assert set(index) == {"S1", "S1_conf", "ST", "ST_conf"}
    for mc in summary["monte_carlo"].values():
        assert mc["samples"] == 6 and {"p_tension_exceeded", "p_slack", "p_overrun"} <= set(mc)
        assert 0.0 <= mc["p_overrun"] <= 1.0 and len(mc["p_overrun_ci"]) == 2
    assert summary["local_agreement"]["comparison"][0]["agree"]
    assert "min_time_damping_controller" in summary["pending_cases"]
    report = (out / "report.md").read_text()
    assert "not run: give --with-controller" in report and "## What matters most" in report
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 4 + 2 + 2  # tornado per output, Sobol bars and histograms per case
    for png in pngs:
        assert f"]({png})" in report


def test_bad_schedule_file_exits_before_any_work(tmp_path):
    (tmp_path / "s.json").write_text("{}")
    assert sensitivity.main(["--serial", "--schedule", str(tmp_path / "s.json"), "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()
