"""Benchmarks of the toolkit: `make bench` (`.venv/bin/python bench/run.py` from the repo root).

Each benchmark is a function registered with @benchmark("key"); it returns a dict, stored under that
key in bench/results.json together with a timestamp and the machine it ran on. The file is merged,
not rewritten: only the keys measured in this run change, so benchmarks added by others (e.g. "ocp")
survive a run of the others.

    .venv/bin/python bench/run.py                 # every benchmark
    .venv/bin/python bench/run.py simulation      # just these keys
    .venv/bin/python bench/run.py --repeats 15    # more warm runs per timing (default 7)

Exit status 1 if a benchmark's own check fails (e.g. CasADi and scipy disagree on the lowering time);
results.json is then left as it was.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

RESULTS = ROOT / "bench" / "results.json"


class BenchmarkError(RuntimeError):
    """A benchmark's own consistency check failed."""


Benchmark = Callable[[argparse.Namespace], dict]
BENCHMARKS: dict[str, Benchmark] = {}


def benchmark(key: str) -> Callable[[Benchmark], Benchmark]:
    """Register a benchmark function; its dict is stored under results[key]."""
    def register(fn: Benchmark) -> Benchmark:
        BENCHMARKS[key] = fn
        return fn
    return register


def machine_info() -> dict:
    import casadi
    import numpy
    import scipy
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor() or None,
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "casadi": casadi.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }


def timed(fn: Callable[[], object]) -> tuple[float, object]:
    """Wall time [s] of one call, and its result."""
    t0 = time.perf_counter()
    result = fn()
    return time.perf_counter() - t0, result


def warm_medians(cases: dict[str, Callable[[], object]], repeats: int) -> tuple[dict, dict, dict]:
    """Median and min wall time [s] of `repeats` warm calls of each case, after one warm-up call each.

    The cases are interleaved round by round, so a slow spell of a shared machine hits them alike."""
    results = {name: fn() for name, fn in cases.items()}  # warm-up: builds and caches integrators
    samples: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, fn in cases.items():
            dt, results[name] = timed(fn)
            samples[name].append(dt)
    medians = {name: statistics.median(s) for name, s in samples.items()}
    minima = {name: min(s) for name, s in samples.items()}
    return medians, minima, results


# --- benchmarks -------------------------------------------------------------------------------------

AGREEMENT_S = 1e-4  # CasADi and scipy lowering times must agree to this
TARGET_S = 0.010  # one 1400-rpm lowering in the default configuration (aim 5 ms) ...
TARGET_SPEEDUP = 100.0  # ... and at least 100x scipy's best method in the same run
EVENT_ACCURACY_S = 1e-5  # the default configuration against an rtol-1e-11 CVODES run: the end time
TENSION_ACCURACY = 1e-4  # ... and the tension, as a fraction of its peak

FIRST_CALL = """
import json, os, time
t0 = time.perf_counter()
from dynamics import DEFAULT, PAPER_VARIANT, ConstantRpm, Simulator
t1 = time.perf_counter()
sim = Simulator(DEFAULT, PAPER_VARIANT)
t2 = time.perf_counter()
sim.run(ConstantRpm(1400.0)(DEFAULT))
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "simulator_s": t2 - t1, "first_run_s": t3 - t2, "method": sim.method,
                  "cache_files": len(os.listdir(os.environ["TMM3M_CACHE_DIR"]))}))
"""


