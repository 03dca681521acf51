"""The on-disk cache of compiled libraries: found again by another process without a compiler, damaged or
half-written entries rebuilt rather than loaded, a failing compile named."""
import ctypes
import os
import subprocess
import sys

import pytest

from dynamics import ccache
from dynamics.errors import SimulationError

SOURCE = {"seven.c": "__attribute__((visibility(\"default\"))) int seven(void) { return 7; }\n"}


@pytest.fixture
def cache(monkeypatch, tmp_path):
    monkeypatch.setenv(ccache.CACHE_ENV, str(tmp_path))
    return tmp_path


def _seven(path):
    return ctypes.CDLL(str(path)).seven()


def test_a_library_is_compiled_once_and_found_again(cache):
    first = ccache.library("seven", SOURCE)
    assert first.parent == cache and _seven(first) == 7
    assert ccache.library("seven", SOURCE) == first
    other = ccache.library("seven", {"seven.c": SOURCE["seven.c"] + "int eight(void) { return 8; }\n"})
    assert other != first  # other sources, another library
    assert not [p for p in cache.iterdir() if p.name.startswith(".") and p.suffix != ".lock"]  # no scratch left


def test_a_library_at_another_optimisation_level_is_another_library_and_a_bad_level_is_refused(cache):
    default = ccache.library("seven", SOURCE)
    assert ccache.library("seven", SOURCE, optimisation=ccache.FLAGS[0]) == default  # FLAGS' own level: the same
    low = ccache.library("seven", SOURCE, optimisation="-O1")
    assert low != default and _seven(low) == 7
    with pytest.raises(SimulationError, match=r"optimisation: one of -O0, .*, got '-O9'"):
        ccache.library("seven", SOURCE, optimisation="-O9")


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_a_damaged_library_is_rebuilt_not_loaded(cache, damage):
    path = ccache.library("seven", SOURCE)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if damage == "truncated" else b"\x7fELF" + os.urandom(len(data)))
    rebuilt = ccache.library("seven", SOURCE)
    assert rebuilt.read_bytes() == data and _seven(rebuilt) == 7


def test_a_half_written_scratch_folder_is_ignored(cache):
    scratch = cache / ".seven-killed"
    scratch.mkdir()
    (scratch / "seven.so").write_bytes(b"\x7fELF half")
    assert _seven(ccache.library("seven", SOURCE)) == 7


def test_a_failing_compile_is_a_simulation_error(cache):
    with pytest.raises(SimulationError, match="compiling broken failed"):
        ccache.library("broken", {"broken.c": "this is not C\n"})
    assert not list(cache.glob("broken-*.so"))


def test_another_process_without_a_compiler_loads_the_cached_library(cache, tmp_path_factory):
    """A fresh process compiles into the cache; a second one, with no compiler on PATH, simulates with DOP853
    from the cache without touching it."""
    script = ("from dynamics import DEFAULT, PAPER_VARIANT, Simulator, ConstantRpm\n"
              "sim = Simulator(DEFAULT, PAPER_VARIANT)\n"
              "print(sim.method, round(sim.run(ConstantRpm(1400.0)(DEFAULT)).lowering_time_s, 6))\n")
    env = dict(os.environ, **{ccache.CACHE_ENV: str(cache)})
    first = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    files = {p.name: p.stat().st_mtime_ns for p in cache.iterdir()}
    assert first.stdout.split()[0] == "dop853" and any(name.startswith("tmm3m_dop853-") for name in files)
    env.pop("CC", None)
    env["PATH"] = str(tmp_path_factory.mktemp("no_compiler"))
    second = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    assert second.stdout == first.stdout
    assert {p.name: p.stat().st_mtime_ns for p in cache.iterdir()} == files
