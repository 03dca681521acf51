"""A site class and its robust schedule: the sites an operator's manual allows, one triggered schedule for all
of them, and its check on gusty winds it was not designed on.

A site class is a range of mean winds (head to tail), of slopes and a set of grounds. Its robust schedule
(`ocp.robust.RobustLowering`) is designed on the class's corners in steady wind, then re-simulated on
`GustTask`s: sites drawn in the class, each with an EN 1991-1-4 turbulent wind about its mean (a seed each).
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
from pathlib import Path
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from analysis import Runner, run_batch
from controllers import OperatingRange
from controllers.safety import WIND_LOG_S
from dynamics.drive import SpeedTable
from dynamics.errors import InputError, WindError
from dynamics.ground import GROUNDS
from dynamics.parameters import Parameters
from dynamics.simulate import Simulator, Trajectory
from dynamics.wind import RECORD_S, Turbulence, WindSeries, turbulent_wind
from ocp import VERIFY_TOLERANCE, Limits, MinimumTimeLowering, SolveFailed
from ocp.constraints import ConstraintReport
from ocp.robust import RobustLowering, RobustSolution, TriggeredSchedule, verify_triggered
from ocp.schedule import ScheduleError

from .envelope import SiteTask, site_parameters, start_tension_N

__all__ = ["SiteClass", "GustTask", "gusty_start", "held_reports", "gust_head_limit", "operating_range", "load_robust_schedule", "precheck_corners", "DesignRound", "design_schedule", "check_site_class", "DESIGN_ROUNDS", "GUST_SPIN_UP_S", "SITE_CLASS_SLOPE_LIMIT_DEG", "SITE_CLASS_WIND_LIMIT_M_S"]

SITE_CLASS_WIND_LIMIT_M_S = 25.0  # the envelope grid's range of mean winds
SITE_CLASS_SLOPE_LIMIT_DEG = math.degrees(0.2)  # Parameters.slope_rad's range
DESIGN_ROUNDS = 4  # solves of the scenario generation before the design gives up
#: A gusty site's bridge is held in its wind this long before the lowering starts [s], so that the lowering
#: starts in the state the gusts have put it in (≈ 5 integral time scales L/v at 8 m/s and the default 44 m),
#: not in the mean wind's equilibrium with a jump in the wind at t = 0.
GUST_SPIN_UP_S = 30.0


@dataclass(frozen=True)
class SiteClass:
    """The sites one robust schedule serves: mean winds from head_wind_m_s (from the front) to tail_wind_m_s
    (from behind), slopes from slope_min_deg to slope_max_deg (+ rising towards the gap), the grounds listed.

    The default class is what the envelope allows with a margin on the paper's bridge (docs/site.md): head
    winds to 8 m/s (the span's wind load then halves the start's cable stretch), tail winds to 1.5 m/s (the
    start alone reaches the tension limit at 3.4 m/s), level to rising slopes to 5° (a falling slope of 0.5°
    reaches it), any ground from rigid pavement to soft soil.

    Parameters
    ----------
    head_wind_m_s : float
        Strongest mean head wind [m/s], in [0, 25].
    tail_wind_m_s : float
        Strongest mean tail wind [m/s], in [0, 25].
    slope_min_deg, slope_max_deg : float
        Slope range [°], within ±11.46 (0.2 rad), min ≤ max.
    grounds : tuple of str
        Ground classes (`dynamics.ground.GROUNDS`), the softest and the stiffest in range.
    turbulence : Turbulence
        The gusts' intensity and length scale (EN 1991-1-4 at 5 m over terrain category II by default).

    Raises
    ------
    InputError
        If a field is out of range, named with its unit.
    """

    head_wind_m_s: float = 8.0
    tail_wind_m_s: float = 1.5
    slope_min_deg: float = 0.0
    slope_max_deg: float = 5.0
    grounds: tuple[str, ...] = ("rigid", "soft")
    turbulence: Turbulence = field(default_factory=Turbulence)

    def __post_init__(self) -> None:
        for name in ("head_wind_m_s", "tail_wind_m_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not 0.0 <= value <= SITE_CLASS_WIND_LIMIT_M_S:
                raise InputError(f"{name} [m/s], allowed [0, {SITE_CLASS_WIND_LIMIT_M_S:g}]: got {value!r}")
        for name in ("slope_min_deg", "slope_max_deg"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not abs(value) <= SITE_CLASS_SLOPE_LIMIT_DEG:
                raise InputError(f"{name} [°], allowed [-{SITE_CLASS_SLOPE_LIMIT_DEG:.2f}, "
                                 f"{SITE_CLASS_SLOPE_LIMIT_DEG:.2f}] (0.2 rad): got {value!r}")
        if self.slope_min_deg > self.slope_max_deg:
            raise InputError(f"slope_min_deg [°] must not exceed slope_max_deg: got {self.slope_min_deg} > "
                             f"{self.slope_max_deg}")
        unknown = [g for g in self.grounds if g not in GROUNDS]
        if not self.grounds or unknown:
            raise InputError(f"grounds: one or more of {sorted(GROUNDS)}, got {list(self.grounds)}")
        for name in ("head_wind_m_s", "tail_wind_m_s", "slope_min_deg", "slope_max_deg"):
            object.__setattr__(self, name, float(getattr(self, name)) + 0.0)  # + 0.0: no -0 in names and reports

    @property
    def calm(self) -> bool:
        """The class is calm air only: its gusts, which scale with the mean wind, are nil."""
        return self.head_wind_m_s == 0.0 and self.tail_wind_m_s == 0.0

    @property
    def winds_m_s(self) -> tuple[float, ...]:
        """The class's corner winds [m/s], signed (+ towards the gap): head, calm, tail (without repeats)."""
        return tuple(sorted({0.0 - self.head_wind_m_s, 0.0, self.tail_wind_m_s}))  # 0.0 - 0.0 is +0

    @property
    def slopes_deg(self) -> tuple[float, ...]:
        """The class's corner slopes [°] (and level ground, if inside the range)."""
        inside = [0.0] if self.slope_min_deg <= 0.0 <= self.slope_max_deg else []
        return tuple(sorted({float(self.slope_min_deg), float(self.slope_max_deg), *inside}))

    def describe(self) -> str:
        """One line for a report."""
        return (f"mean winds from {self.head_wind_m_s:g} m/s head to {self.tail_wind_m_s:g} m/s tail, slopes "
                f"{self.slope_min_deg:g}° to {self.slope_max_deg:g}°, grounds {', '.join(self.grounds)}; "
                + ("no gusts (a calm class: gusts scale with the mean wind)" if self.calm else
                   f"gusts of turbulence intensity {self.turbulence.intensity:.3g} (length scale "
                   f"{self.turbulence.length_scale_m:g} m)"))

    def corner_sites(self) -> list[dict]:
        """Every corner wind × slope × ground, calm and level on the first ground first.

        Returns
        -------
        list of dict
            Sites {"wind_speed_m_s", "slope_deg", "ground"} (the items of `robustness.envelope.SiteTask`).
        """
        order = sorted(itertools.product(self.winds_m_s, self.slopes_deg, self.grounds),
                       key=lambda c: (c[0] != 0.0, c[1] != 0.0, self.grounds.index(c[2]), c))
        return [{"wind_speed_m_s": w, "slope_deg": s, "ground": g} for w, s, g in order]

    @staticmethod
    def site_name(site: dict) -> str:
        """A site's name in reports: ``wind <v> m/s, slope <a>°, <ground>``."""
        return f"wind {site['wind_speed_m_s']:+g} m/s, slope {site['slope_deg']:g}°, {site['ground']}"

    def corners(self, base: Parameters) -> dict[str, Parameters]:
        """The scenarios the robust schedule is designed on: the bridge on every corner site, steady wind.

        Parameters
        ----------
        base : Parameters
            The bridge.

        Returns
        -------
        dict of str to Parameters
            By `site_name`, in `corner_sites` order.
        """
        return {self.site_name(c): site_parameters(base, c["wind_speed_m_s"], c["slope_deg"], c["ground"])
                for c in self.corner_sites()}

    def gust_items(self, count: int, seed: int = 0) -> list[dict]:
        """Sites drawn uniformly in the class, each with its own turbulence seed: the robust schedule's check.

        Parameters
        ----------
        count : int
            How many, ≥ 1.
        seed : int
            Seed of the draw; the turbulence seeds are seed·1000 + k.

        Returns
        -------
        list of dict
            Items of `GustTask`: mean wind, slope, ground, turbulence seed.
        """
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise InputError(f"count [-]: a whole number ≥ 1, got {count!r}")
        rng = np.random.default_rng(seed)
        return [{"wind_speed_m_s": float(rng.uniform(-self.head_wind_m_s, self.tail_wind_m_s)),
                 "slope_deg": float(rng.uniform(self.slope_min_deg, self.slope_max_deg)),
                 "ground": self.grounds[int(rng.integers(len(self.grounds)))], "seed": int(seed * 1000 + k)}
                for k in range(count)]


