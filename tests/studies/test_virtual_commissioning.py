"""`make fmu` (studies/virtual_commissioning.py): its output contract, and a build without a C compiler that says
so."""
import json
import tempfile

import pytest

from dynamics import ccache, compiled
from dynamics.errors import SimulationError


def test_without_a_compiler_the_build_says_so(tmp_path, monkeypatch):
    from fmu import build_bridge

    monkeypatch.setattr(ccache, "find_compiler", lambda: None)
    monkeypatch.setenv(ccache.CACHE_ENV, str(tmp_path / "empty cache"))
    with pytest.raises(SimulationError, match="compiling tmm3m_bridge needs a C compiler, but none of"):
        build_bridge(tmp_path)
    assert not (tmp_path / "tmm3m_bridge.fmu").exists()
    from studies.virtual_commissioning import main

    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    assert main(["--out", str(tmp_path / "fmu")]) == 3  # make fmu: a failed computation, nothing written
    assert not (tmp_path / "fmu").exists() and not list(scratch.iterdir())


@pytest.mark.slow
def test_make_fmu_writes_both_fmus_and_their_checks(tmp_path):
    pytest.importorskip("fmpy")
    if not compiled.available():
        pytest.skip("the FMUs' binaries need a C compiler")
    from studies.virtual_commissioning import main

    out = tmp_path / "fmu"
    assert main(["--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} >= {"tmm3m_bridge.fmu", "tmm3m_plc.fmu", "summary.json", "report.md"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["validation"] == {"tmm3m_bridge.fmu": [], "tmm3m_plc.fmu": []}
    times = summary["paper_lowering"]["lowering_time_s"]
    assert abs(times["fmu"] - times["simulator"]) <= 1e-6 * times["simulator"]
    loop = summary["closed_loop"]
    assert loop["landed"] and abs(loop["stop_time_s"]["fmu"] - loop["stop_time_s"]["python"]) <= 0.005 + 1e-9
    assert abs(loop["landing_error_rad"]["fmu"] - loop["landing_error_rad"]["python"]) <= 1e-6
