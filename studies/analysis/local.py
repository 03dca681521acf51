"""Local sensitivities: normalised elasticities (∂y/∂p)·p/y of the outputs at the nominal parameters.

- A simulated case (the constant-rpm baseline): central finite differences with a relative step
  (RELATIVE_STEP), the perturbed runs as one batch, at TIGHT integrator tolerances (so that the
  integration error, ~1e-8 relative, stays far below the 1e-4 step). `STEP_CHECK` repeats one parameter
  at three steps to show the result does not depend on the step.
- The minimum-time optimum, two independent ways (`studies.analysis.optimum`): the envelope theorem on
  the parametric NLP (dT*/dp = ∂L/∂p from IPOPT's multipliers, one solve, every parameter) and central
  differences of re-solved optima (warm-started from the nominal one and re-simulated, one batch). The
  second gives every output, the first only the optimal value (the lowering time).

Parameters: every float field of `Parameters` except those in EXCLUDED. A parameter whose nominal value
is zero (end_centroid_angle_rad) has no elasticity; it is normalised by REFERENCE_SCALE instead:
(∂y/∂p)·(reference)/y, the relative change for one reference step.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from dynamics.model import PARAMETER_NAMES
from dynamics.parameters import Parameters
from dynamics.simulate import TIGHT
from ocp.lowering import LoweringSolution, MinimumTimeLowering

from .batch import Runner, SweepResult, run_batch
from .cases import OUTPUTS, Case, CaseTask, evaluate
from .optimum import OptimumSpec, resolve, solve_nominal, spec_for

EXCLUDED = {
    "phi0": "an offset: the initial drum angle only moves the origin of the drum angle, the model uses ϕ − ϕ0",
    "gravity_m_s2": "not uncertain: 9.81 m/s²; every weight scales with it, as the mass elasticities show",
    "slack_smoothing_N": "numerical: the width of the unilateral cable's smooth max, not a property of the bridge",
}
LOCAL_PARAMETERS: tuple[str, ...] = tuple(n for n in PARAMETER_NAMES if n not in EXCLUDED)
REFERENCE_SCALE = {"end_centroid_angle_rad": 0.01}  # rad: parameters with a zero nominal value
RELATIVE_STEP = 1e-4
STEP_CHECK = ("k_c", (1e-3, 1e-4, 1e-5))
AGREEMENT_TOP = 5  # the two optimum methods are compared on the five largest lowering-time elasticities
AGREEMENT_REL = 0.05


def normaliser(name: str, base: Parameters) -> float:
    """p for a relative elasticity, or the reference scale for a parameter whose nominal value is zero."""
    value = getattr(base, name)
    return abs(value) if value != 0.0 else REFERENCE_SCALE[name]


def step_items(names: tuple[str, ...], base: Parameters, h: float) -> list[dict]:
    """Two items per parameter, p ± h·normaliser."""
    items = []
    for name in names:
        delta = h * normaliser(name, base)
        for sign in (1, -1):
            items.append({"parameter": name, "sign": sign, "step": h,
                          "overrides": {name: getattr(base, name) + sign * delta}})
    return items


def central_elasticities(items: list[dict], sweep: SweepResult, nominal: dict, base: Parameters,
                         outputs: tuple[str, ...] = OUTPUTS) -> dict[str, dict[str, float | None]]:
    """{output: {parameter: elasticity}} from the ± pairs of step_items; None where a run failed or an output
    is undefined."""
    pairs: dict[tuple[str, float], dict[int, dict | None]] = {}
    for item, record in zip(items, sweep.records):
        pairs.setdefault((item["parameter"], item["step"]), {})[item["sign"]] = record.outputs if record.ok else None
    result: dict[str, dict[str, float | None]] = {out: {} for out in outputs}
    for (name, h), runs in pairs.items():
        for out in outputs:
            plus, minus, y0 = (runs.get(1) or {}).get(out), (runs.get(-1) or {}).get(out), nominal.get(out)
            if plus is None or minus is None or not y0:
                result[out][name] = None
            else:
                result[out][name] = float((plus - minus) / (2 * h) / y0)  # δ = h·norm: (Δy/2δ)·norm/y0
    return result


def top(elasticities: dict[str, float | None], n: int) -> list[tuple[str, float]]:
    """The n parameters with the largest |elasticity|."""
    known = [(k, v) for k, v in elasticities.items() if v is not None]
    return sorted(known, key=lambda kv: -abs(kv[1]))[:n]


@dataclass
class LocalResult:
    """Elasticities of one case, its nominal outputs, and how they were obtained."""

    elasticities: dict[str, dict[str, float | None]]
    nominal: dict
    method: str
    sweeps: list[SweepResult]
    extra: dict = field(default_factory=dict)


def simulated_case(runner: Runner, case: Case, base: Parameters, *, names: tuple[str, ...] = LOCAL_PARAMETERS,
                   h: float = RELATIVE_STEP, checkpoint: Path | None = None, progress=None) -> LocalResult:
    """Central-difference elasticities of a simulated case, plus the step check on STEP_CHECK[0]."""
    nominal = evaluate(case, base, TIGHT)
    items = step_items(names, base, h)
    check_name, check_steps = STEP_CHECK
    check_items = [it for s in check_steps if s != h or check_name not in names
                   for it in step_items((check_name,), base, s)]
    task = CaseTask(case, base, TIGHT)
    sweep = run_batch(runner, f"local_{case.name}", task, items + check_items,
                      context={"case": repr(case), "base": base.to_dict(), "tolerances": repr(TIGHT)},
                      checkpoint=checkpoint, progress=progress)
    elasticities = central_elasticities(items, SweepResult(sweep.name, sweep.records[:len(items)], 0.0), nominal, base)
    step_check = {f"{h:g}": {out: elasticities[out].get(check_name) for out in OUTPUTS}} if check_name in names else {}
    for s in check_steps:
        rows = [(it, r) for it, r in zip(check_items, sweep.records[len(items):]) if it["step"] == s]
        if rows:
            by_step = central_elasticities([it for it, _ in rows], SweepResult("", [r for _, r in rows], 0.0),
                                           nominal, base)
            step_check[f"{s:g}"] = {out: by_step[out].get(check_name) for out in OUTPUTS}
    return LocalResult(elasticities, nominal, f"central differences, relative step {h:g}, TIGHT tolerances",
                       [sweep], {"step_check": {"parameter": check_name, "by_step": step_check}})


@dataclass(frozen=True)
class ResolveTask:
    """A batch task: re-solve and re-simulate the optimum with an item's "overrides" (picklable)."""

    spec: OptimumSpec

    def __call__(self, item: dict) -> dict:
        return resolve(self.spec, item["overrides"])


