"""C compilation of the simulator's native code, and the on-disk cache of the compiled libraries.

A library is built from C sources (the hand-written DOP853 driver, or CasADi-generated model code) with
the first of $CC, cc, gcc, clang on PATH and `FLAGS` (at another of `OPTIMISATIONS` where asked), and kept in the
cache folder: $TMM3M_CACHE_DIR, else $XDG_CACHE_HOME/tmm3m-lowering, else ~/.cache/tmm3m-lowering. A library's
file name carries a hash of its sources and flags, a hash of the compiler (its path and version line) and a hash
of its own bytes:

    <stem>-<sources hash>-<compiler hash>-<content hash>.so

so that a cached library is found again by any process (Dask workers, tests, later sessions), is never
loaded for other sources, and a damaged file (its bytes no longer match its name) is deleted and rebuilt
rather than loaded. A library is compiled in a temporary folder inside the cache folder and moved into
place with one rename, so no process ever sees a half-written file; processes that ask for the same library at
once take turns on a lock file beside it (`.<stem>-<sources hash>-<compiler hash>.lock`), so it is built once.
Without a compiler, a library built earlier for the same sources and flags (by any compiler) is still used. If
the cache folder cannot be written, the library is built in a temporary folder removed at exit.
"""
from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from .errors import SimulationError

CACHE_ENV = "TMM3M_CACHE_DIR"
# -fvisibility=hidden: only the functions marked for export (the driver's entry point, CasADi's functions with
# GCC_HASCLASSVISIBILITY) are visible, so calls between the other functions are direct, not through the PLT.
# -fno-math-errno: sqrt is the processor's instruction, not a call that may set errno (nothing reads errno; the
# same correctly rounded values; 1.4 % fewer instructions in a sweep's task). No -ffast-math: the driver relies
# on IEEE NaN and infinity checks, and results would change.
FLAGS: tuple[str, ...] = ("-O3", "-fno-math-errno", "-fPIC", "-shared", "-fvisibility=hidden",
                          "-DGCC_HASCLASSVISIBILITY")
#: The optimisation levels a library may be built at instead of FLAGS' own (its first flag).
OPTIMISATIONS = ("-O0", "-O1", "-O2", "-O3", "-Os")
_HASH_DIGITS = 16


@dataclass(frozen=True)
class Compiler:
    """A C compiler found on PATH.

    Parameters
    ----------
    path : str
        Its resolved path.
    version : str
        The first line of its ``--version`` output.
    """

    path: str
    version: str

    @property
    def key(self) -> str:
        """A hash of the compiler's path and version, for library file names."""
        return _digest(f"{self.path}\n{self.version}".encode())


@lru_cache(maxsize=1)
def find_compiler() -> Compiler | None:
    """The first of $CC, cc, gcc, clang on PATH (looked up once per process), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        found = shutil.which(name) if name else None
        if found:
            run = subprocess.run([found, "--version"], capture_output=True, text=True)
            lines = run.stdout.splitlines() or [""]
            return Compiler(os.path.realpath(found), lines[0].strip())
    return None


def cache_folder() -> Path:
    """The folder of the compiled libraries: $TMM3M_CACHE_DIR, $XDG_CACHE_HOME/tmm3m-lowering or
    ~/.cache/tmm3m-lowering."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "tmm3m-lowering"


def library(stem: str, sources: dict[str, str], headers: dict[str, str] | None = None,
            optimisation: str | None = None) -> Path:
    """A shared library compiled from C sources, taken from the disk cache or compiled into it.

    Parameters
    ----------
    stem : str
        The library's name stem (letters, digits, underscores).
    sources : dict of str to str
        C file names (as they are compiled, in order) to their text.
    headers : dict of str to str or None
        Files the sources include (written beside them, not compiled on their own), names to text.
    optimisation : str or None
        An `OPTIMISATIONS` level instead of FLAGS' own (None: FLAGS as they are).

    Returns
    -------
    Path
        The library's file, complete and verified.

    Raises
    ------
    SimulationError
        If the library is not cached and no C compiler is found, or the compile fails.
    """
    headers = headers or {}
    flags = _flags(optimisation)
    key = [*flags, *(f"{name}\0{text}" for name, text in sources.items())]
    key += [f"include {name}\0{text}" for name, text in headers.items()]  # none: the key of before
    return cached_build(stem, key, ".so", lambda compiler, scratch: _compile(compiler, stem, sources, scratch,
                                                                             headers, flags))


def _flags(optimisation: str | None) -> tuple[str, ...]:
    """FLAGS at an optimisation level (None: as they are); a level not in `OPTIMISATIONS` is refused."""
    if optimisation is None:
        return FLAGS
    if optimisation not in OPTIMISATIONS:
        raise SimulationError(f"optimisation: one of {', '.join(OPTIMISATIONS)}, got {optimisation!r}")
    return (optimisation, *FLAGS[1:])