def gusty_start(simulator: Simulator, mean_wind_m_s: float, turbulence: Turbulence, seed: int,
                duration_s: float) -> tuple[Trajectory, WindSeries, WindSeries]:
    """A lowering's start in gusts: the bridge held GUST_SPIN_UP_S in a turbulent wind with the drum stopped.

    Parameters
    ----------
    simulator : Simulator
        The bridge on its site (its steady wind the mean).
    mean_wind_m_s : float
        The mean wind [m/s].
    turbulence : Turbulence
        The gusts' intensity and length scale.
    seed : int or stream
        The record's seed, or a Gaussian stream of (seed, weight) pairs (`dynamics.turbulent_wind`).
    duration_s : float
        How long the lowering after the spin-up may take [s].

    Returns
    -------
    tuple of Trajectory, WindSeries, WindSeries
        The held run (its last state the lowering's start), the wind from the lowering's start over duration_s,
        and the whole record (`RECORD_S` long, periodic: the held run's wind on its own time, and what the
        anemometer's logger read before it).
    """
    longest_s = RECORD_S - WIND_LOG_S
    if not 0.0 < duration_s <= longest_s:
        raise WindError(f"duration_s [s], allowed (0, {longest_s:g}]: the record's {RECORD_S:g} s less the "
                        f"anemometer's log of {WIND_LOG_S:g} s before the start, which is its end: got {duration_s!r}")
    run_in = turbulent_wind(mean_wind_m_s, turbulence, GUST_SPIN_UP_S + duration_s, seed=seed)
    held = simulator.run(SpeedTable.constant(0.0), t_max_s=GUST_SPIN_UP_S, events=(), wind=run_in)
    return held, run_in.after(GUST_SPIN_UP_S), turbulent_wind(mean_wind_m_s, turbulence, RECORD_S, seed=seed)