@dataclass(frozen=True)
class NominalTask:
    """A batch task: the parametric NLP's nominal optimum and its envelope-theorem gradient."""

    spec: OptimumSpec

    def __call__(self, item: dict) -> dict:
        return solve_nominal(self.spec)


def optimum(runner: Runner, problem: MinimumTimeLowering, solution: LoweringSolution, *,
            nominal_run: dict | None = None, names: tuple[str, ...] = LOCAL_PARAMETERS, h: float = RELATIVE_STEP,
            resolve_top: int | None = None, checkpoint: Path | None = None, progress=None) -> LocalResult:
    """Elasticities of the minimum-time optimum: envelope theorem (lowering time, every parameter) and
    re-solves (every output; all parameters, or only the resolve_top largest by the envelope method).

    Both run on the runner: the nominal solve first (`optimum.solve_nominal`; pass its result as
    nominal_run if it is done already, e.g. by `optimum.solve_optimum`), then the re-solves warm-started
    from its optimum."""
    base = problem.params
    spec0 = spec_for(problem, solution)
    sweeps = []
    if nominal_run is None:
        if progress:
            progress("optimum: the parametric NLP (every parameter a symbol) at the nominal parameters")
        first = run_batch(runner, "local_min_time_nominal", NominalTask(spec0), [{}], chunk_size=1,
                          context={"base": base.to_dict(), "limits": problem.limits.to_dict(),
                                   "T_ocp": round(solution.collocation.final_time_s, 9)},
                          checkpoint=checkpoint, progress=progress)
        record = first.records[0]
        if not record.ok:
            raise RuntimeError(f"the parametric NLP failed at the nominal parameters: {record.error}")
        nominal_run, sweeps = record.outputs, [first]
    T0 = nominal_run["outputs"]["final_time_s"]
    nominal = nominal_run["outputs"]
    copy_error = abs(T0 - solution.collocation.final_time_s)
    if copy_error > 1e-6 * solution.collocation.final_time_s:
        raise RuntimeError(f"the parametric NLP's optimum ({T0:.9f} s) differs from ocp/'s "
                           f"({solution.collocation.final_time_s:.9f} s): the copy is not the same problem")
    envelope = {name: nominal_run["gradient"][name] * normaliser(name, base) / T0 for name in names}
    chosen = names if resolve_top is None else tuple(name for name, _ in top(envelope, resolve_top))
    spec = replace(spec0, nominal_w=tuple(nominal_run["w"]))
    items = step_items(chosen, base, h)
    sweep = run_batch(runner, "local_min_time_optimum", ResolveTask(spec), items,
                      context={"base": base.to_dict(), "limits": problem.limits.to_dict(), "T0": round(T0, 9),
                               "mesh": len(spec.fractions)},
                      checkpoint=checkpoint, chunk_size=1, progress=progress)
    resolved = central_elasticities(items, sweep, nominal, base)
    # lowering time: the envelope theorem for every parameter; the other outputs: the re-solves
    elasticities = {out: dict(envelope) if out == "lowering_time_s" else {name: resolved[out].get(name) for name in names}
                    for out in OUTPUTS}
    comparison = []
    for name, value in top(envelope, AGREEMENT_TOP):
        other = resolved["lowering_time_s"].get(name)
        rel = None if other is None else abs(value - other) / max(abs(value), abs(other), 1e-300)
        comparison.append({"parameter": name, "envelope": value, "resolve": other, "relative_difference": rel,
                           "agree": rel is not None and rel <= AGREEMENT_REL})
    extra = {
        "envelope": {"lowering_time_s": envelope},
        "resolve": resolved,
        "resolved_parameters": list(chosen),
        "comparison": comparison,
        "agreement_tolerance": AGREEMENT_REL,
        "ocp_final_time_s": solution.collocation.final_time_s,
        "parametric_final_time_s": T0,
        "objective_s": nominal_run["objective"],
        "mesh_intervals": len(spec.fractions),
    }
    method = ("lowering time: envelope theorem on the parametric NLP (dT*/dp = -lam_p); the other outputs: central "
              f"differences of re-solved, re-simulated optima, relative step {h:g}")
    return LocalResult(elasticities, nominal, method, sweeps + [sweep], extra)