def cached_build(stem: str, key: list[str], suffix: str, build: Callable[[Compiler, Path], Path]) -> Path:
    """A file built by the C compiler (a library, a program), taken from the disk cache or built into it.

    The cache's rules for every build: named `<stem>-<key hash>-<compiler hash>-<content hash><suffix>`, found
    again by any process, built once at a time (a lock), in a scratch folder and moved into place with one rename;
    without a compiler, one built earlier for the same key by any compiler is used.

    Parameters
    ----------
    stem : str
        The file's name stem.
    key : list of str
        What the file is built from (its sources, flags, libraries): its hash names it.
    suffix : str
        The file's suffix (".so", ".program").
    build : callable
        (compiler, scratch folder) -> the built file, in the scratch folder (SimulationError if it fails).

    Returns
    -------
    Path
        The file, complete and verified.

    Raises
    ------
    SimulationError
        If it is not cached and no C compiler is found, or the build fails.
    """
    source_key = _digest("\0".join(key).encode())
    compiler = find_compiler()
    folder = cache_folder()
    cached = _cached(folder, f"{stem}-{source_key}-{compiler.key if compiler else '*'}-*{suffix}")
    if cached is not None:
        return cached
    if compiler is None:
        raise SimulationError(f"compiling {stem} needs a C compiler, but none of $CC, cc, gcc, clang is on PATH "
                              f"and {folder} holds no build made earlier for these sources")
    with _compiling(folder, f"{stem}-{source_key}-{compiler.key}"):
        cached = _cached(folder, f"{stem}-{source_key}-{compiler.key}-*{suffix}")  # built meanwhile by another
        if cached is not None:
            return cached
        try:
            folder.mkdir(parents=True, exist_ok=True)
            scratch = Path(tempfile.mkdtemp(prefix=f".{stem}-", dir=folder))
        except OSError:  # an unwritable cache: build for this process only
            folder = Path(tempfile.mkdtemp(prefix="tmm3m_native_"))
            atexit.register(shutil.rmtree, folder, True)
            scratch = Path(tempfile.mkdtemp(dir=folder))
        try:
            built = build(compiler, scratch)
            final = folder / f"{stem}-{source_key}-{compiler.key}-{_digest(built.read_bytes())}{suffix}"
            os.replace(built, final)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    return final


@contextlib.contextmanager
def _compiling(folder: Path, key: str):
    """Hold a lock on compiling one library in the cache folder, so that processes asking for it at once (test or
    Dask workers) build it once and the others wait and load it; no lock where the folder or flock is missing."""
    try:
        import fcntl

        lock = folder / f".{key}.lock"
        folder.mkdir(parents=True, exist_ok=True)
        lock.touch()
    except (ImportError, OSError):
        yield
        return
    with open(lock, "a") as handle:  # closing it releases the lock
        fcntl.flock(handle, fcntl.LOCK_EX)
        yield


def casadi_library(stem: str, functions: list, optimisation: str | None = None) -> Path:
    """A shared library of CasADi functions: their generated C code, compiled or taken from the cache.

    Parameters
    ----------
    stem : str
        The library's name stem, also the C file's.
    functions : list of casadi.Function
        The functions (exported under their names, CasADi's C API with casadi_int = long long).
    optimisation : str or None
        An `OPTIMISATIONS` level instead of FLAGS' own (None: FLAGS as they are).

    Returns
    -------
    Path
        The library's file.

    Raises
    ------
    SimulationError
        If the library is not cached and no C compiler is found, or the compile fails.
    """
    return library(stem, {f"{stem}.c": casadi_source(stem, functions)}, optimisation=optimisation)


def casadi_source(stem: str, functions: list) -> str:
    """The C code CasADi generates for functions, as the cache's libraries are built from.

    Parameters
    ----------
    stem : str
        The C file's name stem.
    functions : list of casadi.Function
        The functions (exported under their names, CasADi's C API with casadi_int = long long).

    Returns
    -------
    str
        The C source.
    """
    import casadi as ca

    gen = ca.CodeGenerator(f"{stem}.c", {"casadi_int": "long long int", "casadi_real": "double"})
    for f in functions:
        gen.add(f)
    return gen.dump()


def _compile(compiler: Compiler, stem: str, sources: dict[str, str], folder: Path,
             headers: dict[str, str] | None = None, flags: tuple[str, ...] = FLAGS) -> Path:
    """Compile sources in folder, the headers beside them (relative names, so the output does not depend on the
    folder)."""
    for name, text in {**(headers or {}), **sources}.items():
        (folder / name).write_text(text)
    cmd = [compiler.path, *flags, *sources, "-o", f"{stem}.so", "-lm"]
    result = subprocess.run(cmd, cwd=folder, capture_output=True, text=True)
    if result.returncode != 0:
        raise SimulationError(f"compiling {stem} failed ({' '.join(cmd)}):\n{result.stderr[-2000:]}")
    return folder / f"{stem}.so"


def _cached(folder: Path, pattern: str) -> Path | None:
    """A complete library matching pattern in folder; damaged ones (bytes not matching the name) are deleted."""
    for path in sorted(folder.glob(pattern)) if folder.is_dir() else ():
        try:
            intact = _digest(path.read_bytes()) == path.stem.rsplit("-", 1)[-1]
            if not intact:
                path.unlink()
        except OSError:  # removed meanwhile by another process, or unreadable
            continue
        if intact:
            return path
    return None


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:_HASH_DIGITS]