def held_reports(lowering: MinimumTimeLowering, held: Trajectory) -> dict[str, ConstraintReport]:
    """The lowering's path constraints (its `constraints`: tension, slack, overload, braking) reported on the run
    with the drum held before it starts, so that one definition of passing covers both phases.

    Parameters
    ----------
    lowering : MinimumTimeLowering
        The bridge on its site, and the limits.
    held : Trajectory
        The run with the drum held (`gusty_start`).

    Returns
    -------
    dict of str to ConstraintReport
        Each constraint's report on the held run, by name.
    """
    return {name: constraint.report(held) for name, constraint in lowering.constraints.items()}


@dataclass(frozen=True)
class GustTask:
    """A batch task: the robust schedule on one site of the class in a turbulent wind; picklable.

    The bridge is held GUST_SPIN_UP_S in the turbulent wind before the schedule starts, from that state. A site
    passes when every limit holds in both phases: while held (`held_reports`) and during the lowering.

    Returns passed, failed (the limits broken beyond VERIFY_TOLERANCE: the lowering's names, and "<name> (held)" for
    the held phase's), lowering_time_s, end_error_rad, peak_tension_N, min_tension_N, overload_N (the largest
    |T - T_static|, as its overload limit reads it) and residual_sway_rad of the lowering, peak_gust_m_s (the strongest
    tail-ward wind of the lowering), held_peak_tension_N, held_min_tension_N and held_overload_N (the same limits'
    figures while the drum is held before the lowering: the gusts alone), and lever_arm_min_m (the cable's shortest lever arm about the hinge in both
    phases: how close the span came to the cable's dead centre).

    Parameters
    ----------
    schedule : TriggeredSchedule
        The robust schedule.
    base : Parameters
        The bridge.
    limits : Limits
        The limits it must meet.
    turbulence : Turbulence
        The gusts' intensity and length scale.
    """

    schedule: TriggeredSchedule
    base: Parameters
    limits: Limits
    turbulence: Turbulence

    def __call__(self, item: dict) -> dict:
        params = site_parameters(self.base, item["wind_speed_m_s"], item["slope_deg"], item["ground"])
        lowering = MinimumTimeLowering(params, self.limits)
        held, wind, _ = gusty_start(lowering.simulator, item["wind_speed_m_s"], self.turbulence, item["seed"],
                                    float(self.schedule.t_s[-1]) + 60.0)
        triggered, verification = verify_triggered(lowering, self.schedule, wind, initial_state=held.states[-1])
        tr = triggered.run.trajectory
        window = triggered.run.window
        held_worst = held_reports(lowering, held)
        failed = _broken(verification.worst) + (["engine"] if verification.engine_problems else []) + [
            f"{name} (held)" for name in _broken(held_worst)]
        return {"passed": not failed, "failed": failed,
                "lowering_time_s": verification.lowering_time_s if math.isfinite(verification.lowering_time_s) else None,
                "end_error_rad": verification.worst["end_reached"].worst_value,
                "peak_tension_N": float(np.max(tr.tension_N[window])),
                "min_tension_N": float(np.min(tr.tension_N[window])),
                "overload_N": abs(verification.worst["overload"].worst_value),
                "residual_sway_rad": verification.residual_sway_rad,
                "peak_gust_m_s": float(np.max(wind(tr.t_s[window]))),
                # before the lowering, with the drum held: what the gusts alone do (the lowering's constraints)
                "held_peak_tension_N": held_worst["tension"].worst_value,
                "held_min_tension_N": held_worst["slack"].worst_value,
                "held_overload_N": abs(held_worst["overload"].worst_value),
                "lever_arm_min_m": float(min(np.min(held["cable_lever_arm_m"]),
                                             np.min(tr["cable_lever_arm_m"][window])))}


