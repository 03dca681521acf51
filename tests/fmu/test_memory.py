"""Both FMUs' binaries under valgrind through every FMI call they are driven by (tests/fmu/memory_harness.c): no
memory error, nothing in use at exit, the same outputs after fmi2Reset. Slow; skips without valgrind."""
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

from controllers.actuators import HYDRAULIC
from dynamics import ccache

from .test_plc import GAINS, TICK_S, _drive

pytestmark = pytest.mark.slow


def _compiled(fmu: Path, folder: Path, compiler: str, names: tuple[str, str]) -> tuple[Path, str, list[str]]:
    """The FMU's binary built again from its sources/ with debug information, its GUID and the value references of
    two Real variables."""
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    description = (folder / "modelDescription.xml").read_text()
    guid = re.search(r'guid="([^"]+)"', description).group(1)
    compiled = [folder / "sources" / name for name in re.findall(r'<File name="([^"]+)"/>', description)]
    references = [re.search(rf'name="{re.escape(name)}" valueReference="(\d+)"', description).group(1)
                  for name in names]
    binary = folder / "model.so"
    subprocess.run([compiler, "-g", "-O1", "-shared", "-fPIC", *map(str, compiled), "-lm", "-o", str(binary)],
                   check=True, capture_output=True)
    return binary, guid, references


@pytest.mark.parametrize("which", ["bridge", "plc"])
def test_no_memory_error_or_leak(bridge_fmu, tmp_path, which):
    valgrind, compiler = shutil.which("valgrind"), ccache.find_compiler()
    if valgrind is None or compiler is None:
        pytest.skip("needs valgrind and a C compiler")
    if which == "bridge":
        fmu, step, start, names = bridge_fmu, "0.01", "0.0", ("span_angle_rad", "cable_tension_N")
    else:
        from fmu import build_plc

        fmu, step, start = build_plc(_drive(HYDRAULIC, GAINS), tmp_path), str(TICK_S), "-0.05"
        names = ("drum_speed_command_rad_s", "engine_rpm_command")
    binary, guid, references = _compiled(fmu, tmp_path / which, compiler.path, names)
    harness = tmp_path / "harness"
    subprocess.run([compiler.path, "-g", "-O0", f"-I{tmp_path / which / 'sources'}",
                    str(Path(__file__).with_name("memory_harness.c")), "-ldl", "-o", str(harness)],
                   check=True, capture_output=True)
    run = subprocess.run([valgrind, "--leak-check=full", "--error-exitcode=9", str(harness), str(binary), guid, step,
                          "200", start, *references], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "in use at exit: 0 bytes in 0 blocks" in run.stderr and "ERROR SUMMARY: 0 errors" in run.stderr
    outputs = re.findall(r"round \d pass \d: (.*)", run.stdout)
    # after a reset and in a new instance the same run (the bridge's span angle and tension after 2 s; the PLC's
    # command, which its readings left at 0, lands at once: a memory check, its loop is test_plc's)
    assert len(outputs) == 4 and len(set(outputs)) == 1, run.stdout
    assert run.stdout.count("but the FMU is at t =") == 4  # each refused step logged