def first_calls() -> dict:
    """The compiled integrator's one-off costs, each in a fresh process on an empty disk cache: compiling the
    driver and the model (the first Simulator), then loading them from the cache (the next process)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, TMM3M_CACHE_DIR=cache)
        runs = [json.loads(subprocess.run([sys.executable, "-c", FIRST_CALL], env=env, check=True,
                                          capture_output=True, text=True).stdout) for _ in range(2)]
    return {"compile_s": runs[0]["simulator_s"], "cached_load_s": runs[1]["simulator_s"],
            "first_run_s": runs[1]["first_run_s"], "import_s": runs[1]["import_s"],
            "methods": [r["method"] for r in runs], "cache_files": runs[0]["cache_files"],
            "statistic": "Simulator(DEFAULT, PAPER_VARIANT) in a fresh process on an empty TMM3M_CACHE_DIR "
                         "(compile_s: the C driver and the model compiled), then in a second process (cached_load_s)"}


@benchmark("simulation")
def simulation(args: argparse.Namespace) -> dict:
    """One 1400-rpm constant-speed lowering of the paper's variant: the Simulator (default: the compiled DOP853;
    CVODES variants for comparison) against scipy's solve_ivp of the printed equations
    (dynamics/paper_equations.py) at the same rtol/atol, and the default's accuracy against rtol 1e-11."""
    import numpy as np

    from dynamics.drive import SpeedTable, drum_speed_from_engine_rpm
    from dynamics.model import PAPER_VARIANT
    from dynamics.parameters import DEFAULT
    from dynamics.simulate import TIGHT, SimulationError, Simulator, Tolerances
    from dynamics.paper_equations import simulate_constant_speed

    speed = drum_speed_from_engine_rpm(1400.0, DEFAULT)
    drive = SpeedTable.constant(speed)
    default = Tolerances()
    compiled_s, simulators = timed(lambda: {"casadi": Simulator(DEFAULT, PAPER_VARIANT)})  # what users get
    simulators.update({
        "casadi_adams": Simulator(DEFAULT, PAPER_VARIANT, tolerances=Tolerances(method="adams")),
        "casadi_bdf": Simulator(DEFAULT, PAPER_VARIANT, tolerances=Tolerances(method="bdf")),
        "casadi_tight": Simulator(DEFAULT, PAPER_VARIANT, tolerances=TIGHT),
        "casadi_tight_adams": Simulator(DEFAULT, PAPER_VARIANT, tolerances=Tolerances(
            rtol=TIGHT.rtol, atol=TIGHT.atol, method="adams")),
    })
    jit_compile_s, jit_error = None, None
    try:
        jit_compile_s, simulators["casadi_jit"] = timed(
            lambda: Simulator(DEFAULT, PAPER_VARIANT, tolerances=Tolerances(method="adams", jit=True)))
        simulators["casadi_tight_jit"] = Simulator(
            DEFAULT, PAPER_VARIANT, tolerances=Tolerances(rtol=TIGHT.rtol, atol=TIGHT.atol, method="adams", jit=True))
    except SimulationError as exc:  # no C compiler: report the plain figures only
        jit_error = str(exc)
    medians, minima, trajectories = warm_medians(
        {name: (lambda sim=sim: sim.run(drive)) for name, sim in simulators.items()}, args.repeats)

    scipy_s, scipy_t = {}, {}
    for method in ("LSODA", "BDF", "Radau", "DOP853"):
        dt, result = timed(lambda method=method: simulate_constant_speed(
            DEFAULT, speed, t_end_s=200.0, rtol=default.rtol, atol=default.atol, method=method))
        if result.status != 1 or not len(result.t_events[0]):
            raise BenchmarkError(f"scipy {method} did not reach the end condition: {result.message}")
        scipy_s[method], scipy_t[method] = dt, float(result.t_events[0][0])
    best = min(scipy_s, key=scipy_s.get)

    lowering = {name: tr.lowering_time_s for name, tr in trajectories.items()}
    lowering.update({f"scipy_{m}": t for m, t in scipy_t.items()})
    spread = max(abs(t - scipy_t[best]) for t in lowering.values())
    if spread > AGREEMENT_S:
        raise BenchmarkError(f"lowering times disagree by {spread:.2e} s > {AGREEMENT_S:g} s: {lowering}")
    reference = Simulator(DEFAULT, PAPER_VARIANT, tolerances=Tolerances(rtol=1e-11, atol=1e-13, method="adams")).run(drive)
    errors = {}
    for name, tr in trajectories.items():
        n = min(tr.t_s.size, reference.t_s.size) - 1
        errors[name] = {"event_s": tr.lowering_time_s - reference.lowering_time_s,
                        "tension_of_peak": float(np.max(np.abs(tr.tension_N[:n] - reference.tension_N[:n]))
                                                 / reference.tension_N.max())}
    if abs(errors["casadi"]["event_s"]) > EVENT_ACCURACY_S or errors["casadi"]["tension_of_peak"] > TENSION_ACCURACY:
        raise BenchmarkError(f"the default configuration is off the rtol-1e-11 reference: {errors['casadi']}")

    return {
        "case": "Simulator(DEFAULT, PAPER_VARIANT).run(SpeedTable.constant(drum_speed_from_engine_rpm(1400, DEFAULT)))"
                " vs dynamics.paper_equations.simulate_constant_speed; static equilibrium to horizontal centroid",
        "casadi_s": medians["casadi"],
        "casadi_config": f"headline = the default configuration: Tolerances() (method={default.method!r} -> "
                         f"{simulators['casadi'].method!r}, rtol {default.rtol:g}, atol {default.atol:g})",
        "casadi_method": simulators["casadi"].method,
        "casadi_adams_s": medians["casadi_adams"],
        "casadi_jit_s": medians.get("casadi_jit"),
        "casadi_bdf_s": medians["casadi_bdf"],
        "casadi_tight_s": medians["casadi_tight"],
        "casadi_tight_adams_s": medians["casadi_tight_adams"],
        "casadi_tight_jit_s": medians.get("casadi_tight_jit"),
        "casadi_min_s": minima,
        "simulator_in_process_s": compiled_s,
        "first_call": first_calls(),
        "jit_compile_s": jit_compile_s,
        "jit_error": jit_error,
        "scipy_s": scipy_s[best],
        "scipy_method": best,
        "scipy_methods_s": scipy_s,
        "speedup": scipy_s[best] / medians["casadi"],
        "speedup_adams": scipy_s[best] / medians["casadi_adams"],
        "speedup_jit": scipy_s[best] / medians["casadi_jit"] if "casadi_jit" in medians else None,
        "adams_over_default": medians["casadi_adams"] / medians["casadi"],
        "target_s": TARGET_S,
        "target_speedup": TARGET_SPEEDUP,
        "targets_met": medians["casadi"] <= TARGET_S and scipy_s[best] / medians["casadi"] >= TARGET_SPEEDUP,
        "tolerances": {"rtol": default.rtol, "atol": default.atol, "output_dt_s": default.output_dt_s,
                       "chunk_s": default.chunk_s, "method": default.method,
                       "tight": {"rtol": TIGHT.rtol, "atol": TIGHT.atol}},
        "lowering_time_s": lowering,
        "lowering_time_spread_s": spread,
        "agreement_required_s": AGREEMENT_S,
        "error_vs_rtol_1e-11": errors,
        "accuracy_required": {"event_s": EVENT_ACCURACY_S, "tension_of_peak": TENSION_ACCURACY},
        "statistic": f"CasADi: median (and min) of {args.repeats} warm runs after one warm-up, variants "
                     "interleaved; scipy: one run of each method (equilibrium solve included), all in this run",
        "repeats": args.repeats,
    }