def _broken(worst: dict[str, ConstraintReport]) -> list[str]:
    """The names of the reports broken beyond VERIFY_TOLERANCE, sorted."""
    return sorted(name for name, report in worst.items() if report.relative_violation > VERIFY_TOLERANCE)


@dataclass(frozen=True)
class DesignRound:
    """One solve of the scenario generation: the corners designed on, IPOPT's figures, the corners that failed.

    Parameters
    ----------
    scenarios : tuple of str
        The corners the NLP had.
    iterations : int
        IPOPT iterations.
    solve_time_s : float
        Wall time of IPOPT [s].
    failing : tuple of str
        The corners whose re-simulation broke a limit with that round's schedule.
    """

    scenarios: tuple[str, ...]
    iterations: int
    solve_time_s: float
    failing: tuple[str, ...]


def gust_head_limit(site_class: SiteClass, gusts: list[dict]) -> dict:
    """The mean head-wind limit the gust check leaves a class: the strongest head wind of a passing gusty site below
    the weakest failing one, rounded down to 0.1 m/s; the class's own when every site passes.

    Parameters
    ----------
    site_class : SiteClass
        The class.
    gusts : list of dict
        The gusty sites' records (wind_speed_m_s and passed, as `GustTask` returns them).

    Returns
    -------
    dict
        head_wind_max_m_s (None: no limit could be derived), weakest_failing_head_wind_m_s and
        strongest_passing_head_wind_m_s (the sample's figures behind it, None where none), sites, failing, and
        reason (how the limit was found, or why none was).
    """
    failed = [g for g in gusts if not g["passed"]]
    found = {"head_wind_max_m_s": None, "weakest_failing_head_wind_m_s": None,
             "strongest_passing_head_wind_m_s": None, "sites": len(gusts), "failing": len(failed)}
    if not failed:
        return {**found, "head_wind_max_m_s": float(site_class.head_wind_m_s),
                "reason": f"every one of the {len(gusts)} gusty sites passes: the class's own head wind"}
    not_head = [g["wind_speed_m_s"] for g in failed if g["wind_speed_m_s"] >= 0.0]
    if not_head:
        return {**found, "reason": f"{len(not_head)} of the {len(failed)} failing gusty sites are in calm air or a "
                                   f"tail wind (up to {max(not_head):+.2f} m/s mean): no head-wind limit excludes them"}
    weakest = min(-g["wind_speed_m_s"] for g in failed)
    below = [-g["wind_speed_m_s"] for g in gusts if g["passed"] and 0.0 < -g["wind_speed_m_s"] < weakest]
    found["weakest_failing_head_wind_m_s"] = weakest
    if not below:
        return {**found, "reason": f"no gusty site in a head wind below the weakest failing one ({weakest:.2f} m/s "
                                   "mean) passes: the sample bounds no limit"}
    strongest = max(below)
    return {**found, "head_wind_max_m_s": math.floor(10 * strongest) / 10, "strongest_passing_head_wind_m_s": strongest,
            "reason": f"every failing gusty site has a mean head wind of {weakest:.2f} m/s or more; the strongest "
                      f"passing one below it, {strongest:.2f} m/s, rounded down to 0.1 m/s (a bound only as fine as the "
                      f"{len(gusts)} sites sampled)"}


