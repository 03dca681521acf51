"""Local sensitivities of the lowering: normalised elasticities (∂y/∂p)·p/y at the nominal parameters.

- A simulated case (the constant-rpm baseline): central finite differences with a relative step
  (RELATIVE_STEP), the perturbed runs as one batch, at TIGHT integrator tolerances (so that the
  integration error, ~1e-8 relative, stays far below the 1e-4 step). `STEP_CHECK` repeats one parameter
  at three steps to show the result does not depend on the step.
- The minimum-time optimum, two independent ways: the envelope theorem on ocp's NLP (dT*/dp from the
  optimum's multipliers, every parameter, no re-solve) and central differences of re-solved optima
  (warm-started from the nominal one and re-simulated, one batch). The second gives every output, the
  first only the optimal value (the lowering time).

Parameters: every `Parameters` field except those in EXCLUDED. A parameter whose nominal value is zero
(end_centroid_angle_rad) is normalised by REFERENCE_SCALE instead: (∂y/∂p)·(reference)/y.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from analysis.batch import Runner, SweepResult, run_batch
from analysis.local import central_elasticities, normaliser, step_items, top
from dynamics.model import PARAMETER_NAMES
from dynamics.parameters import Parameters
from dynamics.simulate import TIGHT
from ocp.lowering import LoweringSolution

from .cases import OUTPUTS, Case, CaseTask, evaluate
from .optimum import OptimumSpec, ResolveTask, optimum_outputs

__all__ = ["EXCLUDED", "LOCAL_PARAMETERS", "REFERENCE_SCALE", "RELATIVE_STEP", "STEP_CHECK", "AGREEMENT_TOP",
           "AGREEMENT_REL", "LocalResult", "simulated_case", "optimum"]

EXCLUDED = {
    "phi0": "an offset: the initial drum angle only moves the origin of the drum angle, the model uses ϕ − ϕ0",
    "gravity_m_s2": "not uncertain: 9.81 m/s²; every weight scales with it, as the mass elasticities show",
    "slack_smoothing_N": "numerical: the width of the unilateral cable's smooth max, not a property of the bridge",
    **{name: "the site, not the bridge: zero on the paper's level, rigid, windless site; the envelope study varies it"
       for name in ("slope_rad", "tyre_ground_compliance_m_N", "outrigger_ground_compliance_m_N", "wind_speed_m_s")},
    **{name: "a wind-load constant: no effect without wind (the envelope study)"
       for name in ("air_density_kg_m3", "span_force_coefficient", "span_length_m", "span_width_m")},
}
LOCAL_PARAMETERS: tuple[str, ...] = tuple(n for n in PARAMETER_NAMES if n not in EXCLUDED)
REFERENCE_SCALE = {"end_centroid_angle_rad": 0.01}  # rad: parameters with a zero nominal value
RELATIVE_STEP = 1e-4
STEP_CHECK = ("k_c", (1e-3, 1e-4, 1e-5))
AGREEMENT_TOP = 5  # the two optimum methods are compared on the five largest lowering-time elasticities
AGREEMENT_REL = 0.05


@dataclass
class LocalResult:
    """Elasticities of one case, its nominal outputs, and how they were obtained.

    Parameters
    ----------
    elasticities : dict
        {output: {parameter: (∂y/∂p)·p/y [-]}}; None where a run failed or y is 0.
    nominal : dict
        The nominal outputs (`evaluate`'s or `optimum_outputs`).
    method : str
        How the elasticities were obtained.
    sweeps : list of SweepResult
        The batches run.
    details : dict
        The step check (simulated case) or the comparison of the two methods (optimum).
    """

    elasticities: dict[str, dict[str, float | None]]
    nominal: dict
    method: str
    sweeps: list[SweepResult]
    details: dict = field(default_factory=dict)


def _steps(names, base: Parameters, h: float) -> list[dict]:
    return step_items(names, base, h, REFERENCE_SCALE)


def simulated_case(runner: Runner, case: Case, base: Parameters, *, names: tuple[str, ...] = LOCAL_PARAMETERS,
                   h: float = RELATIVE_STEP, checkpoint: Path | None = None, progress=None) -> LocalResult:
    """Central-difference elasticities of a simulated case, plus the step check on STEP_CHECK[0].

    Parameters
    ----------
    runner : Runner
        Where the batch runs (`analysis.Runner`).
    case : Case
        The simulated case.
    base : Parameters
        The nominal bridge.
    names : tuple of str
        The `Parameters` fields perturbed.
    h : float
        Relative step [-].
    checkpoint : Path or None
        File the batch is checkpointed to (resumable); None: none.
    progress : callable or None
        Progress callback of the batch.

    Returns
    -------
    LocalResult
        Elasticities of every output (`OUTPUTS`), details["step_check"] the check at STEP_CHECK's steps.
    """
    nominal = evaluate(case, base, TIGHT)
    items = _steps(names, base, h)
    check_name, check_steps = STEP_CHECK
    check_items = [it for s in check_steps if s != h or check_name not in names for it in _steps((check_name,), base, s)]
    sweep = run_batch(runner, f"local_{case.name}", CaseTask(case, base, TIGHT), items + check_items,
                      context={"case": repr(case), "base": base.to_dict(), "tolerances": repr(TIGHT)},
                      checkpoint=checkpoint, progress=progress)
    main = SweepResult(sweep.name, sweep.records[:len(items)], 0.0)
    elasticities = central_elasticities(items, main, nominal, OUTPUTS)
    step_check = {f"{h:g}": {out: elasticities[out].get(check_name) for out in OUTPUTS}} if check_name in names else {}
    for s in check_steps:
        rows = [(it, r) for it, r in zip(check_items, sweep.records[len(items):]) if it["step"] == s]
        if rows:
            by_step = central_elasticities([it for it, _ in rows], SweepResult("", [r for _, r in rows], 0.0),
                                           nominal, OUTPUTS)
            step_check[f"{s:g}"] = {out: by_step[out].get(check_name) for out in OUTPUTS}
    return LocalResult(elasticities, nominal, f"central differences, relative step {h:g}, TIGHT tolerances",
                       [sweep], {"step_check": {"parameter": check_name, "by_step": step_check}})


def optimum(runner: Runner, spec: OptimumSpec, solution: LoweringSolution, gradient: dict[str, float], *,
            names: tuple[str, ...] = LOCAL_PARAMETERS, h: float = RELATIVE_STEP, resolve_top: int | None = None,
            checkpoint: Path | None = None, progress=None) -> LocalResult:
    """Elasticities of the minimum-time optimum: the envelope theorem and re-solves as a batch.

    The envelope theorem gives the lowering time's elasticity for every parameter; the re-solves every output,
    for all parameters or only the resolve_top largest by the envelope method.

    Parameters
    ----------
    runner : Runner
        Where the batch runs (`analysis.Runner`).
    spec : OptimumSpec
        The problem, as the workers pose it again.
    solution : LoweringSolution
        The nominal optimum (the re-solves' warm start and mesh).
    gradient : dict of str to float
        dV*/dp [s per unit of p] by parameter, from `robustness.optimum.solve_optimum`.
    names : tuple of str
        The `Parameters` fields.
    h : float
        Relative step of the re-solves [-].
    resolve_top : int or None
        Re-solve only for the resolve_top largest envelope elasticities; None: for all names.
    checkpoint : Path or None
        File the batch is checkpointed to (resumable); None: none.
    progress : callable or None
        Progress callback of the batch.

    Returns
    -------
    LocalResult
        Elasticities of every output; details["comparison"] the two methods on the AGREEMENT_TOP largest.
    """
    base = spec.params
    T0 = solution.collocation.final_time_s
    nominal = optimum_outputs(solution)
    envelope = {name: gradient[name] * normaliser(name, base, REFERENCE_SCALE) / T0 for name in names}
    chosen = names if resolve_top is None else tuple(name for name, _ in top(envelope, resolve_top))
    items = _steps(chosen, base, h)
    sweep = run_batch(runner, "local_min_time_optimum", ResolveTask(spec, solution.collocation), items,
                      context={"base": base.to_dict(), "limits": spec.limits.to_dict(), "T0": round(T0, 9),
                               "mesh": int(solution.collocation.fractions.size)},
                      checkpoint=checkpoint, chunk_size=1, progress=progress)
    resolved = central_elasticities(items, sweep, nominal, OUTPUTS)
    # lowering time: the envelope theorem for every parameter; the other outputs: the re-solves
    elasticities = {out: dict(envelope) if out == "lowering_time_s" else {name: resolved[out].get(name) for name in names}
                    for out in OUTPUTS}
    comparison = []
    for name, value in top(envelope, AGREEMENT_TOP):
        other = resolved["lowering_time_s"].get(name)
        rel = None if other is None else abs(value - other) / max(abs(value), abs(other), 1e-300)
        comparison.append({"parameter": name, "envelope": value, "resolve": other, "relative_difference": rel,
                           "agree": rel is not None and rel <= AGREEMENT_REL})
    details = {"comparison": comparison, "agreement_tolerance": AGREEMENT_REL, "final_time_s": T0,
               "objective_s": solution.collocation.objective, "resolved_parameters": list(chosen),
               "mesh_intervals": int(solution.collocation.fractions.size)}
    method = ("lowering time: envelope theorem on ocp's NLP (dT*/dp from the optimum's multipliers); the other "
              f"outputs: central differences of re-solved, re-simulated optima, relative step {h:g}")
    return LocalResult(elasticities, nominal, method, [sweep], details)