def print_simulation(r: dict) -> None:
    tol = r["tolerances"]
    print(f"simulation: paper variant, 1400 rpm, rtol {tol['rtol']:g} atol {tol['atol']:g} "
          f"(TIGHT {tol['tight']['rtol']:g}/{tol['tight']['atol']:g}); median of {r['repeats']} warm runs")
    rows = [(f"default {r['casadi_method']} (casadi_s)", r["casadi_s"], "casadi"),
            ("CVODES Adams", r["casadi_adams_s"], "casadi_adams"),
            ("CVODES Adams jit", r["casadi_jit_s"], "casadi_jit"),
            ("CVODES BDF", r["casadi_bdf_s"], "casadi_bdf"),
            ("TIGHT default", r["casadi_tight_s"], "casadi_tight"),
            ("TIGHT CVODES Adams", r["casadi_tight_adams_s"], "casadi_tight_adams"),
            ("TIGHT CVODES Adams jit", r["casadi_tight_jit_s"], "casadi_tight_jit")]
    rows += [(f"scipy {m}" + ("  (scipy_s)" if m == r["scipy_method"] else ""), s, f"scipy_{m}")
             for m, s in r["scipy_methods_s"].items()]
    errors = r["error_vs_rtol_1e-11"]
    for label, seconds, key in rows:
        if seconds is None:
            print(f"  {label:28s}      n/a")
            continue
        error = f"   dT {errors[key]['event_s']:+.1e} s, tension {errors[key]['tension_of_peak']:.1e} of peak" \
            if key in errors else ""
        print(f"  {label:28s} {seconds * 1e3:8.1f} ms   lowering {r['lowering_time_s'][key]:.7f} s{error}")
    first = r["first_call"]
    print(f"  speedup scipy/default {r['speedup']:.0f}x (CVODES Adams {r['speedup_adams']:.0f}x, default "
          f"{r['adams_over_default']:.1f}x faster); targets {r['target_s'] * 1e3:.0f} ms and "
          f"{r['target_speedup']:.0f}x: {'met' if r['targets_met'] else 'NOT met'}")
    print(f"  first call in a fresh process: compile {first['compile_s']:.2f} s, from the disk cache "
          f"{first['cached_load_s'] * 1e3:.0f} ms; lowering times agree to {r['lowering_time_spread_s']:.1e} s")
    if r["jit_error"]:
        print(f"  jit unavailable: {r['jit_error']}")


PRINTERS: dict[str, Callable[[dict], None]] = {"simulation": print_simulation}


COLD_SOLVE = """
import json, time
t0 = time.perf_counter()
from ocp import MinimumTimeLowering
t_import = time.perf_counter()
solution = MinimumTimeLowering().solve()
t_end = time.perf_counter()
print(json.dumps({"cold_s": t_end - t_import, "import_s": t_import - t0, "build_s": solution.collocation.build_time_s,
                  "iterations": solution.iterations, "ipopt_s": solution.solve_time_s,
                  "lowering_time_s": solution.lowering_time_s}))
"""


