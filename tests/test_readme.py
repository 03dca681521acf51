"""The README's worked example runs as printed (from a scratch folder: it writes schedule.csv)."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_worked_example_runs_and_prints_what_its_comments_say(tmp_path, monkeypatch, capsys):
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Worked example\s+```python\n(.*?)```", text, re.S).group(1)
    imports = [line for line in block.splitlines() if line.startswith(("import ", "from "))]
    assert len(imports) <= 3, imports  # two or three imports
    monkeypatch.chdir(tmp_path)
    exec(compile(block, "README.md", "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    paper_time, paper_peak = (float(v) for v in lines[0].split())
    assert round(paper_time, 2) == 66.86 and round(paper_peak / 1e3, 1) == 154.1
    optimum_time, passed = lines[1].split()
    assert round(float(optimum_time), 2) == 49.09 and passed == "True"
    assert (tmp_path / "schedule.csv").read_text().startswith("t_s,engine_rpm,drum_speed_rad_s")
