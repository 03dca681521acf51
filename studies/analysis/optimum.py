"""Local sensitivities of the minimum-time optimum: the NLP with the parameters as symbols.

ocp/'s RadauTranscription bakes the numeric parameter vector into the dynamics, so its NLP cannot be
differentiated with respect to a parameter. `ParametricLowering` builds a copy of the same NLP (same mesh,
degree, constraints, objective and variable scaling) in which every `Parameters` field is an NLP parameter
p and in which everything that ocp/ computes from the parameters before solving is posed inside the NLP:

- the static start (q0, y0, phi0 and the cable pre-stretch Δl0) is a set of variables constrained by the
  four static-equilibrium rows that `dynamics.equilibrium.start_state` solves;
- drum speed and drum acceleration are scaled by the engine limits through the transmission ratio, so the
  engine rpm and rpm-rate bounds are constant while the drum-speed bounds move with the ratio;
- the braking limit is brake_factor · T_static at the start (ocp/ takes the largest static tension along
  the straight path from the start to the end state; it lies at the start, which `ParametricLowering`
  checks on construction).

With all bounds constant, IPOPT's multiplier output lam_p is -∂L/∂p at the optimum, and by the envelope
theorem dV*/dp = ∂L/∂p = -lam_p: the derivative of the optimal objective (final time plus a regularisation
that changes it by < 0.01 %) with respect to every parameter from one solve. The second, independent
method re-solves the same NLP at p(1 ± h) warm-started from the optimum and differences the re-simulated
lowering time (`resolve`, run as a batch on Dask by `studies.analysis.local`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca
import numpy as np

from dynamics.drive import RPM_TO_RAD_S
from dynamics.model import PARAMETER_NAMES, parameter_vector
from dynamics.parameters import Parameters
from ocp.collocation import CollocationSolution, collocation_residuals, radau_coefficients
from ocp.constraints import TENSION_SCALE_N, stop_tension, sway_amplitude
from ocp.limits import Limits
from ocp.lowering import SCALING_LIMITS, LoweringSolution, MinimumTimeLowering, Verification

PRESTRETCH_SCALE_M = 0.05
MAX_SOLVE_S = 60.0  # a re-solve that takes longer is reported as failed (ocp/'s warm solves take ~1 s)
_INDEX = {name: i for i, name in enumerate(PARAMETER_NAMES)}


class ParametricSolveFailed(RuntimeError):
    """IPOPT did not converge on the parametric NLP for a perturbed parameter set."""


@dataclass
class ParametricSolution:
    """One solve of the parametric NLP: the optimum, its sensitivities and the collocation in ocp/'s form."""

    params: Parameters
    objective: float
    final_time_s: float
    prestretch_m: float
    objective_gradient: dict[str, float]  # dV*/dp for every Parameters field, by the envelope theorem
    collocation: CollocationSolution
    w: np.ndarray
    iterations: int
    solve_time_s: float
    success: bool
    status: str