@benchmark("ocp")
def ocp(args: argparse.Namespace) -> dict:
    """Minimum-time lowering, default limits (rpm_max 1800): cold solve in a fresh process (NLP build and the
    verifying re-simulation included, imports apart); warm re-solves in this one, on the solution's mesh, of a
    neighbouring bridge (span mass +2 %) and of the same one, primal-dual and primal only."""
    import subprocess

    from dynamics import DEFAULT
    from ocp import MinimumTimeLowering

    cold = [json.loads(subprocess.run([sys.executable, "-c", COLD_SOLVE], check=True, capture_output=True,
                                      text=True).stdout) for _ in range(3)]
    problem = MinimumTimeLowering()
    solution = problem.solve()
    fractions = solution.collocation.fractions
    neighbour = problem.with_params(DEFAULT.replace(m_b=1.02 * DEFAULT.m_b))
    transcription = neighbour.transcription(fractions)
    neighbour_problem = neighbour.problem()
    primal_guess = transcription.guess_from_solution(neighbour_problem, solution.collocation)
    cases = {
        "neighbour": lambda: neighbour.solve(warm_start=solution, refine=0, fractions=fractions),
        "same": lambda: problem.solve(warm_start=solution, refine=0),
        "neighbour_primal_only": lambda: transcription.solve(primal_guess, neighbour_problem),
    }
    medians, _, last = warm_medians(cases, max(3, args.repeats // 2))
    cold_reference = neighbour.solve(refine=0, fractions=fractions)
    if not all(last[name].success if name.endswith("only") else last[name].collocation.success for name in cases):
        raise BenchmarkError("a warm re-solve failed")
    if abs(last["neighbour"].collocation.final_time_s - cold_reference.collocation.final_time_s) > 1e-5:
        raise BenchmarkError("the warm re-solve of the neighbour and its cold solve disagree on T")
    peer = rockit_side_by_side()
    return {
        "cold_s": statistics.median(c["cold_s"] for c in cold),
        "import_s": statistics.median(c["import_s"] for c in cold),
        "build_s": statistics.median(c["build_s"] for c in cold),
        "ipopt_cold_s": statistics.median(c["ipopt_s"] for c in cold),
        "iterations": solution.iterations,
        "warm_s": medians["neighbour"],
        "warm_iterations": last["neighbour"].iterations,
        "ipopt_warm_s": last["neighbour"].solve_time_s,
        "warm_same_s": medians["same"],
        "warm_same_iterations": last["same"].iterations,
        "warm_primal_only_ipopt_s": medians["neighbour_primal_only"],
        "warm_primal_only_iterations": last["neighbour_primal_only"].iterations,
        "neighbour_cold_iterations": cold_reference.iterations,
        "lowering_time_s": solution.lowering_time_s,
        "intervals": int(fractions.size),
        "target_cold_s": 1.5,
        "target_warm_s": 0.3,
        "statistic": "median of 3 cold runs, each in a fresh process; warm: median of interleaved runs after a "
                     "warm-up; each includes the re-simulation but neighbour_primal_only (IPOPT alone)",
        "rockit": peer,
    }


def rockit_side_by_side() -> dict:
    """The same problem in rockit timed interleaved with ours (bench/rockit_peer.py), when the optional `bench`
    extra (rockit-meco) is installed; ours must stay ahead on build, warm re-solve and total."""
    import rockit_peer

    if not rockit_peer.available():
        return {"available": False, "how": "pip install -e '.[bench]' (rockit-meco)"}
    result = rockit_peer.side_by_side()
    if not result["all_converged"]:
        raise BenchmarkError("a rockit or ours solve of the side-by-side did not converge")
    ratios = result["ratios"]
    behind = [name for name in ("build", "cold_total", "warm_total") if not ratios[name] > 1.0]
    if behind:
        raise BenchmarkError(f"rockit is ahead of ours on {behind}: {ratios}")
    return {"available": True, **result}


SWEEP_TARGET_PER_S = 300.0  # simulations per second on the 2-worker local cluster
SWEEP_ADAMS_SAMPLES = 200


@benchmark("sweep")
def bench_sweep(args: argparse.Namespace) -> dict:
    """1000 baseline simulations (constant 1400 rpm, consistent unilateral cable, each with its abrupt stop: the
    sensitivity study's task) over the Monte Carlo ranges: as a batch on the default local Dask cluster
    (LocalCluster, 2 worker processes) and serially in this process, same items, same chunks."""
    from analysis import Runner, run_batch, uniform_samples
    from dynamics.parameters import DEFAULT
    from dynamics.simulate import Simulator, Tolerances
    from robustness import FACTORS, item_maker
    from robustness.cases import CaseTask, baseline_case

    samples = 1000
    method = Simulator(DEFAULT).method
    make = item_maker(FACTORS, DEFAULT)
    items = [make(row) for row in uniform_samples(FACTORS, samples, seed=1)]
    task = CaseTask(baseline_case(), DEFAULT)
    t_start = time.perf_counter()
    with Runner() as runner:
        cluster_start_s = time.perf_counter() - t_start
        run_batch(runner, "warm-up", task, items[:8])  # workers import the project and build their integrators
        dask_s, on_dask = timed(lambda: run_batch(runner, "sweep", task, items))
        workers, description = runner.worker_count(), runner.describe()
    task(items[0])  # the same warm-up for this process
    serial_s, serial = timed(lambda: run_batch(Runner("serial"), "sweep", task, items))
    failed = len(on_dask.failures) + len(serial.failures)
    if failed:
        raise BenchmarkError(f"{failed} simulations failed: {(on_dask.failures + serial.failures)[0].error}")
    spread = max(abs(a.outputs["lowering_time_s"] - b.outputs["lowering_time_s"])
                 for a, b in zip(on_dask.records, serial.records))
    if spread > 1e-9:
        raise BenchmarkError(f"Dask and serial lowering times differ by {spread:.2e} s")
    adams = CaseTask(baseline_case(), DEFAULT, Tolerances(method="adams"))  # the integrator without a compiler
    adams(items[0])
    some = items[:SWEEP_ADAMS_SAMPLES]
    adams_s, _ = timed(lambda: run_batch(Runner("serial"), "sweep-adams", adams, some))
    return {
        "samples": samples,
        "method": method,
        "dask_s": dask_s,
        "serial_s": serial_s,
        "dask_sims_per_s": samples / dask_s,
        "serial_sims_per_s": samples / serial_s,
        "serial_adams_sims_per_s": len(some) / adams_s,
        "serial_over_adams": (samples / serial_s) / (len(some) / adams_s),
        "target_sims_per_s": SWEEP_TARGET_PER_S,
        "speedup": serial_s / dask_s,
        "workers": workers,
        "cluster": description,
        "cluster_start_s": cluster_start_s,
        "chunk_size": runner.chunk_size,
        "lowering_time_spread_s": spread,
        "statistic": "one warm run of each (the cluster started and warmed up before timing; cluster_start_s apart); "
                     f"CVODES Adams serially on the first {SWEEP_ADAMS_SAMPLES} items, for the ratio",
    }

def print_generic(key: str, r: dict) -> None:
    print(f"{key}:")
    for name, value in r.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            print(f"  {name:28s} {value:.6g}")


# --- runner -----------------------------------------------------------------------------------------

def load_results(path: Path = RESULTS) -> dict:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise SystemExit(f"{path} is not valid JSON ({exc}); fix or remove it, other benchmarks' results are in it")
    return data if isinstance(data, dict) else {}


def save_results(results: dict, path: Path = RESULTS) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(results, indent=2) + "\n")
    os.replace(tmp, path)


PLC_TARGET_US = 50.0  # the aim for one control step on the target


def _ekf_step_ms(params, compiled: bool = False) -> float:
    """One step of the extended Kalman filter (predict and update with all five readings) [ms], in Python around
    CasADi, or the whole step generated to C."""
    import numpy as np

    from controllers.estimation import ExtendedKalmanFilter
    from dynamics.model import DEFAULT_VARIANT
    from dynamics.simulate import Simulator

    design = Simulator(params)
    n = design.start.state.size + 4
    ekf = ExtendedKalmanFilter(DEFAULT_VARIANT, design.start.parameter_vector, design.start.state,
                               np.eye(n) * 1e-4, np.eye(n) * 1e-10, np.diag([1e-8, 1e-8, 1e-8, 1e4, 4.0]), 0.005,
                               compiled=compiled)
    y = np.array([1.5, 0.0, 0.0, 1.5e5, 1400.0])
    ekf.step(0.0, y)
    steps = 2000
    start = time.perf_counter()
    for _ in range(steps):
        ekf.step(0.0, y)
    return (time.perf_counter() - start) / steps * 1e3


@benchmark("plc")
def bench_plc(args: argparse.Namespace) -> dict:
    """One tick of the automation's PLC (angle law with its damping loop, then the safety layer): the generated C
    step called through ctypes, the same two functions evaluated by CasADi; a whole automated lowering (hydraulic
    drive, damping, noisy instruments) on CasADi-evaluated and on compiled parts; one EKF step in Python and
    generated to C."""
    import numpy as np

    from controllers import HYDRAULIC, AngleSchedule, AutomationDrive, design_schedule, verify_automation
    from controllers.linearise import Linearizer
    from controllers.loop import Tick
    from controllers.plc import CompiledPlc
    from controllers.safety import SafetyLayer
    from dynamics.parameters import DEFAULT
    from dynamics.simulate import Simulator
    from ocp import MinimumTimeLowering

    solution = MinimumTimeLowering(DEFAULT).solve()
    angle = AngleSchedule.from_solution(solution)
    gains, _ = design_schedule(Linearizer(DEFAULT), float(np.max(solution.schedule.drum_speed_rad_s)), HYDRAULIC)
    drive = AutomationDrive(Simulator(DEFAULT), angle, HYDRAULIC, gains=gains, seed=1)
    ticks = 20000
    readings = np.zeros((ticks, 24))
    for i in range(ticks):  # a lowering's readings: the angle falling, the tension noisy, the drum turning
        readings[i, 0:3] = (DEFAULT.end_centroid_angle_rad + 1.0 - 5e-5 * i, 1.0, 1.0)
        readings[i, 3:6] = (1.5e5 + 61.0 * (i % 5), 1.0, 1.0)
        readings[i, 6:8], readings[i, 9:11], readings[i, 12:14], readings[i, 15:17] = (1.2, 1), (0.006 * i, 1), \
            (0.006 * i, 1), (1.4, 1)

    compiled = CompiledPlc(angle, gains, drive.lag_s, drive.sample_time_s, drive.safety())
    call, memory, config = compiled._call, compiled.memory, compiled.config
    start = time.perf_counter()
    for i in range(ticks):
        call(0.1, readings[i], memory, config)
    c_call_us = (time.perf_counter() - start) / ticks * 1e6

    def casadi_us() -> float:
        drive.compiled_code = False
        loop = drive.closed_loop()
        law, layer = loop.controller, SafetyLayer(loop.safety, False)
        start = time.perf_counter()
        for i in range(ticks):  # as the loop ticks: the supervisor, the law on its readings, the safety layer
            supervised = layer.supervise(0.005 * i, readings[i])
            command, done = law.step(Tick(0.005 * i, {}, supervised), None, layer)
            layer.step(0.005 * i, readings[i], command, done)
        drive.compiled_code = None
        return (time.perf_counter() - start) / ticks * 1e6

    python_us = min(casadi_us() for _ in range(3))
    runs = {}
    for label, compiled_code in (("python", False), ("c", None)):
        drive = AutomationDrive(Simulator(DEFAULT), angle, HYDRAULIC, gains=gains, seed=1, compiled_code=compiled_code)
        runs[label], _ = timed(lambda drive=drive: verify_automation(drive))
    estimator, estimator_c = _ekf_step_ms(DEFAULT), _ekf_step_ms(DEFAULT, compiled=True)
    if c_call_us > PLC_TARGET_US:
        raise BenchmarkError(f"the C step takes {c_call_us:.1f} µs, above the {PLC_TARGET_US:g} µs aim")
    return {"c_step_call_us": c_call_us, "casadi_plc_step_us": python_us, "casadi_over_c_step": python_us / c_call_us,
            "target_us": PLC_TARGET_US, "automated_lowering_casadi_s": runs["python"],
            "automated_lowering_c_s": runs["c"], "ekf_step_ms": estimator, "ekf_c_step_ms": estimator_c,
            "ekf_python_over_c": estimator / estimator_c,
            "statistic": f"mean over {ticks} ticks (best of 3 for the CasADi steps); one whole lowering each"}


#: The real-time targets of a re-plan, in units of the yardstick S measured in the same run (issue 20).
REPLAN_TARGET_MEDIAN_S_UNITS, REPLAN_TARGET_MAX_S_UNITS = 2.0, 6.0
#: How far [s] a first attempt's plan (FATROP stopped at its first iterations, feasible) may end from IPOPT's converged
#: one: a few times what the bench lowering's re-plans showed (docs/real_time.md, the eighth round).
FIRST_ATTEMPT_BOUND_S = 1e-2


def yardstick_s(repeats: int) -> float:
    """S: the median wall time of one default 1400-rpm lowering (the `simulation` headline), in this run."""
    from closed_loop import default_lowering

    lowering = default_lowering()
    lowering()
    return statistics.median(timed(lowering)[0] for _ in range(max(repeats, 5)))


@contextlib.contextmanager
def busy_core():
    """Another process spinning on a core for the duration: a controller must keep its period whatever its
    neighbour does, so the real-time figures are measured with the second core taken."""
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        yield
    finally:
        spinner.kill()
        spinner.wait()


def _spread(times: list[float]) -> dict:
    import numpy as np

    values = np.asarray(times, dtype=float)
    return {"median_s": float(np.median(values)), "p95_s": float(np.percentile(values, 95)),
            "max_s": float(values.max())}


@benchmark("nmpc")
def bench_nmpc(args: argparse.Namespace) -> dict:
    """The shrinking-horizon NMPC's re-plans with the second core busy: one lowering of the odd bridge (ratio
    −1 %, k_c −30 %; engine path, noisy instruments, the EKF) as a controller runs it (each re-plan bounded by its
    period's wall time), then every re-plan of it replayed, interleaved, by IPOPT as it was (primal start,
    interpreted derivatives), IPOPT as it is (primal-dual start, compiled derivatives), FATROP, and IPOPT and FATROP
    on the condensed NLP (the planner's `formulation="condensed"`, `solver="fatrop"`; FATROP to convergence and as the
    NMPC runs it, its first attempt's feasible plans taken: those end near IPOPT's, not on them); the targets in units
    of the yardstick S of the same run."""
    import numpy as np

    from controllers import ENGINE, verify_automation
    from controllers.nmpc import NMPC_PERIOD_S, NmpcDrive
    from controllers.replan import ShrinkingHorizonPlanner
    from dynamics.parameters import DEFAULT
    from dynamics.simulate import Simulator
    from ocp import MinimumTimeLowering
    from replan_peers import FatropReplan

    design = MinimumTimeLowering(DEFAULT).solve()
    odd = DEFAULT.replace(transmission_ratio=0.99 * DEFAULT.transmission_ratio, k_c=0.7 * DEFAULT.k_c)
    drive = NmpcDrive(Simulator(odd), design, ENGINE, seed=1)
    planner, calls = drive.planner, []
    solve = planner.solve
    planner.solve = lambda *call: calls.append(call) or solve(*call)  # the re-plans, to replay them
    mesh = MinimumTimeLowering(drive.model_params, design.schedule.limits, intervals=drive.intervals)
    peers = {"ipopt_primal_interpreted": ShrinkingHorizonPlanner(mesh, drive.max_iterations, None, False, "primal"),
             "ipopt_primal_dual_compiled": ShrinkingHorizonPlanner(mesh, drive.max_iterations, None, None,
                                                                   formulation="full-space"),
             "ipopt_condensed": ShrinkingHorizonPlanner(mesh, drive.max_iterations, None, None,
                                                        formulation="condensed"),
             "fatrop_condensed": ShrinkingHorizonPlanner(mesh, drive.max_iterations, None, None,
                                                         formulation="condensed", solver="fatrop",
                                                         first_iterations=drive.max_iterations),
             "fatrop_condensed_first_attempt": ShrinkingHorizonPlanner(mesh, drive.max_iterations, None, None,
                                                                       formulation="condensed", solver="fatrop")}
    fatrop = FatropReplan(planner.problem, planner.transcription.fractions, max_iterations=drive.max_iterations)
    with busy_core():
        S = yardstick_s(args.repeats)
        lowering_s, (run, verification) = timed(lambda: verify_automation(drive))
        replayed = {name: [] for name in [*peers, "fatrop"]}
        for peer in peers.values():  # as the controller's planner was before its run (`prepare`)
            peer.prepare(calls[0][4])
        for call in calls:
            for name, peer in peers.items():
                elapsed, solution = timed(lambda peer=peer, call=call: peer.solve(*call))
                replayed[name].append((elapsed, solution.iterations, peer.acceptable(solution),
                                       solution.final_time_s))
            inputs = planner.inputs(*call)
            replayed["fatrop"].append(fatrop.solve(inputs.problem, inputs.guess))
    if not verification.passed:
        raise BenchmarkError(f"the NMPC lowering failed its check: {verification.failed}")
    side_by_side = {}
    for name, rows in replayed.items():
        times, iterations, ok, final = (np.array(column) for column in zip(*rows))
        differences = {}
        for key, reference in (("", "ipopt_primal_interpreted"), ("_to_ipopt_as_it_is", "ipopt_primal_dual_compiled")):
            both = ok & np.array([r[2] for r in replayed[reference]])
            differences[f"final_time_difference{key}_max_s"] = float(np.max(np.abs(
                final[both] - np.array([r[3] for r in replayed[reference]])[both]), initial=0.0))
        bound_s = FIRST_ATTEMPT_BOUND_S if name == "fatrop_condensed_first_attempt" else 1e-3
        if differences["final_time_difference_max_s"] > bound_s:
            raise BenchmarkError(f"{name}'s re-plans end {differences['final_time_difference_max_s']:.2e} s from "
                                 f"IPOPT's, beyond {bound_s:g} s: not the same problem")
        side_by_side[name] = {**_spread(times), "iterations_median": float(np.median(iterations)),
                              "iterations_max": int(iterations.max()), "not_taken": int((~ok).sum()), **differences}
    times = [r.solve_time_s for r in drive.replans]
    spread = _spread(times)
    dropped = int(sum(not r.used for r in drive.replans))
    targets = {"median_within_2S": spread["median_s"] <= REPLAN_TARGET_MEDIAN_S_UNITS * S,
               "max_within_6S": spread["max_s"] <= REPLAN_TARGET_MAX_S_UNITS * S, "none_dropped": dropped == 0}
    return {"solver": planner.solver, "formulation": planner.formulation, "warm_start": planner.warm_start,
            "compiled_derivatives": planner.transcription.compiled,
            "replan_median_s": spread["median_s"], "replan_p95_s": spread["p95_s"], "replan_max_s": spread["max_s"],
            "replans": len(times), "replans_dropped": dropped, "loaded": True, "yardstick_s": S,
            "replan_median_over_S": spread["median_s"] / S, "replan_max_over_S": spread["max_s"] / S,
            "targets": targets, "targets_met": all(targets.values()), "period_s": NMPC_PERIOD_S,
            "iterations_median": float(np.median([r.iterations for r in drive.replans])),
            "lowering_wall_s": lowering_s, "lowering_time_s": run.stop_time_s, "landed": bool(verification.passed),
            "side_by_side": side_by_side, "fatrop_build_s": fatrop.build_time_s,
            "fatrop_condensed_build_s": peers["fatrop_condensed"].condensed.build_time_s,
            "statistic": "the second core spinning throughout; the lowering's own re-plans (wall time of each: "
                         "guess, numbers, solver) and every one of them replayed by each solver, interleaved; S the "
                         "median of warm default lowerings in the same run"}


STUDY_TARGET_S = 600.0  # the full closed-loop study on 2 cores (issue 20)


def _full_study_s(out: Path | None = None) -> float:
    """Wall time of the full closed-loop study (`make closed-loop`: every case, the faults) into `out` (its results
    kept, to read the counts of the timed run), else a scratch folder."""
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        start = time.perf_counter()
        done = subprocess.run([sys.executable, str(ROOT / "studies" / "closed_loop.py"), "--out", str(out or scratch)],
                              check=False, capture_output=True, text=True)
        elapsed = time.perf_counter() - start
        if done.returncode != 0:
            raise BenchmarkError(f"the closed-loop study failed ({done.returncode}): {done.stderr[-500:]}")
    return elapsed


@benchmark("closed_loop")
def bench_closed_loop(args: argparse.Namespace) -> dict:
    """The closed loop ticked in C against the Python runner (bench/closed_loop.py): a whole automated lowering
    and a whole NMPC lowering each way, the states' largest difference, the yardstick S of the same rounds; and,
    with --full-study, the full closed-loop study's wall time (else the last one measured is kept)."""
    from closed_loop import measure_closed_loop, measure_nmpc_lowering

    angle = measure_closed_loop(max(3, args.repeats // 2))
    nmpc = measure_nmpc_lowering()
    for name, difference in (("angle", angle["max_state_difference"]), ("nmpc", nmpc["nmpc_max_state_difference"])):
        if difference > 1e-9:
            raise BenchmarkError(f"the {name} lowering in C is {difference:.2e} from the Python runner's (≤ 1e-9)")
    S = angle["default_lowering_s"]
    previous = load_results().get("closed_loop", {})
    study_s = _full_study_s(args.study_out) if args.full_study else previous.get("study_s")
    measured_at = (datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds") if args.full_study
                   else previous.get("study_measured_at"))
    targets = {"angle_lowering_within_10S": angle["angle_lowering_s"] <= 10.0 * S,
               "nmpc_lowering_within_200S": nmpc["nmpc_lowering_s"] <= 200.0 * nmpc["default_lowering_s"],
               "study_within_10_min": None if study_s is None else study_s <= STUDY_TARGET_S}
    return {"angle_lowering_s": angle["angle_lowering_s"], "nmpc_lowering_s": nmpc["nmpc_lowering_s"],
            "python_reference_s": angle["python_reference_s"],
            "nmpc_python_reference_s": nmpc["nmpc_python_reference_s"],
            "max_state_difference": max(angle["max_state_difference"], nmpc["nmpc_max_state_difference"]),
            "study_s": study_s, "study_measured_at": measured_at, "yardstick_s": S,
            "angle_lowering_over_S": angle["angle_lowering_s"] / S,
            "nmpc_lowering_over_S": nmpc["nmpc_lowering_s"] / nmpc["default_lowering_s"],
            "nmpc_replan_total_s": nmpc["replan_total_s"], "targets": targets,
            "angle": angle, "nmpc": nmpc,
            "statistic": "medians of interleaved rounds (bench/closed_loop.py); study_s one run of "
                         "studies/closed_loop.py (every case) with nothing else running"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default all: {', '.join(BENCHMARKS)})")
    parser.add_argument("--repeats", type=int, default=7, help="warm runs per timing (median)")
    parser.add_argument("--full-study", action="store_true",
                        help="closed_loop: also time the full closed-loop study (about ten minutes)")
    parser.add_argument("--study-out", type=Path, metavar="DIR",
                        help="with --full-study: the study's folder (its summary and report kept), else a scratch one")
    args = parser.parse_args(argv)
    if args.study_out is not None and not args.full_study:
        parser.error("--study-out DIR: the full study's folder; give it with --full-study")
    if args.study_out is not None and (args.study_out.exists() or Path(f"{args.study_out}.checkpoint").exists()):
        parser.error(f"--study-out {args.study_out}: give a folder that does not exist yet (a study there, or its "
                     "checkpoint, would be resumed and timed short)")
    names = args.names or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        parser.error(f"unknown benchmark(s) {unknown}; known: {list(BENCHMARKS)}")

    load_results()  # fail before measuring if the file is unreadable
    measured = {}
    for name in names:
        try:
            result = BENCHMARKS[name](args)
        except BenchmarkError as exc:
            print(f"bench {name} FAILED: {exc}", file=sys.stderr)
            return 1
        result["timestamp"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        result["machine"] = machine_info()
        measured[name] = result
        PRINTERS.get(name, lambda r, name=name: print_generic(name, r))(result)

    results = load_results()  # re-read: another benchmark may have written meanwhile
    results.update(measured)
    save_results(results)
    print(f"wrote {', '.join(measured)} to {RESULTS.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