def operating_range(site_class: SiteClass, gust_limit: dict) -> dict:
    """The sites the class's schedule may start on: the class's mean winds and slopes as the pre-start interlock reads
    them (`controllers.OperatingRange`'s fields), its head wind narrowed to the gust limit when one was derived, and
    its grounds.

    Parameters
    ----------
    site_class : SiteClass
        The class.
    gust_limit : dict
        Its `gust_head_limit`.

    Returns
    -------
    dict
        head_wind_max_m_s, tail_wind_max_m_s [m/s], slope_min_rad, slope_max_rad [rad], source (what the range is),
        grounds (the class's).
    """
    limit = gust_limit["head_wind_max_m_s"]
    narrowed = site_class if limit is None or limit >= site_class.head_wind_m_s else \
        dataclasses.replace(site_class, head_wind_m_s=limit)
    if limit is None:
        gusts = f"no gust limit derived ({gust_limit['reason']}): in gusts the class's head wind is not verified"
    elif narrowed is site_class:
        gusts = "every gusty site passed"
    else:
        gusts = f"head wind narrowed from {site_class.head_wind_m_s:g} m/s by the gust check"
    span = OperatingRange.of_site_class(narrowed)
    return {**dataclasses.asdict(span), "source": f"{span.source}; {gusts}", "grounds": list(site_class.grounds)}



def load_robust_schedule(path: str | Path) -> tuple[TriggeredSchedule, OperatingRange, tuple[str, ...]]:
    """A site class's robust_schedule.json as a PLC loads it: the schedule (`TriggeredSchedule.from_json`'s checks)
    and the sites it may start on, which must be its class narrowed by its gust limit (`operating_range`).

    Parameters
    ----------
    path : str or Path
        The file written by the envelope study.

    Returns
    -------
    tuple
        The schedule, its `controllers.OperatingRange` (the pre-start interlock's) and its grounds. A range that is
        not its class's narrowed by the file's gust limit (a widened head wind, a missing field) raises
        ScheduleError naming the file and the field.
    """
    schedule = TriggeredSchedule.from_json(path)
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    try:
        site_class = SiteClass(**{**data["site_class"], "grounds": tuple(data["site_class"]["grounds"]),
                                  "turbulence": Turbulence(**data["site_class"]["turbulence"])})
        stated, expected = data["operating_range"], operating_range(site_class, data["gust_limit"])
        fields = ("head_wind_max_m_s", "tail_wind_max_m_s", "slope_min_rad", "slope_max_rad")
        stated_values = {name: float(stated[name]) for name in fields}
        grounds = tuple(stated["grounds"])
    except (KeyError, TypeError, ValueError, InputError) as exc:
        raise ScheduleError(f"{path}: site_class, gust_limit or operating_range missing or malformed "
                            f"({type(exc).__name__}: {exc})") from exc
    for name in fields:
        if not math.isclose(stated_values[name], expected[name], rel_tol=1e-9, abs_tol=1e-12):
            raise ScheduleError(f"{path}: operating_range.{name} {stated_values[name]:g} is not its site class's "
                                f"narrowed by its gust limit ({expected[name]:g}); correct or drop the edit")
    if grounds != tuple(expected["grounds"]):
        raise ScheduleError(f"{path}: operating_range.grounds {list(grounds)} are not its site class's "
                            f"{expected['grounds']}")
    return schedule, OperatingRange(**{name: stated_values[name] for name in fields}, source=stated["source"]), grounds