class ParametricLowering:
    """ocp/'s minimum-time NLP on one mesh (interval fractions, Radau degree) with every `Parameters` field symbolic.

    The copy takes the problem's limits, switches and model variant; its scales are the nominal ones
    (constant in p: scaling moves no optimum), except drum speed and acceleration, which are scaled in
    engine units. `initial_guess` turns an ocp/ solution on the same mesh into a starting point.
    """

    def __init__(self, problem: MinimumTimeLowering, fractions: np.ndarray, degree: int = 3) -> None:
        self.params, self.limits, self.disabled = problem.params, problem.limits, problem.disabled
        self.variant = dict(problem.variant)
        self.fractions = np.asarray(fractions, dtype=float)
        self.degree = int(degree)
        self.tau, C = radau_coefficients(self.degree)
        model = problem.model
        self.model = model
        nominal = problem.problem()
        nx, nu, N, d = nominal.x0.size, 1, self.fractions.size, self.degree
        self.shape = (nx, nu, N, d)
        self.time_bounds_s = nominal.time_bounds_s
        self.control_smoothing = nominal.control_smoothing
        self._x_scale_nominal = np.asarray(nominal.x_scale, dtype=float)
        self._check_braking_limit_at_start(problem)

        p = ca.SX.sym("p", len(PARAMETER_NAMES))  # every Parameters field; the pre-stretch is a variable
        per_rpm = RPM_TO_RAD_S / p[_INDEX["transmission_ratio"]]  # the same scales as variable_scales, symbolic
        xs = ca.vertcat(*[float(v) for v in self._x_scale_nominal[:9]], SCALING_LIMITS.engine_rpm_max * per_rpm)
        us = SCALING_LIMITS.engine_rpm_rate_max * per_rpm
        self._x_scale_fn = ca.Function("x_scale", [p], [xs])
        self._u_scale_fn = ca.Function("u_scale", [p], [us])

        # physical expressions of the model on symbols x, u, pv
        x, u = model.x_sym, model.u_sym
        pm = ca.SX.sym("pm", len(PARAMETER_NAMES) + 1)
        y = model.outputs(x, u, pm)
        out = {name: y[i] for i, name in enumerate(model.output_names)}
        P = {name: pm[i] for i, name in enumerate(PARAMETER_NAMES)}
        tension, static = out["tension_N"], out["static_tension_N"]
        symbols = SimpleNamespace(**P)
        limits = self.limits
        x0s = ca.SX.sym("x0", nx)  # the start state, for the braking limit
        static_at_start = ca.substitute(static, x, x0s)
        path = {
            "tension": (tension, -math.inf, limits.tension_max_N),
            "slack": (tension, limits.slack_threshold_N, math.inf),
            "overload": (tension - static, -limits.overload_max_N, limits.overload_max_N),
            "braking": (stop_tension(out, symbols, x) - limits.brake_factor * static_at_start, -math.inf, 0.0),
        }
        path = {name: value for name, value in path.items() if name not in self.disabled}
        self.path_names = tuple(path)
        path_fn = ca.Function("path", [x, u, pm, x0s], [ca.vertcat(*[v[0] for v in path.values()]) / TENSION_SCALE_N])
        self.path_function = ca.Function("path_physical", [x, u, pm, x0s], [ca.vertcat(*[v[0] for v in path.values()])])
        sway = ca.substitute(sway_amplitude(out, symbols, x), u, 0.0)
        self.sway_function = ca.Function("sway", [x, pm], [sway])
        terminal = [model.end_function(x, pm), x[9], x[7]]
        t_lower, t_upper = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        t_scale = list(nominal.terminal_scale[:3])
        if "residual_sway" not in self.disabled:
            terminal.append(sway); t_lower.append(0.0); t_upper.append(limits.residual_sway_max_rad)
            t_scale.append(nominal.terminal_scale[3])
        terminal_fn = ca.Function("terminal", [x, pm], [ca.vertcat(*terminal) / ca.DM(t_scale)])

        # one interval's collocation residuals, in units of the state scale
        xk, xc, uk, h = ca.SX.sym("xk", nx), ca.SX.sym("xc", nx, d), ca.SX.sym("u", nu), ca.SX.sym("h")
        pk = ca.SX.sym("pk", len(PARAMETER_NAMES) + 1)
        xs_k = self._x_scale_fn(pk[:-1])
        X = ca.horzcat(xk, xc) * ca.repmat(xs_k, 1, d + 1)
        uphys = uk * self._u_scale_fn(pk[:-1])
        residual = collocation_residuals(C, X, h, lambda xj: model.ode(xj, uphys, pk), xs_k)
        interval = ca.Function("interval", [xk, xc, uk, h, pk], [residual])
        x0k = ca.SX.sym("x0k", nx)
        path_hat = ca.Function("path_hat", [xk, uk, pk, x0k],
                               [path_fn(xk * xs_k, uk * self._u_scale_fn(pk[:-1]), pk, x0k * xs_k)])

        T = ca.MX.sym("T")
        Xn = ca.MX.sym("Xn", nx, N + 1)
        Xc = ca.MX.sym("Xc", nx, d * N)
        U = ca.MX.sym("U", nu, N)
        S = ca.MX.sym("S")
        P_mx = ca.MX.sym("P", len(PARAMETER_NAMES))
        PV = ca.vertcat(P_mx, S * PRESTRETCH_SCALE_M)
        xs_mx = self._x_scale_fn(P_mx)
        w = ca.vertcat(T, ca.vec(Xn), ca.vec(Xc), ca.vec(U), S)
        h_all = ca.DM(self.fractions).T * T
        g_coll = interval.map(N)(Xn[:, :-1], Xc, U, h_all, PV)
        g_cont = Xn[:, 1:] - Xc[:, d - 1::d]
        U_point = ca.reshape(ca.repmat(U, d, 1), nu, d * N)
        g_path = path_hat.map(d * N)(Xc, U_point, PV, Xn[:, 0]) if path else ca.MX(0, 1)
        g_term = terminal_fn(Xn[:, -1] * xs_mx, PV)
        # the static start, as ocp/'s start_state solves it (forces scaled by m_b g and m_b g l5)
        x0 = Xn[:, 0] * xs_mx
        coords0 = ca.vertcat(x0[0], x0[1], x0[2], x0[3], x0[8])
        forces = model.static_force(coords0, PV)
        weight = P_mx[_INDEX["m_b"]] * P_mx[_INDEX["gravity_m_s2"]]
        g_start = ca.vertcat(forces[0:3] / weight, forces[3] / (weight * P_mx[_INDEX["l5"]]),
                             (x0[3] - P_mx[_INDEX["omega0_rad"]]), (x0[8] - P_mx[_INDEX["phi0"]]))
        g = ca.vertcat(ca.vec(g_coll), ca.vec(g_cont), ca.vec(g_path), g_term, g_start)
        dU = U[:, 1:] - U[:, :-1]
        objective = T + self.control_smoothing * ca.sumsqr(dU)
        self._n_eq = nx * d * N + nx * N
        self._n_path = len(path) * d * N
        self._n_term = g_term.shape[0]
        self._n_start = 6
        path_lo = np.array([v[1] for v in path.values()]) / TENSION_SCALE_N
        path_hi = np.array([v[2] for v in path.values()]) / TENSION_SCALE_N
        self.lbg = np.concatenate([np.zeros(self._n_eq), np.tile(path_lo, d * N) if path else [],
                                   np.array(t_lower) / t_scale, np.zeros(self._n_start)])
        self.ubg = np.concatenate([np.zeros(self._n_eq), np.tile(path_hi, d * N) if path else [],
                                   np.array(t_upper) / t_scale, np.zeros(self._n_start)])
        # bounds on the variables: constant in p (drum speed and acceleration in engine units)
        x_lo, x_hi = np.full(nx, -np.inf), np.full(nx, np.inf)
        x_lo[9], x_hi[9] = 0.0, limits.engine_rpm_max / SCALING_LIMITS.engine_rpm_max
        lbx_n, ubx_n = np.tile(x_lo, (N + 1, 1)), np.tile(x_hi, (N + 1, 1))
        lbx_n[0, 4:8] = ubx_n[0, 4:8] = 0.0  # the start is at rest, the drum too
        lbx_n[0, 9] = ubx_n[0, 9] = 0.0
        u_hi = limits.engine_rpm_rate_max / SCALING_LIMITS.engine_rpm_rate_max
        self.lbx = np.concatenate([[self.time_bounds_s[0]], lbx_n.ravel(), np.tile(x_lo, d * N), np.full(N, -u_hi),
                                   [-np.inf]])
        self.ubx = np.concatenate([[self.time_bounds_s[1]], ubx_n.ravel(), np.tile(x_hi, d * N), np.full(N, u_hi),
                                   [np.inf]])
        options = {"expand": True, "print_time": False, "calc_lam_p": True,
                   "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-7, "acceptable_tol": 1e-5, "max_iter": 800,
                             "mu_strategy": "adaptive", "max_wall_time": MAX_SOLVE_S}}
        self.solver = ca.nlpsol("min_time_parametric", "ipopt", {"x": w, "p": P_mx, "f": objective, "g": g}, options)

    @staticmethod
    def _check_braking_limit_at_start(problem: MinimumTimeLowering) -> None:
        """ocp/'s braking limit uses the largest static tension from start to end; it must be the start's."""
        path = np.linspace(problem.x0, problem.x_end, 200)
        y = np.array(problem.model.outputs(path.T, np.zeros((1, 200)), problem.p_vec))
        static = y[problem.model.output_names.index("static_tension_N")]
        if int(np.argmax(static)) != 0:
            raise NotImplementedError("the largest static tension is not at the start for these parameters; "
                                      "the parametric braking limit (taken at the start) would differ from ocp/'s")

    def solve(self, params: Parameters, guess: np.ndarray) -> ParametricSolution:
        """IPOPT at these parameters from a guess (e.g. a neighbouring optimum's `w`)."""
        p = parameter_vector(params)[:-1]
        args = dict(x0=guess, p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        t0 = time.perf_counter()
        result = self.solver(**args)
        solve_time = time.perf_counter() - t0
        stats = self.solver.stats()
        w = np.array(result["x"]).ravel()
        lam_p = np.array(result["lam_p"]).ravel()
        return ParametricSolution(
            params=params, objective=float(result["f"]), final_time_s=float(w[0]),
            prestretch_m=float(w[-1]) * PRESTRETCH_SCALE_M,
            objective_gradient={name: float(-lam_p[i]) for i, name in enumerate(PARAMETER_NAMES)},
            collocation=self._collocation(w, np.array(result["g"]).ravel(), p, stats, solve_time),
            w=w, iterations=int(stats["iter_count"]), solve_time_s=solve_time, success=bool(stats["success"]),
            status=str(stats["return_status"]))

    def _collocation(self, w: np.ndarray, g: np.ndarray, p: np.ndarray, stats: dict, solve_time: float
                     ) -> CollocationSolution:
        nx, nu, N, d = self.shape
        xs, us = variable_scales(self._x_scale_nominal, p[_INDEX["transmission_ratio"]])
        i = 1
        x_nodes = w[i:i + nx * (N + 1)].reshape(N + 1, nx) * xs; i += nx * (N + 1)
        x_colloc = w[i:i + nx * d * N].reshape(N, d, nx) * xs; i += nx * d * N
        u = w[i:i + nu * N].reshape(N, nu) * us
        violation = float(max(np.max(self.lbg - g, initial=0.0), np.max(g - self.ubg, initial=0.0)))
        return CollocationSolution(
            final_time_s=float(w[0]), fractions=self.fractions, tau=self.tau, x_nodes=x_nodes, x_colloc=x_colloc,
            u=u, success=bool(stats["success"]), status=str(stats["return_status"]),
            iterations=int(stats["iter_count"]), solve_time_s=solve_time, build_time_s=0.0,
            constraint_violation=violation)


def variable_scales(x_scale_nominal: np.ndarray, transmission_ratio: float) -> tuple[np.ndarray, float]:
    """The parametric NLP's state and control scales: ocp/'s nominal ones, drum speed and acceleration in
    engine units (2100 rpm, 500 rpm/s) through the ratio."""
    per_rpm = RPM_TO_RAD_S / transmission_ratio
    xs = np.array(x_scale_nominal, dtype=float)
    xs[9] = SCALING_LIMITS.engine_rpm_max * per_rpm
    return xs, SCALING_LIMITS.engine_rpm_rate_max * per_rpm


def initial_guess(problem: MinimumTimeLowering, solution: LoweringSolution) -> np.ndarray:
    """An ocp/ solution of `problem` as the parametric NLP's variable vector (no NLP needs building)."""
    coll = solution.collocation
    xs, us = variable_scales(problem.problem().x_scale, problem.params.transmission_ratio)
    return np.concatenate([[coll.final_time_s], (coll.x_nodes / xs).ravel(),
                           (coll.x_colloc.reshape(-1, xs.size) / xs).ravel(), coll.u.ravel() / us,
                           [problem.simulator.start.prestretch_m / PRESTRETCH_SCALE_M]])


@dataclass(frozen=True)
class OptimumOutputs:
    """The outputs of one (re-)solved optimum, from its re-simulation by ocp/'s `verify`."""

    final_time_s: float
    lowering_time_s: float
    peak_tension_N: float
    min_tension_N: float
    residual_sway_rad: float
    passed: bool
    iterations: int
    solve_time_s: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def verified_outputs(params: Parameters, limits: Limits, disabled: tuple[str, ...], variant: dict,
                     solution: ParametricSolution) -> OptimumOutputs:
    """Re-simulate a parametric optimum with ocp/'s verification on the parameters it was solved for."""
    problem = MinimumTimeLowering(params, limits, disabled=disabled, cable=variant["cable"],
                                  unilateral=variant["unilateral"])
    schedule = problem.schedule(solution.collocation)
    verification: Verification = problem.verify(schedule)
    tension = verification.trajectory.tension_N
    return OptimumOutputs(solution.final_time_s, float(verification.lowering_time_s), float(tension.max()),
                          float(tension.min()), float(verification.residual_sway_rad), bool(verification.passed),
                          solution.iterations, solution.solve_time_s)


# --- per-process cache, for the Dask workers -----------------------------------------------------------

@dataclass(frozen=True)
class OptimumSpec:
    """What a worker needs to rebuild the parametric NLP: parameters, limits, switches, variant and mesh."""

    params: Parameters
    limits: Limits
    disabled: tuple[str, ...]
    cable: str
    unilateral: bool
    fractions: tuple[float, ...]
    degree: int
    nominal_w: tuple[float, ...]  # the nominal optimum in the parametric NLP's variables (the warm start)


_PARAMETRIC: dict = {}


def _key(spec: OptimumSpec) -> tuple:
    return (spec.params, spec.limits, spec.disabled, spec.cable, spec.unilateral, spec.fractions, spec.degree)


def parametric_for(spec: OptimumSpec) -> ParametricLowering:
    """The parametric NLP for a spec, built once per process (an NLP build takes seconds)."""
    key = _key(spec)
    if key not in _PARAMETRIC:
        problem = MinimumTimeLowering(spec.params, spec.limits, disabled=spec.disabled, cable=spec.cable,
                                      unilateral=spec.unilateral)
        _PARAMETRIC[key] = ParametricLowering(problem, np.array(spec.fractions), spec.degree)
    return _PARAMETRIC[key]


def spec_for(problem: MinimumTimeLowering, solution: LoweringSolution) -> OptimumSpec:
    """The picklable description of the parametric NLP on an ocp/ solution's mesh, warm-started from it."""
    coll = solution.collocation
    return OptimumSpec(problem.params, problem.limits, problem.disabled, problem.variant["cable"],
                       problem.variant["unilateral"], tuple(float(v) for v in coll.fractions), int(coll.tau.size),
                       tuple(float(v) for v in initial_guess(problem, solution)))


def solve_nominal(spec: OptimumSpec) -> dict:
    """Solve the parametric NLP at the nominal parameters from the spec's guess and re-simulate it: the
    optimum, its variable vector and dV*/dp for every parameter (a batch task, so that the NLP is built
    on a worker, which then keeps it for the re-solves)."""
    parametric = parametric_for(spec)
    solution = parametric.solve(spec.params, guess=np.array(spec.nominal_w))
    if not solution.success:
        raise ParametricSolveFailed(f"nominal parameters: IPOPT {solution.status} after {solution.iterations} iterations")
    out = verified_outputs(spec.params, spec.limits, spec.disabled,
                           {"cable": spec.cable, "unilateral": spec.unilateral}, solution)
    return {"outputs": out.as_dict(), "objective": solution.objective, "gradient": solution.objective_gradient,
            "w": solution.w.tolist()}


def resolve(spec: OptimumSpec, overrides: dict[str, float]) -> dict:
    """Re-solve the optimum for the nominal parameters with `overrides`, warm-started from the nominal optimum,
    and re-simulate it: a batch task (runs on a Dask worker)."""
    parametric = parametric_for(spec)
    params = spec.params.replace(**overrides)
    solution = parametric.solve(params, guess=np.array(spec.nominal_w))
    if not solution.success:
        raise ParametricSolveFailed(f"IPOPT: {solution.status} after {solution.iterations} iterations")
    out = verified_outputs(params, spec.limits, spec.disabled, {"cable": spec.cable, "unilateral": spec.unilateral},
                           solution)
    return {**out.as_dict(), "objective": solution.objective}


def solve_optimum(params: Parameters, limits: Limits) -> tuple[LoweringSolution, dict]:
    """ocp/'s minimum-time solution from a cold start and the parametric NLP's nominal optimum on its mesh
    (`solve_nominal`): one task, so that a worker can do it while others run simulations, and then keep
    the parametric NLP for the re-solves. Raises ocp/'s InfeasibleLimits or SolveFailed."""
    problem = MinimumTimeLowering(params, limits)
    solution = problem.solve()
    return solution, solve_nominal(spec_for(problem, solution))