def precheck_corners(site_class: SiteClass, base: Parameters, limits: Limits) -> None:
    """Refuse a class with a corner whose start or end alone breaks a limit, before any work.

    Parameters
    ----------
    site_class : SiteClass
        The class.
    base : Parameters
        The bridge.
    limits : Limits
        The limits.

    Raises
    ------
    InputError
        Naming the first such corner, what it breaks, and that the class must be narrowed.
    """
    for name, params in site_class.corners(base).items():
        issues = MinimumTimeLowering(params, limits).precheck()
        if issues:
            raise InputError(f"site class: the corner {name!r} has no schedule whatever the drive ({issues[0]}); "
                             "narrow the class (--class-head-wind, --class-tail-wind, --class-slopes, --class-grounds)")


def design_schedule(site_class: SiteClass, base: Parameters, limits: Limits,
                    progress: Callable[[str], None] | None = None) -> tuple[RobustSolution, list[DesignRound]]:
    """The robust schedule of a site class, by scenario generation: designed on the calm level corner and the
    corners of the highest and lowest start tension, re-simulated on every corner, the failing ones added
    and the NLP solved again from the last schedule, until every corner passes (at most DESIGN_ROUNDS).

    Parameters
    ----------
    site_class : SiteClass
        The class.
    base : Parameters
        The bridge (on the paper's site; the class sets the site).
    limits : Limits
        The limits.
    progress : callable or None
        Called with one line per round.

    Returns
    -------
    tuple of RobustSolution and list of DesignRound
        The last round's solution with every corner's run and verification, and the rounds.

    Raises
    ------
    InfeasibleLimits
        If a corner's start or end alone breaks a limit.
    SolveFailed
        If IPOPT does not converge, or corners still fail after DESIGN_ROUNDS rounds.
    """
    corners = site_class.corners(base)
    tension = {name: start_tension_N(params) for name, params in corners.items()}
    active = list(dict.fromkeys([next(iter(corners)), max(tension, key=tension.get), min(tension, key=tension.get)]))
    lowerings = {name: MinimumTimeLowering(params, limits) for name, params in corners.items()}
    rounds, guess = [], None
    for _ in range(DESIGN_ROUNDS):
        solution = RobustLowering({name: corners[name] for name in active}, limits).solve(guess)
        checked = {name: verify_triggered(lowering, solution.schedule) for name, lowering in lowerings.items()}
        failing = tuple(name for name, (_, verification) in checked.items() if not verification.passed)
        rounds.append(DesignRound(tuple(active), solution.iterations, solution.solve_time_s, failing))
        if progress:
            progress(f"robust schedule on {len(active)} of {len(corners)} corners: {solution.iterations} IPOPT "
                     f"iterations, {solution.solve_time_s:.1f} s; {len(failing)} corners fail")
        if not failing:
            return dataclasses.replace(solution, runs={n: c[0] for n, c in checked.items()},
                                       verifications={n: c[1] for n, c in checked.items()}), rounds
        active += list(failing)
        guess = solution.schedule
    raise SolveFailed([], f"corners still failing after {DESIGN_ROUNDS} rounds: {', '.join(rounds[-1].failing)}")


def check_site_class(runner: Runner, site_class: SiteClass, params: Parameters, limits: Limits, gusts: int,
                     checkpoint: Path | None = None, progress: Callable[[str], None] | None = None) -> tuple[dict, dict]:
    """The class's robust schedule, each corner's own optimum beside it (a batch), and its check on gusty sites
    (a batch).

    Parameters
    ----------
    runner : Runner
        Where the batches run (started).
    site_class : SiteClass
        The class.
    params : Parameters
        The bridge, on the paper's site.
    limits : Limits
        The limits.
    gusts : int
        Gusty sites to check, ≥ 1.
    checkpoint : Path or None
        Folder of the batches' checkpoints.
    progress : callable or None
        Called with lines of progress.

    Returns
    -------
    tuple of dict
        The JSON-able figures (class, schedule, design rounds, corners, gusty sites), and each corner's run
        sampled for a figure (t_s, engine_rpm, above_horizontal_rad, tension_N, trigger_time_s).
    """
    t_start = time.perf_counter()
    if progress:
        progress(f"site class: {site_class.describe()}")
    solution, rounds = design_schedule(site_class, params, limits, progress)
    schedule = solution.schedule
    corner_sites = site_class.corner_sites()
    own = run_batch(runner, "corner_optima", SiteTask(params, limits), corner_sites, checkpoint=checkpoint,
                    context={"base": params.to_dict(), "limits": limits.to_dict()}, chunk_size=1, progress=progress)
    corners = []
    for site, record in zip(corner_sites, own.records):
        name = SiteClass.site_name(site)
        verification, run = solution.verifications[name], solution.runs[name]
        own_time = (record.outputs or {}).get("lowering_time_s")
        corners.append({**site, "name": name, "passed": verification.passed,
                        "lowering_time_s": verification.lowering_time_s, "own_optimum_s": own_time,
                        "trigger_time_s": run.trigger_time_s,
                        "end_error_rad": verification.worst["end_reached"].worst_value,
                        "peak_tension_N": verification.worst["tension"].worst_value if "tension" in verification.worst
                        else None, "residual_sway_rad": verification.residual_sway_rad})
    items = site_class.gust_items(gusts)
    checked = run_batch(runner, "gusts", GustTask(schedule, params, limits, site_class.turbulence), items,
                        checkpoint=checkpoint, context={"schedule": schedule.to_dict(), "limits": limits.to_dict(),
                                                        "base": params.to_dict()}, progress=progress)
    gusty = [{**r.inputs, **(r.outputs or {"passed": False, "failed": ["error"], "error": r.error})}
             for r in checked.records]
    gust_limit = gust_head_limit(site_class, gusty)
    curves = {c["name"]: _curve(solution.runs[c["name"]], params) for c in corners}
    nominal_run = solution.runs[SiteClass.site_name(corner_sites[0])]
    nominal = nominal_run.run.trajectory
    ramp = (nominal.t_s >= (nominal_run.trigger_time_s or nominal_run.stop_time_s)) & (nominal.t_s <= nominal_run.stop_time_s)
    above = nominal["centroid_angle_rad"] - nominal.params.end_centroid_angle_rad
    span_per_drum = float((above[ramp][0] - above[ramp][-1])
                          / (nominal["drum_angle_rad"][ramp][-1] - nominal["drum_angle_rad"][ramp][0]))
    return {"class": dataclasses.asdict(site_class), "description": site_class.describe(),
            "start_lever_arm_m": float(nominal["cable_lever_arm_m"][0]), "span_per_drum_rad_rad": span_per_drum,
            "schedule": schedule.to_dict(), "rounds": [dataclasses.asdict(r) for r in rounds],
            "corners": corners, "gusts": gusty, "gust_limit": gust_limit,
            "operating_range": operating_range(site_class, gust_limit), "elapsed_s": time.perf_counter() - t_start}, curves


def _curve(triggered, params: Parameters) -> dict:
    """A corner's run for the figure: time, engine rpm, the span's angle above horizontal, the cable tension."""
    tr = triggered.run.trajectory
    window = triggered.run.window
    return {"t_s": tr.t_s[window], "engine_rpm": tr.engine_rpm[window],
            "above_horizontal_rad": (tr["centroid_angle_rad"] - params.end_centroid_angle_rad)[window],
            "tension_N": tr.tension_N[window], "trigger_time_s": triggered.trigger_time_s}
